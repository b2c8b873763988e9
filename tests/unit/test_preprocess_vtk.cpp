// Agreement with an independent implementation: VTK 9.1's vtkGradientFilter (vorticity and
// Q-criterion on a vtkRectilinearGrid), outputs made by tests/data/preprocess/make_vtk_reference.py
// on a 12×10×8 grid, evenly spaced ("uniform") and channel-like stretched ("stretched").
//
// Tolerances, and why (see also ../shared/FACTS.md):
//  * uniform, interior voxels: both tools use the same central difference, so they agree to float
//    rounding: |tvz − VTK| ≤ 1e-5 · max|value|.
//  * boundary voxels and stretched grids: VTK's stencil is first order there, tvz's second order,
//    so they differ by the truncation error of VTK: the RMS difference, relative to the RMS value,
//    is at most 10 % (measured 3–7 %, printed by the test), and tvz is closer to the analytic field than
//    VTK is. Agreement with VTK is a check, not the definition of correct.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <sstream>

#include "preprocess/preprocess.hpp"

namespace tvz::preprocess {
namespace {

const std::string kDir = std::string(TVZ_SOURCE_DIR) + "/tests/data/preprocess/";

template <class T>
std::vector<T> read_raw(const std::string& name, size_t n) {
  std::ifstream f(kDir + name, std::ios::binary);
  std::vector<T> v(n);
  f.read(reinterpret_cast<char*>(v.data()), static_cast<std::streamsize>(n * sizeof(T)));
  EXPECT_TRUE(f.good() && f.peek() == EOF) << name;
  return v;
}

struct Case {
  Grid grid;
  FieldData velocity;
  std::vector<float> q_vtk, vort_vtk;  // vort_vtk: magnitude of VTK's vector
  std::vector<double> q_exact, vort_exact;
};

Case load(const std::string& name) {
  Case c;
  std::ifstream f(kDir + name + "_coords.txt");
  EXPECT_TRUE(f.good()) << name;
  c.grid.rectilinear = true;
  for (int a = 0; a < 3; ++a) {
    std::string line;
    std::getline(f, line);
    std::istringstream ss(line);
    for (double x; ss >> x;) c.grid.coords[a].push_back(x);
    c.grid.dims[a] = static_cast<int64_t>(c.grid.coords[a].size());
    c.grid.origin[a] = c.grid.coords[a].empty() ? 0 : c.grid.coords[a][0];
  }
  const size_t n = static_cast<size_t>(c.grid.voxel_count());
  EXPECT_EQ(n, 960u);
  c.velocity.components = 3;
  c.velocity.values = read_raw<float>(name + "_velocity.f32", 3 * n);
  c.q_vtk = read_raw<float>(name + "_q_vtk.f32", n);
  const auto vv = read_raw<float>(name + "_vorticity_vtk.f32", 3 * n);
  for (size_t i = 0; i < n; ++i)
    c.vort_vtk.push_back(std::sqrt(vv[3 * i] * vv[3 * i] + vv[3 * i + 1] * vv[3 * i + 1] + vv[3 * i + 2] * vv[3 * i + 2]));
  c.q_exact = read_raw<double>(name + "_q_exact.f64", n);
  c.vort_exact = read_raw<double>(name + "_vorticity_exact.f64", n);
  return c;
}

template <class A, class B>
double rms_rel(const A& a, const B& b) {
  double d = 0, s = 0;
  for (size_t i = 0; i < b.size(); ++i) {
    d += (double(a[i]) - double(b[i])) * (double(a[i]) - double(b[i]));
    s += double(b[i]) * double(b[i]);
  }
  return std::sqrt(d / s);
}

std::vector<float> tvz_feature(const Case& c, const char* name) {
  auto f = compute_feature(c.grid, c.velocity, parse_feature(name).value());
  EXPECT_TRUE(f.ok());
  return f.ok() ? f->values : std::vector<float>{};
}

bool interior(const Grid& g, size_t idx) {
  const int64_t v = static_cast<int64_t>(idx);
  const int64_t i = v % g.dims[0], j = (v / g.dims[0]) % g.dims[1], k = v / (g.dims[0] * g.dims[1]);
  return i > 0 && j > 0 && k > 0 && i < g.dims[0] - 1 && j < g.dims[1] - 1 && k < g.dims[2] - 1;
}

TEST(VtkAgreement, UniformGridInteriorMatchesVtkToFloatRounding) {
  const Case c = load("uniform");
  const auto q = tvz_feature(c, "q");
  const auto om = tvz_feature(c, "vorticity");
  ASSERT_EQ(q.size(), 960u);
  double qmax = 0, omax = 0;
  for (size_t i = 0; i < 960; ++i) qmax = std::max(qmax, std::fabs(double(c.q_vtk[i]))), omax = std::max(omax, double(c.vort_vtk[i]));
  int checked = 0;
  for (size_t i = 0; i < 960; ++i) {
    if (!interior(c.grid, i)) continue;
    ++checked;
    EXPECT_NEAR(q[i], c.q_vtk[i], 1e-5 * qmax) << "voxel " << i;
    EXPECT_NEAR(om[i], c.vort_vtk[i], 1e-5 * omax) << "voxel " << i;
  }
  EXPECT_EQ(checked, 10 * 8 * 6);
}

void check_whole_grid(const char* name) {
  const Case c = load(name);
  const auto q = tvz_feature(c, "q");
  const auto om = tvz_feature(c, "vorticity");
  ASSERT_EQ(q.size(), 960u);
  const double q_vs_vtk = rms_rel(q, c.q_vtk), om_vs_vtk = rms_rel(om, c.vort_vtk);
  const double q_tvz = rms_rel(q, c.q_exact), q_vtk = rms_rel(c.q_vtk, c.q_exact);
  const double om_tvz = rms_rel(om, c.vort_exact), om_vtk = rms_rel(c.vort_vtk, c.vort_exact);
  printf("%s: tvz vs VTK rms rel: Q %.4f, |w| %.4f; vs analytic: Q tvz %.4f VTK %.4f, |w| tvz %.4f VTK %.4f\n",
         name, q_vs_vtk, om_vs_vtk, q_tvz, q_vtk, om_tvz, om_vtk);
  EXPECT_LE(q_vs_vtk, 0.10);
  EXPECT_LE(om_vs_vtk, 0.10);
  EXPECT_LT(q_tvz, q_vtk);
  EXPECT_LT(om_tvz, om_vtk);
}

TEST(VtkAgreement, UniformGridWholeVolumeAgreesWithinVtksBoundaryError) { check_whole_grid("uniform"); }
TEST(VtkAgreement, StretchedGridAgreesWithinVtksFirstOrderErrorAndTvzIsCloserToAnalytic) {
  check_whole_grid("stretched");
}

}  // namespace
}  // namespace tvz::preprocess
