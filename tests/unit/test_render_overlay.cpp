// The image overlay (render/overlay.hpp), pixel by pixel: the font covers printable ASCII and
// the units' characters; glyphs land exactly where their bits say, ink opaque, halo around them,
// nothing further; a request with no part leaves the image bit for bit; legend strips show the
// TF's colour at the value of each column and the opacity graph its opacity; the layout keeps to
// its corners and scales with the image; tick values and the step label are formatted as stated;
// project_point inverts camera_ray; the box outline and axes land on the projected edges, hidden
// ones fainter; 8-bit images get the same; hostile text and sizes stay inside the image.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <random>

#include "formats/image.hpp"
#include "render/overlay.hpp"

using namespace tvz;
using namespace tvz::render;

namespace {

formats::ImageRGBA make_image(int w, int h, float value = 0.0f) {
  formats::ImageRGBA img;
  img.width = w;
  img.height = h;
  img.pixels.assign(static_cast<size_t>(w) * static_cast<size_t>(h) * 4, value);
  return img;
}

const float* px(const formats::ImageRGBA& img, int x, int y) {
  return &img.pixels[(static_cast<size_t>(y) * static_cast<size_t>(img.width) + static_cast<size_t>(x)) * 4];
}

// An image with distinct content everywhere, as a rendered frame has.
formats::ImageRGBA noise_image(int w, int h, unsigned seed) {
  auto img = make_image(w, h);
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(0.0f, 1.0f);
  for (size_t i = 0; i < img.pixels.size(); i += 4) {
    const float a = u(rng);
    for (size_t c = 0; c < 3; ++c) img.pixels[i + c] = a * u(rng);
    img.pixels[i + 3] = a;
  }
  return img;
}

OverlayStyle test_style(int scale = 1) {
  OverlayStyle st;
  st.scale = scale;
  st.ink = {1.0f, 0.5f, 0.25f};
  st.halo = {0.0f, 0.0f, 0.0f};
  st.halo_alpha = 0.6f;
  return st;
}

bool glyph_bit(char32_t cp, int col, int row) {
  return (glyph_rows(cp)[static_cast<size_t>(row)] >> (4 - col)) & 1u;
}

TransferFunction rgb_ramp(double lo, double hi) {
  auto tf = TransferFunction::make(
      {{lo, {1.0f, 0.0f, 0.0f, 0.0f}}, {0.5 * (lo + hi), {0.0f, 1.0f, 0.0f, 1.0f}}, {hi, {0.0f, 0.0f, 1.0f, 0.4f}}});
  EXPECT_TRUE(tf.ok());
  return std::move(tf).value();
}

Camera front_camera(int w, int h) {
  Camera cam;
  cam.projection = Projection::orthographic;
  cam.eye = {0.5, 0.5, 5};
  cam.target = {0.5, 0.5, 0.5};
  cam.up = {0, 1, 0};
  cam.ortho_height = 1.5;
  cam.width = w;
  cam.height = h;
  return cam;
}

}  // namespace

TEST(RenderOverlayFont, CoversPrintableAsciiAndTheUnitsCharacters) {
  for (char32_t c = 32; c < 127; ++c) {
    EXPECT_TRUE(has_glyph(c)) << static_cast<int>(c);
    int bits = 0;
    for (uint8_t r : glyph_rows(c)) {
      EXPECT_EQ(r & ~0x1Fu, 0u) << "glyph " << static_cast<int>(c) << " wider than 5 columns";
      bits += std::popcount(static_cast<unsigned>(r));
    }
    if (c == U' ') {
      EXPECT_EQ(bits, 0);
    } else {
      EXPECT_GT(bits, 0) << "glyph " << static_cast<int>(c) << " is empty";
    }
  }
  for (char32_t c : std::u32string(U"²³¹⁻°µμ·′Δλνρστω")) EXPECT_TRUE(has_glyph(c)) << static_cast<uint32_t>(c);
  EXPECT_FALSE(has_glyph(U'\n'));
  EXPECT_FALSE(has_glyph(U'\uFFFD'));
  EXPECT_EQ(glyph_rows(U'\u4E00'), glyph_rows(U'?'));
  // Descenders below the baseline only where letters have them.
  EXPECT_NE(glyph_rows(U'g')[7] | glyph_rows(U'g')[8], 0);
  EXPECT_EQ(glyph_rows(U'a')[7] | glyph_rows(U'a')[8], 0);
  EXPECT_EQ(glyph_rows(U'E')[7] | glyph_rows(U'E')[8], 0);
  // Distinct shapes for characters a reader must not confuse in tick values and labels.
  const std::u32string confusable = U"0O8B1lI5S2Z-_.,e";
  for (size_t i = 0; i < confusable.size(); ++i)
    for (size_t j = i + 1; j < confusable.size(); ++j)
      EXPECT_NE(glyph_rows(confusable[i]), glyph_rows(confusable[j]))
          << static_cast<char>(confusable[i]) << static_cast<char>(confusable[j]);
}

