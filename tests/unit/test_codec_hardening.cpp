// The block decoder on hostile input: every truncated prefix, random byte flips and hand-made
// corrupt headers must give a typed error (or a valid decode), never a crash or an out-of-bounds
// access. Run under ASan/UBSan in the sanitizer build (TVZ_SANITIZE=ON) to make that strict.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <random>
#include <vector>

#include "codec/block_codec.hpp"
#include "codec/decoder.hpp"
#include "codec/encoder.hpp"

namespace {

using tvz::ErrorCode;
namespace codec = tvz::codec;

std::vector<uint16_t> test_block(int n, int kind, unsigned seed) {
  std::mt19937 rng(seed);
  std::vector<uint16_t> v(static_cast<size_t>(n) * n * n);
  for (int z = 0; z < n; ++z)
    for (int y = 0; y < n; ++y)
      for (int x = 0; x < n; ++x) {
        const size_t i = (static_cast<size_t>(z) * n + y) * n + x;
        switch (kind) {
          case 0: v[i] = static_cast<uint16_t>(rng() >> 16); break;  // noise
          case 1: v[i] = static_cast<uint16_t>(30000 + 2000 * std::sin(0.3 * x + 0.2 * y) + 900 * std::cos(0.5 * z) + rng() % 9); break;
          case 2: v[i] = static_cast<uint16_t>(std::min(x, 4) * 9000 + std::min(y, 2) * 700 + (rng() % 3)); break;  // edge block
          default: v[i] = static_cast<uint16_t>((x + y + z) % 2 ? 65535 : 0); break;
        }
      }
  if (kind == 2) {  // clamp padding beyond (5, 3, n) so the extent path is exercised
    for (int z = 0; z < n; ++z)
      for (int y = 0; y < n; ++y)
        for (int x = 0; x < n; ++x)
          v[(static_cast<size_t>(z) * n + y) * n + x] = v[(static_cast<size_t>(z) * n + std::min(y, 2)) * n + std::min(x, 4)];
  }
  return v;
}

// Decodes every level of `s[0..size)` and checks the outcome is ok or one of the typed stream
// errors; returns how many levels decoded.
int decode_all_levels(const uint8_t* s, size_t size, int n) {
  int ok = 0;
  for (int level = 1; level <= n; level *= 2) {
    // Exactly level³ samples, so ASan catches a single write past the end.
    std::vector<uint16_t> out(static_cast<size_t>(level) * level * level);
    const tvz::Status st = codec::decode_block(s, size, n, level, out.data());
    if (st.ok()) {
      ++ok;
    } else {
      EXPECT_TRUE(st.code() == ErrorCode::truncated || st.code() == ErrorCode::corrupt ||
                  st.code() == ErrorCode::bad_version || st.code() == ErrorCode::bad_argument)
          << tvz::error_code_name(st.code()) << ": " << st.message();
      EXPECT_FALSE(st.message().empty());
    }
  }
  return ok;
}

TEST(CodecHardening, EveryTruncatedPrefixDecodesExactlyTheLevelsItHolds) {
  for (int n : {8, 16}) {
    for (int kind = 0; kind < 4; ++kind) {
      for (uint32_t q : {0u, 5u}) {
        const std::vector<uint16_t> v = test_block(n, kind, 7u * kind + q);
        std::vector<uint8_t> s;
        codec::LevelOffsets ends;
        ASSERT_TRUE(codec::encode_block(v.data(), n, q, s, &ends).ok());
        for (size_t len = 0; len <= s.size(); ++len) {
          // A copy of exactly `len` bytes: any read past it is an ASan error.
          std::vector<uint8_t> prefix(s.begin(), s.begin() + static_cast<ptrdiff_t>(len));
          int expect_ok = 0;
          for (int i = 0; i < ends.count; ++i) expect_ok += ends.end[i] <= len ? 1 : 0;
          ASSERT_EQ(decode_all_levels(prefix.data(), prefix.size(), n), expect_ok)
              << "B=" << n << " kind " << kind << " q=" << q << " prefix " << len << "/" << s.size();
        }
      }
    }
  }
}

TEST(CodecHardening, RandomByteFlipsNeverCrash) {
  std::mt19937 rng(99);
  int rejected = 0, trials = 0;
  for (int n : {8, 16}) {
    for (int kind = 0; kind < 4; ++kind) {
      const std::vector<uint16_t> v = test_block(n, kind, 3u + kind);
      std::vector<uint8_t> s;
      ASSERT_TRUE(codec::encode_block(v.data(), n, kind == 1 ? 2u : 0u, s).ok());
      for (int t = 0; t < 300; ++t) {
        std::vector<uint8_t> bad = s;
        const int flips = 1 + static_cast<int>(rng() % 4);
        for (int f = 0; f < flips; ++f) bad[rng() % bad.size()] ^= static_cast<uint8_t>(1u << (rng() % 8));
        if (decode_all_levels(bad.data(), bad.size(), n) < codec::level_count(n)) ++rejected;
        ++trials;
      }
    }
  }
  // The stream has little redundancy, but header and padding checks catch a good share.
  EXPECT_GT(rejected, trials / 10) << rejected << " of " << trials;
}

TEST(CodecHardening, RandomBytesNeverCrash) {
  std::mt19937 rng(5);
  for (int t = 0; t < 3000; ++t) {
    std::vector<uint8_t> bytes(rng() % 300);
    for (auto& b : bytes) b = static_cast<uint8_t>(rng());
    if (!bytes.empty()) bytes[0] = static_cast<uint8_t>((1 << 3) | (rng() % 8 & 5));  // a plausible tag
    decode_all_levels(bytes.data(), bytes.size(), 8);
    decode_all_levels(bytes.data(), bytes.size(), 16);
  }
}

class CorruptHeader : public ::testing::Test {
 protected:
  void SetUp() override {
    const std::vector<uint16_t> v = test_block(16, 1, 1);
    ASSERT_TRUE(codec::encode_block(v.data(), 16, 3, s, &ends).ok());
    out.resize(4096);
  }
  ErrorCode decode(const std::vector<uint8_t>& b, int level = 16) {
    return codec::decode_block(b.data(), b.size(), 16, level, out.data()).code();
  }
  std::vector<uint8_t> s;
  codec::LevelOffsets ends;
  std::vector<uint16_t> out;
};

TEST_F(CorruptHeader, TheUntouchedStreamDecodes) { EXPECT_EQ(decode(s), ErrorCode::ok); }

TEST_F(CorruptHeader, UnknownVersionIsBadVersion) {
  s[0] = static_cast<uint8_t>((s[0] & 7) | (3 << 3));
  EXPECT_EQ(decode(s), ErrorCode::bad_version);
  s[0] = s[0] & 7;
  EXPECT_EQ(decode(s), ErrorCode::bad_version);
}

TEST_F(CorruptHeader, OtherBlockSizeIsBadArgument) {
  EXPECT_EQ(codec::decode_block(s.data(), s.size(), 8, 8, out.data()).code(), ErrorCode::bad_argument);
  EXPECT_EQ(codec::decode_block(s.data(), s.size(), 32, 8, out.data()).code(), ErrorCode::bad_argument);
  s[0] = static_cast<uint8_t>(s[0] | 3);  // size code 3 does not exist
  EXPECT_EQ(decode(s), ErrorCode::bad_argument);
}

TEST_F(CorruptHeader, OverlongVarintIsCorrupt) {
  // Tag, then the tolerance varint: make it four continuation bytes long.
  std::vector<uint8_t> b = {s[0], 0x83, 0x80, 0x80, 0x00, 0, 0};
  EXPECT_EQ(decode(b, 1), ErrorCode::corrupt);
}

TEST_F(CorruptHeader, ToleranceAboveMaximumIsCorrupt) {
  std::vector<uint8_t> b = {s[0], 0x80, 0x80, 0x04, 1, 0, 0, 0, 0, 0};  // 65536
  EXPECT_EQ(decode(b, 1), ErrorCode::corrupt);
}

TEST_F(CorruptHeader, SegmentLengthAboveItsBoundIsCorrupt) {
  std::vector<uint8_t> b = {s[0], 3, 1, 0, 0xff, 0xff, 0x7f, 0, 0, 0};
  EXPECT_EQ(decode(b, 1), ErrorCode::corrupt);
}

TEST_F(CorruptHeader, GroupParameterAboveSeventeenPlusOneIsCorrupt) {
  // Level 2 has 7 codes, one group: its 5-bit parameter 31 names no Rice k.
  std::vector<uint8_t> b = {s[0], 0, 1, 0, 1, 0, 0, 0, 0x1f};
  EXPECT_EQ(decode(b, 2), ErrorCode::corrupt);
  EXPECT_EQ(decode(b, 1), ErrorCode::ok);  // level 1 does not need the bad segment
}

TEST_F(CorruptHeader, NonZeroPaddingOrSpareBytesInASegmentAreCorrupt) {
  // Level 2: parameter 1 (k = 0), seven unary codes "1" → 12 bits, then 4 padding bits.
  std::vector<uint8_t> good = {s[0], 0, 1, 0, 2, 0, 0, 0, 0xe1, 0x0f};
  ASSERT_EQ(decode(good, 2), ErrorCode::ok);
  EXPECT_EQ(out[0], 1);
  std::vector<uint8_t> bad = good;
  bad[9] |= 0x80;
  EXPECT_EQ(decode(bad, 2), ErrorCode::corrupt);
  std::vector<uint8_t> spare = {s[0], 0, 1, 0, 3, 0, 0, 0, good[8], good[9], 0};
  EXPECT_EQ(decode(spare, 2), ErrorCode::corrupt);
}

TEST_F(CorruptHeader, ExtentFieldOutsideTheBlockIsCorrupt) {
  const uint8_t tag = static_cast<uint8_t>(s[0] | 4);
  std::vector<uint8_t> b = {tag, 0xff, 0xff, 0, 1, 0, 0, 0, 0, 0};  // reserved bit set
  EXPECT_EQ(decode(b, 1), ErrorCode::corrupt);
  b = {tag, 0xef, 0x03, 0, 1, 0, 0, 0, 0, 0};  // extent (16, 32, 1) in a 16-block
  EXPECT_EQ(decode(b, 1), ErrorCode::corrupt);
  b = {tag, 0xef, 0x3d, 0, 1, 0, 0, 0, 0, 0};  // 16, 16, 16: not an edge block
  EXPECT_EQ(decode(b, 1), ErrorCode::corrupt);
  b = {tag, 0x0f};
  EXPECT_EQ(decode(b, 1), ErrorCode::truncated);
}

TEST_F(CorruptHeader, HeaderPrefixesAreTruncated) {
  for (size_t len = 0; len < ends.end[0]; ++len) {
    std::vector<uint8_t> b(s.begin(), s.begin() + static_cast<ptrdiff_t>(len));
    EXPECT_EQ(decode(b, 1), ErrorCode::truncated) << len;
    EXPECT_EQ(codec::block_level_size(b.data(), b.size(), 16, 1).code(), ErrorCode::truncated) << len;
  }
}

}  // namespace
