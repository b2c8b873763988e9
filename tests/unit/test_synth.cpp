// Built-in flows: determinism, the analytic vortex formulas, and the physical features the
// boundary-layer scene promises (no-slip wall, streaks, hairpins that appear and advect).
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <numbers>

#include "formats/dataset.hpp"
#include "synth/synth.hpp"

using namespace tvz;
using namespace tvz::synth;

namespace {

// Eigenvalues of a symmetric 3x3 matrix by cyclic Jacobi in long double: an independent check
// of the closed-form λ2 (the production solver lives in preprocess/ and has its own tests).
std::array<long double, 3> jacobi_eigenvalues(long double a[3][3]) {
  for (int sweep = 0; sweep < 60; ++sweep) {
    long double off = a[0][1] * a[0][1] + a[0][2] * a[0][2] + a[1][2] * a[1][2];
    if (off < 1e-40L) break;
    for (int p = 0; p < 2; ++p)
      for (int q = p + 1; q < 3; ++q) {
        if (a[p][q] == 0) continue;
        const long double theta = (a[q][q] - a[p][p]) / (2 * a[p][q]);
        const long double t = (theta >= 0 ? 1 : -1) / (std::fabs(theta) + std::sqrt(theta * theta + 1));
        const long double c = 1 / std::sqrt(t * t + 1), s = t * c;
        for (int k = 0; k < 3; ++k) {
          const long double akp = a[k][p], akq = a[k][q];
          a[k][p] = c * akp - s * akq;
          a[k][q] = s * akp + c * akq;
        }
        for (int k = 0; k < 3; ++k) {
          const long double apk = a[p][k], aqk = a[q][k];
          a[p][k] = c * apk - s * aqk;
          a[q][k] = s * apk + c * aqk;
        }
      }
  }
  std::array<long double, 3> e{a[0][0], a[1][1], a[2][2]};
  std::sort(e.begin(), e.end());
  return e;
}

// λ2 from the analytic velocity by central differences with a tiny step in long double.
double numeric_lambda2(const VortexParams& p, double x, double y, double z) {
  const double h = 1e-5;
  long double g[3][3];
  for (int b = 0; b < 3; ++b) {
    double lo[3] = {x, y, z}, hi[3] = {x, y, z};
    lo[b] -= h;
    hi[b] += h;
    const auto ul = vortex_velocity(p, lo[0], lo[1], lo[2]);
    const auto uh = vortex_velocity(p, hi[0], hi[1], hi[2]);
    for (int a = 0; a < 3; ++a) g[a][b] = (static_cast<long double>(uh[a]) - ul[a]) / (2 * h);
  }
  long double m[3][3];
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      long double acc = 0;
      for (int k = 0; k < 3; ++k) {
        const long double sik = (g[i][k] + g[k][i]) / 2, skj = (g[k][j] + g[j][k]) / 2;
        const long double oik = (g[i][k] - g[k][i]) / 2, okj = (g[k][j] - g[j][k]) / 2;
        acc += sik * skj + oik * okj;
      }
      m[i][j] = acc;
    }
  return static_cast<double>(jacobi_eigenvalues(m)[1]);
}

std::string read_all(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

}  // namespace

TEST(Synth, ClosedFormLambda2MatchesEigenvaluesOfTheAnalyticGradient) {
  for (Flow f : {Flow::lamb_oseen, Flow::burgers}) {
    Options o;
    o.flow = f;
    const auto p = vortex_params(o, 0.7);
    for (double r : {0.0, 1e-4, 0.05, 0.2, 0.35, 0.8}) {
      for (double angle : {0.0, 1.0, 2.5}) {
        const double x = r * std::cos(angle), y = r * std::sin(angle), z = 0.1;
        const double exact = vortex_lambda2(p, x, y, z);
        const double numeric = numeric_lambda2(p, x, y, z);
        EXPECT_NEAR(exact, numeric, 1e-5 * (1 + std::abs(exact))) << flow_name(f) << " r=" << r;
      }
    }
    // On the axis: pure rotation ω = Γ/(πδ²) (plus strain), λ2 = −(ω/2)² + α²/4 for Lamb–Oseen-like cores.
    const double w = p.circulation / (std::numbers::pi * p.core_radius * p.core_radius);
    const double axis = vortex_lambda2(p, 0, 0, 0);
    EXPECT_NEAR(axis, -(w * w) / 4 + p.strain * p.strain / 4, 1e-9 * w * w) << flow_name(f);
    EXPECT_LT(axis, 0.0) << "the vortex core has λ2 < 0";
    EXPECT_GT(vortex_lambda2(p, 3 * p.core_radius, 0, 0), -1e-3 * w * w) << "λ2 ≈ 0 or above far from the core";
  }
}