TEST(RenderOverlayFont, DecodesUtf8AndReplacesEveryInvalidByte) {
  EXPECT_EQ(decode_utf8("m/s\xC2\xB2"), U"m/s²");
  EXPECT_EQ(decode_utf8("\xCE\xBB"
                        "2"),
            U"λ2");
  EXPECT_EQ(decode_utf8("\xF0\x9F\x98\x80"), std::u32string(1, U'\U0001F600'));
  EXPECT_EQ(decode_utf8("a\xFF"
                        "b"),
            U"a\uFFFDb");
  EXPECT_EQ(decode_utf8("\xC0\xAF"), U"\uFFFD\uFFFD");            // overlong '/'
  EXPECT_EQ(decode_utf8("\xE2\x82"), U"\uFFFD\uFFFD");            // truncated
  EXPECT_EQ(decode_utf8("\xED\xA0\x80"), U"\uFFFD\uFFFD\uFFFD");  // a surrogate
  EXPECT_EQ(decode_utf8("\xF4\x90\x80\x80").size(), 4u);          // beyond U+10FFFF
  EXPECT_EQ(decode_utf8(std::string_view("a\0b", 3)), std::u32string(U"a\0b", 3));
  const auto sz = text_size("ab\xC2\xB2", 2);
  EXPECT_EQ(sz[0], (3 * kGlyphAdvance - 1) * 2);
  EXPECT_EQ(sz[1], kGlyphRows * 2);
  EXPECT_EQ(text_size("", 3), (std::array<int, 2>{0, 0}));
}

TEST(RenderOverlayText, GlyphBitsLandExactlyWithAHaloAroundAndNothingBeyond) {
  for (int scale : {1, 3}) {
    auto img = make_image(60, 40);
    const auto st = test_style(scale);
    const int x0 = 7, y0 = 5;
    const PixelRect r = draw_text(img, x0, y0, "T4", st);
    const int radius = std::max(1, scale / 2);
    PixelRect ink_box{1 << 30, 1 << 30, -1, -1};
    for (int y = 0; y < img.height; ++y)
      for (int x = 0; x < img.width; ++x) {
        // Which font pixel (if any) covers (x, y), and how far the nearest set one is.
        bool on = false;
        double nearest = 1e9;
        for (int k = 0; k < 2; ++k) {
          const char32_t c = k == 0 ? U'T' : U'4';
          for (int row = 0; row < kGlyphRows; ++row)
            for (int col = 0; col < kGlyphColumns; ++col) {
              if (!glyph_bit(c, col, row)) continue;
              const int bx0 = x0 + (k * kGlyphAdvance + col) * scale, by0 = y0 + row * scale;
              const double cx = x + 0.5, cy = y + 0.5;
              const double dx = std::max({0.0, bx0 - cx, cx - (bx0 + scale)}),
                           dy = std::max({0.0, by0 - cy, cy - (by0 + scale)});
              nearest = std::min(nearest, std::hypot(dx, dy));
              on = on || (x >= bx0 && x < bx0 + scale && y >= by0 && y < by0 + scale);
            }
        }
        const float* p = px(img, x, y);
        if (on) {
          ink_box = {std::min(ink_box.x0, x), std::min(ink_box.y0, y), std::max(ink_box.x1, x + 1),
                     std::max(ink_box.y1, y + 1)};
          ASSERT_EQ(p[0], st.ink[0]) << scale << " " << x << "," << y;
          ASSERT_EQ(p[1], st.ink[1]);
          ASSERT_EQ(p[2], st.ink[2]);
          ASSERT_EQ(p[3], 1.0f);
        } else if (nearest <= radius - 0.5) {
          // Fully inside the halo: black at the halo's opacity over transparent black.
          ASSERT_FLOAT_EQ(p[3], st.halo_alpha) << scale << " " << x << "," << y;
          ASSERT_EQ(p[0], 0.0f);
        } else if (nearest <= radius) {
          ASSERT_GT(p[3], 0.0f) << "the halo's soft edge";
          ASSERT_LE(p[3], st.halo_alpha);
        } else if (nearest >= radius + 0.5) {
          ASSERT_EQ(p[3], 0.0f) << "pixel " << x << "," << y << " beyond the halo was touched";
        }
      }
    EXPECT_EQ(ink_box.x0, x0 + (glyph_bit(U'T', 0, 0) ? 0 : scale));  // T's bar starts in column 0
    EXPECT_EQ(r.x0, ink_box.x0 - radius);
    EXPECT_EQ(r.y0, ink_box.y0 - radius);
    EXPECT_EQ(r.x1, ink_box.x1 + radius);
    EXPECT_EQ(r.y1, ink_box.y1 + radius);
  }
}

