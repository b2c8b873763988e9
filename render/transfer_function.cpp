#include "render/transfer_function.hpp"

#include <algorithm>
#include <charconv>
#include <cstdlib>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

namespace tvz::render {

namespace {
// "1 sigma", "1.5 sigma": thresholds in messages.
std::string format_sigmas(double k) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g sigma", k);
  return buf;
}
}  // namespace

Result<TransferFunction> TransferFunction::make(std::vector<TfPoint> points) {
  if (points.empty()) return Error{ErrorCode::bad_argument, "a transfer function needs at least one point"};
  for (const auto& p : points) {
    if (!std::isfinite(p.value)) return Error{ErrorCode::bad_argument, "transfer function point value is not finite"};
    for (float c : p.rgba)
      if (!(c >= 0.0f && c <= 1.0f))
        return Error{ErrorCode::bad_argument, "transfer function colour/opacity outside [0, 1] at value " + std::to_string(p.value)};
  }
  for (size_t i = 1; i < points.size(); ++i)
    if (points[i].value < points[i - 1].value)
      return Error{ErrorCode::bad_argument, "transfer function points must be sorted by value (point " + std::to_string(i) + ")"};
  TransferFunction tf;
  tf.points_ = std::move(points);
  return tf;
}

std::array<float, 4> TransferFunction::operator()(double v) const {
  if (points_.empty()) return {0, 0, 0, 0};
  if (!(v > points_.front().value)) return points_.front().rgba;
  if (!(v < points_.back().value)) return points_.back().rgba;
  const auto it = std::upper_bound(points_.begin(), points_.end(), v, [](double x, const TfPoint& p) { return x < p.value; });
  const TfPoint& b = *it;
  const TfPoint& a = *(it - 1);
  const double t = b.value > a.value ? (v - a.value) / (b.value - a.value) : 1.0;
  std::array<float, 4> out;
  for (int c = 0; c < 4; ++c) out[c] = static_cast<float>(a.rgba[c] + t * (b.rgba[c] - a.rgba[c]));
  return out;
}

bool TransferFunction::transparent_on(double lo, double hi) const {
  // Piecewise linear: opacity is 0 on [lo, hi] iff it is 0 at lo, hi and every point inside.
  if ((*this)(lo)[3] > 0 || (*this)(hi)[3] > 0) return false;
  for (const auto& p : points_)
    if (p.value > lo && p.value < hi && p.rgba[3] > 0) return false;
  return true;
}

Result<TransferFunction> preset(std::string_view name, double lo, double hi) {
  if (!(hi >= lo)) return Error{ErrorCode::bad_argument, "preset range must have lo <= hi"};
  std::vector<TfPoint> p;
  if (name == "vortex") {
    // Opaque green for the strongest λ2 < 0, fading to transparent just below λ2 = 0 (thesis
    // fig. 5.1); a range without negative values has no vortex and is fully transparent.
    if (lo >= 0) {
      p = {{lo, {0.2f, 0.9f, 0.2f, 0.0f}}, {hi, {0.2f, 0.9f, 0.2f, 0.0f}}};
    } else {
      const double zero = std::min(0.0, hi), strong = lo + 0.25 * (zero - lo);
      const double fade = std::max(strong, zero - 0.02 * (zero - lo));
      p = {{lo, {0.05f, 0.55f, 0.1f, 0.9f}}, {strong, {0.1f, 0.8f, 0.15f, 0.6f}}, {fade, {0.2f, 0.9f, 0.2f, 0.0f}},
           {std::max(fade, hi), {0.2f, 0.9f, 0.2f, 0.0f}}};
    }
  } else if (name == "disturbance") {
    const double m = std::max(std::abs(lo), std::abs(hi));
    p = {{-m, {0.1f, 0.2f, 0.9f, 0.8f}}, {-0.15 * m, {0.3f, 0.4f, 0.9f, 0.0f}}, {0.15 * m, {0.9f, 0.3f, 0.2f, 0.0f}},
         {m, {0.9f, 0.1f, 0.05f, 0.8f}}};
  } else if (name == "grey") {
    p = {{lo, {0, 0, 0, 0}}, {hi, {1, 1, 1, 0.8f}}};
  } else if (name == "transparent") {
    p = {{lo, {0, 0, 0, 0}}, {hi, {0, 0, 0, 0}}};
  } else {
    return Error{ErrorCode::bad_argument, "unknown transfer function preset \"" + std::string(name) + "\", expected " + preset_names()};
  }
  return TransferFunction::make(std::move(p));
}

