#include "render/color.hpp"

#include <cmath>

namespace tvz::render {

Luv linear_srgb_to_luv(double r, double g, double b) {
  // IEC 61966-2-1 primaries, D65.
  const double X = 0.4124564 * r + 0.3575761 * g + 0.1804375 * b;
  const double Y = 0.2126729 * r + 0.7151522 * g + 0.0721750 * b;
  const double Z = 0.0193339 * r + 0.1191920 * g + 0.9503041 * b;
  constexpr double Xn = 0.95047, Yn = 1.0, Zn = 1.08883;
  constexpr double un = 4 * Xn / (Xn + 15 * Yn + 3 * Zn), vn = 9 * Yn / (Xn + 15 * Yn + 3 * Zn);
  const double yr = Y / Yn;
  constexpr double eps = 216.0 / 24389.0, kappa = 24389.0 / 27.0;
  const double L = yr > eps ? 116.0 * std::cbrt(yr) - 16.0 : (yr > 0 ? kappa * yr : 0.0);
  const double d = X + 15 * Y + 3 * Z;
  if (!(d > 1e-12) || L <= 0) return {std::max(0.0, L), 0.0, 0.0};
  const double u = 4 * X / d, v = 9 * Y / d;
  return {L, 13 * L * (u - un), 13 * L * (v - vn)};
}

double delta_e76(const Luv& a, const Luv& b) {
  return std::sqrt((a[0] - b[0]) * (a[0] - b[0]) + (a[1] - b[1]) * (a[1] - b[1]) + (a[2] - b[2]) * (a[2] - b[2]));
}

}  // namespace tvz::render