TEST(RenderOverlay, NothingRequestedLeavesTheImageBitForBit) {
  auto img = noise_image(97, 61, 3);
  const auto before = img.pixels;
  OverlayRequest rq;  // no legend, no label, no axes
  const auto r = draw_overlay(img, rq, test_style(2));
  ASSERT_TRUE(r.ok()) << r.error().message;
  EXPECT_EQ(std::memcmp(before.data(), img.pixels.data(), before.size() * sizeof(float)), 0);
  EXPECT_TRUE(r->label.empty());
  EXPECT_TRUE(r->axes.empty());
  EXPECT_TRUE(r->legend.empty());
  // Even with a camera of another size: axes off means the camera is not looked at.
  rq.camera.width = 5;
  EXPECT_TRUE(draw_overlay(img, rq, test_style()).ok());
  std::vector<uint8_t> bytes(97 * 61 * 4);
  for (size_t i = 0; i < bytes.size(); ++i) bytes[i] = static_cast<uint8_t>(i * 37);
  const auto bytes_before = bytes;
  ASSERT_TRUE(draw_overlay_rgba8(bytes, 97, 61, OverlayRequest{}, test_style()).ok());
  EXPECT_EQ(bytes, bytes_before);
}

TEST(RenderOverlay, LabelIsDrawnTopLeftAndChangesOnlyItsRegion) {
  auto img = noise_image(320, 200, 5);
  const auto before = img;
  OverlayRequest rq;
  rq.label = "step 12/23  t = 0.35";
  const auto st = test_style();
  const auto r = draw_overlay(img, rq, st);
  ASSERT_TRUE(r.ok());
  // The first glyph's top-left pixel that is set: 's' has no bit in row 0 or 1; its row 2 starts at column 1.
  ASSERT_TRUE(glyph_bit(U's', 1, 2));
  const float* p = px(img, 4 + 1, 4 + 2);
  EXPECT_EQ(p[0], st.ink[0]);
  EXPECT_EQ(p[3], 1.0f);
  const auto sz = text_size(rq.label, 1);
  EXPECT_LE(r->label.x1, 4 + sz[0] + 1);
  EXPECT_LE(r->label.y1, 4 + sz[1] + 1);
  EXPECT_GE(r->label.x0, 0);
  for (int y = 0; y < img.height; ++y)
    for (int x = 0; x < img.width; ++x)
      if (!r->label.contains(x, y)) {
        for (int c = 0; c < 4; ++c) ASSERT_EQ(px(img, x, y)[c], px(before, x, y)[c]) << x << "," << y;
      }
}