std::string preset_names() { return "vortex, disturbance, vorticity, speed, grey, transparent"; }

bool is_preset_name(std::string_view name) {
  for (const char* n : {"vortex", "disturbance", "vorticity", "speed", "grey", "transparent"})
    if (name == n) return true;
  return false;
}

std::string preset_help() {
  return "vortex (green cores: lambda2 < -" + format_sigmas(kVortexLambda2Sigmas) + ", or Q > " + format_sigmas(kVortexQSigmas) +
         " on q), disturbance (udist: blue u' < -" + format_sigmas(kDisturbanceSigmas) + ", red u' > " + format_sigmas(kDisturbanceSigmas) +
         "), vorticity (|omega| > mean + " + format_sigmas(kVorticitySigmas) + "), speed (|u| > mean + " + format_sigmas(kSpeedSigmas) +
         "), grey (a ramp over the field's range), transparent; sigma is the field's standard deviation, and a preset used on a "
         "field it is not made for warns";
}

FieldKind field_kind(std::string_view source, std::string_view name) {
  auto kind_of = [](std::string_view s) {
    if (s == "lambda2" || s == "l2") return FieldKind::lambda2;
    if (s == "q") return FieldKind::q;
    if (s == "vorticity") return FieldKind::vorticity;
    if (s == "speed") return FieldKind::speed;
    if (s.substr(0, 5) == "udist") return FieldKind::udist;
    return FieldKind::other;
  };
  const FieldKind k = kind_of(source);
  return k != FieldKind::other ? k : kind_of(name);
}

const char* field_kind_name(FieldKind kind) {
  switch (kind) {
    case FieldKind::lambda2: return "lambda2";
    case FieldKind::q: return "q";
    case FieldKind::vorticity: return "vorticity";
    case FieldKind::speed: return "speed";
    case FieldKind::udist: return "udist";
    case FieldKind::other: break;
  }
  return "other";
}

const char* default_preset(FieldKind kind) {
  switch (kind) {
    case FieldKind::lambda2:
    case FieldKind::q: return "vortex";
    case FieldKind::vorticity: return "vorticity";
    case FieldKind::speed: return "speed";
    case FieldKind::udist: return "disturbance";
    case FieldKind::other: break;
  }
  return "grey";
}

