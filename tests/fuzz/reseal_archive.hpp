#pragma once
// For fuzz targets: recomputes every checksum of a (mutated) .tvz image — chunk XXH64s, the
// tables' and the header's (archive/FORMAT.md) — wherever the offsets in it make that possible,
// so that mutations reach the table validation, the block decoder and the TSP reconstruction
// instead of stopping at the first checksum. Never reads outside the buffer.
#include <xxhash.h>
#include <zstd.h>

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

inline bool tables_compressed(const std::vector<uint8_t>& v) {
  return v.size() >= 128 && v[8] >= 3 && v[9] == 0 && v[10] == 0 && v[11] == 0 && v[39] == 1;
}

// Rewrites an archive whose tables are one zstd frame (version 3, table coding 1) with raw tables
// (table coding 0), the same archive otherwise, and reseals it; so a test or fuzz target can
// damage table entries in place. Leaves other images alone; false when the frame does not decode
// to the size the header implies (at most 256 MiB).
inline bool decode_tables(std::vector<uint8_t>& v) {
  if (!tables_compressed(v)) return true;
  const uint64_t n = v.size(), nodes = get64(v, 64), end = get64(v, 96);
  if (nodes >= n || end <= nodes || end - nodes > (uint64_t{256} << 20)) return false;
  std::vector<uint8_t> raw(end - nodes);
  const size_t got = ZSTD_decompress(raw.data(), raw.size(), v.data() + nodes, n - nodes);
  if (ZSTD_isError(got) || got != raw.size()) return false;
  v.resize(nodes);
  v.insert(v.end(), raw.begin(), raw.end());
  v[39] = 0;
  put64(v, 16, v.size());
  return true;
}

inline void reseal_archive(std::vector<uint8_t>& v) {
  if (v.size() < 128) return;
  const uint64_t n = v.size();
  const uint64_t chunks = get64(v, 72), index = get64(v, 80), meta = get64(v, 48);
  // The table checksum covers the tables as stored: up to the end of the file when compressed.
  const uint64_t end = tables_compressed(v) ? n : get64(v, 96);
  if (tables_compressed(v)) {
    if (meta <= n) put64(v, 104, XXH64(v.data() + meta, n - meta, 0));
    put64(v, 120, XXH64(v.data(), 120, 0));
    return;  // the chunk table is inside the frame
  }
  if (chunks <= index && index <= n && (index - chunks) % 48 == 0)
    for (uint64_t e = chunks; e < index; e += 48) {
      const uint64_t off = get64(v, e), size = get64(v, e + 8);
      if (off <= n && size <= n - off) put64(v, e + 16, XXH64(v.data() + off, size, 0));
    }
  if (meta <= end && end <= n) put64(v, 104, XXH64(v.data() + meta, end - meta, 0));
  put64(v, 120, XXH64(v.data(), 120, 0));
}

}  // namespace tvz::fuzz