TEST(RenderOverlay, LegendStripShowsTheTfColourAtEachColumnsValueAndTheGraphItsOpacity) {
  for (int scale : {1, 2, 4}) {
    const int w = 420 * scale / 2 + 200, h = 300;
    auto img = noise_image(w, h, 7);
    OverlayRequest rq;
    rq.legend.push_back({"udist", "m/s", rgb_ramp(-0.8, -0.3), -1, 1});
    const auto st = test_style(scale);
    const auto r = draw_overlay(img, rq, st);
    ASSERT_TRUE(r.ok());
    const auto L = legend_layout(w, h, rq.legend, st);
    ASSERT_EQ(L.size(), 1u);
    const auto& l = L[0];
    EXPECT_LE(l.v0, -0.8);
    EXPECT_GE(l.v1, -0.3);
    EXPECT_EQ(l.title, "udist [m/s]");
    ASSERT_GE(l.ticks.size(), 2u);
    EXPECT_EQ(l.ticks.front(), l.v0);
    EXPECT_NEAR(l.ticks.back(), l.v1, 1e-12);
    const auto& tf = rq.legend[0].tf;
    const int gh = l.graph.y1 - l.graph.y0;
    for (int x = l.strip.x0; x < l.strip.x1; ++x) {
      const auto c = tf(l.value_at(x));
      for (int y = l.strip.y0; y < l.strip.y1; ++y) {
        const float* p = px(img, x, y);
        ASSERT_EQ(p[0], c[0]) << "scale " << scale << " column " << x;
        ASSERT_EQ(p[1], c[1]);
        ASSERT_EQ(p[2], c[2]);
        ASSERT_EQ(p[3], 1.0f);
      }
      // Fully covered rows from the bottom: floor(opacity · height).
      int full = 0;
      for (int y = l.graph.y1 - 1; y >= l.graph.y0; --y) {
        const float* p = px(img, x, y);
        if (p[0] == c[0] && p[1] == c[1] && p[2] == c[2] && p[3] == 1.0f)
          ++full;
        else
          break;
      }
      const double level = static_cast<double>(c[3]) * gh;
      ASSERT_EQ(full, static_cast<int>(std::floor(level)))
          << "scale " << scale << " column " << x << " opacity " << c[3];
    }
    // The value at the columns: the ramp's green peak (opacity 1) at the middle value.
    const double mid = -0.55;
    const int xm = l.strip.x0 + static_cast<int>((mid - l.v0) / (l.v1 - l.v0) * (l.strip.x1 - l.strip.x0));
    EXPECT_GT(px(img, xm, l.strip.y0)[1], 0.95f);
    EXPECT_LT(px(img, xm, l.strip.y0)[0], 0.05f);
    // Tick marks in ink under the strip.
    for (int tx : l.tick_x) EXPECT_EQ(px(img, tx, l.strip.y1 + std::max(1, scale / 2))[0], st.ink[0]) << tx;
    // Everything changed lies in the reported region, which lies in the layout's box.
    ASSERT_EQ(r->legend.size(), 1u);
    const auto& reg = r->legend[0];
    EXPECT_GE(reg.x0, l.box.x0);
    EXPECT_LE(reg.x1, l.box.x1);
    EXPECT_GE(reg.y0, l.box.y0);
    EXPECT_LE(reg.y1, l.box.y1);
    const auto before = noise_image(w, h, 7);
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x)
        if (!reg.contains(x, y)) {
          for (int c = 0; c < 4; ++c) ASSERT_EQ(px(img, x, y)[c], px(before, x, y)[c]);
        }
  }
}

