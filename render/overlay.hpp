#pragma once
// What `tvz render --legend --label --axes` draws on its frames, and what the viewer can draw
// on its screenshots: a colour legend per field (the transfer function's colour and opacity over
// its value window, tick values, the field's name and units), a step and time label, and the
// box outline with the axes x streamwise, y wall-normal, z spanwise, projected with the render
// camera. GL-free: it draws into CPU images, the linear premultiplied float RGBA the ray casters
// produce (formats::ImageRGBA, then written as PNG or EXR) or 8-bit sRGB RGBA as a window
// readback gives. Text uses a built-in 5×9 bitmap font (printable ASCII and the few non-ASCII
// characters field units use: ² ³ ¹ ⁻ ° µ · ′ Δ λ ν ρ σ τ ω), scaled by whole image pixels so
// glyphs stay sharp; lines are anti-aliased (coverage from the distance to the segment).
//
// Placement keeps off the volume as far as it can: the label in the top-left corner, the legends
// stacked in the bottom-right corner (the first field on top), both a small margin from the edge;
// sizes follow the image's smaller side (overlay_style), readable from 256² to 2048² and beyond.
// Colours follow the background: light ink with a dark halo on dark or transparent backgrounds,
// dark ink with a light halo on light ones, so text stays readable over the volume too.
//
// Everything a caller passes (names, units, label text) is untrusted: any bytes are accepted,
// invalid UTF-8 and characters the font lacks are drawn as '?', and drawing is clipped to the
// image, so nothing is ever written outside it.
#include <array>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "core/status.hpp"
#include "formats/image.hpp"
#include "render/raycast.hpp"
#include "render/transfer_function.hpp"

