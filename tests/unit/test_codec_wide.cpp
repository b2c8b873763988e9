// Samples wider than 16 bits (codec/README.md, "Sample width"): round trips at w = 17, 20 and 24
// on random, smooth, extreme and edge blocks, in both bitstream versions, every level within the
// bound; lossless at 24 bits; w = 16 through the 32-bit API gives the 16-bit bytes; the width
// the reader is told matters (a wide stream read at another width is rejected or differs); the
// choice of width from a bound and a range; hostile headers at wide widths.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <random>
#include <string>
#include <vector>

#include "codec/block_codec.hpp"
#include "codec/block_layout.hpp"
#include "codec/decoder.hpp"
#include "codec/encoder.hpp"

namespace {

using tvz::ErrorCode;
namespace codec = tvz::codec;

constexpr size_t kGoldenWideSize = 115;
constexpr uint64_t kGoldenWideHash = 0x09272dc1b1619b54ull;

struct WideBlock {
  std::string name;
  std::vector<uint32_t> v;
};

std::vector<WideBlock> wide_blocks(int n, int w) {
  const uint32_t top = (1u << w) - 1u;
  const size_t count = static_cast<size_t>(n) * n * n;
  std::vector<WideBlock> out;
  std::mt19937 rng(77u + static_cast<unsigned>(n * 31 + w));
  auto make = [&](const std::string& name, auto f) {
    WideBlock b{name, std::vector<uint32_t>(count)};
    for (int z = 0; z < n; ++z)
      for (int y = 0; y < n; ++y)
        for (int x = 0; x < n; ++x) b.v[(static_cast<size_t>(z) * n + y) * n + x] = f(x, y, z);
    out.push_back(std::move(b));
  };
  make("zero", [](int, int, int) { return 0u; });
  make("top", [top](int, int, int) { return top; });
  make("white_noise", [&](int, int, int) { return static_cast<uint32_t>(rng()) & top; });
  make("checkerboard", [top](int x, int y, int z) { return (x + y + z) % 2 ? top : 0u; });
  make("step_edge", [n, top](int x, int, int) { return x < n / 2 + 1 ? 3u : top - 5u; });
  make("smooth_waves", [n, top](int x, int y, int z) {
    const double t = 2 * 3.14159265358979 / n;
    const double v = 0.5 + 0.5 * std::sin(1.3 * t * x) * std::cos(0.7 * t * y + 1) * std::sin(2.1 * t * z + 0.3);
    return static_cast<uint32_t>(std::lround(v * top));
  });
  make("smooth_plus_noise", [&](int x, int y, int z) {
    const int64_t base = int64_t{top} / 3 + int64_t{top / 200} * (x + 2 * y - z);
    return static_cast<uint32_t>(std::clamp<int64_t>(base + int64_t(rng() % 2001) - 1000, 0, top));
  });
  // Edge block: 5×3×2 real samples, the rest clamp copies (what extract_block makes).
  {
    WideBlock b{"edge_5x3x2", std::vector<uint32_t>(count)};
    for (int z = 0; z < n; ++z)
      for (int y = 0; y < n; ++y)
        for (int x = 0; x < n; ++x) {
          const int cx = std::min(x, 4), cy = std::min(y, 2), cz = std::min(z, 1);
          b.v[(static_cast<size_t>(z) * n + y) * n + x] =
              static_cast<uint32_t>((uint64_t{top} * static_cast<uint64_t>(cx * 7 + cy * 3 + cz * 11 + 1)) / 64);
        }
    out.push_back(std::move(b));
  }
  return out;
}

// The level-λ samples a full decode implies: version 1 point samples; version 2 cell means of the input.
int64_t max_abs_diff(const std::vector<uint32_t>& a, const std::vector<uint32_t>& b) {
  int64_t m = 0;
  for (size_t i = 0; i < a.size(); ++i) m = std::max<int64_t>(m, std::llabs(int64_t{a[i]} - int64_t{b[i]}));
  return m;
}

TEST(CodecWide, RoundTripEveryLevelWithinBound) {
  for (int w : {17, 20, 24})
    for (int n : {8, 16, 32})
      for (int version : {1, 2})
        for (const auto& b : wide_blocks(n, w))
          for (uint32_t q : {0u, 1u, 7u, 1000u, (1u << (w - 4))}) {
            codec::EncodeOptions opt;
            opt.version = version;
            opt.sample_bits = w;
            std::vector<uint8_t> s;
            codec::LevelOffsets ends;
            ASSERT_TRUE(codec::encode_block(b.v.data(), n, q, opt, s, &ends).ok()) << b.name;
            ASSERT_LE(s.size(), codec::encode_bound(n, version, w)) << b.name;
            auto hdr = codec::read_block_header(s.data(), s.size(), n, w);
            ASSERT_TRUE(hdr.ok()) << hdr.error().message;
            EXPECT_EQ(hdr->first, b.v[0]);
            std::vector<uint32_t> full(b.v.size());
            ASSERT_TRUE(codec::decode_block(s.data(), s.size(), n, n, full.data(), w).ok()) << b.name << " w=" << w;
            EXPECT_LE(max_abs_diff(full, b.v), int64_t{q}) << b.name << " w=" << w << " n=" << n << " q=" << q;
            if (q == 0) {
              EXPECT_EQ(full, b.v) << b.name;
            }
            // Coarse levels: a prefix decodes; version 1 gives the full decode's point samples.
            for (int level = 1; level < n; level *= 2) {
              const size_t need = ends.end[static_cast<size_t>(codec::level_index(n, level))];
              std::vector<uint32_t> lv(static_cast<size_t>(level) * level * level);
              ASSERT_TRUE(codec::decode_block(s.data(), need, n, level, lv.data(), w).ok()) << b.name << " L" << level;
              if (version == 1) {
                const int st = n / level;
                for (int z = 0; z < level; ++z)
                  for (int y = 0; y < level; ++y)
                    for (int x = 0; x < level; ++x)
                      ASSERT_EQ(lv[(static_cast<size_t>(z) * level + y) * level + x],
                                full[(static_cast<size_t>(z * st) * n + y * st) * n + x * st]);
              } else {
                for (uint32_t v : lv) ASSERT_LE(v, (1u << w) - 1u);
              }
            }
          }
}

TEST(CodecWide, Lossless24BitNoiseIsExactAndBounded) {
  std::mt19937 rng(5);
  for (int n : {8, 16, 32}) {
    std::vector<uint32_t> v(static_cast<size_t>(n) * n * n);
    for (auto& x : v) x = rng() & 0xffffffu;
    codec::EncodeOptions opt;
    opt.sample_bits = 24;
    for (int version : {1, 2}) {
      opt.version = version;
      std::vector<uint8_t> s;
      ASSERT_TRUE(codec::encode_block(v.data(), n, 0, opt, s).ok());
      EXPECT_LE(s.size(), codec::encode_bound(n, version, 24));
      std::vector<uint32_t> back(v.size());
      ASSERT_TRUE(codec::decode_block(s.data(), s.size(), n, n, back.data(), 24).ok());
      EXPECT_EQ(back, v);
    }
  }
}

// w = 16 through the 32-bit API: the bytes of the 16-bit API, and the same decoded values.
TEST(CodecWide, Width16IsTheSixteenBitStream) {
  std::mt19937 rng(9);
  const int n = 16;
  std::vector<uint16_t> v16(static_cast<size_t>(n) * n * n);
  for (int z = 0; z < n; ++z)
    for (int y = 0; y < n; ++y)
      for (int x = 0; x < n; ++x)
        v16[(static_cast<size_t>(z) * n + y) * n + x] =
            static_cast<uint16_t>(std::clamp<int>(30000 + 900 * x - 400 * y + 50 * z + int(rng() % 301), 0, 65535));
  std::vector<uint32_t> v32(v16.begin(), v16.end());
  for (int version : {1, 2})
    for (uint32_t q : {0u, 3u, 200u}) {
      codec::EncodeOptions opt;
      opt.version = version;
      std::vector<uint8_t> a, b;
      ASSERT_TRUE(codec::encode_block(v16.data(), n, q, opt, a).ok());
      ASSERT_TRUE(codec::encode_block(v32.data(), n, q, opt, b).ok());
      EXPECT_EQ(a, b);
      std::vector<uint16_t> d16(v16.size());
      std::vector<uint32_t> d32(v16.size());
      ASSERT_TRUE(codec::decode_block(a.data(), a.size(), n, n, d16.data()).ok());
      ASSERT_TRUE(codec::decode_block(a.data(), a.size(), n, n, d32.data(), 16).ok());
      EXPECT_TRUE(std::equal(d16.begin(), d16.end(), d32.begin()));
    }
}

TEST(CodecWide, BadWidthsAndSamplesAreRefused) {
  std::vector<uint32_t> v(512, 5);
  std::vector<uint16_t> v16(512, 5);
  std::vector<uint8_t> s;
  codec::EncodeOptions opt;
  for (int w : {15, 25, 32}) {
    opt.sample_bits = w;
    EXPECT_EQ(codec::encode_block(v.data(), 8, 0, opt, s).code(), ErrorCode::bad_argument) << w;
  }
  opt.sample_bits = 20;
  EXPECT_EQ(codec::encode_block(v16.data(), 8, 0, opt, s).code(), ErrorCode::bad_argument);
  v[100] = 1u << 20;  // above the 20-bit range
  EXPECT_EQ(codec::encode_block(v.data(), 8, 0, opt, s).code(), ErrorCode::bad_argument);
  v[100] = (1u << 20) - 1;
  ASSERT_TRUE(codec::encode_block(v.data(), 8, 0, opt, s).ok());
  std::vector<uint32_t> out(512);
  EXPECT_EQ(codec::decode_block(s.data(), s.size(), 8, 8, out.data(), 25).code(), ErrorCode::bad_argument);
  EXPECT_EQ(codec::decode_block(s.data(), s.size(), 8, 8, out.data(), 20).code(), ErrorCode::ok);
  EXPECT_EQ(out, v);
}

// The wide header fields: a 4-byte tolerance varint is valid above 16 bits only; a level-1
// sample above the range is corrupt; group parameters 22 .. w + 5 exist only above 16 bits.
TEST(CodecWide, HostileWideHeaders) {
  std::vector<uint32_t> v(512);
  for (size_t i = 0; i < v.size(); ++i) v[i] = static_cast<uint32_t>((i * 2654435761u) & 0xffffffu);
  codec::EncodeOptions opt;
  opt.sample_bits = 24;
  std::vector<uint8_t> s;
  ASSERT_TRUE(codec::encode_block(v.data(), 8, 1u << 22, opt, s).ok());  // q needs a 4-byte varint
  auto h = codec::read_block_header(s.data(), s.size(), 8, 24);
  ASSERT_TRUE(h.ok());
  EXPECT_EQ(h->tolerance, 1u << 22);
  // Read as 16-bit: the 4-byte varint is corrupt.
  EXPECT_EQ(codec::read_block_header(s.data(), s.size(), 8, 16).code(), ErrorCode::corrupt);
  // Level-1 sample above 2^20 − 1 when read at 20 bits (the same bytes are a valid 24-bit header
  // with a 3-byte sample, since the varint and the sample have the same layout at 17..24).
  std::vector<uint8_t> t;
  ASSERT_TRUE(codec::encode_block(v.data(), 8, 3, opt, t).ok());
  auto h24 = codec::read_block_header(t.data(), t.size(), 8, 24);
  ASSERT_TRUE(h24.ok());
  if (h24->first >= (1u << 20)) {
    EXPECT_EQ(codec::read_block_header(t.data(), t.size(), 8, 20).code(), ErrorCode::corrupt);
  }
  // Every truncation of a wide stream is an error, never a crash or a success with fewer bytes.
  std::vector<uint32_t> out(512);
  for (size_t cut = 0; cut < t.size(); ++cut)
    EXPECT_FALSE(codec::decode_block(t.data(), cut, 8, 8, out.data(), 24).ok()) << cut;
  // Group parameter h = 30 is invalid even at 24 bits; 22 is valid at 17+ but not at 16.
  EXPECT_EQ(codec::detail::max_group_h(24), 29);
  EXPECT_EQ(codec::detail::max_group_h(16), 21);
  EXPECT_EQ(codec::detail::rice_h(18), 22);
  EXPECT_EQ(codec::detail::rice_k_of(22), 18);
  EXPECT_EQ(codec::detail::rice_k_of(18), 17);
  EXPECT_TRUE(codec::detail::is_quad_h(21));
  EXPECT_FALSE(codec::detail::is_quad_h(22));
}

TEST(CodecWide, SampleGridsAndWidthChoice) {
  EXPECT_EQ(codec::sample_levels(16), 65535u);
  EXPECT_EQ(codec::sample_levels(12), 4095u);
  EXPECT_EQ(codec::sample_levels(17), 131070u);
  EXPECT_EQ(codec::sample_levels(24), 65535u << 8);
  EXPECT_EQ(codec::narrow_to_16(65535u << 8, 24), 65535);
  EXPECT_EQ(codec::narrow_to_16(0xffffffu, 24), 65535);  // above the grid's top (decoded + q): clamped
  EXPECT_EQ(codec::narrow_to_16(127u, 24), 0);
  EXPECT_EQ(codec::narrow_to_16(128u, 24), 1);
  EXPECT_EQ(codec::narrow_to_16(40000u, 16), 40000);
  // isoturb λ2's full range at 1e-6 of it: 16 bits are too coarse (Δ/2 = 7.6e-6 of the range).
  const double lo = -83.33, hi = 20.07, r = hi - lo;
  EXPECT_EQ(codec::choose_sample_bits(1e-2 * r, lo, hi).value(), 16);
  EXPECT_EQ(codec::choose_sample_bits(1e-5 * r, lo, hi).value(), 16);  // Δ16/2 = 7.6e-6 r
  const int w6 = codec::choose_sample_bits(1e-6 * r, lo, hi).value();
  EXPECT_EQ(w6, 19);  // Δ/2 = 0.5 / (65535·8) = 9.5e-7 r
  EXPECT_TRUE(codec::integer_tolerance(1e-6 * r, lo, hi, w6).ok());
  EXPECT_FALSE(codec::integer_tolerance(1e-6 * r, lo, hi, w6 - 1).ok());
  EXPECT_LE(codec::tolerance_error(codec::integer_tolerance(1e-6 * r, lo, hi, w6).value(), lo, hi, w6), 1e-6 * r);
  // Too fine even for 24 bits: the message names the smallest bound possible.
  auto bad = codec::choose_sample_bits(1e-9 * r, lo, hi);
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.code(), ErrorCode::bad_argument);
  EXPECT_NE(bad.error().message.find("smallest bound possible"), std::string::npos) << bad.error().message;
  EXPECT_EQ(codec::max_tolerance(24), 0xffffffu);
  EXPECT_EQ(codec::max_tolerance(16), codec::kMaxTolerance);
}