TEST(RenderOverlay, LegendsStackInTheBottomRightCornerAndScaleWithTheImage) {
  std::vector<LegendField> fields{{"lambda2", "", rgb_ramp(-30, 0), -30, 10},
                                  {"udist", "m/s", rgb_ramp(-0.2, 0.2), -1, 1}};
  int previous_height = 0;
  for (int side : {256, 512, 1024, 2048}) {
    const auto st = overlay_style(side, side, {0, 0, 0}, true);
    const auto L = legend_layout(side, side, fields, st);
    ASSERT_EQ(L.size(), 2u);
    for (const auto& l : L) {
      EXPECT_GE(l.box.x0, 0) << side;
      EXPECT_LE(l.box.x1, side) << side;
      EXPECT_LE(l.box.y1, side) << side;
      EXPECT_GE(l.box.x0, side / 2) << "legend beyond the right half at " << side;
      EXPECT_GE(l.box.y0, side / 2) << "legend beyond the bottom half at " << side;
      EXPECT_GE(l.strip.x1 - l.strip.x0, 40 * st.scale);
      EXPECT_GE(l.ticks.size(), 3u) << "at least three labelled ticks at " << side;
      for (const auto& t : l.tick_labels) EXPECT_FALSE(t.empty()) << side;
    }
    EXPECT_EQ(L[0].strip.x0, L[1].strip.x0);
    EXPECT_LE(L[0].box.y1, L[1].box.y0 + 2 * std::max(1, st.scale / 2)) << "the legends overlap at " << side;
    EXPECT_EQ(L[0].title, "lambda2");
    const int height = L[1].box.y1 - L[0].box.y0;
    EXPECT_GT(height, previous_height);
    EXPECT_LT(height, side * 0.4) << side;
    previous_height = height;
  }
  // A narrow image: the bar shrinks, only end ticks may be labelled, nothing leaves the image.
  const auto st = overlay_style(64, 48, {0, 0, 0}, true);
  for (const auto& l : legend_layout(64, 48, fields, st)) {
    EXPECT_GE(l.strip.x1 - l.strip.x0, 8);
    EXPECT_FALSE(l.tick_labels.front().empty());
  }
  auto small = make_image(64, 48);
  OverlayRequest rq;
  rq.legend = fields;
  EXPECT_TRUE(draw_overlay(small, rq, st).ok());
}

TEST(RenderOverlay, StyleFollowsTheBackgroundAndTheImageSize) {
  const auto dark = overlay_style(640, 360, {0, 0, 0}, true);
  EXPECT_GT(dark.ink[0], 0.8f);
  EXPECT_LT(dark.halo[0], 0.1f);
  const auto white = overlay_style(640, 360, {1, 1, 1}, true);
  EXPECT_LT(white.ink[0], 0.1f);
  EXPECT_GT(white.halo[0], 0.9f);
  const auto grey = overlay_style(640, 360, {0.214f, 0.214f, 0.214f}, true);  // sRGB 0.5
  EXPECT_LT(grey.ink[0], 0.1f);
  const auto transparent = overlay_style(640, 360, {1, 1, 1}, false);
  EXPECT_GT(transparent.ink[0], 0.8f);
  EXPECT_EQ(overlay_style(256, 256, {0, 0, 0}, true).scale, 1);
  EXPECT_EQ(overlay_style(1280, 720, {0, 0, 0}, true).scale, 2);
  EXPECT_EQ(overlay_style(1920, 1080, {0, 0, 0}, true).scale, 3);
  EXPECT_EQ(overlay_style(2048, 2048, {0, 0, 0}, true).scale, 6);
  EXPECT_EQ(overlay_style(1, 1, {0, 0, 0}, true).scale, 1);
}

