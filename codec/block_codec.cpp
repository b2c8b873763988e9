// Shared helpers of the block codec (part of the decoder target: a reader needs them too).
#include "codec/block_codec.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>

#include "codec/block_layout.hpp"
#include "codec/stream_header.hpp"

namespace tvz::codec {

bool is_valid_block_size(int block_size) {
  return block_size == 8 || block_size == 16 || block_size == 32;
}

int level_count(int block_size) {
  return is_valid_block_size(block_size) ? detail::log2_exact(block_size) + 1 : 0;
}

int level_index(int block_size, int level) {
  if (!is_valid_block_size(block_size) || level < 1 || level > block_size) return -1;
  if ((level & (level - 1)) != 0) return -1;
  return detail::log2_exact(level);
}

bool is_valid_sample_bits(int sample_bits) { return detail::valid_sample_bits(sample_bits); }

size_t encode_bound(int block_size, int version, int sample_bits) {
  if (!is_valid_block_size(block_size) || version < detail::kMinStreamVersion || version > detail::kStreamVersion ||
      !detail::valid_sample_bits(sample_bits))
    return 0;
  size_t total = detail::max_header_bytes(version, sample_bits);
  for (int level = 2; level <= block_size; level *= 2) total += detail::segment_bound(level, sample_bits);
  // Version 2's mean segments of levels 1 .. B/2.
  if (version >= 2)
    for (int level = 1; level < block_size; level *= 2) total += detail::mean_segment_bound(level, sample_bits);
  return total;
}

uint32_t sample_levels(int bits) {
  if (bits < 1 || bits > detail::kMaxSampleBits) return 0;
  if (bits <= 16) return (1u << bits) - 1u;
  return 65535u << (bits - 16);
}

uint32_t max_tolerance(int sample_bits) {
  return sample_bits <= 16 ? kMaxTolerance : static_cast<uint32_t>(detail::max_sample(std::min(sample_bits, detail::kMaxSampleBits)));
}

Result<uint32_t> integer_tolerance(double error, double lo, double hi, int bits) {
  if (!std::isfinite(error) || !std::isfinite(lo) || !std::isfinite(hi) || error < 0 || hi < lo)
    return Error{ErrorCode::bad_argument,
                 "integer_tolerance: need finite error >= 0 and lo <= hi (got error=" +
                     std::to_string(error) + ", lo=" + std::to_string(lo) + ", hi=" +
                     std::to_string(hi) + ")"};
  if (bits < 1 || bits > detail::kMaxSampleBits)
    return Error{ErrorCode::bad_argument,
                 "integer_tolerance: bits must be 1..24, got " + std::to_string(bits)};
  if (hi == lo) return kMaxTolerance;
  const double delta = (hi - lo) / static_cast<double>(sample_levels(bits));
  if (!std::isfinite(delta) || delta <= 0)
    return Error{ErrorCode::bad_argument, "integer_tolerance: range hi - lo is not representable"};
  const double ratio = error / delta - 0.5;
  if (ratio < 0)
    return Error{ErrorCode::bad_argument,
                 "integer_tolerance: error " + std::to_string(error) +
                     " is below half the quantization step " + std::to_string(delta / 2)};
  double qd = std::floor(std::min(ratio, static_cast<double>(max_tolerance(bits))));
  // floor() of a rounded quotient can be one too high; step down until the rule holds exactly.
  while (qd > 0 && (qd + 0.5) * delta > error) qd -= 1;
  if ((qd + 0.5) * delta > error)
    return Error{ErrorCode::bad_argument,
                 "integer_tolerance: error " + std::to_string(error) +
                     " is below half the quantization step " + std::to_string(delta / 2)};
  return static_cast<uint32_t>(qd);
}

double tolerance_error(uint32_t q, double lo, double hi, int bits) {
  if (hi == lo || bits < 1 || bits > detail::kMaxSampleBits) return 0;
  const double delta = (hi - lo) / static_cast<double>(sample_levels(bits));
  return (static_cast<double>(std::min(q, max_tolerance(bits))) + 0.5) * delta;
}

namespace {
std::string short_number(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.6g", v);
  return buf;
}
}  // namespace

Result<int> choose_sample_bits(double error, double lo, double hi) {
  for (int w = detail::kMinSampleBits; w <= detail::kMaxSampleBits; ++w) {
    auto q = integer_tolerance(error, lo, hi, w);
    if (q) return w;
    if (w == detail::kMinSampleBits && (!std::isfinite(error) || !std::isfinite(lo) || !std::isfinite(hi) || error < 0 || hi < lo))
      return q.error();
  }
  return Error{ErrorCode::bad_argument,
               "error bound " + short_number(error) + " is below what 24-bit samples over [" + short_number(lo) + ", " +
                   short_number(hi) + "] can meet; the smallest bound possible is " +
                   short_number(tolerance_error(0, lo, hi, detail::kMaxSampleBits))};
}

}  // namespace tvz::codec