namespace tvz::render {

// ---------------------------------------------------------------------------------------------
// Font: 5 columns × 9 rows per glyph, rows 0..6 above the baseline (capitals and digits fill
// them), rows 7..8 descenders (g, j, p, q, y, comma, µ, ρ); one blank column between glyphs.
inline constexpr int kGlyphColumns = 5;
inline constexpr int kGlyphRows = 9;
inline constexpr int kGlyphAscent = 7;
inline constexpr int kGlyphAdvance = 6;

// Rows of the glyph for a code point, row 0 at the top, bit 4 the leftmost column. A code point
// the font lacks gives the glyph of '?'; the space is all zero.
std::array<uint8_t, kGlyphRows> glyph_rows(char32_t code_point);
// True when the font has a glyph of its own for the code point.
bool has_glyph(char32_t code_point);
// Code points of UTF-8 text; each byte of an invalid or overlong sequence gives U+FFFD.
std::u32string decode_utf8(std::string_view text);
// Width and height in image pixels of `text` drawn at `scale` (image pixels per font pixel;
// text beyond 4096 characters is cut, as no image is that wide):
// characters × 6 − 1 columns, 9 rows (descenders included), times scale; 0 × 0 for empty text.
std::array<int, 2> text_size(std::string_view text, int scale);

// ---------------------------------------------------------------------------------------------
// Style

struct OverlayStyle {
  int scale = 1;                                  // image pixels per font pixel, ≥ 1
  std::array<float, 3> ink{0.92f, 0.92f, 0.92f};  // linear RGB of text, frames and the box outline
  std::array<float, 3> halo{0.0f, 0.0f, 0.0f};    // linear RGB of the outline around ink and of the legend's backing
  float halo_alpha = 0.6f;                        // its opacity
};
// The style for a width × height image over a background (linear RGB; `opaque` false for a
// transparent PNG or an EXR, which are composited later over something unknown: drawn as on
// black). scale = max(1, round(min(width, height) / 340)): 1 up to 509 px, 2 at 720 px,
// 3 at 1080, 6 at 2048. Ink is light over a background of relative luminance < 0.18 (linear;
// sRGB grey 0.46), dark over a lighter one; the halo is the opposite.
OverlayStyle overlay_style(int width, int height, const std::array<float, 3>& background_linear, bool opaque);

// ---------------------------------------------------------------------------------------------
// Numbers and text

// Ticks of an axis over [lo, hi] at "nice" steps (1, 2 or 5 × 10^k; Heckbert, Graphics Gems
// 1990), about `count` (≥ 2) of them: the window widened to whole steps, lo ≤ window_lo and
// window_hi ≥ hi, and the tick values from window_lo to window_hi. hi ≤ lo or a non-finite
// bound gives a window around lo (±10 % of |lo|, ±1 at 0; [0, 1] when not finite).
struct NiceTicks {
  double window_lo = 0, window_hi = 1, step = 1;
  std::vector<double> values;
};
NiceTicks nice_ticks(double lo, double hi, int count);
// Labels for ticks `step` apart: fixed point with as many decimals as the step's last
// significant digit needs (step 0.05: 0.15; step 0.25: 0.75; step 10: -120) while that digit's
// place is ≥ 0.001 and every |value| < 10^5, otherwise compact scientific notation with the same
// digits (1.5e-4, -2.5e7); zero (and anything within step · 10^-6 of it) is "0", never "-0".
std::vector<std::string> format_ticks(const std::vector<double>& values, double step);
// The label of step `step` (0-based) of a series with `times` (the archive's time values):
// "step 12/23  t = 0.35", the last index after the slash. Decimals: the fewest (0..6) that
// write every time of the series exactly, so the label does not jitter from frame to frame;
// series that need more, or times of magnitude ≥ 10^7, use 6 significant digits. A step outside
// `times` gives "step S" alone.
std::string step_label(size_t step, const std::vector<double>& times);

// ---------------------------------------------------------------------------------------------
// Projection

// Continuous image position (x right, y down, in pixels; the centre of pixel (i, j) is
// (i + 0.5, j + 0.5)) of world point p under `cam`, the inverse of camera_ray: the ray through
// pixel (i, j) passes through points that project to (i + 0.5, j + 0.5). nullopt for a point on
// or behind the eye's plane (perspective) or a camera that fails validate_camera.
std::optional<std::array<double, 2>> project_point(const Camera& cam, const std::array<double, 3>& p);

// ---------------------------------------------------------------------------------------------
// Layout

struct PixelRect {  // half-open [x0, x1) × [y0, y1), image pixels
  int x0 = 0, y0 = 0, x1 = 0, y1 = 0;
  bool empty() const { return x1 <= x0 || y1 <= y0; }
  bool contains(int x, int y) const { return x >= x0 && x < x1 && y >= y0 && y < y1; }
};

// One field's legend: its name, its units ("" when the archive has none) and its transfer
// function. The window is the span of the TF's control points, where it changes (constant
// beyond); a TF with a single point or all points at one value uses [lo, hi], the field's range.
struct LegendField {
  std::string name, units;
  TransferFunction tf;
  double lo = 0, hi = 1;
};

// Where a legend goes. Its colour strip shows the TF's colour at full strength, column x showing
// value_at(x); the opacity graph above it (an ink rule between them, a frame around both, a
// backing in the halo colour) is filled with that colour from its bottom up to opacity · graph
// height (opacity 0 at the bottom row's lower edge, 1 at the top). Tick marks under the strip,
// their labels under them, the title ("name [units]") above the graph.
struct LegendLayout {
  PixelRect box;           // everything the legend may draw, its halo included
  PixelRect graph, strip;  // the opacity graph and the colour strip (same columns)
  double v0 = 0, v1 = 1;   // values at strip.x0 and strip.x1 (the nice-tick window)
  std::vector<double> ticks;
  std::vector<std::string> tick_labels;
  std::vector<int> tick_x;  // column of each tick mark
  std::string title;
  int title_x = 0, title_y = 0;  // top-left of the title's first glyph cell
  // Value shown by column x of the strip: v0 + (x + 0.5 − strip.x0) / strip width · (v1 − v0).
  double value_at(int x) const;
};
// Layouts of `fields` legends in a width × height image, stacked in the bottom-right corner, the
// first field on top, their strips in the same columns. Bars are a quarter of the width, within
// 40..150 font pixels (less where the image is narrower); ticks as many as fit without their
// labels touching (2..7; where not even two fit, only the end ticks are labelled).
std::vector<LegendLayout> legend_layout(int width, int height, const std::vector<LegendField>& fields,
                                        const OverlayStyle& style);

// ---------------------------------------------------------------------------------------------
// Drawing

struct OverlayRequest {
  std::vector<LegendField> legend;  // empty: no legend
  std::string label;                // empty: no label (step_label makes the usual one)
  bool axes = false;                // box outline and axes
  Camera camera;                    // the render camera; width × height must be the image's (axes only)
  std::array<double, 3> box_lo{0, 0, 0}, box_hi{1, 1, 1};  // the volume's world box (axes only)
  std::array<std::string, 3> axis_names{"x streamwise", "y wall-normal", "z spanwise"};
};
// What each part drew: the bounding rectangles of the pixels it changed, clipped to the image
// (empty where a part was not asked for or fell outside the image).
struct OverlayRegions {
  PixelRect label, axes;
  std::vector<PixelRect> legend;  // one per legend field
};

// Draws the requested parts over `img` ("over" compositing in linear premultiplied RGBA: where
// ink covers a pixel fully the pixel becomes the ink colour with alpha 1). A request with no
// part leaves the image untouched, bit for bit. The box outline: the 12 edges, those behind the
// box (both faces back-facing) at 45 % opacity; the axes: the three edges from box_lo in red (x),
// green (y) and blue (z), with arrowheads and their names beyond the far ends.
// Errors: bad_argument for an image whose pixel count is not width × height × 4, for axes with a
// camera that fails validate_camera or is not the image's size, or non-finite box corners.
Result<OverlayRegions> draw_overlay(formats::ImageRGBA& img, const OverlayRequest& request, const OverlayStyle& style);
// The same into 8-bit RGBA, sRGB-encoded colour with straight (not premultiplied) alpha, row 0
// at the top, `rgba.size()` = width × height × 4 (else bad_argument).
Result<OverlayRegions> draw_overlay_rgba8(std::span<uint8_t> rgba, int width, int height, const OverlayRequest& request,
                                          const OverlayStyle& style);
// Text with its halo; (x, y) is the top-left corner of the first glyph cell. Returns the pixels
// changed (clipped to the image). The image must hold width × height × 4 floats (else nothing is
// drawn and the rectangle is empty).
PixelRect draw_text(formats::ImageRGBA& img, int x, int y, std::string_view text, const OverlayStyle& style);

}  // namespace tvz::render