TEST(RenderOverlayNumbers, NiceTicksCoverTheRangeAtNiceSteps) {
  auto t = nice_ticks(0.13, 0.87, 5);
  EXPECT_DOUBLE_EQ(t.step, 0.2);
  EXPECT_DOUBLE_EQ(t.window_lo, 0.0);
  EXPECT_DOUBLE_EQ(t.window_hi, 1.0);
  EXPECT_EQ(t.values.size(), 6u);
  t = nice_ticks(-21.6, 6.38, 5);
  EXPECT_DOUBLE_EQ(t.step, 10);
  EXPECT_EQ(t.values, (std::vector<double>{-30, -20, -10, 0, 10}));
  t = nice_ticks(3, 3, 4);
  EXPECT_LT(t.window_lo, 3);
  EXPECT_GT(t.window_hi, 3);
  t = nice_ticks(std::nan(""), 1, 4);
  EXPECT_EQ(t.window_lo, 0);
  EXPECT_EQ(t.window_hi, 1);
  t = nice_ticks(-1e308, 1e308, 5);
  EXPECT_EQ(t.values.size(), 2u);
  t = nice_ticks(1e15, 1e15 + 1, 5);
  EXPECT_LE(t.values.size(), 10u);
  EXPECT_LE(t.window_lo, 1e15);
  for (int n = 2; n <= 7; ++n) {
    t = nice_ticks(-0.73, 0.41, n);
    EXPECT_LE(t.window_lo, -0.73);
    EXPECT_GE(t.window_hi, 0.41);
    EXPECT_LE(t.values.size(), static_cast<size_t>(n + 3));
    for (double v : t.values) {
      const double k = v / t.step;
      EXPECT_NEAR(k, std::round(k), 1e-6) << v;
    }
  }
}

TEST(RenderOverlayNumbers, TickLabelsUseTheDecimalsTheStepNeeds) {
  EXPECT_EQ(format_ticks({0, 0.05, 0.1}, 0.05), (std::vector<std::string>{"0", "0.05", "0.10"}));
  EXPECT_EQ(format_ticks({-30, -20, -10, 0, 10}, 10), (std::vector<std::string>{"-30", "-20", "-10", "0", "10"}));
  EXPECT_EQ(format_ticks({-0.0, 1e-18}, 0.5), (std::vector<std::string>{"0", "0"}));
  EXPECT_EQ(format_ticks({0, 5e-5, 1e-4, 1.5e-4}, 5e-5), (std::vector<std::string>{"0", "5e-5", "1.0e-4", "1.5e-4"}));
  EXPECT_EQ(format_ticks({1e6, 2e6}, 1e6), (std::vector<std::string>{"1e6", "2e6"}));
  EXPECT_EQ(format_ticks({-2.5e7, 5e7}, 2.5e7)[0], "-2.5e7");
  EXPECT_EQ(format_ticks({0.001, 0.002}, 0.001), (std::vector<std::string>{"0.001", "0.002"}));
  EXPECT_EQ(format_ticks({0.5, 0.75}, 0.25), (std::vector<std::string>{"0.50", "0.75"}));
}

TEST(RenderOverlayNumbers, StepLabelNamesTheStepTheLastIndexAndTheTime) {
  EXPECT_EQ(step_label(2, {0, 0.25, 0.5, 0.75}), "step 2/3  t = 0.50");
  EXPECT_EQ(step_label(1, {0, 1, 2}), "step 1/2  t = 1");
  EXPECT_EQ(step_label(2, {0.1, 0.2, 0.1 + 0.2}), "step 2/2  t = 0.3");
  EXPECT_EQ(step_label(0, {1.0 / 3, 2.0 / 3}), "step 0/1  t = 0.333333");
  EXPECT_EQ(step_label(0, {-0.0, 1}), "step 0/1  t = 0");
  EXPECT_EQ(step_label(0, {3e9}), "step 0/0  t = 3e+09");
  EXPECT_EQ(step_label(5, {0, 1}), "step 5");
}

TEST(RenderOverlayProjection, ProjectPointInvertsCameraRay) {
  for (const auto projection : {Projection::perspective, Projection::orthographic}) {
    Camera cam;
    cam.projection = projection;
    cam.eye = {3, 2, 7};
    cam.target = {0.4, 0.1, -0.3};
    cam.up = {0.1, 1, 0};
    cam.fov_y_degrees = 40;
    cam.ortho_height = 2.5;
    cam.width = 160;
    cam.height = 90;
    for (int y : {0, 17, 89})
      for (int x : {0, 80, 159}) {
        const Ray ray = camera_ray(cam, x, y);
        for (double t : {0.5, 4.0, 30.0}) {
          const std::array<double, 3> p{ray.origin[0] + t * ray.dir[0], ray.origin[1] + t * ray.dir[1],
                                        ray.origin[2] + t * ray.dir[2]};
          const auto q = project_point(cam, p);
          ASSERT_TRUE(q.has_value());
          EXPECT_NEAR((*q)[0], x + 0.5, 1e-9);
          EXPECT_NEAR((*q)[1], y + 0.5, 1e-9);
        }
      }
    if (projection == Projection::perspective) {
      EXPECT_FALSE(project_point(cam, {6, 4, 14}).has_value()) << "behind the eye";
    }
  }
  Camera bad;
  bad.eye = bad.target;
  EXPECT_FALSE(project_point(bad, {0, 0, 0}).has_value());
}

