// Linear quantization of a range of interest to unsigned normalized integers (16-bit, or 12-bit
// as the seed stores its bricks). All arithmetic is in double: a float range of ±FLT_MAX has a
// width of 6.8e38, far inside double's range, and every float is exact in double.
#include <atomic>
#include <cfloat>
#include <cmath>
#include <limits>
#include <string>

#include "core/parallel.hpp"
#include "preprocess/preprocess.hpp"

namespace tvz::preprocess {

Result<Quantizer> Quantizer::make(double lo, double hi, int bits) {
  if (!std::isfinite(lo) || !std::isfinite(hi))
    return Error{ErrorCode::not_finite, "quantizer range [" + std::to_string(lo) + ", " + std::to_string(hi) +
                                            "] is not finite"};
  if (std::fabs(lo) > FLT_MAX || std::fabs(hi) > FLT_MAX)
    return Error{ErrorCode::out_of_range, "quantizer range [" + std::to_string(lo) + ", " + std::to_string(hi) +
                                              "] exceeds the float range"};
  if (lo > hi)
    return Error{ErrorCode::bad_argument, "quantizer range lo " + std::to_string(lo) + " > hi " + std::to_string(hi)};
  if (bits < 1 || bits > 16)
    return Error{ErrorCode::bad_argument, "quantizer bits " + std::to_string(bits) + ", expected 1..16"};
  Quantizer q;
  q.lo = lo;
  q.hi = hi;
  q.bits = bits;
  return q;
}

uint16_t Quantizer::quantize(float x) const {
  if (!(hi > lo) || std::isnan(x)) return 0;
  const double t = (static_cast<double>(x) - lo) / (hi - lo);
  if (!(t > 0)) return 0;
  const double levels = static_cast<double>(max_code());
  if (t >= 1) return static_cast<uint16_t>(max_code());
  return static_cast<uint16_t>(std::floor(t * levels + 0.5));
}

double Quantizer::dequantize(uint32_t code) const {
  if (!(hi > lo)) return lo;
  if (code >= max_code()) return hi;
  return lo + (hi - lo) * (static_cast<double>(code) / static_cast<double>(max_code()));
}

Result<std::vector<uint16_t>> quantize_volume(const Grid& grid, const FieldData& field, const Quantizer& q,
                                              std::string_view name, size_t step) {
  const int64_t n = grid.voxel_count();
  if (field.components != 1 || field.values.size() != static_cast<size_t>(n))
    return Error{ErrorCode::bad_argument, "quantize step " + std::to_string(step) + " field " + std::string(name) +
                                              ": expected a scalar volume of " + std::to_string(n) + " voxels"};
  std::vector<uint16_t> out(static_cast<size_t>(n));
  std::atomic<int64_t> first{std::numeric_limits<int64_t>::max()};
  const float* v = field.values.data();
  parallel_for(n, 1 << 16, [&](int64_t b, int64_t e) {
    for (int64_t i = b; i < e; ++i) {
      if (!std::isfinite(v[i])) {
        int64_t cur = first.load();
        while (i < cur && !first.compare_exchange_weak(cur, i)) {
        }
        return;
      }
      out[i] = q.quantize(v[i]);
    }
  });
  if (first.load() != std::numeric_limits<int64_t>::max()) {
    const int64_t idx = first.load();
    const int64_t i = idx % grid.dims[0], j = (idx / grid.dims[0]) % grid.dims[1],
                  k = idx / (grid.dims[0] * grid.dims[1]);
    return Error{ErrorCode::not_finite, "quantize step " + std::to_string(step) + " field " + std::string(name) +
                                            ": " + (std::isnan(v[idx]) ? "NaN" : "Inf") + " at voxel (" +
                                            std::to_string(i) + "," + std::to_string(j) + "," + std::to_string(k) +
                                            ")"};
  }
  return out;
}

}  // namespace tvz::preprocess
