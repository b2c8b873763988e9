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
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <random>
#include <string>
#include <vector>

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

// ---------------------------------------------------------------------------------------------
// Batched middle eigenvalue (sym3_middle_eigenvalues): the same bound against Jacobi, the same
// special values, and results that depend on each matrix only.

std::vector<double> batched(const std::vector<Sym3>& ms) {
  std::vector<double> c[6];
  for (const Sym3& m : ms) {
    c[0].push_back(m.xx); c[1].push_back(m.yy); c[2].push_back(m.zz);
    c[3].push_back(m.xy); c[4].push_back(m.xz); c[5].push_back(m.yz);
  }
  std::vector<double> out(ms.size(), -12345.0);
  sym3_middle_eigenvalues(Sym3Arrays{c[0].data(), c[1].data(), c[2].data(), c[3].data(), c[4].data(), c[5].data()},
                          ms.size(), out.data());
  return out;
}

// Largest |batched − Jacobi middle| / ‖A‖₂ over `ms`, each checked against kTol · ‖A‖₂ +
// `absolute` (for subnormal matrices, whose eigenvalues are only representable to the subnormal
// spacing 2^-1074); zero matrices must give exactly 0.
double batched_worst_error(const std::vector<Sym3>& ms, double absolute = 0) {
  const auto mid = batched(ms);
  double worst = 0;
  for (size_t i = 0; i < ms.size(); ++i) {
    const auto ref = jacobi(ms[i]);
    const LD norm = std::max({std::fabs(ref[0]), std::fabs(ref[1]), std::fabs(ref[2])});
    if (norm == 0) {
      EXPECT_EQ(mid[i], 0.0) << i;
      continue;
    }
    const double e = static_cast<double>(std::fabs(mid[i] - ref[1]) / norm);
    EXPECT_LE(static_cast<double>(std::fabs(mid[i] - ref[1])), kTol * static_cast<double>(norm) + absolute)
        << "matrix " << i << " {" << ms[i].xx << ", " << ms[i].yy << ", " << ms[i].zz << ", "
                       << ms[i].xy << ", " << ms[i].xz << ", " << ms[i].yz << "}";
    worst = std::max(worst, e);
  }
  return worst;
}

Sym3 scaled(const Sym3& m, double s) { return Sym3{m.xx * s, m.yy * s, m.zz * s, m.xy * s, m.xz * s, m.yz * s}; }

// A random rotation of the trace-free matrix with eigenvalues 2cos(φ + 2πk/3), φ = acos(r)/3,
// i.e. det(B)/2 = r for the solver's normalised deviator B, shifted by `shift`.
Sym3 with_r(std::mt19937_64& rng, LD r, LD shift) {
  const LD phi = std::acos(r) / 3, two_pi_3 = 2.0943951023931954923084289221863353L;
  return rotated(rng, shift + 2 * std::cos(phi), shift + 2 * std::cos(phi + two_pi_3),
                 shift + 2 * std::cos(phi - two_pi_3));
}

TEST(Eigen3Batched, RandomMatricesAtScalesFrom1em300To1e300MatchJacobi) {
  std::mt19937_64 rng(2024);
  std::uniform_real_distribution<double> u(-1, 1);
  std::vector<Sym3> ms;
  for (int e = -300; e <= 300; e += 10)
    for (int t = 0; t < 200; ++t) {
      const double s = std::pow(10.0, e);
      ms.push_back(Sym3{u(rng) * s, u(rng) * s, u(rng) * s, u(rng) * s, u(rng) * s, u(rng) * s});
    }
  const double worst = batched_worst_error(ms);
  EXPECT_LE(worst, kTol);
  RecordProperty("worst_error_over_norm_in_eps", std::to_string(worst / DBL_EPSILON));
}

TEST(Eigen3Batched, MatricesAroundTheClusterThresholdMatchJacobi) {
  // |r| = 0.99 is where the Newton path hands over to deflation, and where the cubic's middle
  // root is worst conditioned for Newton (|μ| ≈ 0.92): both sides, both signs, with shifts.
  std::mt19937_64 rng(11);
  std::vector<Sym3> ms;
  for (LD r : {0.0L, 0.5L, 0.9L, 0.98L, 0.985L, 0.9899L, 0.99L, 0.9901L, 0.995L, 0.999999L, 1.0L})
    for (LD sign : {1.0L, -1.0L})
      for (LD shift : {0.0L, 0.3L, -5.0L})
        for (int t = 0; t < 40; ++t) ms.push_back(with_r(rng, sign * r, shift));
  const double worst = batched_worst_error(ms);
  EXPECT_LE(worst, kTol);
  RecordProperty("worst_error_over_norm_in_eps", std::to_string(worst / DBL_EPSILON));
}

