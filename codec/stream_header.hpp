#pragma once
// Internal to codec/: sizes of the block header and of level segments (codec/README.md, "Block
// header" and "Level segment").
#include <cstddef>
#include <cstdint>

#include "codec/block_codec.hpp"
#include "codec/block_layout.hpp"

namespace tvz::codec::detail {

// Varints (LEB128, 7 bits per byte, low first) in the header are at most this long (16-bit
// samples; max_varint_bytes(w) in general).
inline constexpr int kMaxVarintBytes = 3;
// Tag byte + extent (edge blocks) + tolerance varint + 16-bit level-1 sample + one length varint per level 2..32;
// version 2 adds the coarse tolerance varint and one mean-segment length per level 1..16.
inline constexpr size_t kMaxHeaderBytesV1 = 1 + 2 + kMaxVarintBytes + 2 + kMaxVarintBytes * (kMaxLevels - 1);
inline constexpr size_t kMaxHeaderBytes = kMaxHeaderBytesV1 + kMaxVarintBytes + kMaxVarintBytes * (kMaxLevels - 1);
// The same at sample width w (4-byte varints and a 3-byte level-1 sample above 16 bits).
inline constexpr size_t max_header_bytes(int version, int w) {
  const size_t v = static_cast<size_t>(max_varint_bytes(w));
  const size_t v1 = 1 + 2 + v + static_cast<size_t>(first_sample_bytes(w)) + v * (kMaxLevels - 1);
  return version >= 2 ? v1 + v + v * (kMaxLevels - 1) : v1;
}
// Largest bytes a reader needs for any header (what the GPU driver fetches).
inline constexpr size_t kMaxHeaderBytesAnyWidth = max_header_bytes(2, kMaxSampleBits);

inline int group_count(int codes) { return (codes + kGroupSize - 1) / kGroupSize; }

// Largest byte length of a segment of n codes at width w: every group at k = max_rice_k(w)
// costs w + 2 bits a code, and the encoder never picks a k that costs more than that.
inline size_t codes_bound(size_t n, int w) {
  const size_t bits = static_cast<size_t>(group_count(static_cast<int>(n))) * kGroupHeaderBits +
                      n * static_cast<size_t>(max_rice_k(w) + 1);
  return (bits + 7) / 8;
}

// Largest byte length of the segment of level L (18 bits a code at w = 16).
inline size_t segment_bound(int level, int w = 16) {
  return codes_bound(static_cast<size_t>(level_new_samples(level)), w);
}

// Largest byte length of the mean segment of level λ (version 2): λ³ codes, same rule.
inline size_t mean_segment_bound(int level, int w = 16) {
  return codes_bound(static_cast<size_t>(level) * level * level, w);
}

}  // namespace tvz::codec::detail
