#pragma once
// For fuzz targets: recomputes every checksum of a (mutated) .tvz image — chunk XXH64s, the
// tables' and the header's (formats/FORMAT.md) — wherever the offsets in it make that possible,
// so that mutations reach the table validation, the block decoder and the TSP reconstruction
// instead of stopping at the first checksum. Never reads outside the buffer.
#include <xxhash.h>

#include <cstdint>
#include <vector>

namespace tvz::fuzz {

inline uint64_t get64(const std::vector<uint8_t>& v, size_t o) {
  uint64_t x = 0;
  for (int i = 7; i >= 0; --i) x = x << 8 | v[o + static_cast<size_t>(i)];
  return x;
}
inline void put64(std::vector<uint8_t>& v, size_t o, uint64_t x) {
  for (int i = 0; i < 8; ++i) v[o + static_cast<size_t>(i)] = static_cast<uint8_t>(x >> (8 * i));
}

inline void reseal_archive(std::vector<uint8_t>& v) {
  if (v.size() < 128) return;
  const uint64_t n = v.size();
  const uint64_t chunks = get64(v, 72), index = get64(v, 80), meta = get64(v, 48), end = get64(v, 96);
  if (chunks <= index && index <= n && (index - chunks) % 48 == 0)
    for (uint64_t e = chunks; e < index; e += 48) {
      const uint64_t off = get64(v, e), size = get64(v, e + 8);
      if (off <= n && size <= n - off) put64(v, e + 16, XXH64(v.data() + off, size, 0));
    }
  if (meta <= end && end <= n) put64(v, 104, XXH64(v.data() + meta, end - meta, 0));
  put64(v, 120, XXH64(v.data(), 120, 0));
}

}  // namespace tvz::fuzz
