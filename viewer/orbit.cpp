#include "viewer/orbit.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

namespace tvz::viewer {

namespace {

using Vec3 = std::array<double, 3>;
double dot(const Vec3& a, const Vec3& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
Vec3 cross(const Vec3& a, const Vec3& b) { return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]}; }
Vec3 sub(const Vec3& a, const Vec3& b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
Vec3 add_scaled(const Vec3& a, const Vec3& b, double k) { return {a[0] + k * b[0], a[1] + k * b[1], a[2] + k * b[2]}; }
Vec3 scaled(const Vec3& a, double k) { return {a[0] * k, a[1] * k, a[2] * k}; }
double norm(const Vec3& a) { return std::sqrt(dot(a, a)); }
Vec3 normalized(const Vec3& a) { return scaled(a, 1.0 / norm(a)); }
constexpr double kDegree = std::numbers::pi / 180.0;

}  // namespace

OrbitController::OrbitController(const render::Camera& initial) : initial_(initial) {
  if (!render::validate_camera(initial_).ok()) {
    initial_ = render::Camera{};
    initial_.width = initial.width;
    initial_.height = initial.height;
  }
  const Vec3 offset = sub(initial_.eye, initial_.target);
  distance0_ = norm(offset);
  pole_ = normalized(initial_.up);
  const Vec3 o = scaled(offset, 1.0 / distance0_);
  const double along = std::clamp(dot(o, pole_), -1.0, 1.0);
  pitch0_ = std::asin(along);
  h_ = normalized(add_scaled(o, pole_, -along));  // not parallel: validate_camera refuses that
  s_ = cross(pole_, h_);
  target0_ = initial_.target;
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
  const Vec3 f = normalized(sub(cam.target, cam.eye));
  const Vec3 r = normalized(cross(f, cam.up));
  const Vec3 u = cross(r, f);
  const double view_height = cam.projection == render::Projection::perspective
                                 ? 2 * distance_ * std::tan(0.5 * cam.fov_y_degrees * kDegree)
                                 : ortho_height_;
  const double world_per_pixel = view_height / viewport_height;
  // The scene follows the cursor: the target moves against the drag.
  target_ = add_scaled(target_, r, -dx * world_per_pixel);
  target_ = add_scaled(target_, u, dy * world_per_pixel);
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
  const double cp = std::cos(pitch_), sp = std::sin(pitch_), cy = std::cos(yaw_), sy = std::sin(yaw_);
  Vec3 dir{0, 0, 0};
  for (int a = 0; a < 3; ++a) dir[a] = cp * (cy * h_[a] + sy * s_[a]) + sp * pole_[a];
  cam.target = target_;
  cam.eye = add_scaled(target_, dir, distance_);
  cam.up = pole_;
  cam.ortho_height = ortho_height_;
  return cam;
}

double OrbitController::yaw_degrees() const { return yaw_ / kDegree; }
double OrbitController::pitch_degrees() const { return pitch_ / kDegree; }

}  // namespace tvz::viewer