Result<PlacedPreset> place_preset(std::string_view name, FieldKind kind, const FieldStatistics& st, std::string_view field) {
  if (!is_preset_name(name))
    return Error{ErrorCode::bad_argument, "unknown transfer function preset \"" + std::string(name) + "\", expected " + preset_names()};
  if (!std::isfinite(st.min) || !std::isfinite(st.max) || !std::isfinite(st.mean) || !std::isfinite(st.stddev) ||
      !std::isfinite(st.robust_stddev) || st.min > st.max)
    return Error{ErrorCode::bad_argument, "preset " + std::string(name) + " on field \"" + std::string(field) + "\": statistics are not finite"};
  PlacedPreset out;
  if (name == "grey" || name == "transparent") {
    auto tf = preset(name, st.min, st.max);
    if (!tf) return tf.error();
    out.tf = std::move(tf).value();
    return out;
  }
  const std::string f(field);
  auto misfit = [&](const std::string& fits, const std::string& placed) {
    out.warning = "preset " + std::string(name) + " is made for " + fits + "; field \"" + f + "\" holds " +
                  (kind == FieldKind::other ? std::string("an unknown quantity") : std::string(field_kind_name(kind))) +
                  ", so it is placed " + placed;
  };
  // The robust spread: a heavy tail (λ2's strongest cores) must not set its own threshold.
  const double s = st.robust_stddev;
  std::vector<TfPoint> p;
  using C = std::array<float, 4>;
  // Each feature preset is transparent up to its threshold t and ramps to nearly opaque over
  // the next 1.5 σ (half opaque after 0.5 σ), so the strongest features read darkest while the
  // fringe stays faint.
  auto above = [&](double t, C a, C b, C c) { p = {{t, a}, {t + 0.5 * s, b}, {t + 1.5 * s, c}}; };
  auto below = [&](double t, C a, C b, C c) { p = {{t - 1.5 * s, c}, {t - 0.5 * s, b}, {t, a}}; };
  if (name == "vortex") {
    const C faint{0.2f, 0.9f, 0.2f, 0.0f}, mid{0.1f, 0.8f, 0.15f, 0.5f}, core{0.05f, 0.55f, 0.1f, 0.9f};
    if (kind == FieldKind::q) {
      above(kVortexQSigmas * s, faint, mid, core);
    } else {
      if (kind != FieldKind::lambda2)
        misfit("lambda2 (cores where lambda2 < -" + format_sigmas(kVortexLambda2Sigmas) + ") and q (Q > " + format_sigmas(kVortexQSigmas) + ")",
               "as on lambda2 (visible below -" + format_sigmas(kVortexLambda2Sigmas) + ")");
      below(-kVortexLambda2Sigmas * s, faint, mid, core);
    }
  } else if (name == "disturbance") {
    if (kind != FieldKind::udist)
      misfit("udist (u' = u - <u>: |u'| > " + format_sigmas(kDisturbanceSigmas) + ")", "about 0 (visible where |value| > " + format_sigmas(kDisturbanceSigmas) + ")");
    const double t = kDisturbanceSigmas * s;
    p = {{-t - 2 * s, {0.1f, 0.2f, 0.9f, 0.8f}}, {-t, {0.3f, 0.4f, 0.9f, 0.0f}}, {t, {0.9f, 0.3f, 0.2f, 0.0f}}, {t + 2 * s, {0.9f, 0.1f, 0.05f, 0.8f}}};
  } else {
    const bool vort = name == "vorticity";
    const FieldKind fits = vort ? FieldKind::vorticity : FieldKind::speed;
    const double k = vort ? kVorticitySigmas : kSpeedSigmas;
    if (kind != fits)
      misfit(std::string(field_kind_name(fits)) + " (visible where it exceeds mean + " + format_sigmas(k) + ")",
             "above the mean (visible where value > mean + " + format_sigmas(k) + ")");
    const double t = st.mean + k * s;
    if (vort)
      above(t, {1.0f, 0.85f, 0.3f, 0.0f}, {1.0f, 0.6f, 0.15f, 0.5f}, {0.9f, 0.25f, 0.05f, 0.9f});
    else
      above(t, {0.6f, 0.8f, 1.0f, 0.0f}, {0.3f, 0.5f, 0.95f, 0.5f}, {0.05f, 0.15f, 0.8f, 0.9f});
  }
  if (!(s > 0) || st.voxels <= 0) p = {{st.min, {0, 0, 0, 0}}, {st.max, {0, 0, 0, 0}}};  // no spread: nothing stands out
  auto tf = TransferFunction::make(std::move(p));
  if (!tf) return tf.error();
  out.tf = std::move(tf).value();
  return out;
}

double visible_fraction(const TransferFunction& tf, const float* values, size_t n) {
  if (n == 0) return 0;
  size_t visible = 0;
  for (size_t i = 0; i < n; ++i)
    if (std::isfinite(values[i]) && tf(values[i])[3] > 0) ++visible;
  return static_cast<double>(visible) / static_cast<double>(n);
}