TEST(RenderOverlayAxes, EdgesAndAxesLandOnTheProjectedBoxHiddenOnesFainter) {
  const int w = 200, h = 160;
  // The most opaque pixel within 2 pixels of where world point p projects: on a line of any
  // slope one of them lies within half a pixel of it.
  auto strongest = [](const formats::ImageRGBA& img, const Camera& cam, const std::array<double, 3>& p) {
    const auto q = project_point(cam, p);
    EXPECT_TRUE(q.has_value());
    const int cx = static_cast<int>((*q)[0]), cy = static_cast<int>((*q)[1]);
    const float* best = px(img, cx, cy);
    for (int y = cy - 2; y <= cy + 2; ++y)
      for (int x = cx - 2; x <= cx + 2; ++x)
        if (x >= 0 && y >= 0 && x < img.width && y < img.height && px(img, x, y)[3] > best[3]) best = px(img, x, y);
    return best;
  };
  // Orthographic, from behind (looking along +z at the z = lo face, x to the left): the box
  // [0, 1]³ is a square, x along its bottom edge (red), y up its right edge (green), both in
  // front; z points away from the eye.
  auto img = make_image(w, h);
  OverlayRequest rq;
  rq.axes = true;
  rq.camera = front_camera(w, h);
  rq.camera.eye = {0.5, 0.5, -5};
  rq.box_lo = {0, 0, 0};
  rq.box_hi = {1, 1, 1};
  const auto st = test_style();
  const auto r = draw_overlay(img, rq, st);
  ASSERT_TRUE(r.ok()) << r.error().message;
  const float* x_mid = strongest(img, rq.camera, {0.5, 0, 0});
  EXPECT_GT(x_mid[0], 0.8f) << "the x axis is red";
  EXPECT_LT(x_mid[1], 0.2f);
  EXPECT_EQ(x_mid[3], 1.0f);
  const float* y_mid = strongest(img, rq.camera, {0, 0.5, 0});
  EXPECT_GT(y_mid[1], 0.6f) << "the y axis is green";
  EXPECT_LT(y_mid[0], 0.2f);
  EXPECT_EQ(y_mid[3], 1.0f);
  const float* top = strongest(img, rq.camera, {0.5, 1, 0});  // the top edge: ink
  EXPECT_GT(top[3], 0.8f);
  EXPECT_GT(top[0], 3 * top[2]) << "the ink (1, 0.5, 0.25)";
  EXPECT_EQ(px(img, w / 2, h / 2)[3], 0.0f) << "nothing drawn inside the box's outline";
  EXPECT_FALSE(r->axes.empty());
  for (const std::array<double, 3>& corner : {std::array<double, 3>{0, 0, 0}, std::array<double, 3>{1, 1, 0}}) {
    const auto q = *project_point(rq.camera, corner);
    EXPECT_TRUE(r->axes.contains(static_cast<int>(q[0]), static_cast<int>(q[1])));
  }

  // Perspective from above, beside and upstream (as tvz render's diagonal preset): the edge
  // along x at y = lo, z = lo lies behind the box (both its faces face away) and is drawn at
  // 45 % opacity; the edge along x at y = hi, z = hi is in front. (At x = 0.3 no other edge
  // crosses the hidden one on screen.)
  auto img2 = make_image(w, h);
  Camera cam;
  cam.eye = {0.5 - 1.8, 0.5 + 2.1, 0.5 + 3.0};
  cam.target = {0.5, 0.5, 0.5};
  cam.width = w;
  cam.height = h;
  rq.camera = cam;
  ASSERT_TRUE(draw_overlay(img2, rq, st).ok());
  const float* hidden = strongest(img2, cam, {0.3, 0, 0});
  const float* shown = strongest(img2, cam, {0.5, 1, 1});
  EXPECT_GT(shown[3], 0.8f);
  EXPECT_GT(hidden[3], 0.3f);
  EXPECT_LT(hidden[3], 0.65f);
  EXPECT_GT(hidden[0], 3 * hidden[1]) << "still red";
}