TEST(Eigen3Batched, ClusteredRankDeficientAndIllConditionedMatricesMatchJacobi) {
  std::mt19937_64 rng(8);
  std::vector<Sym3> ms;
  for (double s : {1e-30, 1.0, 1e30})
    for (int t = 0; t < 100; ++t) {
      ms.push_back(rotated(rng, 2 * s, 2 * s, -1 * s));
      ms.push_back(rotated(rng, -3 * s, 5 * s, 5 * s));
      ms.push_back(rotated(rng, 0, 0, s));
      ms.push_back(rotated(rng, 7 * s, 7 * s, 7 * s));
      for (double d : {1e-4, 1e-8, 1e-12, 1e-17}) {
        ms.push_back(rotated(rng, s, s * (1 + d), 3 * s));
        ms.push_back(rotated(rng, s, s * (1 + d), s * (1 + 2 * d)));
      }
      ms.push_back(rotated(rng, s, 1e-8 * s, 1e-16 * s));
      ms.push_back(rotated(rng, -s, 1e-30 * s, 1e-15 * s));
    }
  ms.push_back(Sym3{1e30, 1e-30, 1, 1e-30, 1e-30, 1e-30});
  ms.push_back(Sym3{1, 1, 1, 1e-30, 1e-30, 1e30});
  EXPECT_LE(batched_worst_error(ms), kTol);
}

TEST(Eigen3Batched, ScalesAroundTheRescalingThresholdsMatchJacobi) {
  // The fast lanes need sum |entries| in [2^-397, 2^400]; just inside and outside both ends, and
  // where squares of entries overflow or underflow, including subnormal entries.
  std::mt19937_64 rng(21);
  std::vector<Sym3> ms;
  for (double s : {0x1p-410, 0x1p-400, 0x1p-399, 0x1p-398, 0x1p-397, 0x1p-396, 0x1p398, 0x1p399, 0x1p400, 0x1p401,
                   0x1p410, 1e-300, 1e300, 1e308})
    for (int t = 0; t < 30; ++t) {
      const Sym3 r = rotated(rng, -1, 0.5, 1);
      ms.push_back(scaled(r, s / 6));
      ms.push_back(scaled(r, s));
    }
  EXPECT_LE(batched_worst_error(ms), kTol);
  // Subnormal matrices: their eigenvalues round to the subnormal grid, one spacing at most.
  std::vector<Sym3> sub;
  for (double s : {1e-310, 1e-315, 1e-320})
    for (int t = 0; t < 30; ++t) sub.push_back(scaled(rotated(rng, -1, 0.5, 1), s));
  batched_worst_error(sub, DBL_TRUE_MIN);
}

TEST(Eigen3Batched, ZeroIdentityAndNonFiniteLanesAmongOrdinaryOnes) {
  std::mt19937_64 rng(4);
  std::uniform_real_distribution<double> u(-1, 1);
  std::vector<Sym3> ms;
  std::vector<int> kind;  // 0 ordinary, 1 zero, 2 c·I, 3 non-finite
  const double cs[] = {1.0, -3.5, 1e-30, 1e30, -1e-300, 1e300, 4.9e-324};
  const double bads[] = {NAN, INFINITY, -INFINITY};
  for (int i = 0; i < 200; ++i) {  // not a multiple of the solver's chunk of 64
    const int k = i % 7 == 3 ? 1 : i % 11 == 5 ? 2 : i % 13 == 7 ? 3 : 0;
    Sym3 m{u(rng), u(rng), u(rng), u(rng), u(rng), u(rng)};
    if (k == 1) m = Sym3{};
    if (k == 2) m = Sym3{cs[i % 7], cs[i % 7], cs[i % 7], 0, 0, 0};
    if (k == 3) (&m.xx)[i % 6] = bads[i % 3];
    ms.push_back(m);
    kind.push_back(k);
  }
  const auto mid = batched(ms);
  for (size_t i = 0; i < ms.size(); ++i) {
    if (kind[i] == 1) {
      EXPECT_EQ(mid[i], 0.0) << i;
    } else if (kind[i] == 2) {
      EXPECT_EQ(mid[i], ms[i].xx) << i;
    } else if (kind[i] == 3) {
      EXPECT_TRUE(std::isnan(mid[i])) << i;
    } else {
      const auto ref = jacobi(ms[i]);
      const LD norm = std::max({std::fabs(ref[0]), std::fabs(ref[1]), std::fabs(ref[2])});
      EXPECT_LE(static_cast<double>(std::fabs(mid[i] - ref[1]) / norm), kTol) << i;
    }
  }
}

