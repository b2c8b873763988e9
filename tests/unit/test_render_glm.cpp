// GLM as render uses it (render/vec3.hpp): the conversions are exact, GLM's dot, cross, length
// and normalize compute exactly what the hand-written helpers they replaced computed (the
// reference images and the stored cameras depend on that, to the last bit), normalize_or_zero
// handles the zero vector, and camera_ray's view basis is glm::lookAt's right-handed one.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>

#include <glm/gtc/matrix_transform.hpp>

#include "render/raycast.hpp"
#include "render/vec3.hpp"

using namespace tvz;
using namespace tvz::render;

namespace {

using Vec3 = std::array<double, 3>;

// The formulas of the helpers GLM replaced, spelt out.
double dot_ref(const Vec3& a, const Vec3& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
Vec3 cross_ref(const Vec3& a, const Vec3& b) {
  return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}

// Bitwise equality (EXPECT_EQ on doubles would call −0 and +0 equal).
void expect_same_bits(double a, double b, const char* what) {
  EXPECT_EQ(std::signbit(a), std::signbit(b)) << what;
  EXPECT_EQ(a, b) << what;
}

Vec3 random_vec(std::mt19937_64& rng) {
  // Mixed magnitudes, so roundings differ between formulas that are not the same operations.
  std::uniform_real_distribution<double> m(-1, 1), e(-8, 8);
  Vec3 v;
  for (auto& x : v) x = m(rng) * std::exp2(e(rng));
  return v;
}

}  // namespace

TEST(RenderGlm, ConversionsAreExact) {
  const Vec3 a{-0.0, std::numeric_limits<double>::denorm_min(), std::numeric_limits<double>::infinity()};
  const Vec3 b = to_array(to_glm(a));
  for (int i = 0; i < 3; ++i) expect_same_bits(b[static_cast<size_t>(i)], a[static_cast<size_t>(i)], "round trip");
  const glm::dvec3 g = to_glm({1.0 / 3, 2, -5e-300});
  EXPECT_EQ(g.x, 1.0 / 3);
  EXPECT_EQ(g.y, 2.0);
  EXPECT_EQ(g.z, -5e-300);
}

TEST(RenderGlm, DotCrossLengthNormalizeAreTheHandWrittenFormulasBitForBit) {
  std::mt19937_64 rng(11);
  for (int i = 0; i < 2000; ++i) {
    const Vec3 a = random_vec(rng), b = random_vec(rng);
    const glm::dvec3 ga = to_glm(a), gb = to_glm(b);
    expect_same_bits(glm::dot(ga, gb), dot_ref(a, b), "dot");
    const Vec3 c = cross_ref(a, b), gc = to_array(glm::cross(ga, gb));
    for (size_t k = 0; k < 3; ++k) expect_same_bits(gc[k], c[k], "cross");
    const double n = std::sqrt(dot_ref(a, a));
    expect_same_bits(glm::length(ga), n, "length");
    const Vec3 by_reciprocal = to_array(glm::normalize(ga)), by_division = to_array(ga / glm::length(ga));
    const Vec3 or_zero = to_array(normalize_or_zero(ga));
    for (size_t k = 0; k < 3; ++k) {
      expect_same_bits(by_reciprocal[k], a[k] * (1.0 / n), "normalize multiplies by 1 / |a|");
      expect_same_bits(or_zero[k], a[k] * (1.0 / n), "normalize_or_zero likewise");
      expect_same_bits(by_division[k], a[k] / n, "vec / scalar divides each component");
    }
  }
}

TEST(RenderGlm, NormalizeOrZeroGivesZeroWhereTheLengthIsZeroOrNaN) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  for (const glm::dvec3& v : {glm::dvec3(0.0), glm::dvec3(-0.0, 0.0, -0.0), glm::dvec3(1e-200, 0, 0), glm::dvec3(nan, 1, 2)}) {
    const glm::dvec3 n = normalize_or_zero(v);
    EXPECT_EQ(n.x, 0.0);
    EXPECT_EQ(n.y, 0.0);
    EXPECT_EQ(n.z, 0.0);
  }
  const glm::dvec3 u = normalize_or_zero(glm::dvec3(0, -3, 4));
  EXPECT_DOUBLE_EQ(u.y, -0.6);
  EXPECT_DOUBLE_EQ(u.z, 0.8);
}

// The image's right is f × up and its top is up's side, looking along f: the basis of
// glm::lookAtRH (view space x right, y up, the view along −z). A mirrored camera (left-handed,
// or r = up × f) fails here.
TEST(RenderGlm, CameraRayBasisIsGlmLookAtRightHanded) {
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> u(-10, 10);
  for (int i = 0; i < 200; ++i) {
    Camera cam;
    cam.projection = i % 2 ? Projection::orthographic : Projection::perspective;
    cam.eye = {u(rng), u(rng), u(rng)};
    cam.target = {u(rng), u(rng), u(rng)};
    cam.up = {u(rng), u(rng), u(rng)};
    cam.fov_y_degrees = 50;
    cam.ortho_height = 3;
    cam.width = 41;
    cam.height = 31;
    if (!validate_camera(cam).ok()) continue;
    const glm::dmat4 view = glm::lookAtRH(to_glm(cam.eye), to_glm(cam.target), to_glm(cam.up));
    // A ray's point one unit along it, in view space.
    auto at = [&](int x, int y) {
      const Ray r = camera_ray(cam, x, y);
      return glm::dvec3(view * glm::dvec4(to_glm(r.origin) + to_glm(r.dir), 1.0));
    };
    const glm::dvec3 centre = at(20, 15), right = at(40, 15), top = at(20, 0);
    EXPECT_NEAR(centre.x, 0, 1e-9);
    EXPECT_NEAR(centre.y, 0, 1e-9);
    EXPECT_LT(centre.z, 0) << "the view looks along -z of glm::lookAtRH";
    EXPECT_GT(right.x, centre.x + 1e-3) << "the last column lies to the right (+x)";
    EXPECT_NEAR(right.y, centre.y, 1e-9);
    EXPECT_GT(top.y, centre.y + 1e-3) << "row 0 lies at the top (+y)";
    EXPECT_NEAR(top.x, centre.x, 1e-9);
  }
}
