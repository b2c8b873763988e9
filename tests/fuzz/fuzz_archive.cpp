// Fuzz target: hostile bytes as a .tvz archive, as they are and with every checksum recomputed
// (reseal_archive.hpp, so mutations also reach the table validation behind the checksums).
// Opening validates every table; every block and level the tables describe is then read, a node's
// blocks once more through the batched read path, and all checksums verified. Must never crash, leak or allocate without bound.
#include <cstddef>
#include <cstdint>
#include <vector>

#include "archive/archive.hpp"
#include "reseal_archive.hpp"

namespace {
void exercise(std::vector<uint8_t> image) {
  auto r = tvz::archive::ArchiveReader::open_memory(std::move(image));
  if (!r.ok()) return;
  auto& a = **r;
  const auto& l = a.layout();
  int64_t budget = 4096;  // bound the work per input
  for (size_t n = 0; n < a.nodes().size() && budget > 0; ++n)
    for (int f = 0; f < l.fields && budget > 0; ++f)
      for (int64_t b = 0; b < l.block_count() && budget > 0; ++b, --budget) {
        (void)a.stats(n, f, b);
        for (int level = 1; level <= l.block_size; level *= 2) {
          auto sz = a.level_size(n, f, b, level);
          auto bytes = a.read_block(n, f, b, level);
          if (sz.ok() && bytes.ok() && *sz != bytes->size()) __builtin_trap();
        }
      }
  // The batched path: one prefetch for a node's blocks at full level, then the same bytes as
  // read_block gives (a small cache budget makes units evict each other).
  a.set_cache_budget(1u << 12);
  std::vector<tvz::archive::BlockRef> refs;
  for (int64_t b = 0; b < l.block_count() && b < 256; ++b) refs.push_back({a.nodes().size() - 1, 0, b, l.block_size});
  auto batch = a.read_blocks(refs);
  if (batch.ok())
    for (size_t i = 0; i < refs.size(); ++i) {
      auto one = a.read_block(refs[i].node, refs[i].field, refs[i].block, refs[i].level);
      if (one.ok() && *one != (*batch)[i]) __builtin_trap();
    }
  (void)a.verify_all();
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  std::vector<uint8_t> image(data, data + size);
  exercise(image);
  tvz::fuzz::reseal_archive(image);
  exercise(std::move(image));
  return 0;
}