Result<TransferFunction> rescale(const TransferFunction& tf, double from_lo, double from_hi, double to_lo, double to_hi) {
  if (!std::isfinite(from_lo) || !std::isfinite(from_hi) || !std::isfinite(to_lo) || !std::isfinite(to_hi) || to_hi < to_lo)
    return Error{ErrorCode::bad_argument, "rescale needs finite ranges with to_lo <= to_hi"};
  std::vector<TfPoint> pts = tf.points();
  const double width = from_hi - from_lo;
  for (auto& q : pts) q.value = width != 0 ? to_lo + (q.value - from_lo) / width * (to_hi - to_lo) : to_lo;
  if (width < 0) std::reverse(pts.begin(), pts.end());
  return TransferFunction::make(std::move(pts));
}

namespace {
// Messages for a file of the wrong shape: the file, the key, what was expected.
Error shape_error(const std::string& path, const std::string& key, const std::string& expected) {
  return Error{ErrorCode::syntax, path + ": key \"" + key + "\" must be " + expected};
}
constexpr const char* kTvzShape = "{\"points\": [{\"value\": v, \"rgba\": [r, g, b, a]}, ...]}";
constexpr const char* kParaViewShape = "[{\"Name\": ..., \"RGBPoints\": [x, r, g, b, ...], \"Points\": [x, a, 0.5, 0, ...]}]";

double sRGB_to_linear(double v) { return v <= 0.04045 ? v / 12.92 : std::pow((v + 0.055) / 1.055, 2.4); }

// A flat array of finite numbers in groups of `group`, at least one group.
Result<std::vector<double>> number_groups(const std::string& path, const nlohmann::json& m, const char* key, size_t group,
                                          const std::string& what) {
  const auto& v = m.at(key);
  const std::string expected = "a flat array of numbers, " + what;
  if (!v.is_array() || v.empty() || v.size() % group != 0) return shape_error(path, key, expected);
  std::vector<double> out;
  for (size_t i = 0; i < v.size(); ++i) {
    if (!v[i].is_number()) return shape_error(path, key + std::string("[") + std::to_string(i) + "]", "a number (" + what + ")");
    out.push_back(v[i].get<double>());
    if (!std::isfinite(out.back())) return shape_error(path, key + std::string("[") + std::to_string(i) + "]", "a finite number");
  }
  return out;
}

Result<TfFile> read_tvz(const std::string& path, const nlohmann::json& j) {
  for (const auto& item : j.items())
    if (item.key() != "points")
      return Error{ErrorCode::syntax, path + ": unknown key \"" + item.key() + "\" in a tvz transfer function (expected " + kTvzShape + ")"};
  const auto& pts = j.at("points");
  if (!pts.is_array() || pts.empty()) return shape_error(path, "points", std::string("a non-empty array of points, as in ") + kTvzShape);
  TfFile out;
  std::vector<TfPoint> points;
  for (size_t i = 0; i < pts.size(); ++i) {
    const std::string key = "points[" + std::to_string(i) + "]";
    const auto& p = pts[i];
    if (!p.is_object()) return shape_error(path, key, "an object {\"value\": v, \"rgba\": [r, g, b, a]}");
    for (const auto& item : p.items())
      if (item.key() != "value" && item.key() != "rgba")
        return Error{ErrorCode::syntax, path + ": unknown key \"" + item.key() + "\" in " + key + " (expected \"value\" and \"rgba\")"};
    if (!p.contains("value") || !p.at("value").is_number()) return shape_error(path, key + ".value", "a number (the field's value)");
    if (!p.contains("rgba") || !p.at("rgba").is_array() || p.at("rgba").size() != 4)
      return shape_error(path, key + ".rgba", "an array of 4 numbers [r, g, b, a] in [0, 1]");
    TfPoint t;
    t.value = p.at("value").get<double>();
    for (size_t c = 0; c < 4; ++c) {
      const auto& x = p.at("rgba")[c];
      if (!x.is_number()) return shape_error(path, key + ".rgba[" + std::to_string(c) + "]", "a number in [0, 1]");
      t.rgba[c] = x.get<float>();
    }
    points.push_back(t);
  }
  auto tf = TransferFunction::make(std::move(points));
  if (!tf) return Error{tf.error().code, path + ": " + tf.error().message};
  out.tf = std::move(tf).value();
  out.lo = out.tf.points().front().value;
  out.hi = out.tf.points().back().value;
  return out;
}

Result<TfFile> read_paraview(const std::string& path, const nlohmann::json& j) {
  if (j.is_array() && j.empty()) return Error{ErrorCode::syntax, path + ": an empty list, expected a ParaView colour map " + kParaViewShape};
  const nlohmann::json& m = j.is_array() ? j[0] : j;
  const std::string where = j.is_array() ? "[0]" : "the top level";
  if (!m.is_object())
    return Error{ErrorCode::syntax, path + ": " + where + " is not an object; expected tvz " + kTvzShape + " or ParaView " + kParaViewShape};
  if (!m.contains("RGBPoints"))
    return Error{ErrorCode::syntax, path + ": neither tvz \"points\" nor ParaView \"RGBPoints\"; expected tvz " + kTvzShape +
                                        " or ParaView " + kParaViewShape};
  auto rgb = number_groups(path, m, "RGBPoints", 4, "x, r, g, b quadruples");
  if (!rgb) return rgb.error();
  std::vector<std::pair<double, double>> opacity;
  if (m.contains("Points")) {
    auto op = number_groups(path, m, "Points", 4, "x, opacity, midpoint, sharpness quadruples");
    if (!op) return op.error();
    for (size_t i = 0; i < op->size(); i += 4) opacity.emplace_back((*op)[i], (*op)[i + 1]);
    for (size_t i = 1; i < opacity.size(); ++i)
      if (opacity[i].first < opacity[i - 1].first) return shape_error(path, "Points", "sorted by x (point " + std::to_string(i) + ")");
  }
  TfFile out;
  out.format = TfFileFormat::paraview;
  if (m.contains("Name") && m.at("Name").is_string()) out.name = m.at("Name").get<std::string>();
  std::vector<TfPoint> colour;
  for (size_t i = 0; i < rgb->size(); i += 4)
    colour.push_back({(*rgb)[i], {static_cast<float>((*rgb)[i + 1]), static_cast<float>((*rgb)[i + 2]), static_cast<float>((*rgb)[i + 3]), 1.0f}});
  auto c = TransferFunction::make(colour);
  if (!c) return Error{c.error().code, path + ": \"RGBPoints\": " + c.error().message};
  const double x0 = c->points().front().value, x1 = c->points().back().value;
  // Without opacity points ParaView's volume default applies: a ramp over the map's range.
  if (opacity.empty()) opacity = {{x0, 0.0}, {x1, 1.0}};
  auto alpha = TransferFunction::make([&] {
    std::vector<TfPoint> a;
    for (const auto& [x, o] : opacity) a.push_back({x, {0, 0, 0, static_cast<float>(o)}});
    return a;
  }());
  if (!alpha) return Error{alpha.error().code, path + ": \"Points\": " + alpha.error().message};
  // Merge the colour and opacity control points so both are exact at their own positions.
  std::vector<double> xs;
  for (const auto& p : c->points()) xs.push_back(p.value);
  for (const auto& o : opacity) xs.push_back(o.first);
  std::sort(xs.begin(), xs.end());
  xs.erase(std::unique(xs.begin(), xs.end()), xs.end());
  std::vector<TfPoint> pts;
  for (double x : xs) {
    auto v = (*c)(x);
    // ParaView's colours are sRGB-encoded; tvz works in linear RGB.
    for (int k = 0; k < 3; ++k) v[k] = static_cast<float>(sRGB_to_linear(v[k]));
    v[3] = (*alpha)(x)[3];
    pts.push_back({x, v});
  }
  auto tf = TransferFunction::make(std::move(pts));
  if (!tf) return Error{tf.error().code, path + ": " + tf.error().message};
  out.tf = std::move(tf).value();
  out.lo = out.tf.points().front().value;
  out.hi = out.tf.points().back().value;
  return out;
}
}  // namespace

