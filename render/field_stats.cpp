#include "render/field_stats.hpp"

#include <algorithm>
#include <cmath>

namespace tvz::render {

namespace {
// Mean and variance (in codes) of one block from its simplified histogram; false when the
// histogram holds no mass.
bool histogram_moments(const formats::BlockStats& s, double lo_code, double hi_code, double* mean, double* var) {
  double w = 0, m1 = 0, m2 = 0;
  int first = static_cast<int>(lo_code) >> 8;
  const int segments = std::min<int>(s.segments, formats::kHistogramSegments);
  for (int i = 0; i < segments; ++i) {
    const int last = s.segment_last_bin[i];
    const double f = s.segment_fraction[i] / 65535.0;
    for (int bin = std::max(first, 0); bin <= std::min(last, 255) && f > 0; ++bin) {
      // The bin's codes inside the block's range, taken as uniformly spread.
      const double a = std::max(lo_code, bin * 256.0), b = std::min(hi_code, bin * 256.0 + 255.0);
      if (a > b) continue;
      const double mid = 0.5 * (a + b), half = 0.5 * (b - a);
      w += f;
      m1 += f * mid;
      m2 += f * (mid * mid + half * half / 3.0);
    }
    first = last + 1;
  }
  if (!(w > 0)) return false;
  *mean = m1 / w;
  *var = std::max(0.0, m2 / w - *mean * *mean);
  return true;
}
}  // namespace

FieldStatistics field_statistics(const std::vector<const formats::BlockStats*>& nodes, const std::array<int64_t, 3>& dims,
                                 int block_size, double lo, double hi, int bits) {
  FieldStatistics out;
  if (block_size <= 0 || bits < 1 || bits > 16 || !std::isfinite(lo) || !std::isfinite(hi)) return out;
  for (int64_t d : dims)
    if (d <= 0) return out;
  std::array<int64_t, 3> grid;
  for (int a = 0; a < 3; ++a) grid[a] = (dims[a] + block_size - 1) / block_size;
  const int64_t count = grid[0] * grid[1] * grid[2];
  const double max_code = static_cast<double>((1u << bits) - 1u);
  // Two passes would need the global mean first; accumulating sums of n·mean, n·mean² and
  // n·var gives the same total variance in one.
  double n_total = 0, s_mean = 0, s_mean2 = 0, s_var = 0, cmin = max_code, cmax = 0;
  for (const formats::BlockStats* node : nodes) {
    if (!node) continue;
    for (int64_t k = 0; k < count; ++k) {
      const formats::BlockStats& s = node[k];
      if (s.segments == 0) continue;  // an empty block (as LOD selection treats it)
      const int64_t bx = k % grid[0], by = (k / grid[0]) % grid[1], bz = k / (grid[0] * grid[1]);
      const double n = static_cast<double>(std::min<int64_t>(block_size, dims[0] - bx * block_size)) *
                       static_cast<double>(std::min<int64_t>(block_size, dims[1] - by * block_size)) *
                       static_cast<double>(std::min<int64_t>(block_size, dims[2] - bz * block_size));
      const double a = std::min<double>(std::min(s.min, s.max), max_code), b = std::min<double>(std::max(s.min, s.max), max_code);
      const double mean = std::clamp<double>(s.mean, a, b);
      double hmean = mean, var = 0;
      if (b > a && !histogram_moments(s, a, b, &hmean, &var)) var = (b - a) * (b - a) / 12.0;
      var = std::min(var, 0.25 * (b - a) * (b - a));  // no distribution on [a, b] spreads more
      n_total += n;
      s_mean += n * mean;
      s_mean2 += n * mean * mean;
      s_var += n * var;
      cmin = std::min(cmin, a);
      cmax = std::max(cmax, b);
    }
  }
  if (!(n_total > 0)) return out;
  const double scale = (hi - lo) / max_code;
  const double m = s_mean / n_total;
  const double var = std::max(0.0, s_var / n_total + s_mean2 / n_total - m * m);
  out.voxels = static_cast<int64_t>(n_total);
  out.mean = lo + scale * m;
  out.stddev = std::abs(scale) * std::sqrt(var);
  out.min = lo + scale * (scale >= 0 ? cmin : cmax);
  out.max = lo + scale * (scale >= 0 ? cmax : cmin);
  return out;
}

}  // namespace tvz::render