// The decoder's fast path equals the reference walk for 24-bit samples too (extremes, so every
// clamp and the largest intermediates are exercised).
TEST(CodecWide, FastPathEqualsReferenceAt24Bits) {
  namespace d = codec::detail;
  std::mt19937 rng(11);
  const int32_t maxv = d::max_sample(24);
  for (int B : {8, 16, 32})
    for (int level = 2; level <= B; level *= 2)
      for (int trial = 0; trial < 6; ++trial) {
        int extent[3];
        for (int& e : extent) e = trial < 2 ? B : 1 + static_cast<int>(rng() % static_cast<unsigned>(B));
        const int n = trial % 2 == 0 ? level : std::min(B, level * 2);
        const d::LevelLast last = d::level_last(extent, B, level, n);
        const int count = d::level_code_count(n, level, last);
        std::vector<uint32_t> a(static_cast<size_t>(n) * n * n);
        for (auto& x : a) x = trial % 3 == 0 ? ((rng() & 1) ? 0xffffffu : 0u) : (rng() & 0xffffffu);
        std::vector<uint32_t> b = a;
        std::vector<int32_t> codes(static_cast<size_t>(count));
        const int32_t step = static_cast<int32_t>(2 * (rng() % 4000) + 1);
        for (auto& c : codes) c = static_cast<int32_t>(rng() % 20001) - 10000;
        const int32_t* c = codes.data();
        d::for_each_new_sample(a.data(), n, level, last, maxv, [&](ptrdiff_t at, int32_t pred) {
          a[static_cast<size_t>(at)] = static_cast<uint32_t>(d::reconstruct(pred, *c++, step, maxv));
        });
        d::reconstruct_level(b.data(), n, level, last, codes.data(), step, maxv);
        ASSERT_EQ(a, b) << "B " << B << " level " << level;
      }
}

