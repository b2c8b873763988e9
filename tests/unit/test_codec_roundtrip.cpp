// Round trips through the block codec: lossless exactness, the error bound on every voxel of
// every level, the progressive prefix property and the worst-case size, on adversarial blocks.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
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

struct Block {
  std::string name;
  int n;
  std::vector<uint16_t> v;
};

// Blocks chosen to break predictors, quantizers and entropy coders: extremes, discontinuities,
// incompressible noise, smooth data, and an edge block padded by clamping.
std::vector<Block> adversarial_blocks(int n) {
  std::vector<Block> out;
  const size_t count = static_cast<size_t>(n) * n * n;
  auto make = [&](const std::string& name, auto f) {
    Block b{name, n, std::vector<uint16_t>(count)};
    for (int z = 0; z < n; ++z)
      for (int y = 0; y < n; ++y)
        for (int x = 0; x < n; ++x) b.v[(static_cast<size_t>(z) * n + y) * n + x] = f(x, y, z);
    out.push_back(std::move(b));
  };
  std::mt19937 rng(1234u + static_cast<unsigned>(n));
  make("all_zero", [](int, int, int) { return uint16_t{0}; });
  make("all_65535", [](int, int, int) { return uint16_t{65535}; });
  make("constant_12345", [](int, int, int) { return uint16_t{12345}; });
  make("white_noise", [&](int, int, int) { return static_cast<uint16_t>(rng() >> 16); });
  make("checkerboard", [](int x, int y, int z) { return uint16_t((x + y + z) % 2 ? 65535 : 0); });
  make("checkerboard_x", [](int x, int, int) { return uint16_t(x % 2 ? 65535 : 0); });
  make("step_edge_x", [n](int x, int, int) { return uint16_t(x < n / 2 + 1 ? 3 : 65530); });
  make("step_edge_diag", [n](int x, int y, int z) { return uint16_t(x + y + z < n ? 65535 : 0); });
  make("ramp_x", [n](int x, int, int) { return uint16_t(x * 65535 / (n - 1)); });
  make("ramp_xyz", [n](int x, int y, int z) { return uint16_t((x + 2 * y + 3 * z) * 65535 / (6 * (n - 1))); });
  make("smooth_waves", [n](int x, int y, int z) {
    const double t = 2 * 3.14159265358979 / n;
    return uint16_t(32767.5 + 32767.5 * std::sin(1.3 * t * x) * std::cos(0.7 * t * y + 1) * std::sin(2.1 * t * z + 0.3));
  });
  make("sparse_spikes", [&](int, int, int) {
    return uint16_t((rng() % 61) == 0 ? (rng() & 1 ? 65535 : 0) : 30000);
  });
  make("smooth_plus_noise", [&](int x, int y, int z) {
    return uint16_t(std::clamp<int>(20000 + 300 * x + 200 * y - 100 * z + int(rng() % 201) - 100, 0, 65535));
  });
  // An edge block: 3×5×2 samples of a smooth field, the rest clamped copies (what the caller
  // pads with).
  make("clamp_padded_edge", [n](int x, int y, int z) {
    const double t = 2 * 3.14159265358979 / n;
    const int cx = std::min(x, 2), cy = std::min(y, 4), cz = std::min(z, 1);
    return uint16_t(32767.5 + 32767.5 * std::sin(1.3 * t * cx) * std::cos(0.7 * t * cy + 1) * std::sin(2.1 * t * cz + 0.3));
  });
  return out;
}

// Samples of level λ of a block in its own λ³ grid: the original voxels at multiples of B/λ.
std::vector<uint16_t> pyramid_level(const Block& b, int level) {
  const int s = b.n / level;
  std::vector<uint16_t> out(static_cast<size_t>(level) * level * level);
  for (int z = 0; z < level; ++z)
    for (int y = 0; y < level; ++y)
      for (int x = 0; x < level; ++x)
        out[(static_cast<size_t>(z) * level + y) * level + x] =
            b.v[(static_cast<size_t>(z * s) * b.n + y * s) * b.n + x * s];
  return out;
}

