#include "preprocess/blocks.hpp"

#include <algorithm>
#include <cmath>

namespace tvz::preprocess {

std::array<int64_t, 3> block_grid(const std::array<int64_t, 3>& dims, int block_size) {
  return {(dims[0] + block_size - 1) / block_size, (dims[1] + block_size - 1) / block_size,
          (dims[2] + block_size - 1) / block_size};
}

std::array<int, 3> block_extent(const std::array<int64_t, 3>& dims, int block_size, int64_t bx, int64_t by, int64_t bz) {
  return {static_cast<int>(std::min<int64_t>(block_size, dims[0] - bx * block_size)),
          static_cast<int>(std::min<int64_t>(block_size, dims[1] - by * block_size)),
          static_cast<int>(std::min<int64_t>(block_size, dims[2] - bz * block_size))};
}

std::array<int, 3> extract_block(const uint16_t* volume, const std::array<int64_t, 3>& dims, int block_size,
                                 int64_t bx, int64_t by, int64_t bz, uint16_t* out) {
  const int64_t x0 = bx * block_size, y0 = by * block_size, z0 = bz * block_size;
  const std::array<int, 3> extent = block_extent(dims, block_size, bx, by, bz);
  for (int k = 0; k < block_size; ++k) {
    const int64_t z = z0 + std::min(k, extent[2] - 1);
    for (int j = 0; j < block_size; ++j) {
      const int64_t y = y0 + std::min(j, extent[1] - 1);
      const uint16_t* row = volume + (z * dims[1] + y) * dims[0] + x0;
      uint16_t* dst = out + (static_cast<int64_t>(k) * block_size + j) * block_size;
      std::copy(row, row + extent[0], dst);
      std::fill(dst + extent[0], dst + block_size, row[extent[0] - 1]);
    }
  }
  return extent;
}

archive::BlockStats block_stats(const uint16_t* block, int B, const std::array<int, 3>& extent) {
  archive::BlockStats s;
  uint32_t hist[256] = {};
  uint32_t lo = 65535, hi = 0;
  uint64_t sum = 0, n = 0;
  for (int k = 0; k < extent[2]; ++k)
    for (int j = 0; j < extent[1]; ++j)
      for (int i = 0; i < extent[0]; ++i) {
        const uint16_t v = block[(k * B + j) * B + i];
        lo = std::min<uint32_t>(lo, v);
        hi = std::max<uint32_t>(hi, v);
        sum += v;
        ++hist[v >> 8];
        ++n;
      }
  if (n == 0) return s;  // an empty block: no voxels, no segments
  s.min = static_cast<uint16_t>(lo);
  s.max = static_cast<uint16_t>(hi);
  s.mean = static_cast<uint16_t>((sum + n / 2) / n);
  if (extent[0] < B || extent[1] < B || extent[2] < B) s.flags |= archive::kStatsEdge;
  if (lo == hi) s.flags |= archive::kStatsConstant;

  // Equal-width segments over [first bin, last bin], then greedy merging.
  struct Seg {
    int first, last;
    double count;  // voxels in the segment
    double height() const { return count / (last - first + 1); }
  };
  const int b0 = static_cast<int>(lo >> 8), b1 = static_cast<int>(hi >> 8);
  const int span = b1 - b0 + 1;
  const int initial = std::min(span, 32);
  std::vector<Seg> segs;
  for (int i = 0; i < initial; ++i) {
    const int f = b0 + span * i / initial, l = b0 + span * (i + 1) / initial - 1;
    double c = 0;
    for (int b = f; b <= l; ++b) c += hist[b];
    segs.push_back({f, l, c});
  }
  while (segs.size() > static_cast<size_t>(archive::kHistogramSegments)) {
    size_t best = 0;
    double best_cost = INFINITY;
    for (size_t i = 0; i + 1 < segs.size(); ++i) {
      // Added squared error when two constant pieces become one: w1 w2 / (w1 + w2) (h1 − h2)².
      const double w1 = segs[i].last - segs[i].first + 1, w2 = segs[i + 1].last - segs[i + 1].first + 1;
      const double d = segs[i].height() - segs[i + 1].height();
      const double cost = w1 * w2 / (w1 + w2) * d * d;
      if (cost < best_cost) {
        best_cost = cost;
        best = i;
      }
    }
    segs[best].last = segs[best + 1].last;
    segs[best].count += segs[best + 1].count;
    segs.erase(segs.begin() + static_cast<ptrdiff_t>(best) + 1);
  }
  s.segments = static_cast<uint8_t>(segs.size());
  for (size_t i = 0; i < segs.size(); ++i) {
    s.segment_last_bin[i] = static_cast<uint8_t>(segs[i].last);
    s.segment_fraction[i] = static_cast<uint16_t>(std::lround(std::min(1.0, segs[i].height() / static_cast<double>(n)) * 65535.0));
  }
  return s;
}

double histogram_fraction(const archive::BlockStats& s, int bin) {
  int first = s.min >> 8;
  for (int i = 0; i < std::min<int>(s.segments, archive::kHistogramSegments); ++i) {
    if (bin >= first && bin <= s.segment_last_bin[i]) return s.segment_fraction[i] / 65535.0;
    first = s.segment_last_bin[i] + 1;
  }
  return 0.0;
}

}  // namespace tvz::preprocess
