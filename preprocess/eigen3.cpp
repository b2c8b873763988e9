// Eigenvalues of a symmetric 3×3 matrix: the trigonometric solution of the characteristic cubic
// (Smith 1961) where it is accurate, and deflation where it is not (Kopp 2008, "Efficient
// numerical diagonalization of hermitian 3×3 matrices", discusses both).
//
//  * Scaling: a matrix whose largest entry is outside [2^-400, 2^400] is scaled by a power of two
//    (exact) so that entry lies in [0.5, 1); squares of entries from 1e-300 to 1e300 then
//    neither underflow nor overflow.
//  * Deviator: B = (A − qI)/p with q = tr A / 3 and p² = tr((A − qI)²)/6, so B has trace 0,
//    ‖B‖²_F = 6 and eigenvalues μ_k = 2 cos(φ + 2πk/3), φ = acos(det(B)/2)/3.
//  * Clusters: when |det(B)/2| → 1 two eigenvalues meet, and acos turns an O(ε) error of
//    det(B) into an O(√ε) error of the pair (measured 1e-8 relative to ‖A‖). The isolated
//    eigenvalue stays accurate (cos is flat where acos is steep), its eigenvector is
//    well-conditioned (the gap to the pair is ≈ 3 in units of p), and the pair is then taken
//    from the 2×2 restriction of B to the orthogonal complement, whose eigenvalues
//    m ± hypot(·,·) carry no cancellation.
// Result: every eigenvalue within a small multiple of ε‖A‖ (tests/unit/test_preprocess_eigen.cpp
// against long-double Jacobi).
#include <algorithm>
#include <cmath>
#include <limits>

#include "preprocess/preprocess.hpp"

namespace tvz::preprocess {

namespace {

constexpr double kTwoPiOver3 = 2.09439510239319549230842892218633526;
// Beyond this |det(B)/2| the trigonometric pair loses more than a few ulps (error growth
// ≈ 1/sqrt(1 − r²) ≤ 7 below it).
constexpr double kClusterR = 0.99;

struct Reduced {
  bool degenerate = false;  // a multiple of the identity (p == 0) or non-finite input
  int exponent = 0;         // eigenvalue = 2^exponent * (q + p μ)
  double q = 0, p = 0, r = 0, phi = 0;
  double b[3][3] = {};      // the deviator B
};

Reduced reduce(const Sym3& m) {
  Reduced r;
  // Each entry is tested: std::max drops a NaN that is not its first argument.
  if (!(std::isfinite(m.xx) && std::isfinite(m.yy) && std::isfinite(m.zz) && std::isfinite(m.xy) &&
        std::isfinite(m.xz) && std::isfinite(m.yz))) {
    r.degenerate = true;
    r.q = std::numeric_limits<double>::quiet_NaN();
    return r;
  }
  const double amax = std::max({std::fabs(m.xx), std::fabs(m.yy), std::fabs(m.zz), std::fabs(m.xy),
                                std::fabs(m.xz), std::fabs(m.yz)});
  if (amax == 0) {
    r.degenerate = true;
    return r;
  }
  // Squares of entries in [2^-400, 2^400] are safe as they are (the deviator is normalised
  // before its cube is taken), which covers λ2's everyday input without two libm calls per
  // entry; beyond, ldexp per entry (2^-e itself overflows for subnormal input).
  int e = 0;
  if (amax < 0x1p-400 || amax > 0x1p400) std::frexp(amax, &e);
  r.exponent = e;
  const double xx = e ? std::ldexp(m.xx, -e) : m.xx, yy = e ? std::ldexp(m.yy, -e) : m.yy,
               zz = e ? std::ldexp(m.zz, -e) : m.zz;
  const double xy = e ? std::ldexp(m.xy, -e) : m.xy, xz = e ? std::ldexp(m.xz, -e) : m.xz,
               yz = e ? std::ldexp(m.yz, -e) : m.yz;
  // Written around xx so that equal diagonals give q == xx exactly.
  r.q = xx + ((yy - xx) + (zz - xx)) / 3.0;
  const double b00 = xx - r.q, b11 = yy - r.q, b22 = zz - r.q;
  const double p2 = (b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * (xy * xy + xz * xz + yz * yz)) / 6.0;
  if (!(p2 > 0)) {
    r.degenerate = true;
    return r;
  }
  r.p = std::sqrt(p2);
  const double ip = 1.0 / r.p;
  auto& b = r.b;
  b[0][0] = b00 * ip; b[1][1] = b11 * ip; b[2][2] = b22 * ip;
  b[0][1] = b[1][0] = xy * ip; b[0][2] = b[2][0] = xz * ip; b[1][2] = b[2][1] = yz * ip;
  const double det = b[0][0] * (b[1][1] * b[2][2] - b[1][2] * b[1][2]) -
                     b[0][1] * (b[0][1] * b[2][2] - b[1][2] * b[0][2]) +
                     b[0][2] * (b[0][1] * b[1][2] - b[1][1] * b[0][2]);
  r.r = std::clamp(0.5 * det, -1.0, 1.0);
  r.phi = std::acos(r.r) / 3.0;  // in [0, π/3]
  return r;
}

// Deflation for a cluster: returns μ_iso (the isolated eigenvalue of B) and the pair, ascending.
// r > 0: the pair is the lower two; r < 0: the upper two.
void clustered(const Reduced& r, double* iso, double* pair_lo, double* pair_hi) {
  const auto& b = r.b;
  *iso = r.r > 0 ? 2.0 * std::cos(r.phi) : 2.0 * std::cos(r.phi + kTwoPiOver3);
  // Eigenvector of μ_iso: the largest cross product of two rows of B − μ_iso I (rank 2, its
  // other eigenvalues are ≈ −3 or 3 away, so the rows are far from parallel).
  double c[3][3];
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) c[i][j] = b[i][j] - (i == j ? *iso : 0.0);
  auto cross = [](const double* a, const double* d, double* o) {
    o[0] = a[1] * d[2] - a[2] * d[1];
    o[1] = a[2] * d[0] - a[0] * d[2];
    o[2] = a[0] * d[1] - a[1] * d[0];
  };
  double cand[3][3];
  cross(c[0], c[1], cand[0]);
  cross(c[0], c[2], cand[1]);
  cross(c[1], c[2], cand[2]);
  int best = 0;
  double best_n = -1;
  for (int k = 0; k < 3; ++k) {
    const double n = cand[k][0] * cand[k][0] + cand[k][1] * cand[k][1] + cand[k][2] * cand[k][2];
    if (n > best_n) best_n = n, best = k;
  }
  double v[3];
  const double vn = 1.0 / std::sqrt(best_n);
  for (int i = 0; i < 3; ++i) v[i] = cand[best][i] * vn;
  // Orthonormal u, w spanning v's complement: u from the axis least aligned with v.
  int ax = 0;
  for (int i = 1; i < 3; ++i)
    if (std::fabs(v[i]) < std::fabs(v[ax])) ax = i;
  double eax[3] = {0, 0, 0};
  eax[ax] = 1;
  double u[3], w[3];
  cross(v, eax, u);
  const double un = 1.0 / std::sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2]);
  for (double& x : u) x *= un;
  cross(v, u, w);
  auto quad = [&](const double* x, const double* y) {
    double s = 0;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) s += x[i] * b[i][j] * y[j];
    return s;
  };
  const double buu = quad(u, u), bww = quad(w, w), buw = quad(u, w);
  const double mean = 0.5 * (buu + bww), rad = std::hypot(0.5 * (buu - bww), buw);
  *pair_lo = mean - rad;
  *pair_hi = mean + rad;
}

}  // namespace

