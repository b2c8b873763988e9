// Stability catalogue: trilinear interpolation exactly on the last cell face; resampling of
// non-monotone coordinates rejected. Also: linear fields reproduced, extent preserved, --grid.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <random>

#include "preprocess/preprocess.hpp"
#include "tests/support/support.hpp"

namespace tvz::preprocess {
namespace {

using tvz::test::rect_grid;

Grid awkward_grid() {
  // Coordinates whose extents are not representable as origin + (n−1)·spacing exactly.
  return rect_grid({0.1, 0.35, 0.7, 1.3}, {-1.0 / 3, 0.2, 2.0 / 7, 0.9, 1.7}, {1e-3, 0.31, 0.77});
}

FieldData random_field(const Grid& g, int C, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<float> u(-100, 100);
  FieldData d;
  d.components = C;
  for (int64_t i = 0; i < g.voxel_count() * C; ++i) d.values.push_back(u(rng));
  return d;
}

TEST(Resample, TargetSpansTheSourceExtentWithTheRequestedCounts) {
  const Grid src = awkward_grid();
  auto t = uniform_target(src, {7, 0, 11});
  ASSERT_TRUE(t.ok());
  EXPECT_FALSE(t->rectilinear);
  EXPECT_EQ(t->dims, (std::array<int64_t, 3>{7, 5, 11}));
  for (int a = 0; a < 3; ++a) {
    EXPECT_DOUBLE_EQ(t->lower(a), src.lower(a));
    EXPECT_NEAR(t->upper(a), src.upper(a), 1e-15);
  }
}

TEST(Resample, LastCellFaceIsReproducedBitExactly) {
  const Grid src = awkward_grid();
  for (int C : {1, 3}) {
    const FieldData f = random_field(src, C, 42 + C);
    for (std::array<int64_t, 3> dims : {std::array<int64_t, 3>{0, 0, 0}, {13, 9, 6}, {3, 17, 2}}) {
      auto dst = uniform_target(src, dims);
      ASSERT_TRUE(dst.ok());
      auto r = resample_trilinear(src, f, *dst);
      ASSERT_TRUE(r.ok());
      const auto& d = dst->dims;
      const auto& s = src.dims;
      // The 8 corners, and every voxel on the x = max, y = max and z = max faces that lies on a
      // source sample line, must equal the source bit for bit.
      for (int64_t k : {int64_t{0}, d[2] - 1})
        for (int64_t j : {int64_t{0}, d[1] - 1})
          for (int64_t i : {int64_t{0}, d[0] - 1}) {
            const int64_t si = i ? s[0] - 1 : 0, sj = j ? s[1] - 1 : 0, sk = k ? s[2] - 1 : 0;
            for (int c = 0; c < C; ++c) {
              const float a = r->values[((k * d[1] + j) * d[0] + i) * C + c];
              const float b = f.values[((sk * s[1] + sj) * s[0] + si) * C + c];
              EXPECT_EQ(std::memcmp(&a, &b, 4), 0) << "corner " << i << "," << j << "," << k;
            }
          }
      // Whole last-x face against a 2D bilinear check computed from the source's last x plane
      // when y and z keep the source counts (then only the x weight matters and it is exactly 1).
      if (dims[1] == 0 && dims[2] == 0)
        for (int64_t k = 0; k < d[2]; ++k)
          for (int64_t j = 0; j < d[1]; ++j)
            for (int c = 0; c < C; ++c) {
              // y, z target positions are uniform, so only the end rows coincide with source rows.
              if ((j != 0 && j != d[1] - 1) || (k != 0 && k != d[2] - 1)) continue;
              const float a = r->values[((k * d[1] + j) * d[0] + d[0] - 1) * C + c];
              const float b = f.values[((k * s[1] + j) * s[0] + s[0] - 1) * C + c];
              EXPECT_EQ(a, b);
            }
    }
  }
}

TEST(Resample, TrilinearFieldsAreReproducedAtEveryTargetSample) {
  // a + bx + cy + dz + exy + ... (multilinear) is reproduced by trilinear interpolation exactly.
  const Grid src = awkward_grid();
  auto fn = [](double x, double y, double z) { return 1 + 2 * x - 3 * y + 0.5 * z + x * y - y * z + 2 * x * y * z; };
  FieldData f{1, {}};
  for (int64_t k = 0; k < src.dims[2]; ++k)
    for (int64_t j = 0; j < src.dims[1]; ++j)
      for (int64_t i = 0; i < src.dims[0]; ++i)
        f.values.push_back(static_cast<float>(fn(src.position(0, i), src.position(1, j), src.position(2, k))));
  auto dst = uniform_target(src, {21, 19, 17});
  ASSERT_TRUE(dst.ok());
  auto r = resample_trilinear(src, f, *dst);
  ASSERT_TRUE(r.ok());
  for (int64_t k = 0; k < 17; ++k)
    for (int64_t j = 0; j < 19; ++j)
      for (int64_t i = 0; i < 21; ++i)
        ASSERT_NEAR(r->values[(k * 19 + j) * 21 + i], fn(dst->position(0, i), dst->position(1, j), dst->position(2, k)),
                    2e-5)
            << i << "," << j << "," << k;
}

TEST(Resample, UniformToSameUniformGridIsTheIdentity) {
  Grid g;
  g.dims = {6, 5, 4};
  g.origin = {0.1, 0.2, 0.3};
  g.spacing = {0.1, 0.7, 1.3};
  const FieldData f = random_field(g, 3, 9);
  auto dst = uniform_target(g);
  ASSERT_TRUE(dst.ok());
  auto r = resample_trilinear(g, f, *dst);
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->values, f.values);
}

TEST(Resample, NonMonotoneOrRepeatedCoordinatesAreRejected) {
  const FieldData f{1, std::vector<float>(24, 1.0f)};
  Grid bad = rect_grid({0, 1, 0.5, 2}, {0, 1, 2}, {0, 1});
  Grid ok = rect_grid({0, 1, 1.5, 2}, {0, 1, 2}, {0, 1});
  auto dst = uniform_target(ok);
  ASSERT_TRUE(dst.ok());
  EXPECT_EQ(resample_trilinear(bad, f, *dst).code(), ErrorCode::non_monotone);
  EXPECT_EQ(uniform_target(bad).code(), ErrorCode::non_monotone);
  Grid rep = rect_grid({0, 1, 1, 2}, {0, 1, 2}, {0, 1});
  EXPECT_EQ(resample_trilinear(rep, f, *dst).code(), ErrorCode::non_monotone);
  Grid nan = rect_grid({0, 1, NAN, 2}, {0, 1, 2}, {0, 1});
  EXPECT_NE(resample_trilinear(nan, f, *dst).code(), ErrorCode::ok);
  EXPECT_EQ(resample_trilinear(ok, FieldData{1, std::vector<float>(23)}, *dst).code(), ErrorCode::bad_argument);
}

TEST(Resample, SingleSampleAxisAndParseGridDims) {
  const Grid src = rect_grid({0, 1, 3}, {5}, {0, 2});
  const FieldData f{1, {1, 2, 4, 10, 20, 40}};
  auto dst = uniform_target(src, {4, 3, 3});
  ASSERT_TRUE(dst.ok());
  auto r = resample_trilinear(src, f, *dst);
  ASSERT_TRUE(r.ok());
  EXPECT_FLOAT_EQ(r->values[0], 1);
  EXPECT_FLOAT_EQ(r->values[3], 4);
  EXPECT_FLOAT_EQ(r->values[(2 * 3 + 1) * 4 + 3], 40);  // z = max, any y: the one y sample
  EXPECT_FLOAT_EQ(r->values[(1 * 3 + 0) * 4 + 0], 5.5);  // z = 1 of [0, 2]: halfway
  auto d = parse_grid_dims("256,128,64");
  ASSERT_TRUE(d.ok());
  EXPECT_EQ(*d, (std::array<int64_t, 3>{256, 128, 64}));
  for (const char* bad : {"", "1,2", "1,2,3,4", "0,1,1", "-4,2,2", "a,b,c", "3,3,3 ", "99999999,1,1"})
    EXPECT_EQ(parse_grid_dims(bad).code(), ErrorCode::bad_argument) << bad;
}

}  // namespace
}  // namespace tvz::preprocess
