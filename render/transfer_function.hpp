#pragma once
// Piecewise-linear RGBA transfer functions over a field's physical values: presets that fit the
// seed thesis's figures, tvz's JSON format, and ParaView's exported colour maps (RGBPoints).
#include <array>
#include <string>
#include <string_view>
#include <vector>

#include "core/status.hpp"

namespace tvz::render {

struct TfPoint {
  double value = 0;                  // physical value of the field
  std::array<float, 4> rgba{0, 0, 0, 0};  // linear RGB, opacity
};

class TransferFunction {
 public:
  TransferFunction() = default;
  // Points sorted by value (equal values allowed: a step); at least one point. Colours outside
  // [0, 1] or non-finite values are bad_argument.
  static Result<TransferFunction> make(std::vector<TfPoint> points);

  // Linear interpolation between the points; constant beyond the first and last.
  std::array<float, 4> operator()(double value) const;
  // True when opacity is 0 on [lo, hi] (a field the scene does not need at all).
  bool transparent_on(double lo, double hi) const;
  const std::vector<TfPoint>& points() const { return points_; }

 private:
  std::vector<TfPoint> points_;
};

// Presets, placed over a field's range [lo, hi]:
//   "vortex"       green, opaque where λ2 < 0 (vortex cores), transparent for λ2 ≥ 0
//   "disturbance"  red for u′ > 0, blue for u′ < 0, transparent near 0
//   "grey"         a grey ramp, opacity rising with the value
//   "transparent"  fully transparent (the field costs nothing)
Result<TransferFunction> preset(std::string_view name, double lo, double hi);
std::string preset_names();

// tvz JSON: {"points": [{"value": v, "rgba": [r, g, b, a]}, ...]}. ParaView colour-map JSON
// (a list of maps or one map with "RGBPoints": [x, r, g, b, ...] and optionally
// "Points": [x, opacity, midpoint, sharpness, ...]; without opacity points the ramp is opaque).
// `path` names the file in messages; errors: io, syntax, bad_argument.
Result<TransferFunction> load_transfer_function(const std::string& path);
Status save_transfer_function(const std::string& path, const TransferFunction& tf);

}  // namespace tvz::render