std::array<double, 3> sym3_eigenvalues(const Sym3& m) {
  const Reduced r = reduce(m);
  if (r.degenerate) {
    const double v = std::ldexp(r.q, r.exponent);
    return {v, v, v};
  }
  std::array<double, 3> mu;
  if (std::fabs(r.r) > kClusterR) {
    double iso, lo, hi;
    clustered(r, &iso, &lo, &hi);
    mu = r.r > 0 ? std::array<double, 3>{lo, hi, iso} : std::array<double, 3>{iso, lo, hi};
  } else {
    // For φ in [0, π/3]: cos(φ + 2π/3) ≤ cos(φ − 2π/3) ≤ cos φ.
    mu = {2.0 * std::cos(r.phi + kTwoPiOver3), 2.0 * std::cos(r.phi - kTwoPiOver3), 2.0 * std::cos(r.phi)};
  }
  std::array<double, 3> ev;
  for (int i = 0; i < 3; ++i) ev[i] = r.exponent ? std::ldexp(r.q + r.p * mu[i], r.exponent) : r.q + r.p * mu[i];
  std::sort(ev.begin(), ev.end());  // rounding may swap a near tie
  return ev;
}

double sym3_middle_eigenvalue(const Sym3& m) {
  const Reduced r = reduce(m);
  if (r.degenerate) return std::ldexp(r.q, r.exponent);
  double mu;
  if (std::fabs(r.r) > kClusterR) {
    double iso, lo, hi;
    clustered(r, &iso, &lo, &hi);
    mu = r.r > 0 ? hi : lo;
  } else {
    mu = 2.0 * std::cos(r.phi - kTwoPiOver3);
  }
  return r.exponent ? std::ldexp(r.q + r.p * mu, r.exponent) : r.q + r.p * mu;
}

}  // namespace tvz::preprocess
