// Feature registry, the fused feature kernels against analytic flows (solid-body rotation,
// pure strain, the Lamb–Oseen vortex with its measured convergence order), and the NaN policy.
#include <gtest/gtest.h>

#include <cfloat>
#include <cmath>
#include <functional>

#include "preprocess/preprocess.hpp"
#include "tests/support/support.hpp"

namespace tvz::preprocess {
namespace {

using tvz::test::rect_grid;

// n points on [-L, L] clustered towards 0 (sinh stretching, ratio of end to middle cells ≈ 2.4).
std::vector<double> stretched(int n, double L) {
  std::vector<double> x(n);
  for (int i = 0; i < n; ++i) x[i] = L * std::sinh(1.5 * (2.0 * i / (n - 1) - 1)) / std::sinh(1.5);
  return x;
}

FieldData sample(const Grid& g, const std::function<std::array<double, 3>(double, double, double)>& f) {
  FieldData d;
  d.components = 3;
  d.values.resize(static_cast<size_t>(g.voxel_count()) * 3);
  size_t idx = 0;
  for (int64_t k = 0; k < g.dims[2]; ++k)
    for (int64_t j = 0; j < g.dims[1]; ++j)
      for (int64_t i = 0; i < g.dims[0]; ++i) {
        const auto v = f(g.position(0, i), g.position(1, j), g.position(2, k));
        for (int c = 0; c < 3; ++c) d.values[idx++] = static_cast<float>(v[c]);
      }
  return d;
}

FeatureSpec spec(std::string_view name) {
  auto s = parse_feature(name);
  EXPECT_TRUE(s.ok());
  return s.ok() ? *s : FeatureSpec{};
}

TEST(FeatureRegistry, ParsesKnownNamesAxesAndPassThrough) {
  EXPECT_EQ(spec("lambda2").kind, FeatureKind::lambda2);
  EXPECT_EQ(spec("l2").name, "lambda2");
  EXPECT_EQ(spec("q").kind, FeatureKind::q);
  EXPECT_EQ(spec("vorticity").kind, FeatureKind::vorticity);
  EXPECT_EQ(spec("speed").kind, FeatureKind::speed);
  EXPECT_EQ(spec("udist").axis, 2);
  EXPECT_EQ(spec("udist:x").axis, 0);
  EXPECT_EQ(spec("udist:y").name, "udist_y");
  EXPECT_EQ(spec("pressure").kind, FeatureKind::passthrough);
  EXPECT_EQ(spec("pressure").name, "pressure");
  EXPECT_FALSE(is_vector_derived(FeatureKind::passthrough));
  EXPECT_TRUE(is_vector_derived(FeatureKind::lambda2));
  EXPECT_EQ(parse_feature("").code(), ErrorCode::bad_argument);
  EXPECT_EQ(parse_feature("udist:w").code(), ErrorCode::bad_argument);
  EXPECT_EQ(parse_feature("a=b").code(), ErrorCode::bad_argument);
  auto list = parse_feature_list("lambda2, q,pressure");
  ASSERT_TRUE(list.ok());
  ASSERT_EQ(list->size(), 3u);
  EXPECT_EQ((*list)[1].kind, FeatureKind::q);
  EXPECT_EQ(parse_feature_list("q,q").code(), ErrorCode::bad_argument);
  EXPECT_EQ(parse_feature_list("q,,speed").code(), ErrorCode::bad_argument);
  // field:NAME passes an input field through even when its name is a feature's.
  EXPECT_EQ(spec("field:q").kind, FeatureKind::passthrough);
  EXPECT_EQ(spec("field:q").name, "q");
  EXPECT_EQ(spec("field:lambda2").kind, FeatureKind::passthrough);
  EXPECT_EQ(parse_feature("field:").code(), ErrorCode::bad_argument);
  EXPECT_EQ(parse_feature("field:a:b").code(), ErrorCode::bad_argument);
  EXPECT_EQ(parse_feature_list("q,field:q").code(), ErrorCode::bad_argument) << "both would be stored as q";
}

TEST(Features, SolidBodyRotationGivesAnalyticValuesOnAStretchedGrid) {
  // u = ω × x with ω = (0, 0, w): vorticity 2w, Q = w², S = 0 so λ2 = −w² (a repeated eigenvalue).
  const double w = 1.75;
  const Grid g = rect_grid(stretched(9, 2), stretched(8, 1.5), {0, 0.3, 1.0, 1.2});
  const FieldData v = sample(g, [&](double x, double y, double) { return std::array<double, 3>{-w * y, w * x, 0.3}; });
  for (auto [name, expect] : {std::pair<const char*, double>{"vorticity", 2 * w}, {"q", w * w}, {"lambda2", -w * w},
                              {"speed", NAN}}) {
    auto f = compute_feature(g, v, spec(name));
    ASSERT_TRUE(f.ok()) << name << ": " << f.error().message;
    ASSERT_EQ(f->values.size(), static_cast<size_t>(g.voxel_count()));
    for (int64_t i = 0; i < g.voxel_count(); ++i) {
      const double e = std::isnan(expect)
                           ? std::sqrt(double(v.values[3 * i]) * v.values[3 * i] +
                                       double(v.values[3 * i + 1]) * v.values[3 * i + 1] + 0.09)
                           : expect;
      ASSERT_NEAR(f->values[i], e, 1e-5 * std::max(1.0, std::fabs(e))) << name << " voxel " << i;
    }
  }
}

TEST(Features, PureStrainHasNegativeQAndPositiveLambda2) {
  // u = (a x, −a y, 0): Ω = 0, S² = diag(a², a², 0), so λ2 = a², Q = −a², no vorticity.
  const double a = 0.8;
  const Grid g = rect_grid(stretched(6, 1), stretched(7, 1), {0, 1, 2});
  const FieldData v = sample(g, [&](double x, double y, double) { return std::array<double, 3>{a * x, -a * y, 0}; });
  auto l2 = compute_feature(g, v, spec("lambda2"));
  auto q = compute_feature(g, v, spec("q"));
  auto om = compute_feature(g, v, spec("vorticity"));
  ASSERT_TRUE(l2.ok() && q.ok() && om.ok());
  for (int64_t i = 0; i < g.voxel_count(); ++i) {
    EXPECT_NEAR(l2->values[i], a * a, 1e-5);
    EXPECT_NEAR(q->values[i], -a * a, 1e-5);
    EXPECT_NEAR(om->values[i], 0, 1e-5);
  }
}

// Lamb–Oseen vortex along z, Γ = 2π, core radius 1: u_θ = V(r) = (1 − e^{−r²})/r. For a planar
// axisymmetric flow S² + Ω² has eigenvalues {−Q, −Q, 0} with −Q = −V V′/r, so λ2 = −V V′/r.
double lamb_oseen_lambda2(double r) {
  if (r < 1e-4) return -1.0 + 2.0 * r * r;  // series: V/r = 1 − r²/2 + ..., V′ = 1 − 3r²/2 + ...
  const double e = std::exp(-r * r);
  const double V = (1 - e) / r;
  const double dV = -(1 - e) / (r * r) + 2 * e;
  return -V * dV / r;
}

TEST(Features, LambOseenLambda2ConvergesToAnalyticAtSecondOrder) {
  std::vector<double> errs;
  for (int n : {17, 33, 65, 129}) {
    const Grid g = rect_grid(stretched(n, 3), stretched(n, 3), {0, 0.5, 1});
    const FieldData v = sample(g, [](double x, double y, double) {
      const double r2 = x * x + y * y;
      const double vr = r2 < 1e-16 ? 1.0 : (1 - std::exp(-r2)) / r2;  // V/r
      return std::array<double, 3>{-y * vr, x * vr, 0.0};
    });
    auto l2 = compute_feature(g, v, spec("lambda2"));
    ASSERT_TRUE(l2.ok());
    double err = 0;
    for (int64_t k = 0; k < g.dims[2]; ++k)
      for (int64_t j = 0; j < g.dims[1]; ++j)
        for (int64_t i = 0; i < g.dims[0]; ++i) {
          const double r = std::hypot(g.position(0, i), g.position(1, j));
          err = std::max(err, std::fabs(l2->values[(k * g.dims[1] + j) * g.dims[0] + i] - lamb_oseen_lambda2(r)));
        }
    errs.push_back(err);
  }
  for (size_t i = 1; i < errs.size(); ++i) {
    const double order = std::log2(errs[i - 1] / errs[i]);
    printf("lambda2 max error %.3g -> %.3g, order %.3f\n", errs[i - 1], errs[i], order);
    EXPECT_GE(order, 1.8);
    EXPECT_LE(order, 2.3);
  }
  EXPECT_LT(errs.back(), 2e-3);  // λ2(0) = −1: the finest grid is accurate to 0.2 %
}

TEST(Features, VelocityDisturbanceRemovesTheMeanAlongTheAxis) {
  const Grid g = rect_grid({0, 1, 2, 4}, {0, 1, 3}, {0, 0.5, 1, 1.5, 2});
  const FieldData v = sample(g, [](double x, double y, double z) {
    return std::array<double, 3>{x + y * y + std::sin(3 * z), 5 * z, 0};
  });
  auto ud = compute_feature(g, v, spec("udist"));
  ASSERT_TRUE(ud.ok());
  for (int64_t j = 0; j < g.dims[1]; ++j)
    for (int64_t i = 0; i < g.dims[0]; ++i) {
      double mean = 0;
      for (int64_t k = 0; k < 5; ++k) mean += std::sin(3 * g.position(2, k)) / 5;
      for (int64_t k = 0; k < 5; ++k) {
        const int64_t idx = (k * g.dims[1] + j) * g.dims[0] + i;
        EXPECT_NEAR(ud->values[idx], std::sin(3 * g.position(2, k)) - mean, 1e-5);
      }
    }
  // Along x, of a scalar input: subtracts the per-(y,z) mean of the samples.
  FieldData s;
  s.components = 1;
  for (int64_t i = 0; i < g.voxel_count(); ++i) s.values.push_back(static_cast<float>(i % 4) * 2.0f);
  auto udx = compute_feature(g, s, spec("udist:x"));
  ASSERT_TRUE(udx.ok());
  for (int64_t i = 0; i < g.voxel_count(); ++i) EXPECT_FLOAT_EQ(udx->values[i], (i % 4) * 2.0f - 3.0f);
}

TEST(Features, PassThroughCopiesScalarsAndKindsAreChecked) {
  const Grid g = rect_grid({0, 1}, {0, 1}, {0, 1});
  FieldData s{1, {1, 2, 3, 4, 5, 6, 7, 8}};
  auto p = compute_feature(g, s, spec("pressure"));
  ASSERT_TRUE(p.ok());
  EXPECT_EQ(p->values, s.values);
  EXPECT_EQ(compute_feature(g, s, spec("lambda2")).code(), ErrorCode::bad_argument);
  FieldData v{3, std::vector<float>(24, 1.0f)};
  EXPECT_EQ(compute_feature(g, v, spec("pressure")).code(), ErrorCode::bad_argument);
  FieldData shortv{3, std::vector<float>(23, 1.0f)};
  EXPECT_EQ(compute_feature(g, shortv, spec("q")).code(), ErrorCode::bad_argument);
}

TEST(Features, OverflowingResultIsNotFiniteNamingTheVoxel) {
  const Grid g = rect_grid({0, 1e-10, 2e-10}, {0, 1, 2}, {0, 1});
  FieldData v{3, std::vector<float>(18 * 3, 0.0f)};
  // v at voxel (2,1,0): dv/dx ≈ 3e48 there and at (0,1,0), whose one-sided stencil reaches it.
  v.values[(1 * 3 + 2) * 3 + 1] = 3e38f;
  auto q = compute_feature(g, v, spec("vorticity"));
  ASSERT_EQ(q.code(), ErrorCode::not_finite);
  EXPECT_NE(q.error().message.find("vorticity"), std::string::npos);
  EXPECT_NE(q.error().message.find("(0,1,0)"), std::string::npos) << q.error().message;
}

TEST(NanPolicy, RejectNamesStepFieldVoxelAndComponent) {
  const Grid g = rect_grid({0, 1, 2}, {0, 1}, {0, 1, 2});
  FieldData v{3, std::vector<float>(18 * 3, 1.0f)};
  v.values[((2 * 2 + 1) * 3 + 2) * 3 + 1] = NAN;       // voxel (2,1,2) component 1
  v.values[((2 * 2 + 1) * 3 + 2) * 3 + 2] = INFINITY;  // later in memory: not the one named
  auto r = apply_nan_policy(g, v, NanPolicy{}, 7, "velocity");
  ASSERT_EQ(r.code(), ErrorCode::not_finite);
  const std::string& m = r.error().message;
  EXPECT_NE(m.find("step 7"), std::string::npos) << m;
  EXPECT_NE(m.find("velocity"), std::string::npos) << m;
  EXPECT_NE(m.find("(2,1,2)"), std::string::npos) << m;
  EXPECT_NE(m.find("component 1"), std::string::npos) << m;
  EXPECT_NE(m.find("NaN"), std::string::npos) << m;
}

TEST(NanPolicy, ReplaceRewritesEveryNonFiniteValueAndCountsThem) {
  const Grid g = rect_grid({0, 1}, {0, 1}, {0, 1});
  FieldData s{1, {1, NAN, 3, INFINITY, -INFINITY, 6, 7, 8}};
  auto p = parse_nan_policy("-2.5");
  ASSERT_TRUE(p.ok());
  auto r = apply_nan_policy(g, s, *p, 0, "p");
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(*r, 3);
  EXPECT_EQ(s.values, (std::vector<float>{1, -2.5f, 3, -2.5f, -2.5f, 6, 7, 8}));
  EXPECT_FALSE(parse_nan_policy("reject")->replace);
  EXPECT_EQ(parse_nan_policy("nan").code(), ErrorCode::bad_argument);
  EXPECT_EQ(parse_nan_policy("1e39").code(), ErrorCode::bad_argument);
  EXPECT_EQ(parse_nan_policy("3x").code(), ErrorCode::bad_argument);
}

}  // namespace
}  // namespace tvz::preprocess
