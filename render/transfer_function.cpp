#include "render/transfer_function.hpp"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

namespace tvz::render {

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

std::string preset_names() { return "vortex, disturbance, grey, transparent"; }

Result<TransferFunction> load_transfer_function(const std::string& path) {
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
  try {
    std::vector<TfPoint> pts;
    if (j.is_object() && j.contains("points")) {
      for (const auto& p : j.at("points")) {
        TfPoint t;
        t.value = p.at("value").get<double>();
        const auto& c = p.at("rgba");
        if (!c.is_array() || c.size() != 4) return Error{ErrorCode::syntax, path + ": \"rgba\" must hold 4 numbers"};
        for (int k = 0; k < 4; ++k) t.rgba[k] = c.at(k).get<float>();
        pts.push_back(t);
      }
    } else {
      // ParaView: [ { "Name": ..., "RGBPoints": [...], "Points": [...] } ] or the object alone.
      const nlohmann::json& m = j.is_array() ? j.at(0) : j;
      if (!m.is_object() || !m.contains("RGBPoints"))
        return Error{ErrorCode::syntax, path + ": neither tvz \"points\" nor ParaView \"RGBPoints\""};
      const auto& rgb = m.at("RGBPoints");
      if (!rgb.is_array() || rgb.size() < 4 || rgb.size() % 4 != 0)
        return Error{ErrorCode::syntax, path + ": \"RGBPoints\" must hold x, r, g, b quadruples"};
      std::vector<std::pair<double, double>> opacity;
      if (m.contains("Points")) {
        const auto& op = m.at("Points");
        if (!op.is_array() || op.size() % 4 != 0) return Error{ErrorCode::syntax, path + ": \"Points\" must hold x, a, mid, sharp quadruples"};
        for (size_t i = 0; i < op.size(); i += 4) opacity.emplace_back(op.at(i).get<double>(), op.at(i + 1).get<double>());
      }
      auto alpha_at = [&](double x) {
        if (opacity.empty()) return 1.0;
        if (x <= opacity.front().first) return opacity.front().second;
        if (x >= opacity.back().first) return opacity.back().second;
        for (size_t i = 1; i < opacity.size(); ++i)
          if (x <= opacity[i].first) {
            const double t = (x - opacity[i - 1].first) / std::max(1e-300, opacity[i].first - opacity[i - 1].first);
            return opacity[i - 1].second + t * (opacity[i].second - opacity[i - 1].second);
          }
        return opacity.back().second;
      };
      // Merge the colour and opacity control points so both are exact at their own positions.
      std::vector<double> xs;
      for (size_t i = 0; i < rgb.size(); i += 4) xs.push_back(rgb.at(i).get<double>());
      for (const auto& o : opacity) xs.push_back(o.first);
      std::sort(xs.begin(), xs.end());
      xs.erase(std::unique(xs.begin(), xs.end()), xs.end());
      std::vector<TfPoint> colour;
      for (size_t i = 0; i < rgb.size(); i += 4)
        colour.push_back({rgb.at(i).get<double>(), {rgb.at(i + 1).get<float>(), rgb.at(i + 2).get<float>(), rgb.at(i + 3).get<float>(), 1.0f}});
      auto c = TransferFunction::make(colour);
      if (!c) return Error{c.error().code, path + ": " + c.error().message};
      for (double x : xs) {
        auto v = (*c)(x);
        // ParaView's colours are sRGB-encoded; tvz works in linear RGB.
        for (int k = 0; k < 3; ++k) v[k] = v[k] <= 0.04045f ? v[k] / 12.92f : std::pow((v[k] + 0.055f) / 1.055f, 2.4f);
        v[3] = static_cast<float>(alpha_at(x));
        pts.push_back({x, v});
      }
    }
    auto tf = TransferFunction::make(std::move(pts));
    if (!tf) return Error{tf.error().code, path + ": " + tf.error().message};
    return tf;
  } catch (const nlohmann::json::exception& e) {
    return Error{ErrorCode::syntax, path + ": " + e.what()};
  }
}

Status save_transfer_function(const std::string& path, const TransferFunction& tf) {
  nlohmann::json j;
  j["points"] = nlohmann::json::array();
  for (const auto& p : tf.points()) j["points"].push_back({{"value", p.value}, {"rgba", p.rgba}});
  std::ofstream out(path);
  out << j.dump(1) << "\n";
  if (!out) return {ErrorCode::io, path + ": cannot write"};
  return {};
}

}  // namespace tvz::render
