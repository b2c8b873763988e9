// Shared helpers of the block codec (part of the decoder target: a reader needs them too).
#include "codec/block_codec.hpp"

#include <cmath>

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

size_t encode_bound(int block_size, int version) {
  if (!is_valid_block_size(block_size) || version < detail::kMinStreamVersion || version > detail::kStreamVersion) return 0;
  size_t total = version >= 2 ? detail::kMaxHeaderBytes : detail::kMaxHeaderBytesV1;
  for (int level = 2; level <= block_size; level *= 2) total += detail::segment_bound(level);
  // Version 2's mean segments of levels 1 .. B/2.
  if (version >= 2)
    for (int level = 1; level < block_size; level *= 2) total += detail::mean_segment_bound(level);
  return total;
}

Result<uint32_t> integer_tolerance(double error, double lo, double hi, int bits) {
  if (!std::isfinite(error) || !std::isfinite(lo) || !std::isfinite(hi) || error < 0 || hi < lo)
    return Error{ErrorCode::bad_argument,
                 "integer_tolerance: need finite error >= 0 and lo <= hi (got error=" +
                     std::to_string(error) + ", lo=" + std::to_string(lo) + ", hi=" +
                     std::to_string(hi) + ")"};
  if (bits < 1 || bits > 16)
    return Error{ErrorCode::bad_argument,
                 "integer_tolerance: bits must be 1..16, got " + std::to_string(bits)};
  if (hi == lo) return kMaxTolerance;
  const double delta = (hi - lo) / static_cast<double>((1u << bits) - 1);
  if (!std::isfinite(delta) || delta <= 0)
    return Error{ErrorCode::bad_argument, "integer_tolerance: range hi - lo is not representable"};
  const double ratio = error / delta - 0.5;
  if (ratio < 0)
    return Error{ErrorCode::bad_argument,
                 "integer_tolerance: error " + std::to_string(error) +
                     " is below half the quantization step " + std::to_string(delta / 2)};
  double qd = std::floor(std::min(ratio, static_cast<double>(kMaxTolerance)));
  // floor() of a rounded quotient can be one too high; step down until the rule holds exactly.
  while (qd > 0 && (qd + 0.5) * delta > error) qd -= 1;
  if ((qd + 0.5) * delta > error)
    return Error{ErrorCode::bad_argument,
                 "integer_tolerance: error " + std::to_string(error) +
                     " is below half the quantization step " + std::to_string(delta / 2)};
  return static_cast<uint32_t>(qd);
}

double tolerance_error(uint32_t q, double lo, double hi, int bits) {
  if (hi == lo || bits < 1 || bits > 16) return 0;
  const double delta = (hi - lo) / static_cast<double>((1u << bits) - 1);
  return (static_cast<double>(std::min(q, kMaxTolerance)) + 0.5) * delta;
}

}  // namespace tvz::codec
