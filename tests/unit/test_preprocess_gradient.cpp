// Stability catalogue: derivatives on stretched (Chebyshev) grids converge at second order on
// analytic fields. Also: exactness for quadratics on arbitrary spacing, the degenerate axes, and
// the input checks.
#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <random>

#include "preprocess/preprocess.hpp"
#include "tests/support/support.hpp"

namespace tvz::preprocess {
namespace {

using tvz::test::rect_grid;

// Chebyshev–Gauss–Lobatto points on [-1, 1]: spacing ≈ π/n in the middle, ≈ 5/n² at the ends.
std::vector<double> chebyshev(int n) {
  std::vector<double> x(n);
  for (int i = 0; i < n; ++i) x[i] = -std::cos(M_PI * i / (n - 1));
  return x;
}

using Vec3Fn = std::function<std::array<double, 3>(double, double, double)>;

FieldData sample(const Grid& g, const Vec3Fn& f) {
  FieldData d;
  d.components = 3;
  d.values.resize(static_cast<size_t>(g.voxel_count()) * 3);
  for (int64_t k = 0; k < g.dims[2]; ++k)
    for (int64_t j = 0; j < g.dims[1]; ++j)
      for (int64_t i = 0; i < g.dims[0]; ++i) {
        const auto v = f(g.position(0, i), g.position(1, j), g.position(2, k));
        const size_t idx = static_cast<size_t>((k * g.dims[1] + j) * g.dims[0] + i) * 3;
        for (int c = 0; c < 3; ++c) d.values[idx + c] = static_cast<float>(v[c]);
      }
  return d;
}

// Largest |numerical − analytic| over all voxels and all 9 entries of J.
double max_gradient_error(const Grid& g, const FieldData& d,
                          const std::function<void(double, double, double, double[3][3])>& exact) {
  auto gr = gradient(g, d);
  EXPECT_TRUE(gr.ok()) << (gr.ok() ? "" : gr.error().message);
  if (!gr) return INFINITY;
  double err = 0;
  for (int64_t k = 0; k < g.dims[2]; ++k)
    for (int64_t j = 0; j < g.dims[1]; ++j)
      for (int64_t i = 0; i < g.dims[0]; ++i) {
        double J[3][3];
        exact(g.position(0, i), g.position(1, j), g.position(2, k), J);
        const size_t idx = static_cast<size_t>((k * g.dims[1] + j) * g.dims[0] + i) * 9;
        for (int c = 0; c < 3; ++c)
          for (int a = 0; a < 3; ++a) err = std::max(err, std::fabs((*gr)[idx + 3 * c + a] - J[c][a]));
      }
  return err;
}

TEST(Gradient, QuadraticFieldIsExactOnRandomNonUniformSpacing) {
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> step(0.2, 1.0);
  std::vector<double> ax[3];
  for (int a = 0; a < 3; ++a) {
    double x = -1.5;
    for (int i = 0; i < 7 - a; ++i) ax[a].push_back(x += step(rng));
  }
  const Grid g = rect_grid(ax[0], ax[1], ax[2]);
  const auto f = [](double x, double y, double z) {
    return std::array<double, 3>{1 + 2 * x + 3 * y * y - x * z, x * x - 2 * y * z + z, 0.5 * z * z + x * y};
  };
  const double err = max_gradient_error(g, sample(g, f), [](double x, double y, double z, double J[3][3]) {
    J[0][0] = 2 - z; J[0][1] = 6 * y; J[0][2] = -x;
    J[1][0] = 2 * x; J[1][1] = -2 * z; J[1][2] = -2 * y + 1;
    J[2][0] = y; J[2][1] = x; J[2][2] = z;
  });
  // Only float rounding of the inputs (|f| ≲ 30, smallest spacing 0.2) remains.
  EXPECT_LE(err, 2e-4);
}

TEST(Gradient, ChebyshevGridsConvergeAtSecondOrder) {
  const auto f = [](double x, double y, double z) {
    return std::array<double, 3>{std::sin(2 * x) * std::cos(y), std::cos(x + z) * y, std::exp(0.5 * z) * std::sin(y)};
  };
  const auto exact = [](double x, double y, double z, double J[3][3]) {
    J[0][0] = 2 * std::cos(2 * x) * std::cos(y); J[0][1] = -std::sin(2 * x) * std::sin(y); J[0][2] = 0;
    J[1][0] = -std::sin(x + z) * y; J[1][1] = std::cos(x + z); J[1][2] = -std::sin(x + z) * y;
    J[2][0] = 0; J[2][1] = std::exp(0.5 * z) * std::cos(y); J[2][2] = 0.5 * std::exp(0.5 * z) * std::sin(y);
  };
  std::vector<double> errs;
  for (int n : {9, 17, 33, 65}) {
    const Grid g = rect_grid(chebyshev(n), chebyshev(n), chebyshev(n));
    errs.push_back(max_gradient_error(g, sample(g, f), exact));
  }
  for (size_t i = 1; i < errs.size(); ++i) {
    const double order = std::log2(errs[i - 1] / errs[i]);
    printf("order %.3f (%.3g -> %.3g)\n", order, errs[i - 1], errs[i]);
    EXPECT_GE(order, 1.8) << "refinement " << i << ": errors " << errs[i - 1] << " -> " << errs[i];
    EXPECT_LE(order, 2.3) << "refinement " << i << ": errors " << errs[i - 1] << " -> " << errs[i];
  }
}

// Spacing alternating h, 2h: the ratio of neighbouring cells never tends to 1, so the naive
// (f[i+1] − f[i−1]) / (x[i+1] − x[i−1]) is only first order here (it is second order on smoothly
// stretched grids like Chebyshev's); the three-point non-uniform stencil keeps second order.
TEST(Gradient, AlternatingSpacingStillConvergesAtSecondOrder) {
  const auto f = [](double x, double y, double z) {
    return std::array<double, 3>{std::sin(3 * x), std::cos(2 * y), std::sin(z) * std::cos(x)};
  };
  const auto exact = [](double x, double y, double z, double J[3][3]) {
    for (int c = 0; c < 3; ++c)
      for (int a = 0; a < 3; ++a) J[c][a] = 0;
    J[0][0] = 3 * std::cos(3 * x);
    J[1][1] = -2 * std::sin(2 * y);
    J[2][0] = -std::sin(z) * std::sin(x);
    J[2][2] = std::cos(z) * std::cos(x);
  };
  auto alternating = [](int cells) {
    std::vector<double> x{0};
    for (int i = 0; i < cells; ++i) x.push_back(x.back() + (i % 2 ? 2.0 : 1.0));
    for (double& v : x) v = -1 + 2 * v / x.back();
    return x;
  };
  std::vector<double> errs;
  for (int cells : {12, 24, 48, 96}) {
    const Grid g = rect_grid(alternating(cells), alternating(cells), alternating(cells));
    errs.push_back(max_gradient_error(g, sample(g, f), exact));
  }
  for (size_t i = 1; i < errs.size(); ++i) {
    const double order = std::log2(errs[i - 1] / errs[i]);
    printf("order %.3f (%.3g -> %.3g)\n", order, errs[i - 1], errs[i]);
    EXPECT_GE(order, 1.8) << "refinement " << i << ": errors " << errs[i - 1] << " -> " << errs[i];
    EXPECT_LE(order, 2.3) << "refinement " << i << ": errors " << errs[i - 1] << " -> " << errs[i];
  }
}

TEST(Gradient, AxisWithOneSampleHasZeroDerivativeAndTwoSamplesAFirstDifference) {
  const Grid g = rect_grid({0.0, 0.5, 2.0}, {1.0, 4.0}, {3.0});
  const auto f = [](double x, double y, double z) { return std::array<double, 3>{x * x, 2 * y, z}; };
  auto gr = gradient(g, sample(g, f));
  ASSERT_TRUE(gr.ok());
  for (int64_t v = 0; v < g.voxel_count(); ++v) {
    const int64_t i = v % 3;
    const double x = g.position(0, i);
    EXPECT_NEAR((*gr)[v * 9 + 0], 2 * x, 1e-5);  // quadratic in x: exact even at the ends
    EXPECT_NEAR((*gr)[v * 9 + 4], 2.0, 1e-6);    // d(2y)/dy from two samples
    EXPECT_EQ((*gr)[v * 9 + 8], 0.0f);           // one z sample
  }
}

TEST(Gradient, RejectsSizeMismatchAndNonMonotoneCoordinates) {
  const Grid g = rect_grid({0, 1, 2}, {0, 1}, {0, 1});
  FieldData d;
  d.components = 3;
  d.values.assign(11, 0.f);
  EXPECT_EQ(gradient(g, d).code(), ErrorCode::bad_argument);
  d.values.assign(36, 0.f);
  EXPECT_TRUE(gradient(g, d).ok());
  Grid bad = rect_grid({0, 2, 1}, {0, 1}, {0, 1});
  EXPECT_EQ(gradient(bad, d).code(), ErrorCode::non_monotone);
  Grid dup = rect_grid({0, 1, 1}, {0, 1}, {0, 1});
  EXPECT_EQ(gradient(dup, d).code(), ErrorCode::non_monotone);
}

TEST(Gradient, UniformGridUsesSpacing) {
  Grid g;
  g.dims = {5, 4, 3};
  g.origin = {1, 2, 3};
  g.spacing = {0.5, 0.25, 2};
  const auto f = [](double x, double y, double z) { return std::array<double, 3>{3 * x, -y, x * z}; };
  const double err = max_gradient_error(g, sample(g, f), [](double x, double, double z, double J[3][3]) {
    for (int c = 0; c < 3; ++c)
      for (int a = 0; a < 3; ++a) J[c][a] = 0;
    J[0][0] = 3; J[1][1] = -1; J[2][0] = z; J[2][2] = x;
  });
  EXPECT_LE(err, 1e-5);
}

}  // namespace
}  // namespace tvz::preprocess
