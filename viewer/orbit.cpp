#include "viewer/orbit.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

#include "render/vec3.hpp"

namespace tvz::viewer {

namespace {

using render::to_array;
using render::to_glm;
constexpr double kDegree = std::numbers::pi / 180.0;

}  // namespace

OrbitController::OrbitController(const render::Camera& initial) : initial_(initial) {
  if (!render::validate_camera(initial_).ok()) {
    initial_ = render::Camera{};
    initial_.width = initial.width;
    initial_.height = initial.height;
  }
  const glm::dvec3 offset = to_glm(initial_.eye) - to_glm(initial_.target);
  distance0_ = glm::length(offset);
  pole_ = glm::normalize(to_glm(initial_.up));
  const glm::dvec3 o = offset * (1.0 / distance0_);
  const double along = std::clamp(glm::dot(o, pole_), -1.0, 1.0);
  pitch0_ = std::asin(along);
  h_ = glm::normalize(o + -along * pole_);  // not parallel: validate_camera refuses that
  s_ = glm::cross(pole_, h_);
  target0_ = to_glm(initial_.target);
  ortho_height0_ = initial_.ortho_height;
  reset();
}

void OrbitController::reset() {
  target_ = target0_;
  distance_ = distance0_;
  yaw_ = 0;
  pitch_ = pitch0_;
  ortho_height_ = ortho_height0_;
}

void OrbitController::orbit(double dx, double dy) {
  if (!std::isfinite(dx) || !std::isfinite(dy)) return;
  const double per_pixel = 2 * std::numbers::pi / kOrbitPixelsPerTurn;
  // Dragging right turns the scene right: the eye moves the other way round the pole.
  yaw_ = std::remainder(yaw_ - dx * per_pixel, 2 * std::numbers::pi);
  const double limit = std::max(kMaxPitchDegrees * kDegree, std::abs(pitch0_));
  if (dy != 0) pitch_ = std::clamp(pitch_ + dy * per_pixel, -limit, limit);
}

void OrbitController::pan(double dx, double dy, int viewport_height) {
  if (!std::isfinite(dx) || !std::isfinite(dy) || viewport_height <= 0) return;
  const render::Camera cam = camera(1, 1);
  const glm::dvec3 f = glm::normalize(to_glm(cam.target) - to_glm(cam.eye));
  const glm::dvec3 r = glm::normalize(glm::cross(f, to_glm(cam.up)));
  const glm::dvec3 u = glm::cross(r, f);
  const double view_height = cam.projection == render::Projection::perspective
                                 ? 2 * distance_ * std::tan(0.5 * cam.fov_y_degrees * kDegree)
                                 : ortho_height_;
  const double world_per_pixel = view_height / viewport_height;
  // The scene follows the cursor: the target moves against the drag.
  target_ += (-dx * world_per_pixel) * r;
  target_ += (dy * world_per_pixel) * u;
}

void OrbitController::zoom(double steps) {
  if (!std::isfinite(steps)) return;
  const double factor = std::pow(kZoomPerStep, -steps);
  const double d = std::clamp(distance_ * factor, kMinDistanceFraction * distance0_, kMaxDistanceFactor * distance0_);
  ortho_height_ *= d / distance_;
  distance_ = d;
}

render::Camera OrbitController::camera(int width, int height) const {
  render::Camera cam = initial_;
  cam.width = width;
  cam.height = height;
  // Unmoved (or reset): the initial camera bit for bit, not its rounded reconstruction, so a
  // state file saved without touching the view reads back and saves again unchanged.
  if (yaw_ == 0 && pitch_ == pitch0_ && distance_ == distance0_ && target_ == target0_ && ortho_height_ == ortho_height0_) return cam;
  const double cp = std::cos(pitch_), sp = std::sin(pitch_), cy = std::cos(yaw_), sy = std::sin(yaw_);
  const glm::dvec3 dir = cp * (cy * h_ + sy * s_) + sp * pole_;
  cam.target = to_array(target_);
  cam.eye = to_array(target_ + distance_ * dir);
  cam.up = to_array(pole_);
  cam.ortho_height = ortho_height_;
  return cam;
}

double OrbitController::yaw_degrees() const { return yaw_ / kDegree; }
double OrbitController::pitch_degrees() const { return pitch_ / kDegree; }

}  // namespace tvz::viewer
