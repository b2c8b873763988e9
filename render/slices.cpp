#include "render/slices.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <sstream>

namespace tvz::render {

Status validate_slices(const Slices& s) {
  static const char* names[3] = {"x", "y", "z"};
  for (int a = 0; a < 3; ++a) {
    const double p = s.plane[static_cast<size_t>(a)].position;
    if (!(p >= 0 && p <= 1))
      return Error{ErrorCode::bad_argument, std::string("slice ") + names[a] + ": position must lie in [0, 1] across the box"};
  }
  if (!(s.opacity >= 0 && s.opacity <= 1)) return Error{ErrorCode::bad_argument, "slice opacity must lie in [0, 1]"};
  return {};
}

Result<Slices> parse_slices(const std::string& text) {
  Slices s;
  if (text.empty() || text == "none") return s;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    const auto eq = item.find('=');
    const std::string key = eq == std::string::npos ? item : item.substr(0, eq);
    const std::string val = eq == std::string::npos ? "" : item.substr(eq + 1);
    char* end = nullptr;
    const double v = val.empty() ? std::nan("") : std::strtod(val.c_str(), &end);
    const bool number = !val.empty() && end && *end == '\0' && std::isfinite(v);
    if (key == "x" || key == "y" || key == "z") {
      if (!number || v < 0 || v > 1)
        return Error{ErrorCode::bad_argument, "slice \"" + item + "\": expected " + key + "=POS with POS in [0, 1] across the box"};
      auto& p = s.plane[static_cast<size_t>(key[0] - 'x')];
      p.on = true;
      p.position = v;
    } else if (key == "opacity") {
      if (!number || v < 0 || v > 1) return Error{ErrorCode::bad_argument, "slice \"" + item + "\": expected opacity=A with A in [0, 1]"};
      s.opacity = v;
    } else {
      return Error{ErrorCode::bad_argument, "slice \"" + item + "\": expected x=POS, y=POS, z=POS (POS in [0, 1]) or opacity=A"};
    }
  }
  return s;
}

std::string format_slices(const Slices& s) {
  std::string out;
  char buf[64];
  for (int a = 0; a < 3; ++a) {
    const auto& p = s.plane[static_cast<size_t>(a)];
    if (!p.on) continue;
    std::snprintf(buf, sizeof buf, "%s%c=%.17g", out.empty() ? "" : ",", static_cast<char>('x' + a), p.position);
    out += buf;
  }
  if (out.empty()) return "none";
  if (s.opacity < 1) {
    std::snprintf(buf, sizeof buf, ",opacity=%.17g", s.opacity);
    out += buf;
  }
  return out;
}

SliceCrossings slice_crossings(const Slices& s, const std::array<double, 3>& ov, const std::array<double, 3>& dv,
                               const std::array<double, 3>& top, double t_near, double t_far) {
  SliceCrossings c;
  for (int a = 0; a < 3; ++a) {
    const auto& p = s.plane[static_cast<size_t>(a)];
    if (!p.on || dv[static_cast<size_t>(a)] == 0) continue;
    const double coord = p.position * top[static_cast<size_t>(a)];
    const double t = (coord - ov[static_cast<size_t>(a)]) / dv[static_cast<size_t>(a)];
    if (!(t >= t_near && t <= t_far)) continue;
    const auto i = static_cast<size_t>(c.count++);
    c.t[i] = t;
    c.axis[i] = a;
    c.coord[i] = coord;
  }
  // At most three: insertion sort by distance.
  for (int i = 1; i < c.count; ++i)
    for (int j = i; j > 0 && c.t[static_cast<size_t>(j)] < c.t[static_cast<size_t>(j - 1)]; --j) {
      std::swap(c.t[static_cast<size_t>(j)], c.t[static_cast<size_t>(j - 1)]);
      std::swap(c.axis[static_cast<size_t>(j)], c.axis[static_cast<size_t>(j - 1)]);
      std::swap(c.coord[static_cast<size_t>(j)], c.coord[static_cast<size_t>(j - 1)]);
    }
  return c;
}

std::vector<int64_t> slice_blocks(const Slices& s, const std::array<int64_t, 3>& dims, int block_size) {
  std::vector<int64_t> out;
  if (block_size < 1 || dims[0] < 1 || dims[1] < 1 || dims[2] < 1) return out;
  const int64_t B = block_size;
  const std::array<int64_t, 3> g{(dims[0] + B - 1) / B, (dims[1] + B - 1) / B, (dims[2] + B - 1) / B};
  std::vector<bool> mark(static_cast<size_t>(g[0] * g[1] * g[2]), false);
  for (int a = 0; a < 3; ++a) {
    const auto& p = s.plane[static_cast<size_t>(a)];
    if (!p.on) continue;
    const double c = p.position * static_cast<double>(dims[static_cast<size_t>(a)] - 1);
    const int64_t lo = std::clamp<int64_t>(static_cast<int64_t>(std::floor(c - 1)) / B, 0, g[static_cast<size_t>(a)] - 1);
    const int64_t hi = std::clamp<int64_t>(static_cast<int64_t>(std::ceil(c + 1)) / B, 0, g[static_cast<size_t>(a)] - 1);
    for (int64_t z = 0; z < g[2]; ++z)
      for (int64_t y = 0; y < g[1]; ++y)
        for (int64_t x = 0; x < g[0]; ++x) {
          const int64_t k = a == 0 ? x : a == 1 ? y : z;
          if (k >= lo && k <= hi) mark[static_cast<size_t>(x + g[0] * (y + g[1] * z))] = true;
        }
  }
  for (size_t i = 0; i < mark.size(); ++i)
    if (mark[i]) out.push_back(static_cast<int64_t>(i));
  return out;
}

}  // namespace tvz::render
