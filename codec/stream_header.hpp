#pragma once
// Internal to codec/: sizes of the block header and of level segments (codec/README.md, "Block
// header" and "Level segment").
#include <cstddef>
#include <cstdint>

#include "codec/block_codec.hpp"
#include "codec/block_layout.hpp"

namespace tvz::codec::detail {

// Varints (LEB128, 7 bits per byte, low first) in the header are at most this long.
inline constexpr int kMaxVarintBytes = 3;
// Tag byte + extent (edge blocks) + tolerance varint + 16-bit level-1 sample + one length varint per level 2..32;
// version 2 adds the coarse tolerance varint and one mean-segment length per level 1..16.
inline constexpr size_t kMaxHeaderBytesV1 = 1 + 2 + kMaxVarintBytes + 2 + kMaxVarintBytes * (kMaxLevels - 1);
inline constexpr size_t kMaxHeaderBytes = kMaxHeaderBytesV1 + kMaxVarintBytes + kMaxVarintBytes * (kMaxLevels - 1);

inline int group_count(int codes) { return (codes + kGroupSize - 1) / kGroupSize; }

// Largest byte length of the segment of level L: every group at k = 17 costs 18 bits a code, and
// the encoder never picks a k that costs more than that.
inline size_t segment_bound(int level) {
  const size_t n = static_cast<size_t>(level_new_samples(level));
  const size_t bits = static_cast<size_t>(group_count(static_cast<int>(n))) * kGroupHeaderBits +
                      n * (kMaxRiceK + 1);
  return (bits + 7) / 8;
}

// Largest byte length of the mean segment of level λ (version 2): λ³ codes, same rule.
inline size_t mean_segment_bound(int level) {
  const size_t n = static_cast<size_t>(level) * level * level;
  const size_t bits = static_cast<size_t>(group_count(static_cast<int>(n))) * kGroupHeaderBits + n * (kMaxRiceK + 1);
  return (bits + 7) / 8;
}

}  // namespace tvz::codec::detail
