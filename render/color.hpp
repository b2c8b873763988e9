#pragma once
// Perceptual colour for LOD selection (seed thesis eq. 3.3-3.4): linear sRGB to CIE XYZ (D65) to
// CIELUV, and the CIE76 colour difference ΔE*uv.
#include <array>

namespace tvz::render {

using Luv = std::array<double, 3>;  // L*, u*, v*

// Linear (not gamma-encoded) sRGB in [0, 1] to CIELUV with the D65 white point (L* of white is
// 100). Black (X + 15Y + 3Z = 0), where u′ and v′ are undefined, maps to (0, 0, 0); components
// outside [0, 1] (out-of-gamut colours) are used as given, negative luminance clamps to L* = 0.
Luv linear_srgb_to_luv(double r, double g, double b);

// CIE76 ΔE*uv: the Euclidean distance in CIELUV.
double delta_e76(const Luv& a, const Luv& b);

}  // namespace tvz::render
