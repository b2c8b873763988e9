#pragma once
// Plots tvz eval draws itself, as SVG text (no Python, no plotting library at run time): x–y
// charts with linear or logarithmic axes, several series with markers and lines, point labels,
// and a marked Pareto front.
#include <array>
#include <string>
#include <vector>

namespace tvz::eval {

struct PlotSeries {
  std::string name;
  std::vector<std::array<double, 2>> points;  // drawn in the given order
  std::vector<std::string> labels;             // optional, one per point (e.g. "1e-3r")
  bool line = true;                            // join the points
};

struct Plot {
  std::string title, x_label, y_label;
  bool log_x = false, log_y = false;
  std::vector<PlotSeries> series;
  // Points (in plot coordinates) on a Pareto front, drawn as a dashed staircase with rings.
  std::vector<std::array<double, 2>> pareto;
  int width = 640, height = 420;
};

// The plot as a standalone SVG document. Points with a non-finite coordinate, or a coordinate
// ≤ 0 on a logarithmic axis, are left out (and a series with none left draws only its legend
// entry); an empty plot draws its frame and says "no data". Text is XML-escaped.
std::string plot_svg(const Plot& plot);

// "Nice" tick positions covering [lo, hi]: 1-2-5 steps on a linear axis, decades (with 2 and 5
// between them when the axis spans fewer than three decades) on a logarithmic one.
std::vector<double> plot_ticks(double lo, double hi, bool log_axis);

// A tick's label: integers as integers ("50000"), |v| ≥ 1e6 or < 1e-3 with a compact exponent
// ("2e6", "1e-5"), else up to four significant digits.
std::string tick_label(double v);

// XML text escaping (&, <, >, ", ').
std::string xml_escape(const std::string& text);

}  // namespace tvz::eval
