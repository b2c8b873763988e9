// Flat blocking and block statistics, including the stability catalogue's histogram cases:
// a constant block, a single-bin block, an empty block.
#include <gtest/gtest.h>

#include <numeric>

#include "preprocess/blocks.hpp"

using namespace tvz;
using namespace tvz::preprocess;

TEST(Blocks, EdgeBlocksArePaddedByClampingAndReportTheirExtent) {
  const std::array<int64_t, 3> dims{20, 9, 17};
  std::vector<uint16_t> vol(20 * 9 * 17);
  for (size_t i = 0; i < vol.size(); ++i) vol[i] = static_cast<uint16_t>(i);
  EXPECT_EQ(block_grid(dims, 8), (std::array<int64_t, 3>{3, 2, 3}));
  std::vector<uint16_t> b(512);
  const auto ext = extract_block(vol.data(), dims, 8, 2, 1, 2, b.data());
  EXPECT_EQ(ext, (std::array<int, 3>{4, 1, 1}));
  auto at = [&](int64_t x, int64_t y, int64_t z) { return vol[static_cast<size_t>((z * 9 + y) * 20 + x)]; };
  EXPECT_EQ(b[0], at(16, 8, 16));
  EXPECT_EQ(b[3], at(19, 8, 16));
  EXPECT_EQ(b[7], at(19, 8, 16)) << "x padding repeats the last real sample";
  EXPECT_EQ(b[511], at(19, 8, 16)) << "y and z padding too";
  const auto interior = extract_block(vol.data(), dims, 8, 1, 0, 1, b.data());
  EXPECT_EQ(interior, (std::array<int, 3>{8, 8, 8}));
  EXPECT_EQ(b[(3 * 8 + 2) * 8 + 1], at(9, 2, 11));
}

TEST(Blocks, StatisticsIgnorePaddingAndFlagEdgeAndConstantBlocks) {
  std::vector<uint16_t> b(512, 60000);  // padding value must not count
  for (int k = 0; k < 2; ++k)
    for (int j = 0; j < 3; ++j)
      for (int i = 0; i < 4; ++i) b[(k * 8 + j) * 8 + i] = static_cast<uint16_t>(1000 + i);
  const auto s = block_stats(b.data(), 8, {4, 3, 2});
  EXPECT_EQ(s.min, 1000);
  EXPECT_EQ(s.max, 1003);
  EXPECT_EQ(s.mean, 1002);  // (1000+1001+1002+1003)/4 = 1001.5, rounded half up
  EXPECT_TRUE(s.flags & archive::kStatsEdge);
  EXPECT_FALSE(s.flags & archive::kStatsConstant);
}

TEST(Blocks, HistogramOfAConstantBlockIsOneFullSegment) {
  std::vector<uint16_t> b(4096, 12345);
  const auto s = block_stats(b.data(), 16, {16, 16, 16});
  EXPECT_TRUE(s.flags & archive::kStatsConstant);
  EXPECT_EQ(s.segments, 1);
  EXPECT_EQ(s.segment_last_bin[0], 12345 >> 8);
  EXPECT_NEAR(histogram_fraction(s, 12345 >> 8), 1.0, 1e-9);
  EXPECT_EQ(histogram_fraction(s, (12345 >> 8) + 1), 0.0);
}

TEST(Blocks, HistogramOfASingleBinBlockWithDistinctValues) {
  std::vector<uint16_t> b(4096);
  for (size_t i = 0; i < b.size(); ++i) b[i] = static_cast<uint16_t>(0x4200 + i % 256);  // all in bin 0x42
  const auto s = block_stats(b.data(), 16, {16, 16, 16});
  EXPECT_FALSE(s.flags & archive::kStatsConstant);
  EXPECT_EQ(s.segments, 1);
  EXPECT_NEAR(histogram_fraction(s, 0x42), 1.0, 1e-9);
}

TEST(Blocks, HistogramOfAnEmptyBlockHasNoSegments) {
  std::vector<uint16_t> b(512, 7);
  const auto s = block_stats(b.data(), 8, {0, 8, 8});
  EXPECT_EQ(s.segments, 0);
  EXPECT_EQ(histogram_fraction(s, 0), 0.0);
}

TEST(Blocks, SimplifiedHistogramKeepsMassAndSeparatesModes) {
  // Two modes far apart (bins 10 and 200) and nothing in between: the simplification must keep
  // both, keep the total mass, and give (almost) nothing to the empty middle.
  std::vector<uint16_t> b(4096);
  for (size_t i = 0; i < b.size(); ++i) b[i] = static_cast<uint16_t>(i < 3000 ? 10 * 256 + (i % 50) : 200 * 256 + (i % 7));
  const auto s = block_stats(b.data(), 16, {16, 16, 16});
  EXPECT_LE(s.segments, archive::kHistogramSegments);
  double mass = 0;
  for (int bin = 0; bin < 256; ++bin) mass += histogram_fraction(s, bin);
  EXPECT_NEAR(mass, 1.0, 0.01);
  EXPECT_GT(histogram_fraction(s, 10), 0.05);
  EXPECT_GT(histogram_fraction(s, 200), 0.01);
  EXPECT_LT(histogram_fraction(s, 100), 0.001);
}