std::vector<uint16_t> decode(const std::vector<uint8_t>& s, size_t size, int n, int level) {
  std::vector<uint16_t> out(static_cast<size_t>(level) * level * level, 0xdead);
  const tvz::Status st = codec::decode_block(s.data(), size, n, level, out.data());
  EXPECT_TRUE(st.ok()) << st.message();
  return out;
}

int max_abs_diff(const std::vector<uint16_t>& a, const std::vector<uint16_t>& b) {
  int m = 0;
  for (size_t i = 0; i < a.size(); ++i) m = std::max(m, std::abs(int(a[i]) - int(b[i])));
  return m;
}

class CodecBlockSize : public ::testing::TestWithParam<int> {};

TEST_P(CodecBlockSize, LosslessDecodeIsExactAtEveryLevel) {
  const int n = GetParam();
  for (const Block& b : adversarial_blocks(n)) {
    std::vector<uint8_t> s;
    ASSERT_TRUE(codec::encode_block(b.v.data(), n, 0, s).ok());
    for (int level = 1; level <= n; level *= 2)
      EXPECT_EQ(decode(s, s.size(), n, level), pyramid_level(b, level))
          << b.name << " B=" << n << " level " << level;
  }
}

TEST_P(CodecBlockSize, ErrorBoundHoldsOnEveryVoxelOfEveryLevelForEveryTolerance) {
  const int n = GetParam();
  for (uint32_t q : {0u, 1u, 7u, 63u, 1000u}) {
    for (const Block& b : adversarial_blocks(n)) {
      std::vector<uint8_t> s;
      ASSERT_TRUE(codec::encode_block(b.v.data(), n, q, s).ok());
      const std::vector<uint16_t> full = decode(s, s.size(), n, n);
      ASSERT_LE(max_abs_diff(full, b.v), int(q)) << b.name << " B=" << n << " q=" << q;
      for (int level = 1; level < n; level *= 2) {
        const std::vector<uint16_t> coarse = decode(s, s.size(), n, level);
        EXPECT_LE(max_abs_diff(coarse, pyramid_level(b, level)), int(q))
            << b.name << " B=" << n << " q=" << q << " level " << level;
        // A coarse decode must be the same bits as those voxels of the full decode.
        EXPECT_EQ(coarse, pyramid_level(Block{b.name, n, full}, level))
            << b.name << " B=" << n << " q=" << q << " level " << level;
      }
    }
  }
}

TEST_P(CodecBlockSize, LevelPrefixDecodesThatLevelAndOneByteLessIsTruncated) {
  const int n = GetParam();
  for (uint32_t q : {0u, 7u}) {
    for (const Block& b : adversarial_blocks(n)) {
      std::vector<uint8_t> s;
      codec::LevelOffsets ends;
      ASSERT_TRUE(codec::encode_block(b.v.data(), n, q, s, &ends).ok());
      ASSERT_EQ(ends.count, codec::level_count(n));
      EXPECT_EQ(ends.end[ends.count - 1], s.size()) << b.name;
      const std::vector<uint16_t> full = decode(s, s.size(), n, n);
      for (int i = 0, level = 1; level <= n; ++i, level *= 2) {
        if (i > 0) {
          EXPECT_GE(ends.end[i], ends.end[i - 1]);
        }
        auto need = codec::block_level_size(s.data(), s.size(), n, level);
        ASSERT_TRUE(need.ok()) << need.error().message;
        EXPECT_EQ(*need, ends.end[i]);
        // Only the prefix is handed over: anything read past it would differ from `full`.
        std::vector<uint8_t> prefix(s.begin(), s.begin() + ends.end[i]);
        EXPECT_EQ(decode(prefix, prefix.size(), n, level), pyramid_level(Block{b.name, n, full}, level))
            << b.name << " level " << level;
        std::vector<uint16_t> out(static_cast<size_t>(level) * level * level);
        EXPECT_EQ(codec::decode_block(prefix.data(), prefix.size() - 1, n, level, out.data()).code(),
                  ErrorCode::truncated)
            << b.name << " level " << level;
      }
    }
  }
}

