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
//
// Batched middle eigenvalue (λ2 over a volume): the scalar path is one long dependent chain per
// matrix (and acos/cos are opaque libm calls), so a loop over voxels is latency-bound.
// sym3_middle_eigenvalues runs the same reduction as straight-line loops over arrays, so GCC
// vectorizes them at -O3 with the baseline SSE2 (two matrices per instruction, and independent
// chains overlap), and replaces acos + cos by polynomials and Newton steps on the normalised
// characteristic polynomial f(μ) = μ³ − 3μ − 2r:
//  * |r| ≤ 0.99: the middle root μ = −2 sin(asin(r)/3), from a degree-6 polynomial in
//    s = √(1 − |r|) (the root has a square-root branch point at |r| = 1, so it is smooth in s;
//    fit error 7e-6) and two Newton steps (error ≤ C e², C = |μ|/(1 − μ²) ≤ 5.8 here:
//    7e-6 → 3e-10 → 1e-18, so rounding-limited).
//  * |r| > 0.99 (a cluster): the isolated root from a degree-4 polynomial in s (error 6e-11)
//    and one Newton step (f' ≈ 9), then the deflation of `clustered` below, on the lanes of the
//    cluster gathered into their own arrays so that it vectorizes too.
//  * Lanes outside the fast path's assumptions (non-finite, sum |entries| outside
//    [2^-397, 2^400], a multiple of the identity) are redone by sym3_middle_eigenvalue.
// The coefficients come from numpy: s = Chebyshev nodes on the interval, t = 1 − s²,
// Polynomial.fit(s, μ(t), degree).convert().coef.
// Measured against long-double Jacobi: worst 9.2 ε‖A‖ on 2·10^5 random matrices (scalar path
// 9.0 ε), within the same 16 ε bound as the scalar solver.
#include <algorithm>
#include <cmath>
#include <limits>
#if defined(__SSE2__)
#include <emmintrin.h>
#endif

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

namespace {

// x[i] = √x[i]. Apart from this, the batched solver is plain C++ that GCC vectorizes at -O3 with
// the baseline SSE2; std::sqrt would not vectorize, because of errno (-fmath-errno is the
// default, and a square root of a negative number must set it), so SSE2's is called directly.
// Rejected lanes may hold negative or NaN values here: sqrtpd just returns NaN for them.
void sqrt_in_place(double* x, size_t n) {
  size_t i = 0;
#if defined(__SSE2__)
  for (; i + 2 <= n; i += 2) _mm_storeu_pd(x + i, _mm_sqrt_pd(_mm_loadu_pd(x + i)));
#endif
  for (; i < n; ++i) x[i] = x[i] >= 0 ? std::sqrt(x[i]) : std::numeric_limits<double>::quiet_NaN();
}

}  // namespace

