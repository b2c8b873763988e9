#pragma once
// GLM views of the std::array<double, 3> vectors in render's public types (Camera, Ray,
// Lighting) and in formats::Grid. The public types stay plain arrays, as the grid's origin and
// spacing are: aggregates that nlohmann-json writes as they are and that every caller builds
// with braces. The vector math on them (camera bases, rays, lighting, orbit, camera fitting) is
// GLM's, in double: glm::dvec3 wherever the code computes in double.
//
// Bit for bit: glm::dot is (x·x' + y·y') + z·z', glm::cross the usual component formula,
// glm::length sqrt(dot), glm::normalize v · (1 / length(v)) and v / s divides each component,
// so code written with these computes what the hand-written helpers they replaced computed.
// GLM_FORCE_EXPLICIT_CTOR (set by the render target for everyone who links it) makes a
// conversion between float and double vectors explicit.
#include <array>
#include <glm/geometric.hpp>
#include <glm/vec3.hpp>

namespace tvz::render {

// The array as a GLM vector (exact).
inline glm::dvec3 to_glm(const std::array<double, 3>& a) { return glm::dvec3(a[0], a[1], a[2]); }
// The GLM vector as an array (exact).
inline std::array<double, 3> to_array(const glm::dvec3& v) { return {v.x, v.y, v.z}; }

// v · (1 / |v|), as glm::normalize computes it, but the zero vector where |v| is 0 or NaN (where
// glm::normalize gives inf or NaN): for directions a caller may leave zero (a headlight light
// direction, a half vector of opposite vectors).
inline glm::dvec3 normalize_or_zero(const glm::dvec3& v) {
  const double n = glm::length(v);
  return n > 0 ? v * (1.0 / n) : glm::dvec3(0.0);
}

}  // namespace tvz::render