TEST_P(CodecBlockSize, EncodedSizeNeverExceedsEncodeBound) {
  const int n = GetParam();
  const size_t bound = codec::encode_bound(n);
  ASSERT_GT(bound, 0u);
  // 18 bits a code at worst, 5 bits per group of 64, byte padding per level, the header.
  EXPECT_LE(bound, (static_cast<size_t>(n) * n * n * (18 + 5.0 / 64) + 7 * 8) / 8 + 32);
  for (uint32_t q : {0u, 1u, 1000u, 70000u}) {
    for (const Block& b : adversarial_blocks(n)) {
      std::vector<uint8_t> s = {1, 2, 3};  // encode_block appends
      ASSERT_TRUE(codec::encode_block(b.v.data(), n, q, s).ok());
      EXPECT_LE(s.size() - 3, bound) << b.name << " q=" << q;
      EXPECT_EQ(s[0], 1);
      s.erase(s.begin(), s.begin() + 3);
      EXPECT_LE(max_abs_diff(decode(s, s.size(), n, n), b.v), int(std::min(q, codec::kMaxTolerance)));
    }
  }
}

TEST_P(CodecBlockSize, ConstantBlockCostsOnlyTheHeader) {
  const int n = GetParam();
  const std::vector<uint16_t> v(static_cast<size_t>(n) * n * n, 777);
  std::vector<uint8_t> s;
  codec::LevelOffsets ends;
  ASSERT_TRUE(codec::encode_block(v.data(), n, 0, s, &ends).ok());
  // Tag, tolerance, the 16-bit sample and one zero length per level above 1.
  EXPECT_EQ(s.size(), 4u + static_cast<size_t>(codec::level_count(n) - 1));
  for (int i = 1; i < ends.count; ++i) EXPECT_EQ(ends.end[i], ends.end[0]);
}

TEST_P(CodecBlockSize, NoiseAtLosslessStaysNearSixteenBitsPerVoxel) {
  const int n = GetParam();
  const std::vector<Block> blocks = adversarial_blocks(n);
  const Block& noise = blocks[3];
  ASSERT_EQ(noise.name, "white_noise");
  std::vector<uint8_t> s;
  ASSERT_TRUE(codec::encode_block(noise.v.data(), n, 0, s).ok());
  const double bits = 8.0 * double(s.size()) / double(noise.v.size());
  EXPECT_LT(bits, 17.5);  // Rice on incompressible data: 16 bits + unary + group parameters
}

INSTANTIATE_TEST_SUITE_P(BlockSizes, CodecBlockSize, ::testing::Values(8, 16, 32));

TEST(CodecRoundTrip, LargerToleranceNeverCostsMoreOnSmoothData) {
  const Block b = adversarial_blocks(16)[10];
  ASSERT_EQ(b.name, "smooth_waves");
  size_t last = SIZE_MAX;
  for (uint32_t q : {0u, 1u, 7u, 63u, 1000u}) {
    std::vector<uint8_t> s;
    ASSERT_TRUE(codec::encode_block(b.v.data(), 16, q, s).ok());
    EXPECT_LT(s.size(), last) << "q=" << q;
    last = s.size();
  }
}

TEST(CodecRoundTrip, ClampPaddedEdgeBlockCostsFarLessThanTheFullBlock) {
  const std::vector<Block> blocks = adversarial_blocks(16);
  const Block& padded = blocks.back();
  const Block& full = blocks[10];
  ASSERT_EQ(padded.name, "clamp_padded_edge");
  ASSERT_EQ(full.name, "smooth_waves");
  for (uint32_t q : {0u, 7u}) {
    std::vector<uint8_t> sp, sf;
    ASSERT_TRUE(codec::encode_block(padded.v.data(), 16, q, sp).ok());
    ASSERT_TRUE(codec::encode_block(full.v.data(), 16, q, sf).ok());
    // 30 real samples of 4096: the copies must cost next to nothing.
    EXPECT_LT(sp.size() * 8, sf.size()) << "q=" << q << " padded " << sp.size() << " full " << sf.size();
  }
}

