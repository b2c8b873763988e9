#include "cli/archive_tools.hpp"

#include "codec/block_codec.hpp"

#include <algorithm>
#include <cmath>
#include <string>

#include "cli/common.hpp"
#include "archive/tsp.hpp"
#include "core/parallel.hpp"
#include "preprocess/preprocess.hpp"

namespace tvz::cli {

ArchiveInfo read_archive_info(const archive::ArchiveReader& r, const std::string& path) { return unwrap(archive::read_info(r, path)); }

DecodedVolume decode_volume(archive::ArchiveReader& r, const ArchiveInfo& info, size_t node, int field, int level) {
  const auto& layout = r.layout();
  const int B = layout.block_size;
  if (level < 1 || level > B || (level & (level - 1)) != 0)
    throw InputError("level " + std::to_string(level) + " is not one of 1, 2, 4, ..., " + std::to_string(B));
  const int stride = B / level;
  DecodedVolume out;
  out.grid = info.grid;
  for (int a = 0; a < 3; ++a) {
    out.grid.dims[a] = (info.grid.dims[a] + stride - 1) / stride;
    out.grid.spacing[a] = info.grid.spacing[a] * stride;
  }
  const auto& d = out.grid.dims;
  out.values.assign(static_cast<size_t>(out.grid.voxel_count()), 0.0f);
  const auto bg = layout.block_grid();
  const auto& f = info.fields[static_cast<size_t>(field)];
  auto quantizer = preprocess::Quantizer::make(f.lo, f.hi, f.bits);
  if (!quantizer) throw_error(quantizer.error());
  const preprocess::Quantizer q = *quantizer;
  // Reconstruct serially (through the TSP parent chain; per-step archives: one decode per
  // block), scatter in parallel. The reads are gathered per batch of blocks (a quarter of the
  // reader's cache budget, so a batch stays cached until it is used): one pass over the file.
  // Wide fields: the full-width codes (the bound holds on them), lo + c·(hi − lo)/levels.
  const int w = r.sample_bits(field);
  const double wlevels = static_cast<double>(codec::sample_levels(w));
  auto value_of = [&](uint32_t c) -> double {
    if (w <= 16) return q.dequantize(c);
    if (!(q.hi > q.lo)) return q.lo;
    if (c >= codec::sample_levels(w)) return q.hi;
    return q.lo + (q.hi - q.lo) * (static_cast<double>(c) / wlevels);
  };
  std::vector<std::vector<uint32_t>> blocks(static_cast<size_t>(layout.block_count()));
  const uint64_t batch_bytes = std::max<uint64_t>(r.cache_budget() / 4, 1);
  for (int64_t b0 = 0; b0 < layout.block_count();) {
    std::vector<archive::BlockRef> batch, links;
    uint64_t bytes = 0;
    int64_t b1 = b0;
    for (; b1 < layout.block_count() && (b1 == b0 || bytes < batch_bytes); ++b1) {
      batch.push_back({node, field, b1, level});
      links.clear();
      if (r.append_chain_reads(node, field, b1, level, links).ok())
        for (const auto& k : links)
          if (auto n = r.level_size(k.node, k.field, k.block, k.level)) bytes += *n;
    }
    check(archive::prefetch_blocks(r, batch));
    for (int64_t b = b0; b < b1; ++b) {
      auto rec = archive::reconstruct_block_wide(r, node, field, b, level, &out.compressed_bytes);
      if (!rec) throw InputError("node " + std::to_string(node) + " field " + f.name + " block " + std::to_string(b) + ": " + rec.error().message);
      blocks[static_cast<size_t>(b)] = std::move(*rec);
    }
    b0 = b1;
  }
  parallel_for(layout.block_count(), 8, [&](int64_t b0, int64_t b1) {
    for (int64_t b = b0; b < b1; ++b) {
      const auto& block = blocks[static_cast<size_t>(b)];
      const int64_t bx = b % bg[0], by = b / bg[0] % bg[1], bz = b / (bg[0] * bg[1]);
      for (int k = 0; k < level; ++k) {
        const int64_t z = bz * level + k;
        if (z >= d[2]) break;
        for (int j = 0; j < level; ++j) {
          const int64_t y = by * level + j;
          if (y >= d[1]) break;
          for (int i = 0; i < level; ++i) {
            const int64_t x = bx * level + i;
            if (x >= d[0]) break;
            out.values[static_cast<size_t>((z * d[1] + y) * d[0] + x)] =
                static_cast<float>(value_of(block[static_cast<size_t>((k * level + j) * level + i)]));
          }
        }
      }
    }
  });
  return out;
}

}  // namespace tvz::cli
