#pragma once
// For fuzz targets: recomputes every checksum of a (mutated) .tvz image — chunk XXH64s, version
// 4's unit XXH32s, the tables' and the header's (archive/FORMAT.md) — wherever the offsets in it make that possible,
// so that mutations reach the table validation, the block decoder and the TSP reconstruction
// instead of stopping at the first checksum. Never reads outside the buffer.
#include <xxhash.h>
#include <zstd.h>

#include <algorithm>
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

inline uint32_t get32(const std::vector<uint8_t>& v, size_t o) {
  uint32_t x = 0;
  for (int i = 3; i >= 0; --i) x = x << 8 | v[o + static_cast<size_t>(i)];
  return x;
}
inline void put32(std::vector<uint8_t>& v, size_t o, uint32_t x) {
  for (int i = 0; i < 4; ++i) v[o + static_cast<size_t>(i)] = static_cast<uint8_t>(x >> (8 * i));
}

// Version 4 with raw tables: the XXH32 of every verification unit (archive/FORMAT.md
// "Verification units"), derived from the chunk table and the index as a reader derives them,
// written where the unit table ends at tables_end. Gives up where an offset leaves the buffer.
inline void reseal_units(std::vector<uint8_t>& v) {
  const uint64_t n = v.size();
  if (n < 128 || get32(v, 8) != 4 || v[39] != 0) return;
  const uint64_t dims[3] = {get32(v, 24), get32(v, 28), get32(v, 32)};
  const uint64_t B = v[36], G = v[37], L = v[38], F = get32(v, 40), N = get32(v, 44);
  if (B == 0 || G == 0 || L == 0 || L > 6 || F == 0 || F > 64) return;
  uint64_t bg[3], gg[3];
  for (int a = 0; a < 3; ++a) {
    if (dims[a] == 0 || dims[a] > (1u << 24)) return;
    bg[a] = (dims[a] + B - 1) / B;
    gg[a] = (bg[a] + G - 1) / G;
  }
  const uint64_t K = bg[0] * bg[1] * bg[2], Q = gg[0] * gg[1] * gg[2];
  if (K > (1u << 20) || N > (1u << 16) || N * F * Q > (1u << 20)) return;  // a fuzz input, not a real archive
  const uint64_t chunks = get64(v, 72), index = get64(v, 80), end = get64(v, 96);
  if (chunks > n || N * F * Q * 48 > n - chunks || index > n || N * F * K * L * 4 > n - index || end > n) return;
  std::vector<uint32_t> hashes;
  for (uint64_t c = 0; c < N * F * Q; ++c) {
    const uint64_t e = chunks + 48 * c, off = get64(v, e), size = get64(v, e + 8);
    if (off > n || size > n - off) return;
    const uint64_t g = c % Q, nf = c / Q;
    const uint64_t gx = g % gg[0], gy = g / gg[0] % gg[1], gz = g / (gg[0] * gg[1]);
    std::vector<uint64_t> members;
    for (uint64_t z = gz * G; z < std::min(bg[2], (gz + 1) * G); ++z)
      for (uint64_t y = gy * G; y < std::min(bg[1], (gy + 1) * G); ++y)
        for (uint64_t x = gx * G; x < std::min(bg[0], (gx + 1) * G); ++x) members.push_back((z * bg[1] + y) * bg[0] + x);
    for (uint64_t l = 0; l < L; ++l) {
      const uint64_t rs = get32(v, e + 24 + 4 * l), re = l + 1 < L ? get32(v, e + 24 + 4 * (l + 1)) : size;
      uint64_t begin = rs;
      for (size_t k = 0; k < members.size(); ++k) {
        const uint64_t stop = k + 1 < members.size() ? rs + get32(v, index + 4 * ((nf * K + members[k + 1]) * L + l)) : re;
        if (stop < begin || stop > size) return;
        if (stop - begin >= 128 || (k + 1 == members.size() && stop > begin)) {
          hashes.push_back(XXH32(v.data() + off + begin, stop - begin, 0));
          begin = stop;
        }
      }
    }
  }
  if (4 * hashes.size() > end) return;
  const uint64_t at = end - 4 * hashes.size();
  if (at < index) return;
  for (size_t u = 0; u < hashes.size(); ++u) put32(v, at + 4 * u, hashes[u]);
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
  reseal_units(v);
  if (meta <= end && end <= n) put64(v, 104, XXH64(v.data() + meta, end - meta, 0));
  put64(v, 120, XXH64(v.data(), 120, 0));
}

}  // namespace tvz::fuzz
