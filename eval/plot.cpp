#include "eval/plot.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>

namespace tvz::eval {

namespace {

// Colour-blind-safe qualitative palette (Okabe–Ito, then Tol's muted colours for series 9–12).
constexpr const char* kColours[] = {"#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9",
                                    "#000000", "#F0E442", "#882255", "#44AA99", "#999933", "#332288"};

std::string fmt(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.1f", v);
  return buf;
}

bool usable(const std::array<double, 2>& p, bool log_x, bool log_y) {
  return std::isfinite(p[0]) && std::isfinite(p[1]) && (!log_x || p[0] > 0) && (!log_y || p[1] > 0);
}

struct Axis {
  double lo = 0, hi = 1;
  bool log = false;
  double map(double v) const {  // to [0, 1]
    const double a = log ? std::log10(v) : v, l = log ? std::log10(lo) : lo, h = log ? std::log10(hi) : hi;
    return h > l ? (a - l) / (h - l) : 0.5;
  }
};

Axis make_axis(double lo, double hi, bool log) {
  Axis ax;
  ax.log = log;
  if (!(lo <= hi)) {
    lo = log ? 1 : 0;
    hi = log ? 10 : 1;
  }
  if (log) {
    if (lo == hi) {
      lo /= 2;
      hi *= 2;
    }
    ax.lo = std::pow(10.0, std::floor(std::log10(lo) * 8) / 8);
    ax.hi = std::pow(10.0, std::ceil(std::log10(hi) * 8) / 8);
  } else {
    if (lo == hi) {
      const double d = lo == 0 ? 1 : std::abs(lo) * 0.1;
      lo -= d;
      hi += d;
    }
    const double pad = (hi - lo) * 0.05;
    ax.lo = lo - pad;
    ax.hi = hi + pad;
    if (lo >= 0 && ax.lo < 0) ax.lo = 0;  // non-negative data keeps its zero
  }
  return ax;
}

}  // namespace

// Axis labels short and exact: integers as integers ("50000", not printf's "5e+04"), very large or
// small values as a compact exponent ("2e5", "1e-5", "2.5e-4").
std::string tick_label(double v) {
  char buf[32];
  if (v == 0) return "0";
  const double a = std::abs(v);
  if (a >= 1e6 || a < 1e-3) {
    std::snprintf(buf, sizeof buf, "%.2g", v);
    std::string s = buf;
    const size_t e = s.find('e');
    if (e == std::string::npos) return s;
    std::string mant = s.substr(0, e), ex = s.substr(e + 1);
    const bool neg = !ex.empty() && ex[0] == '-';
    if (!ex.empty() && (ex[0] == '+' || ex[0] == '-')) ex.erase(0, 1);
    while (ex.size() > 1 && ex[0] == '0') ex.erase(0, 1);
    return mant + "e" + (neg ? "-" : "") + ex;
  }
  if (a >= 1 && v == std::round(v)) {
    std::snprintf(buf, sizeof buf, "%.0f", v);
    return buf;
  }
  std::snprintf(buf, sizeof buf, "%.4g", v);
  return buf;
}

std::string xml_escape(const std::string& text) {
  std::string out;
  for (char c : text) {
    switch (c) {
      case '&': out += "&amp;"; break;
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '"': out += "&quot;"; break;
      case '\'': out += "&apos;"; break;
      default: out += c;
    }
  }
  return out;
}

std::vector<double> plot_ticks(double lo, double hi, bool log_axis) {
  std::vector<double> t;
  if (!(lo < hi) || !std::isfinite(lo) || !std::isfinite(hi)) return t;
  if (log_axis) {
    if (lo <= 0) return t;
    const int d0 = static_cast<int>(std::floor(std::log10(lo))), d1 = static_cast<int>(std::ceil(std::log10(hi)));
    const bool fine = d1 - d0 < 3;
    for (int d = d0; d <= d1; ++d)
      for (double m : fine ? std::vector<double>{1, 2, 5} : std::vector<double>{1}) {
        const double v = m * std::pow(10.0, d);
        if (v >= lo * (1 - 1e-9) && v <= hi * (1 + 1e-9)) t.push_back(v);
      }
    return t;
  }
  const double raw = (hi - lo) / 6;
  const double mag = std::pow(10.0, std::floor(std::log10(raw)));
  double step = mag;
  for (double m : {1.0, 2.0, 5.0, 10.0})
    if (m * mag >= raw) {
      step = m * mag;
      break;
    }
  for (double v = std::ceil(lo / step) * step; v <= hi + step * 1e-9; v += step) t.push_back(std::abs(v) < step * 1e-9 ? 0.0 : v);
  return t;
}

std::string plot_svg(const Plot& p) {
  const double W = p.width, H = p.height;
  const double left = 78, right = 170, top = 36, bottom = 52;
  const double pw = W - left - right, ph = H - top - bottom;
  double xlo = std::numeric_limits<double>::infinity(), xhi = -xlo, ylo = xlo, yhi = -xlo;
  size_t shown = 0;
  for (const auto& s : p.series)
    for (const auto& pt : s.points)
      if (usable(pt, p.log_x, p.log_y)) {
        xlo = std::min(xlo, pt[0]), xhi = std::max(xhi, pt[0]);
        ylo = std::min(ylo, pt[1]), yhi = std::max(yhi, pt[1]);
        ++shown;
      }
  const Axis ax = make_axis(xlo, xhi, p.log_x), ay = make_axis(ylo, yhi, p.log_y);
  const auto X = [&](double v) { return left + ax.map(v) * pw; };
  const auto Y = [&](double v) { return top + (1 - ay.map(v)) * ph; };

  std::string s;
  s += "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"" + fmt(W) + "\" height=\"" + fmt(H) + "\" viewBox=\"0 0 " + fmt(W) + " " +
       fmt(H) + "\" font-family=\"sans-serif\" font-size=\"12\">\n";
  s += "<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n";
  s += "<text x=\"" + fmt(left + pw / 2) + "\" y=\"20\" text-anchor=\"middle\" font-size=\"14\">" + xml_escape(p.title) + "</text>\n";
  // Grid and ticks.
  for (double t : plot_ticks(ax.lo, ax.hi, ax.log)) {
    const double x = X(t);
    s += "<line x1=\"" + fmt(x) + "\" y1=\"" + fmt(top) + "\" x2=\"" + fmt(x) + "\" y2=\"" + fmt(top + ph) + "\" stroke=\"#e4e4e4\"/>\n";
    s += "<text x=\"" + fmt(x) + "\" y=\"" + fmt(top + ph + 16) + "\" text-anchor=\"middle\">" + tick_label(t) + "</text>\n";
  }
  for (double t : plot_ticks(ay.lo, ay.hi, ay.log)) {
    const double y = Y(t);
    s += "<line x1=\"" + fmt(left) + "\" y1=\"" + fmt(y) + "\" x2=\"" + fmt(left + pw) + "\" y2=\"" + fmt(y) + "\" stroke=\"#e4e4e4\"/>\n";
    s += "<text x=\"" + fmt(left - 6) + "\" y=\"" + fmt(y + 4) + "\" text-anchor=\"end\">" + tick_label(t) + "</text>\n";
  }
  s += "<rect x=\"" + fmt(left) + "\" y=\"" + fmt(top) + "\" width=\"" + fmt(pw) + "\" height=\"" + fmt(ph) +
       "\" fill=\"none\" stroke=\"#444\"/>\n";
  s += "<text x=\"" + fmt(left + pw / 2) + "\" y=\"" + fmt(H - 12) + "\" text-anchor=\"middle\">" + xml_escape(p.x_label) +
       (p.log_x ? " (log)" : "") + "</text>\n";
  s += "<text transform=\"translate(16," + fmt(top + ph / 2) + ") rotate(-90)\" text-anchor=\"middle\">" + xml_escape(p.y_label) +
       (p.log_y ? " (log)" : "") + "</text>\n";
  if (shown == 0)
    s += "<text x=\"" + fmt(left + pw / 2) + "\" y=\"" + fmt(top + ph / 2) + "\" text-anchor=\"middle\" fill=\"#888\">no data</text>\n";

  // Pareto front: a dashed staircase under the series, rings on its points.
  std::vector<std::array<double, 2>> front;
  for (const auto& pt : p.pareto)
    if (usable(pt, p.log_x, p.log_y)) front.push_back(pt);
  std::sort(front.begin(), front.end());
  if (!front.empty()) {
    std::string d;
    for (size_t i = 0; i < front.size(); ++i) {
      d += (i ? " L" : "M") + fmt(X(front[i][0])) + "," + fmt(Y(front[i][1]));
      if (i + 1 < front.size()) d += " L" + fmt(X(front[i + 1][0])) + "," + fmt(Y(front[i][1]));
    }
    s += "<path d=\"" + d + "\" fill=\"none\" stroke=\"#999\" stroke-width=\"1.5\" stroke-dasharray=\"5,4\"/>\n";
    for (const auto& pt : front)
      s += "<circle cx=\"" + fmt(X(pt[0])) + "\" cy=\"" + fmt(Y(pt[1])) + "\" r=\"7\" fill=\"none\" stroke=\"#999\" stroke-width=\"1.5\"/>\n";
  }

  for (size_t si = 0; si < p.series.size(); ++si) {
    const auto& ser = p.series[si];
    const char* colour = kColours[si % (sizeof kColours / sizeof kColours[0])];
    std::string d;
    size_t n = 0;
    for (const auto& pt : ser.points)
      if (usable(pt, p.log_x, p.log_y)) d += (n++ ? " L" : "M") + fmt(X(pt[0])) + "," + fmt(Y(pt[1]));
    if (ser.line && n > 1) s += "<path d=\"" + d + "\" fill=\"none\" stroke=\"" + std::string(colour) + "\" stroke-width=\"1.8\"/>\n";
    for (size_t i = 0; i < ser.points.size(); ++i) {
      const auto& pt = ser.points[i];
      if (!usable(pt, p.log_x, p.log_y)) continue;
      s += "<circle cx=\"" + fmt(X(pt[0])) + "\" cy=\"" + fmt(Y(pt[1])) + "\" r=\"3.5\" fill=\"" + std::string(colour) + "\"/>\n";
      if (i < ser.labels.size() && !ser.labels[i].empty())
        s += "<text x=\"" + fmt(X(pt[0]) + 6) + "\" y=\"" + fmt(Y(pt[1]) - 6) + "\" font-size=\"10\" fill=\"" + std::string(colour) + "\">" +
             xml_escape(ser.labels[i]) + "</text>\n";
    }
    // Legend entry.
    const double ly = top + 10 + 18 * static_cast<double>(si);
    s += "<rect x=\"" + fmt(left + pw + 14) + "\" y=\"" + fmt(ly - 5) + "\" width=\"14\" height=\"3\" fill=\"" + std::string(colour) + "\"/>\n";
    s += "<text x=\"" + fmt(left + pw + 34) + "\" y=\"" + fmt(ly) + "\">" + xml_escape(ser.name) + "</text>\n";
  }
  if (!front.empty()) {
    const double ly = top + 10 + 18 * static_cast<double>(p.series.size());
    s += "<circle cx=\"" + fmt(left + pw + 21) + "\" cy=\"" + fmt(ly - 4) + "\" r=\"6\" fill=\"none\" stroke=\"#999\" stroke-width=\"1.5\"/>\n";
    s += "<text x=\"" + fmt(left + pw + 34) + "\" y=\"" + fmt(ly) + "\">Pareto front</text>\n";
  }
  s += "</svg>\n";
  return s;
}

}  // namespace tvz::eval