TEST(Eigen3Batched, EachResultDependsOnItsMatrixOnlyNotOnBatchOrPosition) {
  std::mt19937_64 rng(77);
  std::uniform_real_distribution<double> u(-1, 1);
  std::vector<Sym3> ms;
  for (int i = 0; i < 150; ++i) {
    ms.push_back(Sym3{u(rng), u(rng), u(rng), u(rng), u(rng), u(rng)});
    if (i % 10 == 0) ms.push_back(with_r(rng, 0.995L, 0));  // a deflation lane now and then
  }
  const auto all = batched(ms);
  for (size_t i = 0; i < ms.size(); ++i) {
    const double alone = batched({ms[i]})[0];
    EXPECT_EQ(std::memcmp(&alone, &all[i], sizeof(double)), 0) << i;
  }
  // Shifted by one lane: every matrix lands in a different SIMD slot and chunk position.
  const auto shifted = batched(std::vector<Sym3>(ms.begin() + 1, ms.end()));
  for (size_t i = 1; i < ms.size(); ++i) EXPECT_EQ(std::memcmp(&shifted[i - 1], &all[i], sizeof(double)), 0) << i;
  // And the batch never strays far from the scalar solver (both are within kTol of Jacobi).
  for (size_t i = 0; i < ms.size(); ++i) {
    const auto ref = jacobi(ms[i]);
    const LD norm = std::max({std::fabs(ref[0]), std::fabs(ref[1]), std::fabs(ref[2])});
    EXPECT_LE(std::fabs(all[i] - sym3_middle_eigenvalue(ms[i])), 2 * kTol * static_cast<double>(norm)) << i;
  }
}

// The λ2 kernel feeds the batched solver in runs of a row (centred stencils inside, one-sided at
// the ends, a last partial run): on a stretched grid, every voxel must match the scalar solver
// applied to S² + Ω² of gradient()'s J (stored as float, hence the float-level tolerance), and
// the volume must be bit-identical for any thread count.
TEST(Eigen3Batched, Lambda2FeatureMatchesScalarSolverAndIgnoresThreadCount) {
  Grid g;
  g.rectilinear = true;
  g.dims = {150, 9, 7};  // runs of 64: one at each end of the row, one inside, a partial one
  for (int a = 0; a < 3; ++a) {
    for (int64_t i = 0; i < g.dims[a]; ++i) g.coords[a].push_back(std::pow(static_cast<double>(i) / g.dims[a], 1.5) * 3);
    g.origin[a] = g.coords[a][0];
  }
  FieldData v;
  v.components = 3;
  for (int64_t k = 0; k < g.dims[2]; ++k)
    for (int64_t j = 0; j < g.dims[1]; ++j)
      for (int64_t i = 0; i < g.dims[0]; ++i) {
        const double x = g.coords[0][i], y = g.coords[1][j], z = g.coords[2][k];
        v.values.push_back(static_cast<float>(std::sin(2 * x) * std::cos(y) + 0.3 * z));
        v.values.push_back(static_cast<float>(-std::cos(x) * std::sin(3 * y) + z * x));
        v.values.push_back(static_cast<float>(std::cos(x + y) * std::sin(z) + 0.1 * y * y));
      }
  const FeatureSpec spec = parse_feature("lambda2").value();
  const char* saved = std::getenv("TVZ_THREADS");
  const std::string saved_value = saved ? saved : "";
  setenv("TVZ_THREADS", "1", 1);
  auto one = compute_feature(g, v, spec);
  setenv("TVZ_THREADS", "3", 1);
  auto three = compute_feature(g, v, spec);
  if (saved) setenv("TVZ_THREADS", saved_value.c_str(), 1);
  else unsetenv("TVZ_THREADS");
  ASSERT_TRUE(one) << one.error().message;
  ASSERT_TRUE(three) << three.error().message;
  ASSERT_EQ(one->values.size(), three->values.size());
  EXPECT_EQ(std::memcmp(one->values.data(), three->values.data(), one->values.size() * sizeof(float)), 0);

  auto J = gradient(g, v);
  ASSERT_TRUE(J) << J.error().message;
  double worst = 0;
  for (size_t n = 0; n < one->values.size(); ++n) {
    const float* j = &(*J)[9 * n];
    double M[3][3];
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b) {
        double s = 0;
        for (int c = 0; c < 3; ++c) s += j[3 * a + c] * j[3 * c + b] + j[3 * c + a] * j[3 * b + c];
        M[a][b] = 0.5 * s;
      }
    const Sym3 m{M[0][0], M[1][1], M[2][2], M[0][1], M[0][2], M[1][2]};
    const auto ev = sym3_eigenvalues(m);
    const double scale = std::max(std::fabs(ev[0]), std::fabs(ev[2]));
    const double e = std::fabs(one->values[n] - sym3_middle_eigenvalue(m)) / std::max(scale, 1e-30);
    EXPECT_LE(e, 1e-5) << "voxel " << n;
    worst = std::max(worst, e);
  }
  char text[32];
  std::snprintf(text, sizeof text, "%.3g", worst);
  RecordProperty("worst_error_over_norm", text);
}

}  // namespace
}  // namespace tvz::preprocess