TEST(Synth, SameOptionsGiveIdenticalBytes) {
  namespace fs = std::filesystem;
  const fs::path d = fs::temp_directory_path() / ("tvz_test_synth_" + std::to_string(::getpid()));
  fs::remove_all(d);
  Options o;
  o.dims = {32, 16, 16};
  o.steps = 3;
  ASSERT_TRUE(write_dataset(o, (d / "a" / "dataset.json").string()).ok());
  ASSERT_TRUE(write_dataset(o, (d / "b" / "dataset.json").string()).ok());
  for (int s = 0; s < 3; ++s) {
    char name[32];
    std::snprintf(name, sizeof name, "dataset_%04d.raw", s);
    const auto a = read_all(d / "a" / name), b = read_all(d / "b" / name);
    EXPECT_EQ(a.size(), 32u * 16 * 16 * 3 * 4);
    EXPECT_TRUE(a == b) << "step " << s;
  }
  o.seed = 2;
  ASSERT_TRUE(write_dataset(o, (d / "c" / "dataset.json").string()).ok());
  EXPECT_FALSE(read_all(d / "a" / "dataset_0002.raw") == read_all(d / "c" / "dataset_0002.raw")) << "seed changes the hairpins";
  auto ds = formats::open_dataset((d / "a" / "dataset.json").string());
  ASSERT_TRUE(ds.ok()) << ds.error().message;
  EXPECT_TRUE((*ds)->info().grid.rectilinear);
  EXPECT_EQ((*ds)->info().fields[0].components, 3);
}

TEST(Synth, BoundaryLayerHasNoSlipWallStreaksAndAdvectingHairpins) {
  Options o = with_defaults({});
  auto info = describe(o);
  ASSERT_TRUE(info.ok());
  const auto& g = info->grid;
  const int64_t nx = g.dims[0], ny = g.dims[1], nz = g.dims[2];
  // Wall-normal spacing refines towards the wall.
  EXPECT_LT(g.coords[1][1] - g.coords[1][0], 0.25 * (g.coords[1][ny - 1] - g.coords[1][ny - 2]));
  auto at = [&](const formats::FieldData& v, int64_t i, int64_t j, int64_t k, int c) {
    return v.values[static_cast<size_t>(3 * ((k * ny + j) * nx + i) + c)];
  };
  std::vector<double> centroid;
  for (int step : {0, 8}) {
    auto v = velocity_step(o, *info, step);
    ASSERT_TRUE(v.ok());
    double max_wall = 0, top = 0;
    for (int64_t k = 0; k < nz; ++k)
      for (int64_t i = 0; i < nx; ++i) {
        max_wall = std::max(max_wall, std::abs(double(at(*v, i, 0, k, 0))));
        top += at(*v, i, ny - 1, k, 0);
      }
    EXPECT_LT(max_wall, 1e-3) << "no slip at y = 0";
    EXPECT_NEAR(top / static_cast<double>(nx * nz), 1.0, 0.05) << "free stream U = 1";
    // Streaks: spanwise variation of u in the laminar part (x ≈ 2.5, y near the streak peak).
    const int64_t i_lam = nx / 4;
    int64_t j_mid = 0;
    while (g.coords[1][static_cast<size_t>(j_mid)] < 0.15) ++j_mid;
    double umin = 1e9, umax = -1e9;
    for (int64_t k = 0; k < nz; ++k) {
      umin = std::min<double>(umin, at(*v, i_lam, j_mid, k, 0));
      umax = std::max<double>(umax, at(*v, i_lam, j_mid, k, 0));
    }
    EXPECT_GT(umax - umin, 0.1) << "streaks give ± u disturbances across the span";
    // Hairpins: wall-normal velocity away from the wall appears only downstream of transition.
    double w_lam = 0, w_turb = 0, cx = 0, wsum = 0;
    for (int64_t k = 0; k < nz; ++k)
      for (int64_t j = 0; j < ny; ++j)
        for (int64_t i = 0; i < nx; ++i) {
          const double a = std::abs(double(at(*v, i, j, k, 1)));
          (g.coords[0][static_cast<size_t>(i)] < 3.0 ? w_lam : w_turb) += a;
          cx += a * g.coords[0][static_cast<size_t>(i)];
          wsum += a;
        }
    EXPECT_GT(w_turb, 20 * w_lam) << "vortices live downstream of the transition";
    centroid.push_back(cx / wsum);
  }
  EXPECT_NE(centroid[0], centroid[1]) << "the vortex population changes over time";
}