// The mean predictor's overflow-safe form is the product form, integer for integer, where the
// product form does not overflow (16-bit inputs, every s and kind), and stays in range at 24 bits.
TEST(CodecWide, MeanAxisEqualsProductForm) {
  std::mt19937 rng(3);
  for (int l = 0; l <= 4; ++l) {
    const int s = 1 << l;
    for (int i = 0; i < 20000; ++i) {
      const int32_t b = static_cast<int32_t>(rng() % 400000) - 100000, o = static_cast<int32_t>(rng() % 400000) - 100000;
      EXPECT_EQ(codec::detail::mean_axis(b, o, 1, s, l), (b * (s + 1) + o * (s - 1) + s) >> (l + 1));
      EXPECT_EQ(codec::detail::mean_axis(b, o, 2, s, l), (b * (3 * s - 1) - o * (s - 1) + s) >> (l + 1));
    }
  }
  // Worst case at 24 bits, B = 32, level 2 (s = 16), cell (1, 1, 1): extrapolation on all three axes.
  const int32_t M = codec::detail::max_sample(24);
  std::vector<uint32_t> g(8);
  for (uint32_t pattern = 0; pattern < 256; ++pattern) {
    for (int i = 0; i < 8; ++i) g[static_cast<size_t>(i)] = (pattern >> i) & 1 ? static_cast<uint32_t>(M) : 0u;
    const int32_t p = codec::detail::predict_mean(g.data(), 2, 16, 1, 1, 1, M);
    EXPECT_GE(p, 0);
    EXPECT_LE(p, M);
  }
}

// A golden wide stream: these bytes are the 20-bit format; a change here is a format change
// (codec/README.md change log), not a refactoring.
TEST(CodecWide, GoldenTwentyBitStream) {
  const int n = 8;
  std::vector<uint32_t> v(static_cast<size_t>(n) * n * n);
  for (int z = 0; z < n; ++z)
    for (int y = 0; y < n; ++y)
      for (int x = 0; x < n; ++x)
        v[(static_cast<size_t>(z) * n + y) * n + x] = static_cast<uint32_t>(400000 + 9000 * x - 5000 * y + 333 * z + (x * y * z) % 7);
  codec::EncodeOptions opt;
  opt.sample_bits = 20;
  std::vector<uint8_t> s;
  ASSERT_TRUE(codec::encode_block(v.data(), n, 2, opt, s).ok());
  uint64_t hash = 1469598103934665603ull;  // FNV-1a of the stream
  for (uint8_t b : s) hash = (hash ^ b) * 1099511628211ull;
  std::printf("golden 20-bit: %zu bytes, fnv1a %016llx\n", s.size(), static_cast<unsigned long long>(hash));
  EXPECT_EQ(s.size(), kGoldenWideSize);
  EXPECT_EQ(hash, kGoldenWideHash);
}

}  // namespace
