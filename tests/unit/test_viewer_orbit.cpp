// Orbit camera controller (viewer/orbit.hpp): pure math, no window.
#include <gtest/gtest.h>

#include <cmath>

#include "render/raycast.hpp"
#include "viewer/orbit.hpp"

namespace {

using tvz::render::Camera;
using tvz::viewer::OrbitController;
using Vec3 = std::array<double, 3>;

Camera diagonal_camera() {
  Camera c;
  c.eye = {-3.0, 4.0, 5.0};
  c.target = {0.5, 0.25, 0.125};
  c.up = {0, 1, 0};
  c.fov_y_degrees = 30;
  c.width = 64;
  c.height = 48;
  return c;
}

double distance(const Vec3& a, const Vec3& b) { return std::hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]); }
double dot(const Vec3& a, const Vec3& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
Vec3 sub(const Vec3& a, const Vec3& b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }

void expect_near(const Vec3& a, const Vec3& b, double tol) {
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(a[i], b[i], tol) << "component " << i;
}

TEST(ViewerOrbit, UntouchedControllerReproducesTheInitialCamera) {
  const Camera c = diagonal_camera();
  OrbitController orbit(c);
  const Camera out = orbit.camera(c.width, c.height);
  expect_near(out.eye, c.eye, 1e-12);
  expect_near(out.target, c.target, 0);
  EXPECT_EQ(out.width, 64);
  EXPECT_EQ(out.height, 48);
  EXPECT_TRUE(tvz::render::validate_camera(out).ok());
}

TEST(ViewerOrbit, FullTurnOfHorizontalDragReturnsToTheStartCamera) {
  const Camera c = diagonal_camera();
  OrbitController orbit(c);
  // In uneven pieces, as mouse events come.
  double left = tvz::viewer::kOrbitPixelsPerTurn;
  for (double piece : {13.0, 101.5, 250.0, 7.25}) {
    orbit.orbit(piece, 0);
    left -= piece;
  }
  const Camera mid = orbit.camera(64, 48);
  EXPECT_GT(distance(mid.eye, c.eye), 0.5) << "a partial turn must move the eye";
  orbit.orbit(left, 0);
  expect_near(orbit.camera(64, 48).eye, c.eye, 1e-9);
}

TEST(ViewerOrbit, OrbitKeepsTheDistanceToTheTarget) {
  const Camera c = diagonal_camera();
  OrbitController orbit(c);
  const double d0 = distance(c.eye, c.target);
  orbit.orbit(123, -77);
  orbit.orbit(-40, 300);
  const Camera out = orbit.camera(64, 48);
  EXPECT_NEAR(distance(out.eye, out.target), d0, 1e-9);
  expect_near(out.target, c.target, 0);
}

TEST(ViewerOrbit, VerticalDragIsClampedShortOfThePole) {
  OrbitController orbit(diagonal_camera());
  orbit.orbit(0, 1e6);
  EXPECT_LE(orbit.pitch_degrees(), tvz::viewer::kMaxPitchDegrees + 1e-9);
  EXPECT_TRUE(tvz::render::validate_camera(orbit.camera(64, 48)).ok());
  orbit.orbit(0, -1e7);
  EXPECT_GE(orbit.pitch_degrees(), -tvz::viewer::kMaxPitchDegrees - 1e-9);
  EXPECT_TRUE(tvz::render::validate_camera(orbit.camera(64, 48)).ok());
}

TEST(ViewerOrbit, TopViewLookingAlongTheUpAxisOfTheWorldStillOrbits) {
  // The cli's top preset looks straight down y with up = -z: the pole is the camera's up, not
  // world y, so the view is not degenerate and a drag moves it.
  Camera c;
  c.eye = {0, 10, 0};
  c.target = {0, 0, 0};
  c.up = {0, 0, -1};
  OrbitController orbit(c);
  expect_near(orbit.camera(8, 8).eye, c.eye, 1e-12);
  orbit.orbit(200, 0);
  const Camera out = orbit.camera(8, 8);
  EXPECT_TRUE(tvz::render::validate_camera(out).ok());
  EXPECT_GT(distance(out.eye, c.eye), 1.0);
}

TEST(ViewerOrbit, ZoomNeverCrossesTheTarget) {
  const Camera c = diagonal_camera();
  OrbitController orbit(c);
  const Vec3 offset0 = sub(c.eye, c.target);
  const double d0 = distance(c.eye, c.target);
  orbit.zoom(1);
  EXPECT_NEAR(orbit.distance(), d0 / tvz::viewer::kZoomPerStep, 1e-12);
  for (int i = 0; i < 10000; ++i) orbit.zoom(3);
  const Camera out = orbit.camera(64, 48);
  EXPECT_GT(dot(sub(out.eye, out.target), offset0), 0) << "the eye stays on its side of the target";
  EXPECT_NEAR(orbit.distance(), tvz::viewer::kMinDistanceFraction * d0, 1e-12);
  EXPECT_TRUE(tvz::render::validate_camera(out).ok());
  orbit.zoom(-1e6);
  EXPECT_NEAR(orbit.distance(), tvz::viewer::kMaxDistanceFactor * d0, 1e-9);
  orbit.zoom(std::nan(""));
  EXPECT_TRUE(std::isfinite(orbit.distance()));
}

TEST(ViewerOrbit, ZoomScalesTheOrthographicHeight) {
  Camera c = diagonal_camera();
  c.projection = tvz::render::Projection::orthographic;
  c.ortho_height = 4;
  OrbitController orbit(c);
  orbit.zoom(2);
  EXPECT_NEAR(orbit.camera(64, 48).ortho_height, 4 / (1.1 * 1.1), 1e-12);
}

TEST(ViewerOrbit, PanMovesEyeAndTargetAlike) {
  const Camera c = diagonal_camera();
  OrbitController orbit(c);
  orbit.pan(37, -12, 48);
  const Camera out = orbit.camera(64, 48);
  const Vec3 de = sub(out.eye, c.eye), dt = sub(out.target, c.target);
  expect_near(de, dt, 1e-12);
  EXPECT_GT(std::sqrt(dot(dt, dt)), 0.01) << "a pan must move the target";
  // In the view plane: perpendicular to the view direction.
  const Vec3 f = sub(c.target, c.eye);
  EXPECT_NEAR(dot(dt, f), 0, 1e-9);
}

TEST(ViewerOrbit, PanOfOneViewportHeightMovesTheTargetByTheViewHeightAtItsDepth) {
  Camera c;
  c.eye = {0, 0, 10};
  c.target = {0, 0, 0};
  c.fov_y_degrees = 90;  // view height at the target = 2 · 10 · tan 45° = 20
  OrbitController orbit(c);
  orbit.pan(0, 100, 100);  // drag down by the viewport's height: the scene follows down, the target moves up
  expect_near(orbit.camera(100, 100).target, {0, 20, 0}, 1e-9);
}

TEST(ViewerOrbit, ResetRestoresTheInitialCamera) {
  const Camera c = diagonal_camera();
  OrbitController orbit(c);
  orbit.orbit(321, 45);
  orbit.pan(10, 20, 48);
  orbit.zoom(4);
  EXPECT_GT(distance(orbit.camera(64, 48).eye, c.eye), 0.1);
  orbit.reset();
  const Camera out = orbit.camera(64, 48);
  expect_near(out.eye, c.eye, 1e-12);
  expect_near(out.target, c.target, 0);
  EXPECT_NEAR(orbit.yaw_degrees(), 0, 0);
}

TEST(ViewerOrbit, InvalidInitialCameraGivesAValidDefault) {
  Camera c;
  c.eye = c.target = {1, 2, 3};
  OrbitController orbit(c);
  EXPECT_TRUE(tvz::render::validate_camera(orbit.camera(16, 16)).ok());
}

}  // namespace