TEST(RenderOverlayAxes, RefusesAMismatchedCameraOrImage) {
  auto img = make_image(40, 30);
  OverlayRequest rq;
  rq.axes = true;
  rq.camera = front_camera(41, 30);
  EXPECT_EQ(draw_overlay(img, rq, test_style()).error().code, ErrorCode::bad_argument);
  rq.camera = front_camera(40, 30);
  rq.box_hi = {1, std::numeric_limits<double>::infinity(), 1};
  EXPECT_EQ(draw_overlay(img, rq, test_style()).error().code, ErrorCode::bad_argument);
  img.pixels.pop_back();
  EXPECT_EQ(draw_overlay(img, OverlayRequest{}, test_style()).error().code, ErrorCode::bad_argument);
  std::vector<uint8_t> bytes(10);
  EXPECT_EQ(draw_overlay_rgba8(bytes, 2, 2, OverlayRequest{}, test_style()).error().code, ErrorCode::bad_argument);
  auto ok = make_image(8, 8);
  OverlayStyle zero = test_style();
  zero.scale = 0;
  OverlayRequest label;
  label.label = "x";
  EXPECT_EQ(draw_overlay(ok, label, zero).error().code, ErrorCode::bad_argument);
}

TEST(RenderOverlay, EightBitImagesGetTheSameOverlayInSrgb) {
  const int w = 120, h = 80;
  std::vector<uint8_t> bytes(static_cast<size_t>(w) * h * 4, 255);  // opaque white
  const auto st = overlay_style(w, h, {1, 1, 1}, true);
  OverlayRequest rq;
  rq.label = "t";
  const auto r = draw_overlay_rgba8(bytes, w, h, rq, st);
  ASSERT_TRUE(r.ok());
  // 't' has a bit at column 1, row 0: the label's first glyph at the margin (4, 4).
  ASSERT_TRUE(glyph_bit(U't', 1, 0));
  const uint8_t* p = &bytes[(static_cast<size_t>(4) * w + 5) * 4];
  const auto ink8 = static_cast<uint8_t>(std::lround(formats::srgb_encode(st.ink[0]) * 255.0f));
  EXPECT_EQ(p[0], ink8);
  EXPECT_EQ(p[3], 255);
  EXPECT_FALSE(r->label.empty());
  EXPECT_EQ(bytes[(static_cast<size_t>(70) * w + 100) * 4], 255) << "far from the label, untouched";
}

TEST(RenderOverlay, HostileTextAndTinyImagesStayInside) {
  std::string huge(100000, 'W');
  huge += "\xFF\xC0\n\t";
  for (int side : {0, 1, 3, 17}) {
    auto img = make_image(side, side, 0.25f);
    OverlayRequest rq;
    rq.label = huge;
    rq.legend.push_back({huge, huge, rgb_ramp(0, 1), 0, 1});
    const auto r = draw_overlay(img, rq, overlay_style(side, side, {0, 0, 0}, true));
    ASSERT_TRUE(r.ok());
    EXPECT_EQ(img.pixels.size(), static_cast<size_t>(side) * side * 4);
    for (const auto& rect : {r->label, r->legend[0]})
      if (!rect.empty()) {
        EXPECT_GE(rect.x0, 0);
        EXPECT_GE(rect.y0, 0);
        EXPECT_LE(rect.x1, side);
        EXPECT_LE(rect.y1, side);
      }
  }
  auto img = make_image(50, 20);
  const auto r = draw_text(img, -1000000, 1 << 29, huge, test_style(1024));
  EXPECT_TRUE(r.empty());
}
