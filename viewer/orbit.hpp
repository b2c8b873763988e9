#pragma once
// Orbit camera controller: turns mouse drags and wheel steps into a render::Camera. Pure math,
// no window: the viewer feeds it pixel motions, tests feed it numbers.
//
// The orbit is a sphere around the target. Its pole is the initial camera's up vector, so every
// view the cli can make (presets fitted to the archive's box, camera files) starts at
// yaw 0 and its own pitch, and the initial camera is reproduced exactly up to rounding:
//   eye = target + distance · (cos pitch · (cos yaw · h + sin yaw · s) + sin pitch · a)
// with a the pole, h the initial horizontal offset direction and s = a × h. Pitch stays within
// ±kMaxPitchDegrees of the equator so the view direction never becomes parallel to up.
#include <glm/vec3.hpp>

#include "render/raycast.hpp"

namespace tvz::viewer {

inline constexpr double kMaxPitchDegrees = 89.0;
inline constexpr double kOrbitPixelsPerTurn = 800.0;  // a drag of this many pixels turns 360°
inline constexpr double kZoomPerStep = 1.1;           // one wheel step moves the eye 1/1.1 closer
inline constexpr double kMinDistanceFraction = 1e-3;  // closest approach, of the initial distance
inline constexpr double kMaxDistanceFactor = 1e3;     // farthest, times the initial distance

class OrbitController {
 public:
  // `initial` must pass render::validate_camera (eye ≠ target, up not parallel to the view);
  // a camera that does not is replaced by a default one looking along −z at the origin (the
  // controller never produces an invalid camera). Width and height are not used: camera()
  // takes the viewport size.
  explicit OrbitController(const render::Camera& initial);

  // Left drag by (dx, dy) pixels (x right, y down): the eye moves around the target, a full
  // kOrbitPixelsPerTurn horizontally brings it back where it was; vertical motion changes the
  // pitch, clamped to ±kMaxPitchDegrees.
  void orbit(double dx_pixels, double dy_pixels);
  // Right (or shift+left) drag: target and eye move together in the view plane so the point
  // under the cursor follows it (at the target's depth), for a viewport `viewport_height`
  // pixels high.
  void pan(double dx_pixels, double dy_pixels, int viewport_height);
  // Wheel: positive steps move the eye towards the target (distance / kZoomPerStep per step),
  // never past it (distance stays within [kMinDistanceFraction, kMaxDistanceFactor] of the
  // initial one). Orthographic views scale their height alike. Non-finite steps are ignored.
  void zoom(double steps);
  // Back to the initial camera.
  void reset();

  // The camera for a viewport of width × height pixels (same field of view; a wider viewport
  // shows more at the sides). Before any motion (or after reset) exactly the initial camera.
  render::Camera camera(int width, int height) const;

  double distance() const { return distance_; }
  double yaw_degrees() const;
  double pitch_degrees() const;

 private:
  render::Camera initial_;
  glm::dvec3 pole_{0, 1, 0}, h_{0, 0, 1}, s_{1, 0, 0};
  // State.
  glm::dvec3 target_{0, 0, 0};
  double distance_ = 1, yaw_ = 0, pitch_ = 0, ortho_height_ = 2;
  // Initial state, for reset().
  glm::dvec3 target0_{0, 0, 0};
  double distance0_ = 1, pitch0_ = 0, ortho_height0_ = 2;
};

}  // namespace tvz::viewer