TEST(CodecRoundTrip, RejectsInvalidBlockSizesAndLevels) {
  std::vector<uint16_t> v(4096, 1);
  std::vector<uint8_t> s;
  EXPECT_EQ(codec::encode_block(v.data(), 12, 0, s).code(), ErrorCode::bad_argument);
  EXPECT_EQ(codec::encode_block(v.data(), 64, 0, s).code(), ErrorCode::bad_argument);
  EXPECT_EQ(codec::encode_block(nullptr, 16, 0, s).code(), ErrorCode::bad_argument);
  EXPECT_TRUE(s.empty());
  ASSERT_TRUE(codec::encode_block(v.data(), 16, 0, s).ok());
  std::vector<uint16_t> out(4096);
  EXPECT_EQ(codec::decode_block(s.data(), s.size(), 16, 3, out.data()).code(), ErrorCode::bad_argument);
  EXPECT_EQ(codec::decode_block(s.data(), s.size(), 16, 32, out.data()).code(), ErrorCode::bad_argument);
  EXPECT_EQ(codec::decode_block(s.data(), s.size(), 16, 0, out.data()).code(), ErrorCode::bad_argument);
  EXPECT_EQ(codec::decode_block(s.data(), s.size(), 8, 8, out.data()).code(), ErrorCode::bad_argument);
  EXPECT_EQ(codec::level_index(16, 4), 2);
  EXPECT_EQ(codec::level_count(32), 6);
  EXPECT_EQ(codec::level_count(7), 0);
}

// The decoder's fast path (reconstruct_level: predictor case per row, restrict rows) must be the
// reference definition (for_each_new_sample + reconstruct) bit for bit, for every block size,
// level, edge extent, step, and for sample values and codes that drive the predictor into its
// clamps. Both run on the same random coarse samples and codes.
TEST(CodecDecoderFastPath, ReconstructLevelEqualsTheReferenceWalkOnRandomBlocks) {
  namespace d = tvz::codec::detail;
  std::mt19937 rng(99);
  int cases = 0;
  for (int B : {8, 16, 32})
    for (int level = 2; level <= B; level *= 2)
      for (int trial = 0; trial < 12; ++trial) {
        int extent[3];
        for (int& e : extent) e = trial < 3 ? B : 1 + static_cast<int>(rng() % static_cast<unsigned>(B));
        // The grid the caller decodes into: the level itself or a finer one (n ≥ level).
        const int n = trial % 2 == 0 ? level : std::min(B, level * 2);
        const d::LevelLast last = d::level_last(extent, B, level, n);
        const int count = d::level_code_count(n, level, last);
        std::vector<uint16_t> a(static_cast<size_t>(n) * n * n);
        for (auto& x : a) x = trial % 3 == 0 ? static_cast<uint16_t>((rng() & 1) ? 65535 : 0) : static_cast<uint16_t>(rng());
        std::vector<uint16_t> b = a;
        std::vector<int32_t> codes(static_cast<size_t>(count));
        const int32_t step = static_cast<int32_t>(2 * (rng() % 40) + 1);
        for (auto& c : codes) c = static_cast<int32_t>(rng() % 2001) - 1000;
        const int32_t* c = codes.data();
        d::for_each_new_sample(a.data(), n, level, last, 65535, [&](ptrdiff_t at, int32_t pred) {
          a[static_cast<size_t>(at)] = static_cast<uint16_t>(d::reconstruct(pred, *c++, step, 65535));
        });
        ASSERT_EQ(c, codes.data() + count) << "reference consumed a different number of codes";
        d::reconstruct_level(b.data(), n, level, last, codes.data(), step, 65535);
        ASSERT_EQ(a, b) << "B " << B << " level " << level << " n " << n << " extent " << extent[0] << "," << extent[1] << "," << extent[2];
        ++cases;
      }
  EXPECT_EQ(cases, 12 * (3 + 4 + 5));
}

}  // namespace
