#pragma once
// Piecewise-linear RGBA transfer functions over a field's physical values: presets placed with a
// field's statistics (or, for the seed thesis's figures, its range), tvz's JSON format, and
// ParaView's exported colour maps (RGBPoints, opacity Points).
#include <array>
#include <nlohmann/json_fwd.hpp>
#include <string>
#include <string_view>
#include <vector>

#include "core/status.hpp"
#include "render/field_stats.hpp"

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

// Presets placed over a field's range [lo, hi] alone, with no statistics (the seed thesis's
// figures; the committed reference scenes and benches use them):
//   "vortex"       green, opaque where λ2 < 0 (vortex cores), transparent for λ2 ≥ 0
//   "disturbance"  red for u′ > 0, blue for u′ < 0, transparent near 0
//   "grey"         a grey ramp, opacity rising with the value
//   "transparent"  fully transparent (the field costs nothing)
// `tvz render` and `tvz view` place presets with the field's statistics instead (place_preset).
Result<TransferFunction> preset(std::string_view name, double lo, double hi);
// The names place_preset knows, comma separated (for messages and --help).
std::string preset_names();
bool is_preset_name(std::string_view name);
// One line per preset of place_preset with its thresholds (for --help).
std::string preset_help();

// What a field holds, as far as presets care.
enum class FieldKind { lambda2, q, vorticity, speed, udist, other };
// From the archive field's "source" (the feature kind `tvz convert` wrote: "lambda2", "q",
// "vorticity", "speed", "udist") or, when that names none of them, from the field's name
// ("lambda2"/"l2", "q", "vorticity", "speed", "udist*"). Anything else is other.
FieldKind field_kind(std::string_view source, std::string_view name);
const char* field_kind_name(FieldKind kind);
// The preset made for a kind of field: lambda2 and q → "vortex", udist → "disturbance",
// vorticity → "vorticity", speed → "speed", other → "grey".
const char* default_preset(FieldKind kind);

// Thresholds of the statistics-placed presets, in robust standard deviations σ of the field
// (FieldStatistics::robust_stddev: winsorized at the 0.5/99.5 percentiles, so a heavy tail does
// not set its own threshold; chosen so
// that on isoturb and the built-in flows at most about 10 % of the voxels are visible; README
// "Transfer functions" lists the measured fractions).
inline constexpr double kVortexLambda2Sigmas = 1.75;  // vortex on λ2: λ2 < −k σ
inline constexpr double kVortexQSigmas = 1.5;        // vortex on Q: Q > k σ
inline constexpr double kDisturbanceSigmas = 2.0;    // disturbance: |u′| > k σ
inline constexpr double kVorticitySigmas = 1.75;     // vorticity: |ω| > mean + k σ
inline constexpr double kSpeedSigmas = 2.0;          // speed: |u| > mean + k σ

// A preset placed with a field's statistics (field_statistics over the steps shown):
//   "vortex"       vortex cores in green, the strongest darkest and most opaque: on λ2 where
//                  λ2 < −kVortexLambda2Sigmas σ, on Q where Q > kVortexQSigmas σ; the rest clear
//   "disturbance"  u′ (udist): red where u′ > kDisturbanceSigmas σ, blue where u′ < −that
//   "vorticity"    |ω|: yellow to orange where |ω| > mean + kVorticitySigmas σ
//   "speed"        |u|: light to deep blue where |u| > mean + kSpeedSigmas σ
//   "grey", "transparent"  as preset(), over [stats.min, stats.max]; fit any field
// `kind` is the field's (field_kind); a preset used on a field it does not fit is placed as on
// the field it was made for (vortex as on λ2, disturbance about 0, vorticity and speed above the
// mean) and `warning` says so, naming `field`; empty when the preset fits. σ is
// stats.robust_stddev. Statistics with σ = 0 or no voxels give a fully transparent vortex, disturbance, vorticity or speed preset.
// Errors: bad_argument for an unknown name or non-finite statistics.
struct PlacedPreset {
  TransferFunction tf;
  std::string warning;
};
Result<PlacedPreset> place_preset(std::string_view name, FieldKind kind, const FieldStatistics& stats, std::string_view field);

// Fraction of `n` values at which `tf` has opacity > 0 (the voxels a preset leaves visible);
// 0 for n = 0. Non-finite values count as not visible.
double visible_fraction(const TransferFunction& tf, const float* values, size_t n);

// tvz's own TF JSON (README "Transfer functions"): an object with exactly one key,
//   {"points": [{"value": v, "rgba": [r, g, b, a]}, ...]}
// values in the field's physical units, sorted (equal values make a step), linear RGB and
// opacity in [0, 1], at least one point. ParaView colour-map JSON ("Export color map" / preset
// files): a list of maps (the first is used) or one map with "RGBPoints": [x, r, g, b, ...]
// (sRGB, decoded to linear) and optionally "Points": [x, opacity, midpoint, sharpness, ...]
// (midpoint and sharpness ignored: linear between the points). Without "Points" the opacity is
// ParaView's default for volumes, a ramp from 0 at the first x to 1 at the last.
// `path` names the file in messages; a file of the wrong shape is a syntax error naming the file,
// the key and the expected shape. Errors: io, syntax, bad_argument (colours outside [0, 1]).
enum class TfFileFormat { tvz, paraview };
struct TfFile {
  TransferFunction tf;
  TfFileFormat format = TfFileFormat::tvz;
  std::string name;        // ParaView: the map's "Name", if any
  double lo = 0, hi = 0;   // the file's own range: its first and last control point
};
Result<TfFile> read_transfer_function_file(const std::string& path);
// read_transfer_function_file(path).tf: the file's own values, never rescaled.
Result<TransferFunction> load_transfer_function(const std::string& path);
Status save_transfer_function(const std::string& path, const TransferFunction& tf);
// The tvz TF JSON object of `tf` ({"points": [...]}, what save_transfer_function writes); every
// value and colour reads back bit for bit (doubles as the shortest exact decimal, floats widened).
nlohmann::json transfer_function_json(const TransferFunction& tf);
// Parses a tvz TF JSON object or a ParaView colour map already held as JSON (a state file's
// "tf" key, a file's contents), with read_transfer_function_file's rules; `where` prefixes every
// message (a file name, "F.json: key \"fields[0].tf\""). Untrusted input: every access checked.
// Errors: syntax (wrong shape), bad_argument (colours outside [0, 1]).
Result<TfFile> parse_transfer_function_json(const nlohmann::json& j, const std::string& where);
// Writes `tf` as a ParaView colour map (one map in a list: "Name", "ColorSpace": "RGB",
// "RGBPoints" with sRGB-encoded colours, "Points" with opacity, midpoint 0.5, sharpness 0), which
// ParaView's "Import" and read_transfer_function_file read back (colours up to the 8-bit-free
// sRGB round trip). Errors: io.
Status save_paraview_colormap(const std::string& path, const TransferFunction& tf, const std::string& name);

// `tf` with its control points mapped linearly from [from_lo, from_hi] onto [to_lo, to_hi] (how
// ParaView applies a preset to a field's range). A degenerate source range maps every point to
// to_lo. Errors: bad_argument for non-finite ranges or to_hi < to_lo.
Result<TransferFunction> rescale(const TransferFunction& tf, double from_lo, double from_hi, double to_lo, double to_hi);

}  // namespace tvz::render