Result<TfFile> parse_transfer_function_json(const nlohmann::json& j, const std::string& path) {
  try {
    if (j.is_object() && j.contains("points")) return read_tvz(path, j);
    if (j.is_object() || j.is_array()) return read_paraview(path, j);
    return Error{ErrorCode::syntax, path + ": expected tvz " + std::string(kTvzShape) + " or ParaView " + kParaViewShape};
  } catch (const nlohmann::json::exception& e) {
    // Every access above is checked first; this is a last line against a missed case.
    return Error{ErrorCode::syntax, path + ": " + e.what()};
  }
}

Result<TfFile> read_transfer_function_file(const std::string& path) {
  std::ifstream in(path);
  if (!in) return Error{ErrorCode::io, path + ": cannot open transfer function"};
  std::stringstream ss;
  ss << in.rdbuf();
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(ss.str());
  } catch (const nlohmann::json::parse_error& e) {
    return Error{ErrorCode::syntax, path + ": invalid JSON at byte " + std::to_string(e.byte)};
  } catch (const nlohmann::json::exception& e) {
    // A number too large for a double throws out_of_range, not parse_error.
    return Error{ErrorCode::syntax, path + ": invalid JSON: " + e.what()};
  }
  return parse_transfer_function_json(j, path);
}

Result<TransferFunction> load_transfer_function(const std::string& path) {
  auto f = read_transfer_function_file(path);
  if (!f) return f.error();
  return std::move(f->tf);
}