// The hairpins move downstream from one step to the next (slower than the free stream U = 1),
// and the vortex population is denser towards the outlet than just behind the transition. The
// shift is found as the x offset that best correlates |v| of step s with |v| of step s + 1.
TEST(Synth, BoundaryLayerHairpinsAdvectDownstreamAndCrowdTowardsTheOutlet) {
  Options o = with_defaults({});
  auto info = describe(o);
  ASSERT_TRUE(info.ok());
  const auto& g = info->grid;
  const int64_t nx = g.dims[0], ny = g.dims[1], nz = g.dims[2];
  const double dx = g.coords[0][1] - g.coords[0][0];
  auto abs_v = [&](int step) {
    auto v = velocity_step(o, *info, step);
    EXPECT_TRUE(v.ok());
    std::vector<double> a(static_cast<size_t>(nx * ny * nz));
    if (v.ok())
      for (size_t i = 0; i < a.size(); ++i) a[i] = std::abs(static_cast<double>(v->values[3 * i + 1]));
    return a;
  };
  for (int step : {6, 16}) {
    const auto a = abs_v(step), b = abs_v(step + 1);
    // Pearson correlation of a(x) with b(x + shift) over the overlap.
    auto correlation = [&](int64_t shift) {
      double sa = 0, sb = 0, saa = 0, sbb = 0, sab = 0, n = 0;
      for (int64_t r = 0; r < ny * nz; ++r)
        for (int64_t i = std::max<int64_t>(0, -shift); i < nx - std::max<int64_t>(0, shift); ++i) {
          const double p = a[static_cast<size_t>(r * nx + i)], q = b[static_cast<size_t>(r * nx + i + shift)];
          sa += p, sb += q, saa += p * p, sbb += q * q, sab += p * q, n += 1;
        }
      return (sab - sa * sb / n) / std::sqrt((saa - sa * sa / n) * (sbb - sb * sb / n));
    };
    int64_t best = 0;
    double best_c = -2;
    for (int64_t shift = -4; shift <= 6; ++shift)
      if (const double c = correlation(shift); c > best_c) best_c = c, best = shift;
    const double speed = static_cast<double>(best) * dx / (info->times[static_cast<size_t>(step) + 1] - info->times[static_cast<size_t>(step)]);
    EXPECT_GT(speed, 0.2) << "step " << step << ": the vortices must move downstream (best shift " << best << " cells)";
    EXPECT_LT(speed, 1.0) << "step " << step << ": and slower than the free stream (best shift " << best << " cells)";
    EXPECT_GT(best_c, 0.9) << "step " << step << ": one step later the same vortices, shifted";
    EXPECT_GT(correlation(best), correlation(0) + 0.05) << "step " << step << ": a shift explains more than no shift";
    // Denser towards the outlet: |v| summed over the last 30 % of x against the 30 % behind x = 4.
    double mid = 0, outlet = 0;
    for (int64_t r = 0; r < ny * nz; ++r)
      for (int64_t i = 0; i < nx; ++i) {
        const double x = g.coords[0][static_cast<size_t>(i)];
        if (x >= 4.0 && x < 7.0) mid += a[static_cast<size_t>(r * nx + i)];
        if (x >= 7.0) outlet += a[static_cast<size_t>(r * nx + i)];
      }
    EXPECT_GT(outlet, 2 * mid) << "step " << step << ": the hairpin population grows towards the outlet";
  }
}

TEST(Synth, TaylorGreenMatchesItsFormula) {
  Options o;
  o.flow = Flow::taylor_green;
  o.dims = {9, 9, 9};
  o.steps = 2;
  auto info = describe(o);
  ASSERT_TRUE(info.ok());
  auto v = velocity_step(o, *info, 1);
  ASSERT_TRUE(v.ok());
  const auto& g = info->grid;
  const double t = info->times[1], f = std::exp(-3 * 0.05 * t);
  for (int64_t idx : {0, 10, 123, 500, 728}) {
    const int64_t i = idx % 9, j = idx / 9 % 9, k = idx / 81;
    const double x = g.position(0, i), y = g.position(1, j), z = g.position(2, k);
    EXPECT_NEAR(v->values[static_cast<size_t>(3 * idx)], f * std::sin(x) * std::cos(y) * std::cos(z), 1e-6);
    EXPECT_NEAR(v->values[static_cast<size_t>(3 * idx + 1)], -f * std::cos(x) * std::sin(y) * std::cos(z), 1e-6);
  }
}

TEST(Synth, RejectsBadOptions) {
  EXPECT_EQ(parse_flow("channel").code(), ErrorCode::bad_argument);
  Options o;
  o.dims = {2, 8, 8};
  EXPECT_EQ(describe(o).code(), ErrorCode::bad_argument);
}