void sym3_middle_eigenvalues(const Sym3Arrays& m, size_t n, double* out) {
  constexpr double kThird = 1.0 / 3.0, kSixth = 1.0 / 6.0;
  // Lane states: the Newton path, the vectorized deflation, or the scalar solver.
  constexpr double kFast = 0, kCluster = 1, kScalar = 2;
  // Middle root μ(|r|) ≈ Σ a_k s^k, s = √(1 − |r|), least squares on Chebyshev nodes of s in
  // [0.1, 1] (|r| ≤ 0.99); max error 7e-6, two Newton steps.
  constexpr double a0 = -0.9998179034355592, a1 = 0.8126401214298148, a2 = 0.14117557423381963,
                   a3 = -0.07476903369748003, a4 = 0.2354246575904902, a5 = -0.2080865774081495,
                   a6 = 0.09342623880640409;
  // Largest root 2cos(acos(|r|)/3) ≈ Σ g_k s^k on s in [0, 0.1] (|r| ≥ 0.99); max error 6e-11,
  // one Newton step (f' ≈ 9 there, so the step squares the error with a small constant).
  constexpr double g0 = 1.9999999999539133, g1 = 2.218810634703472e-08, g2 = -0.2222238853104254,
                   g3 = 4.1358442340635494e-05, g4 = -0.03327589137699702;
  constexpr size_t kChunk = 64;
  // Per lane: q, p² then p, r (clamped to [−1, 1]), 1 − |r| then its root, the state.
  double q[kChunk], p[kChunk], r[kChunk], s[kChunk], state[kChunk];
  // Per clustered lane (compacted): B, then the pair's mean and radius² then radius.
  double cb[6][kChunk], cmean[kChunk], crad[kChunk];
  size_t cidx[kChunk];
  for (size_t base = 0; base < n; base += kChunk) {
    const size_t len = std::min(kChunk, n - base);
    const double *xx = m.xx + base, *yy = m.yy + base, *zz = m.zz + base, *xy = m.xy + base, *xz = m.xz + base,
                 *yz = m.yz + base;
    double* o = out + base;
    // Straight-line loops with selects instead of branches, split at the square roots.
    for (size_t i = 0; i < len; ++i) {
      // The sum propagates NaN and Inf (a max would drop NaN); max |entry| ≥ sum/6 ≥ 2^-400,
      // so the scalar path would not rescale these either.
      const double sum =
          std::fabs(xx[i]) + std::fabs(yy[i]) + std::fabs(zz[i]) + std::fabs(xy[i]) + std::fabs(xz[i]) + std::fabs(yz[i]);
      const double qi = xx[i] + ((yy[i] - xx[i]) + (zz[i] - xx[i])) * kThird;
      const double b00 = xx[i] - qi, b11 = yy[i] - qi, b22 = zz[i] - qi;
      const double p2 =
          (b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * (xy[i] * xy[i] + xz[i] * xz[i] + yz[i] * yz[i])) * kSixth;
      state[i] = sum >= 0x1p-397 && sum <= 0x1p400 && p2 > 0 ? kFast : kScalar;
      q[i] = qi;
      p[i] = p2;
    }
    sqrt_in_place(p, len);
    for (size_t i = 0; i < len; ++i) {
      const double ip = 1.0 / p[i];
      const double b00 = (xx[i] - q[i]) * ip, b11 = (yy[i] - q[i]) * ip, b22 = (zz[i] - q[i]) * ip;
      const double b01 = xy[i] * ip, b02 = xz[i] * ip, b12 = yz[i] * ip;
      const double det = b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02) + b02 * (b01 * b12 - b11 * b02);
      // Not clamped to [−1, 1] here (a clamp stops GCC's if-conversion): only clustered lanes
      // can exceed 1, and they are clamped when gathered.
      const double ri = 0.5 * det, t = std::fabs(ri);
      // Single selects (nested ones stop GCC's if-conversion): kFast + 1 = kCluster.
      state[i] += state[i] == kFast && t > kClusterR ? 1.0 : 0.0;
      r[i] = ri;
      s[i] = 1.0 - t;
    }
    sqrt_in_place(s, len);
    for (size_t i = 0; i < len; ++i) {
      const double si = s[i], t = std::fabs(r[i]);
      double mu = a0 + si * (a1 + si * (a2 + si * (a3 + si * (a4 + si * (a5 + si * a6)))));
      for (int it = 0; it < 2; ++it) {
        const double mm = mu * mu;
        mu -= (mu * (mm - 3.0) - 2.0 * t) / (3.0 * (mm - 1.0));
      }
      mu = r[i] < 0 ? -mu : mu;  // the middle root is odd in r
      o[i] = q[i] + p[i] * mu;
    }

    // Clusters (a few percent of a flow's voxels): the deflation of `clustered`, compacted so it
    // runs vectorized too. v need not be normalised: the quadratic forms divide by |u|², |w|².
    size_t nc = 0;
    for (size_t i = 0; i < len; ++i) {
      cidx[nc] = i;
      nc += state[i] == kCluster;
    }
    for (size_t k = 0; k < nc; ++k) {
      const size_t i = cidx[k];
      const double ip = 1.0 / p[i];
      cb[0][k] = (xx[i] - q[i]) * ip, cb[1][k] = (yy[i] - q[i]) * ip, cb[2][k] = (zz[i] - q[i]) * ip;
      cb[3][k] = xy[i] * ip, cb[4][k] = xz[i] * ip, cb[5][k] = yz[i] * ip;
      cmean[k] = std::clamp(r[i], -1.0, 1.0);
      crad[k] = s[i] >= 0 ? s[i] : 0.0;  // √(1 − |r|) was NaN for |r| > 1
    }
    for (size_t k = 0; k < nc; ++k) {
      const double ri = cmean[k], si = crad[k], t = std::fabs(ri);
      double mu = g0 + si * (g1 + si * (g2 + si * (g3 + si * g4)));
      const double mm = mu * mu;
      mu -= (mu * (mm - 3.0) - 2.0 * t) / (3.0 * (mm - 1.0));
      const double iso = ri > 0 ? mu : -mu;  // r < 0: the isolated eigenvalue is the lowest
      const double b00 = cb[0][k], b11 = cb[1][k], b22 = cb[2][k], b01 = cb[3][k], b02 = cb[4][k], b12 = cb[5][k];
      const double c00 = b00 - iso, c11 = b11 - iso, c22 = b22 - iso;
      // Cross products of the rows of B − iso·I; the largest is the isolated eigenvector.
      const double x0 = b01 * b12 - b02 * c11, x1 = b02 * b01 - c00 * b12, x2 = c00 * c11 - b01 * b01;
      const double y0 = b01 * c22 - b02 * b12, y1 = b02 * b02 - c00 * c22, y2 = c00 * b12 - b01 * b02;
      const double z0 = c11 * c22 - b12 * b12, z1 = b12 * b02 - b01 * c22, z2 = b01 * b12 - c11 * b02;
      const double nx = x0 * x0 + x1 * x1 + x2 * x2, ny = y0 * y0 + y1 * y1 + y2 * y2, nz = z0 * z0 + z1 * z1 + z2 * z2;
      // Single selects throughout (nested ones stop GCC's if-conversion).
      const bool pick_y = ny > nx;
      double v0 = pick_y ? y0 : x0, v1 = pick_y ? y1 : x1, v2 = pick_y ? y2 : x2;
      const bool pick_z = (nz > nx) & (nz > ny);  // nz > max(nx, ny), with no max (if-conversion)
      v0 = pick_z ? z0 : v0, v1 = pick_z ? z1 : v1, v2 = pick_z ? z2 : v2;
      // u = v × (the axis least aligned with v), w = v × u.
      const double f0 = std::fabs(v0), f1 = std::fabs(v1), f2 = std::fabs(v2);
      const bool ax1 = f1 < f0;
      const bool ax2 = (f2 < f0) & (f2 < f1);
      // The axis as a 0/1 vector and a full cross product: selects of zeros let GCC specialise
      // later products per branch, which it then may not execute unconditionally (they could
      // trap, -ftrapping-math), and the loop would not vectorize.
      const double e2 = ax2 ? 1.0 : 0.0, e1 = ax2 ? 0.0 : ax1 ? 1.0 : 0.0, e0 = 1.0 - e1 - e2;
      const double u0 = v1 * e2 - v2 * e1, u1 = v2 * e0 - v0 * e2, u2 = v0 * e1 - v1 * e0;
      const double w0 = v1 * u2 - v2 * u1, w1 = v2 * u0 - v0 * u2, w2 = v0 * u1 - v1 * u0;
      const double bu0 = b00 * u0 + b01 * u1 + b02 * u2, bu1 = b01 * u0 + b11 * u1 + b12 * u2,
                   bu2 = b02 * u0 + b12 * u1 + b22 * u2;
      const double bw0 = b00 * w0 + b01 * w1 + b02 * w2, bw1 = b01 * w0 + b11 * w1 + b12 * w2,
                   bw2 = b02 * w0 + b12 * w1 + b22 * w2;
      const double iuu = 1.0 / (u0 * u0 + u1 * u1 + u2 * u2), iww = 1.0 / (w0 * w0 + w1 * w1 + w2 * w2);
      const double buu = (u0 * bu0 + u1 * bu1 + u2 * bu2) * iuu, bww = (w0 * bw0 + w1 * bw1 + w2 * bw2) * iww;
      const double buw = u0 * bw0 + u1 * bw1 + u2 * bw2;
      const double d = 0.5 * (buu - bww);
      cmean[k] = 0.5 * (buu + bww);
      crad[k] = d * d + buw * buw * (iuu * iww);
      cb[0][k] = ri;  // keep r's sign for the choice within the pair
    }
    sqrt_in_place(crad, nc);
    for (size_t k = 0; k < nc; ++k) {
      const size_t i = cidx[k];
      // r > 0: the pair is the lower two, the middle its upper member; r < 0 the converse.
      o[i] = q[i] + p[i] * (cb[0][k] > 0 ? cmean[k] + crad[k] : cmean[k] - crad[k]);
    }

    for (size_t i = 0; i < len; ++i)
      if (state[i] == kScalar) o[i] = sym3_middle_eigenvalue(Sym3{xx[i], yy[i], zz[i], xy[i], xz[i], yz[i]});
  }
}

}  // namespace tvz::preprocess