nlohmann::json transfer_function_json(const TransferFunction& tf) {
  nlohmann::json j;
  j["points"] = nlohmann::json::array();
  // Each colour as the double of its shortest float decimal ("0.05", not 0.05000000074505806):
  // it reads back as the same float and stays legible.
  auto legible = [](float v) {
    char buf[32];
    const auto r = std::to_chars(buf, buf + sizeof buf, v);
    return std::strtod(std::string(buf, r.ptr).c_str(), nullptr);
  };
  for (const auto& p : tf.points()) {
    nlohmann::json rgba = nlohmann::json::array();
    for (float c : p.rgba) rgba.push_back(legible(c));
    j["points"].push_back({{"value", p.value}, {"rgba", rgba}});
  }
  return j;
}

Status save_transfer_function(const std::string& path, const TransferFunction& tf) {
  std::ofstream out(path);
  out << transfer_function_json(tf).dump(1) << "\n";
  if (!out) return {ErrorCode::io, path + ": cannot write"};
  return {};
}

Status save_paraview_colormap(const std::string& path, const TransferFunction& tf, const std::string& name) {
  // ParaView's colours are sRGB-encoded; tvz's are linear (read_paraview decodes them again).
  auto encode = [](double v) { return v <= 0.0031308 ? 12.92 * v : 1.055 * std::pow(v, 1.0 / 2.4) - 0.055; };
  nlohmann::json rgb = nlohmann::json::array(), opacity = nlohmann::json::array();
  for (const auto& p : tf.points()) {
    rgb.push_back(p.value);
    for (int c = 0; c < 3; ++c) rgb.push_back(std::clamp(encode(p.rgba[static_cast<size_t>(c)]), 0.0, 1.0));
    for (double v : {p.value, static_cast<double>(p.rgba[3]), 0.5, 0.0}) opacity.push_back(v);
  }
  nlohmann::json map = {{"Name", name}, {"ColorSpace", "RGB"}, {"RGBPoints", rgb}, {"Points", opacity}};
  std::ofstream out(path);
  out << nlohmann::json::array({map}).dump(1) << "\n";
  if (!out) return {ErrorCode::io, path + ": cannot write"};
  return {};
}

}  // namespace tvz::render
