// Stability catalogue: symmetric 3×3 eigenvalues (zero matrix, repeated and nearly repeated
// eigenvalues, scales from 1e-30 to 1e30, large condition numbers) against a long-double Jacobi
// reference.
//
// Bound: |λ_i − λ_i,ref| ≤ kTol · ‖A‖₂ with kTol = 16 ε (ε = 2^-52, so 3.6e-15), ‖A‖₂ = max |λ_ref|;
// the worst case measured over these tests is 6.4 ε (random matrices).
// That is the norm-wise accuracy any backward-stable method guarantees (Weyl's theorem: a
// perturbation E moves each eigenvalue by at most ‖E‖₂); small eigenvalues of an ill-conditioned
// matrix are not promised relative accuracy.
#include <gtest/gtest.h>

#include <algorithm>
#include <cfloat>
#include <cmath>
#include <random>

#include "preprocess/preprocess.hpp"

namespace tvz::preprocess {
namespace {

using LD = long double;
constexpr double kTol = 16 * DBL_EPSILON;

// Cyclic Jacobi in long double (64-bit mantissa), run until the off-diagonal part is exactly 0
// or negligible: an independent, slow and very accurate reference.
std::array<LD, 3> jacobi(const Sym3& m) {
  LD a[3][3] = {{m.xx, m.xy, m.xz}, {m.xy, m.yy, m.yz}, {m.xz, m.yz, m.zz}};
  for (int sweep = 0; sweep < 100; ++sweep) {
    LD off = 0, diag = 0;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) (i == j ? diag : off) += a[i][j] * a[i][j];
    if (off == 0 || off < 1e-44L * diag) break;
    for (int p = 0; p < 2; ++p)
      for (int q = p + 1; q < 3; ++q) {
        if (a[p][q] == 0) continue;
        const LD theta = (a[q][q] - a[p][p]) / (2 * a[p][q]);
        const LD t = (theta >= 0 ? 1 : -1) / (std::fabs(theta) + std::sqrt(theta * theta + 1));
        const LD c = 1 / std::sqrt(t * t + 1), s = t * c;
        LD r[3][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
        r[p][p] = c; r[q][q] = c; r[p][q] = s; r[q][p] = -s;
        LD tmp[3][3] = {}, out[3][3] = {};
        for (int i = 0; i < 3; ++i)
          for (int j = 0; j < 3; ++j)
            for (int k = 0; k < 3; ++k) tmp[i][j] += a[i][k] * r[k][j];
        for (int i = 0; i < 3; ++i)
          for (int j = 0; j < 3; ++j)
            for (int k = 0; k < 3; ++k) out[i][j] += r[k][i] * tmp[k][j];
        for (int i = 0; i < 3; ++i)
          for (int j = 0; j < 3; ++j) a[i][j] = out[i][j];
        a[p][q] = a[q][p] = 0;
      }
  }
  std::array<LD, 3> ev = {a[0][0], a[1][1], a[2][2]};
  std::sort(ev.begin(), ev.end());
  return ev;
}

// Q diag(l) Qᵀ with a random rotation Q, rounded to double.
Sym3 rotated(std::mt19937_64& rng, LD l0, LD l1, LD l2) {
  std::normal_distribution<double> n01;
  LD w = n01(rng), x = n01(rng), y = n01(rng), z = n01(rng);
  const LD norm = std::sqrt(w * w + x * x + y * y + z * z);
  w /= norm; x /= norm; y /= norm; z /= norm;
  const LD q[3][3] = {{1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)},
                      {2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)},
                      {2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)}};
  const LD l[3] = {l0, l1, l2};
  LD a[3][3] = {};
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      for (int k = 0; k < 3; ++k) a[i][j] += q[i][k] * l[k] * q[j][k];
  return Sym3{static_cast<double>(a[0][0]), static_cast<double>(a[1][1]), static_cast<double>(a[2][2]),
              static_cast<double>(a[0][1]), static_cast<double>(a[0][2]), static_cast<double>(a[1][2])};
}

// Largest error in units of ‖A‖₂ over the three eigenvalues and over the middle-only solver.
double scaled_error(const Sym3& m) {
  const auto ref = jacobi(m);
  const auto ev = sym3_eigenvalues(m);
  const double mid = sym3_middle_eigenvalue(m);
  const LD norm = std::max({std::fabs(ref[0]), std::fabs(ref[1]), std::fabs(ref[2])});
  if (norm == 0) {
    EXPECT_EQ(ev[0], 0.0); EXPECT_EQ(ev[1], 0.0); EXPECT_EQ(ev[2], 0.0); EXPECT_EQ(mid, 0.0);
    return 0;
  }
  LD err = std::fabs(ev[1] - ref[1]);
  for (int i = 0; i < 3; ++i) err = std::max(err, std::fabs(ev[i] - ref[i]));
  err = std::max(err, std::fabs(mid - ref[1]));
  EXPECT_LE(ev[0], ev[1]);
  EXPECT_LE(ev[1], ev[2]);
  return static_cast<double>(err / norm);
}

TEST(Eigen3, ZeroMatrixGivesExactZeros) {
  const auto ev = sym3_eigenvalues(Sym3{});
  EXPECT_EQ(ev[0], 0.0);
  EXPECT_EQ(ev[1], 0.0);
  EXPECT_EQ(ev[2], 0.0);
  EXPECT_EQ(sym3_middle_eigenvalue(Sym3{}), 0.0);
}

