// Fuzz target for the block codec (libFuzzer; replayed from tests/fuzz/corpus/block_decoder/ in
// every build). Byte 0 picks the mode:
//   even: hostile stream. Byte 1 picks B (8/16/32); the rest is handed to decode_block for every
//         level, with outputs of exactly level³ samples so ASan sees any overrun.
//   odd:  round trip. Byte 1 picks B, bytes 2-3 the tolerance, byte 4 an edge-block extent; the
//         rest become the samples (as deltas of a running sum, so smooth and rough blocks both
//         occur). Encodes, checks the size against encode_bound and every level against the bound
//         and against the full decode; aborts on any violation. Byte 0 bit 1 set: the stream is
//         written in version 2 too (coarse tolerance from byte 0 bits 2-7: 0 automatic, else
//         (b − 1)·37), whose full level must equal version 1's and whose coarse levels must be
//         within the coarse tolerance of the input's cell means.
#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <vector>

#include "codec/block_codec.hpp"
#include "codec/decoder.hpp"
#include "codec/encoder.hpp"

namespace {

namespace codec = tvz::codec;

int block_size_from(uint8_t b) { return 8 << (b % 3); }

void fail(const char* what, int n, uint32_t q, int level) {
  std::fprintf(stderr, "fuzz_block_decoder: %s (B=%d q=%u level %d)\n", what, n, q, level);
  std::abort();
}

void hostile(const uint8_t* data, size_t size, int n) {
  for (int level = 1; level <= n; level *= 2) {
    std::vector<uint16_t> out(static_cast<size_t>(level) * level * level);
    const tvz::Status st = codec::decode_block(data, size, n, level, out.data());
    auto need = codec::block_level_size(data, size, n, level);
    // A decoded level must have had all the bytes its header asked for.
    if (st.ok() && (!need.ok() || *need > size)) fail("decoded a level from too few bytes", n, 0, level);
  }
}

// Version 2 of the same block: the full level is version 1's, each coarse level the cell means
// within qc, each from exactly its prefix.
void round_trip_v2(const std::vector<uint16_t>& v, int n, uint32_t q, int coarse, const std::vector<uint16_t>& full1) {
  codec::EncodeOptions opt;
  opt.version = 2;
  if (coarse > 0) opt.coarse_tolerance = static_cast<uint32_t>(coarse - 1) * 37;
  std::vector<uint8_t> s;
  codec::LevelOffsets ends;
  if (!codec::encode_block(v.data(), n, q, opt, s, &ends).ok()) fail("v2 encode failed", n, q, 0);
  if (s.size() > codec::encode_bound(n, 2)) fail("v2 encode_bound exceeded", n, q, 0);
  auto h = codec::read_block_header(s.data(), s.size(), n);
  if (!h.ok()) fail("v2 header unreadable", n, q, 0);
  for (int li = 0, level = 1; level <= n; ++li, level *= 2) {
    std::vector<uint16_t> out(static_cast<size_t>(level) * level * level);
    std::vector<uint8_t> prefix(s.begin(), s.begin() + ends.end[li]);
    if (!codec::decode_block(prefix.data(), prefix.size(), n, level, out.data()).ok()) fail("v2 prefix decode failed", n, q, level);
    if (level == n) {
      if (out != full1) fail("v2 full level differs from v1", n, q, level);
      continue;
    }
    const int s3 = n / level;
    for (int z = 0; z < level; ++z)
      for (int y = 0; y < level; ++y)
        for (int x = 0; x < level; ++x) {
          uint64_t sum = 0;
          for (int k = 0; k < s3; ++k)
            for (int j = 0; j < s3; ++j)
              for (int i = 0; i < s3; ++i) sum += v[(static_cast<size_t>(z * s3 + k) * n + y * s3 + j) * n + x * s3 + i];
          const uint64_t cells = static_cast<uint64_t>(s3) * s3 * s3;
          const int mean = static_cast<int>((sum + cells / 2) / cells);
          if (std::abs(out[(static_cast<size_t>(z) * level + y) * level + x] - mean) > static_cast<int>(h->coarse_tolerance))
            fail("v2 coarse level beyond the coarse tolerance", n, q, level);
        }
    if (ends.end[li] > 0 &&
        codec::decode_block(prefix.data(), prefix.size() - 1, n, level, out.data()).code() != tvz::ErrorCode::truncated)
      fail("v2 short prefix not reported as truncated", n, q, level);
  }
}

void round_trip(const uint8_t* data, size_t size, int n, int v2_mode) {
  if (size < 3) return;
  const uint32_t q = (data[0] | (data[1] << 8)) % 1200;
  const uint8_t ext = data[2];
  data += 3;
  size -= 3;
  const size_t count = static_cast<size_t>(n) * n * n;
  std::vector<uint16_t> v(count);
  int32_t acc = 32768;
  for (size_t i = 0; i < count; ++i) {
    const uint8_t b = size ? data[i % size] : 0;
    acc = (b & 0x80) ? static_cast<int32_t>(b) * 257 : std::clamp(acc + (b & 0x3f) - 32, 0, 65535);
    v[i] = static_cast<uint16_t>(acc);
  }
  if (ext & 1) {  // clamp padding beyond a fuzzed extent
    const int ex = 1 + (ext >> 1) % n, ey = 1 + (ext >> 3) % n, ez = 1 + (ext >> 5) % n;
    std::vector<uint16_t> p(count);
    for (int z = 0; z < n; ++z)
      for (int y = 0; y < n; ++y)
        for (int x = 0; x < n; ++x)
          p[(static_cast<size_t>(z) * n + y) * n + x] =
              v[(static_cast<size_t>(std::min(z, ez - 1)) * n + std::min(y, ey - 1)) * n + std::min(x, ex - 1)];
    v.swap(p);
  }
  std::vector<uint8_t> s;
  codec::LevelOffsets ends;
  if (!codec::encode_block(v.data(), n, q, s, &ends).ok()) fail("encode failed", n, q, 0);
  if (s.size() > codec::encode_bound(n)) fail("encode_bound exceeded", n, q, 0);
  std::vector<uint16_t> full(count);
  if (!codec::decode_block(s.data(), s.size(), n, n, full.data()).ok()) fail("full decode failed", n, q, n);
  for (size_t i = 0; i < count; ++i)
    if (std::abs(int(full[i]) - int(v[i])) > int(q)) fail("error bound violated", n, q, n);
  for (int li = 0, level = 1; level <= n; ++li, level *= 2) {
    const int st = n / level;
    std::vector<uint16_t> out(static_cast<size_t>(level) * level * level);
    // Exactly the prefix the level needs.
    std::vector<uint8_t> prefix(s.begin(), s.begin() + ends.end[li]);
    if (!codec::decode_block(prefix.data(), prefix.size(), n, level, out.data()).ok())
      fail("prefix decode failed", n, q, level);
    for (int z = 0; z < level; ++z)
      for (int y = 0; y < level; ++y)
        for (int x = 0; x < level; ++x)
          if (out[(static_cast<size_t>(z) * level + y) * level + x] !=
              full[(static_cast<size_t>(z * st) * n + y * st) * n + x * st])
            fail("coarse level differs from the full decode", n, q, level);
    if (ends.end[li] > 0 &&
        codec::decode_block(prefix.data(), prefix.size() - 1, n, level, out.data()).code() != tvz::ErrorCode::truncated)
      fail("short prefix not reported as truncated", n, q, level);
  }
  if (v2_mode & 1) round_trip_v2(v, n, q, v2_mode >> 1, full);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 2) return 0;
  const int n = block_size_from(data[1]);
  if (data[0] & 1)
    round_trip(data + 2, size - 2, n, data[0] >> 1);
  else
    hostile(data + 2, size - 2, n);
  return 0;
}