TEST(Eigen3, MultiplesOfIdentityAreExactAtEveryScale) {
  for (double c : {1.0, -3.5, 1e-30, 1e30, -1e-300, 1e300, 4.9e-324}) {
    const auto ev = sym3_eigenvalues(Sym3{c, c, c, 0, 0, 0});
    for (double v : ev) EXPECT_EQ(v, c) << c;
    EXPECT_EQ(sym3_middle_eigenvalue(Sym3{c, c, c, 0, 0, 0}), c);
  }
}

TEST(Eigen3, KnownDiagonalAndTwoByTwoBlock) {
  auto ev = sym3_eigenvalues(Sym3{3, -1, 2, 0, 0, 0});
  EXPECT_NEAR(ev[0], -1, 1e-15);
  EXPECT_NEAR(ev[1], 2, 1e-15);
  EXPECT_NEAR(ev[2], 3, 1e-15);
  // [[2,1],[1,2]] ⊕ [5]: eigenvalues 1, 3, 5.
  ev = sym3_eigenvalues(Sym3{2, 2, 5, 1, 0, 0});
  EXPECT_NEAR(ev[0], 1, 1e-15);
  EXPECT_NEAR(ev[1], 3, 1e-15);
  EXPECT_NEAR(ev[2], 5, 1e-15);
}

TEST(Eigen3, NonFiniteEntryGivesNaN) {
  for (double bad : {NAN, INFINITY, -INFINITY}) {
    Sym3 m{1, 2, 3, 0.5, 0.25, bad};
    for (double v : sym3_eigenvalues(m)) EXPECT_TRUE(std::isnan(v));
    EXPECT_TRUE(std::isnan(sym3_middle_eigenvalue(m)));
  }
}

TEST(Eigen3, RandomMatricesAtScalesFrom1em30To1e30MatchJacobi) {
  std::mt19937_64 rng(12345);
  std::uniform_real_distribution<double> u(-1, 1);
  double worst = 0;
  for (int e = -30; e <= 30; e += 5)
    for (int t = 0; t < 400; ++t) {
      const double s = std::pow(10.0, e);
      const Sym3 m{u(rng) * s, u(rng) * s, u(rng) * s, u(rng) * s, u(rng) * s, u(rng) * s};
      worst = std::max(worst, scaled_error(m));
    }
  EXPECT_LE(worst, kTol);
  RecordProperty("worst_error_over_norm", std::to_string(worst));
}

TEST(Eigen3, RepeatedEigenvaluesMatchJacobi) {
  std::mt19937_64 rng(7);
  double worst = 0;
  for (double s : {1e-30, 1.0, 1e30})
    for (int t = 0; t < 300; ++t) {
      worst = std::max(worst, scaled_error(rotated(rng, 2 * s, 2 * s, -1 * s)));  // double low
      worst = std::max(worst, scaled_error(rotated(rng, -3 * s, 5 * s, 5 * s)));  // double high
      worst = std::max(worst, scaled_error(rotated(rng, 0, 0, s)));               // rank one
      worst = std::max(worst, scaled_error(rotated(rng, 7 * s, 7 * s, 7 * s)));   // rotated c·I
    }
  EXPECT_LE(worst, kTol);
}

TEST(Eigen3, NearlyRepeatedEigenvaluesMatchJacobi) {
  std::mt19937_64 rng(99);
  double worst = 0;
  for (double d : {1e-4, 1e-8, 1e-12, 1e-15, 1e-17})
    for (int t = 0; t < 300; ++t) {
      worst = std::max(worst, scaled_error(rotated(rng, 1, 1 + d, 3)));
      worst = std::max(worst, scaled_error(rotated(rng, -2, 1 - d, 1)));
      worst = std::max(worst, scaled_error(rotated(rng, 1, 1 + d, 1 + 2 * d)));  // triple cluster
      worst = std::max(worst, scaled_error(rotated(rng, 1e30, 1e30 * (1 + d), -1e30)));
    }
  EXPECT_LE(worst, kTol);
}

TEST(Eigen3, LargeConditionNumbersAndMixedMagnitudesMatchJacobi) {
  std::mt19937_64 rng(3);
  double worst = 0;
  for (int t = 0; t < 300; ++t) {
    worst = std::max(worst, scaled_error(rotated(rng, 1, 1e-8, 1e-16)));
    worst = std::max(worst, scaled_error(rotated(rng, -1e30, 1e-30, 1)));
    worst = std::max(worst, scaled_error(rotated(rng, 1e15, -1e-15, 0)));
  }
  // Diagonally dominant matrices whose entries span 1e-30 .. 1e30 at once.
  worst = std::max(worst, scaled_error(Sym3{1e30, 1e-30, 1, 1e-30, 1e-30, 1e-30}));
  worst = std::max(worst, scaled_error(Sym3{1e-30, 1e-30, 1e30, 1e-31, 1e-29, 1e-30}));
  worst = std::max(worst, scaled_error(Sym3{1, 1, 1, 1e-30, 1e-30, 1e30}));
  EXPECT_LE(worst, kTol);
}

TEST(Eigen3, ExtremeButFiniteScalesDoNotOverflowOrUnderflow) {
  // Squares of these entries overflow (1e200² = inf) or underflow (1e-200² = 0) in double: the
  // power-of-two scaling must keep the result accurate anyway.
  std::mt19937_64 rng(5);
  double worst = 0;
  for (double s : {1e-200, 1e-300, 1e200, 1e300})
    for (int t = 0; t < 100; ++t) {
      const Sym3 r = rotated(rng, -1, 0.5, 1);
      worst = std::max(worst, scaled_error(Sym3{r.xx * s, r.yy * s, r.zz * s, r.xy * s, r.xz * s, r.yz * s}));
    }
  EXPECT_LE(worst, kTol);
}

}  // namespace
}  // namespace tvz::preprocess
