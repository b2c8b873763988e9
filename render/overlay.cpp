// Overlay of legends, label and axes (render/overlay.hpp). Every part is drawn in two passes
// through coverage masks: first the halo (the ink's shape widened, in the halo colour), then the
// ink, each pixel composited once per mask, so overlapping strokes of one part never darken
// twice. Masks are clipped to the image, so hostile sizes or positions cost at most the image.
#include "render/overlay.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <numbers>

#include "render/vec3.hpp"

namespace tvz::render {

namespace {

using Rgb = std::array<float, 3>;

struct Vec2 {
  double x = 0, y = 0;
};

// Composites an opaque colour with coverage a over one pixel: linear premultiplied floats.
struct FloatCanvas {
  float* px;
  int width, height;
  void over(int x, int y, const Rgb& c, float a) const {
    float* p = px + (static_cast<size_t>(y) * static_cast<size_t>(width) + static_cast<size_t>(x)) * 4;
    const float k = 1.0f - a;
    for (size_t i = 0; i < 3; ++i) p[i] = c[i] * a + k * p[i];
    p[3] = a + k * p[3];
  }
};

// The same over 8-bit sRGB with straight alpha: decoded to linear premultiplied, composited,
// encoded again (the pixel's own value comes back where a = 0, but a = 0 is never composited).
struct Rgba8Canvas {
  uint8_t* px;
  int width, height;
  const std::array<float, 256>* decode;
  void over(int x, int y, const Rgb& c, float a) const {
    uint8_t* p = px + (static_cast<size_t>(y) * static_cast<size_t>(width) + static_cast<size_t>(x)) * 4;
    const float ad = static_cast<float>(p[3]) / 255.0f;
    const float ao = a + (1.0f - a) * ad;
    for (size_t i = 0; i < 3; ++i) {
      const float premult = c[i] * a + (1.0f - a) * (*decode)[p[i]] * ad;
      const float straight = ao > 0 ? std::clamp(premult / ao, 0.0f, 1.0f) : 0.0f;
      p[i] = static_cast<uint8_t>(std::lround(formats::srgb_encode(straight) * 255.0f));
    }
    p[3] = static_cast<uint8_t>(std::lround(std::clamp(ao, 0.0f, 1.0f) * 255.0f));
  }
};

// Bounds checks and the bounding rectangle of what a part changes.
template <class Canvas>
struct Painter {
  Canvas canvas;
  PixelRect* touched = nullptr;
  int width() const { return canvas.width; }
  int height() const { return canvas.height; }
  void over(int x, int y, const Rgb& c, float a) const {
    if (!(a > 0) || x < 0 || y < 0 || x >= canvas.width || y >= canvas.height) return;
    canvas.over(x, y, c, std::min(a, 1.0f));
    if (touched) {
      if (touched->empty()) {
        *touched = {x, y, x + 1, y + 1};
      } else {
        touched->x0 = std::min(touched->x0, x);
        touched->y0 = std::min(touched->y0, y);
        touched->x1 = std::max(touched->x1, x + 1);
        touched->y1 = std::max(touched->y1, y + 1);
      }
    }
  }
};

PixelRect intersect(const PixelRect& a, const PixelRect& b) {
  return {std::max(a.x0, b.x0), std::max(a.y0, b.y0), std::min(a.x1, b.x1), std::min(a.y1, b.y1)};
}

// Coverage in [0, 1] per pixel of a rectangle clipped to the image; strokes combine by max.
// The pixels written are listed, so compositing and clearing visit the strokes' pixels, not the
// whole rectangle (thin lines across a large image), and one mask serves several layers.
class Mask {
 public:
  Mask(const PixelRect& want, int width, int height) : r_(intersect(want, {0, 0, width, height})) {
    if (!r_.empty()) v_.assign(static_cast<size_t>(r_.x1 - r_.x0) * static_cast<size_t>(r_.y1 - r_.y0), 0.0f);
  }
  const PixelRect& rect() const { return r_; }
  void put(int x, int y, float c) {
    if (!r_.contains(x, y) || !(c > 0)) return;
    const size_t i = index(x, y);
    if (v_[i] == 0) written_.push_back(i);
    v_[i] = std::max(v_[i], c);
  }
  template <class P>
  void composite(const P& p, const Rgb& colour, float alpha) const {
    const auto w = static_cast<size_t>(r_.x1 - r_.x0);
    for (const size_t i : written_)
      p.over(r_.x0 + static_cast<int>(i % w), r_.y0 + static_cast<int>(i / w), colour, v_[i] * alpha);
  }
  void clear() {
    for (const size_t i : written_) v_[i] = 0;
    written_.clear();
  }

 private:
  size_t index(int x, int y) const {
    return static_cast<size_t>(y - r_.y0) * static_cast<size_t>(r_.x1 - r_.x0) + static_cast<size_t>(x - r_.x0);
  }
  PixelRect r_;
  std::vector<float> v_;
  std::vector<size_t> written_;
};

// Longer text is cut: no image is that wide, and it keeps pixel positions within int.
constexpr size_t kMaxOverlayChars = 4096;

// Halo radius around ink, in image pixels.
int halo_radius(const OverlayStyle& st) {
  return std::max(1, st.scale / 2);
}

PixelRect text_rect(int x, int y, std::string_view text, int scale) {
  const auto sz = text_size(text, scale);
  return {x, y, x + sz[0], y + sz[1]};
}

PixelRect grow(const PixelRect& r, int by) {
  return {r.x0 - by, r.y0 - by, r.x1 + by, r.y1 + by};
}

// Solid rectangle into the ink mask and its rounded halo (pixels whose centre lies within
// `radius` of the rectangle, anti-aliased over the last half pixel) into the halo mask.
void stamp_block(Mask& ink, Mask* halo, int x0, int y0, int x1, int y1, int radius) {
  for (int y = y0; y < y1; ++y)
    for (int x = x0; x < x1; ++x) ink.put(x, y, 1.0f);
  if (!halo) return;
  for (int y = y0 - radius; y < y1 + radius; ++y)
    for (int x = x0 - radius; x < x1 + radius; ++x) {
      const double cx = x + 0.5, cy = y + 0.5;
      const double dx = std::max({0.0, x0 - cx, cx - x1}), dy = std::max({0.0, y0 - cy, cy - y1});
      const double d = std::sqrt(dx * dx + dy * dy);
      halo->put(x, y, static_cast<float>(std::clamp(radius + 0.5 - d, 0.0, 1.0)));
    }
}

void stamp_text(Mask& ink, Mask* halo, int x, int y, const std::u32string& text, int s, int radius) {
  const PixelRect& r = ink.rect();
  for (size_t k = 0; k < std::min(text.size(), kMaxOverlayChars); ++k) {
    const int64_t gx64 = x + static_cast<int64_t>(k) * kGlyphAdvance * s;
    if (gx64 >= r.x1 + radius) break;
    if (gx64 + kGlyphColumns * s + radius < r.x0 || y >= r.y1 + radius || y + kGlyphRows * s + radius < r.y0) continue;
    const int gx = static_cast<int>(gx64);
    const auto rows = glyph_rows(text[k]);
    for (int r = 0; r < kGlyphRows; ++r)
      for (int c = 0; c < kGlyphColumns; ++c)
        if (rows[static_cast<size_t>(r)] & (0x10u >> c))
          stamp_block(ink, halo, gx + c * s, y + r * s, gx + (c + 1) * s, y + (r + 1) * s, radius);
  }
}

// Ink and halo masks over one region, composited halo first.
struct InkGroup {
  Mask ink, halo;
  int radius;
  InkGroup(const PixelRect& region, int width, int height, int halo_radius)
      : ink(grow(region, halo_radius + 1), width, height),
        halo(grow(region, halo_radius + 1), width, height),
        radius(halo_radius) {}
  void text(int x, int y, std::string_view t, int s) { stamp_text(ink, &halo, x, y, decode_utf8(t), s, radius); }
  void block(int x0, int y0, int x1, int y1) { stamp_block(ink, &halo, x0, y0, x1, y1, radius); }
  template <class P>
  void composite(const P& p, const OverlayStyle& st) const {
    halo.composite(p, st.halo, st.halo_alpha);
    ink.composite(p, st.ink, 1.0f);
  }
};

double distance_to_segment(const Vec2& p, const Vec2& a, const Vec2& b) {
  const double dx = b.x - a.x, dy = b.y - a.y, len2 = dx * dx + dy * dy;
  double t = len2 > 0 ? ((p.x - a.x) * dx + (p.y - a.y) * dy) / len2 : 0.0;
  t = std::clamp(t, 0.0, 1.0);
  const double ex = p.x - (a.x + t * dx), ey = p.y - (a.y + t * dy);
  return std::sqrt(ex * ex + ey * ey);
}

// Liang–Barsky clip of segment a–b to the rectangle [lo, hi]²; false when nothing is left.
bool clip_segment(Vec2& a, Vec2& b, const Vec2& lo, const Vec2& hi) {
  double t0 = 0, t1 = 1;
  const double dx = b.x - a.x, dy = b.y - a.y;
  const double p[4] = {-dx, dx, -dy, dy}, q[4] = {a.x - lo.x, hi.x - a.x, a.y - lo.y, hi.y - a.y};
  for (int i = 0; i < 4; ++i) {
    if (p[i] == 0) {
      if (q[i] < 0) return false;
      continue;
    }
    const double t = q[i] / p[i];
    if (p[i] < 0)
      t0 = std::max(t0, t);
    else
      t1 = std::min(t1, t);
    if (t0 > t1) return false;
  }
  const Vec2 a0 = a;
  a = {a0.x + t0 * dx, a0.y + t0 * dy};
  b = {a0.x + t1 * dx, a0.y + t1 * dy};
  return true;
}

// Anti-aliased stroke of width 2·half_width with round caps: coverage clamp(hw + 0.5 − d),
// d the distance from the pixel centre to the segment (a box filter of one pixel, near enough).
// Only the pixels within reach of the segment are visited, row by row.
void stamp_segment(Mask& m, Vec2 a, Vec2 b, double half_width, float alpha) {
  const PixelRect& r = m.rect();
  if (r.empty() || !std::isfinite(a.x) || !std::isfinite(a.y) || !std::isfinite(b.x) || !std::isfinite(b.y)) return;
  const double reach = half_width + 1.0;
  if (!clip_segment(a, b, {r.x0 - reach, r.y0 - reach}, {r.x1 + reach, r.y1 + reach})) return;
  const int ylo = std::max(r.y0, static_cast<int>(std::floor(std::min(a.y, b.y) - reach)));
  const int yhi = std::min(r.y1 - 1, static_cast<int>(std::ceil(std::max(a.y, b.y) + reach)));
  const double dy = b.y - a.y;
  for (int y = ylo; y <= yhi; ++y) {
    const double cy = y + 0.5;
    double t0 = 0, t1 = 1;
    if (std::abs(dy) > 1e-12) {
      t0 = (cy - reach - a.y) / dy;
      t1 = (cy + reach - a.y) / dy;
      if (t0 > t1) std::swap(t0, t1);
      t0 = std::clamp(t0, 0.0, 1.0);
      t1 = std::clamp(t1, 0.0, 1.0);
    }
    const double xa = a.x + t0 * (b.x - a.x), xb = a.x + t1 * (b.x - a.x);
    const int xlo = std::max(r.x0, static_cast<int>(std::floor(std::min(xa, xb) - reach)));
    const int xhi = std::min(r.x1 - 1, static_cast<int>(std::ceil(std::max(xa, xb) + reach)));
    for (int x = xlo; x <= xhi; ++x) {
      const double d = distance_to_segment({x + 0.5, cy}, a, b);
      const double c = std::clamp(half_width + 0.5 - d, 0.0, 1.0);
      if (c > 0) m.put(x, y, static_cast<float>(c) * alpha);
    }
  }
}

// The camera basis camera_ray uses.
struct View {
  glm::dvec3 eye, f, r, u;
  double half = 1, aspect = 1;
  bool perspective = true;
  int width = 0, height = 0;
};

View make_view(const Camera& cam) {
  View v;
  v.eye = to_glm(cam.eye);
  v.f = glm::normalize(to_glm(cam.target) - v.eye);
  v.r = glm::normalize(glm::cross(v.f, to_glm(cam.up)));
  v.u = glm::cross(v.r, v.f);
  v.aspect = cam.height > 0 ? static_cast<double>(cam.width) / cam.height : 1.0;
  v.perspective = cam.projection == Projection::perspective;
  v.half = v.perspective ? std::tan(cam.fov_y_degrees * (std::numbers::pi / 360.0)) : 0.5 * cam.ortho_height;
  v.width = std::max(1, cam.width);
  v.height = std::max(1, cam.height);
  return v;
}

double view_depth(const View& v, const glm::dvec3& p) {
  return glm::dot(p - v.eye, v.f);
}

std::optional<Vec2> project(const View& v, const glm::dvec3& p) {
  const glm::dvec3 d = p - v.eye;
  double nx = glm::dot(d, v.r), ny = glm::dot(d, v.u);
  if (v.perspective) {
    const double z = glm::dot(d, v.f);
    if (!(z > 0)) return std::nullopt;
    nx /= z * v.half;
    ny /= z * v.half;
  } else {
    nx /= v.half;
    ny /= v.half;
  }
  const Vec2 out{(nx / v.aspect + 1.0) * 0.5 * v.width, (1.0 - ny) * 0.5 * v.height};
  if (!std::isfinite(out.x) || !std::isfinite(out.y)) return std::nullopt;
  return out;
}

// A world segment clipped to the space in front of the eye (perspective) and projected.
bool project_segment(const View& v, glm::dvec3 a, glm::dvec3 b, double near, Vec2* pa, Vec2* pb) {
  if (v.perspective) {
    const double za = view_depth(v, a), zb = view_depth(v, b);
    if (za < near && zb < near) return false;
    if (za < near) a = a + (b - a) * ((near - za) / (zb - za));
    if (zb < near) b = b + (a - b) * ((near - zb) / (za - zb));
  }
  const auto qa = project(v, a), qb = project(v, b);
  if (!qa || !qb) return false;
  *pa = *qa;
  *pb = *qb;
  return true;
}

constexpr Rgb kAxisColour[3] = {{0.9f, 0.12f, 0.08f}, {0.1f, 0.75f, 0.12f}, {0.15f, 0.35f, 1.0f}};
constexpr float kHiddenAlpha = 0.45f;

template <class P>
void draw_axes(const P& p, const OverlayRequest& rq, const OverlayStyle& st) {
  const View v = make_view(rq.camera);
  const glm::dvec3 lo = to_glm(rq.box_lo), hi = to_glm(rq.box_hi);
  const double near = 1e-6 * std::max(1.0, glm::length(to_glm(rq.camera.target) - v.eye));
  const int s = st.scale;
  // A face is front-facing when the eye lies on its outer side (orthographic: against the view).
  auto front = [&](int axis, bool upper) {
    glm::dvec3 n(0.0), q = 0.5 * (lo + hi);
    n[axis] = upper ? 1.0 : -1.0;
    q[axis] = upper ? hi[axis] : lo[axis];
    return v.perspective ? glm::dot(n, v.eye - q) > 0 : glm::dot(n, -v.f) > 0;
  };
  const double line_hw = 0.5 * std::max(1.0, 0.6 * s), axis_hw = 0.5 * std::max(2.0, 1.2 * s);
  const double halo_extra = std::max(1.0, 0.5 * s);
  // Strokes by layer: 0 the box outline (ink), 1..3 the axes x, y, z (their colours); every
  // stroke also goes into the halo, drawn first.
  struct Stroke {
    Vec2 a, b;
    double hw;
    float alpha;
    int layer;
  };
  std::vector<Stroke> strokes;
  struct Tip {
    bool ok = false;
    Vec2 base, tip;
  };
  std::array<Tip, 3> tips;
  for (int a = 0; a < 3; ++a) {
    const int b = (a + 1) % 3, c = (a + 2) % 3;
    for (int k = 0; k < 4; ++k) {
      const bool ub = k & 1, uc = k & 2;
      glm::dvec3 p0, p1;
      p0[a] = lo[a];
      p1[a] = hi[a];
      p0[b] = p1[b] = ub ? hi[b] : lo[b];
      p0[c] = p1[c] = uc ? hi[c] : lo[c];
      Vec2 q0, q1;
      if (!project_segment(v, p0, p1, near, &q0, &q1)) continue;
      const float alpha = !front(b, ub) && !front(c, uc) ? kHiddenAlpha : 1.0f;
      const bool is_axis = k == 0;
      strokes.push_back({q0, q1, is_axis ? axis_hw : line_hw, alpha, is_axis ? 1 + a : 0});
      if (is_axis && view_depth(v, p1) > near && view_depth(v, p0) > near)
        tips[static_cast<size_t>(a)] = {true, q0, q1};
    }
  }
  // Arrowheads, and where each axis's name goes: beyond the tip along the axis on screen (away
  // from the box's centre where the axis points at the eye).
  const auto centre = project(v, 0.5 * (lo + hi));
  const double head = 4.0 * s + 2.0;
  std::array<Vec2, 3> dirs{};
  for (size_t a = 0; a < 3; ++a) {
    if (!tips[a].ok) continue;
    Vec2 d{tips[a].tip.x - tips[a].base.x, tips[a].tip.y - tips[a].base.y};
    double len = std::hypot(d.x, d.y);
    if (len < 2.0 * head && centre) {
      d = {tips[a].tip.x - centre->x, tips[a].tip.y - centre->y};
      len = std::hypot(d.x, d.y);
    }
    if (!(len > 1e-9)) d = {1, 0}, len = 1;
    d = {d.x / len, d.y / len};
    dirs[a] = d;
    const Vec2 t = tips[a].tip, n{-d.y, d.x};
    for (const double side : {-1.0, 1.0}) {
      const Vec2 w{t.x - head * d.x + side * 0.45 * head * n.x, t.y - head * d.y + side * 0.45 * head * n.y};
      strokes.push_back({t, w, axis_hw, 1.0f, 1 + static_cast<int>(a)});
    }
  }
  // One mask at a time over the strokes' bounding box (clipped to the image), so a large image
  // costs one coverage buffer, not five.
  PixelRect reach;
  bool any = false;
  for (const auto& k : strokes) {
    if (!std::isfinite(k.a.x) || !std::isfinite(k.a.y) || !std::isfinite(k.b.x) || !std::isfinite(k.b.y)) continue;
    const double r = k.hw + halo_extra + 2;
    const auto lo_x = std::clamp(std::min(k.a.x, k.b.x) - r, -1.0, p.width() + 1.0),
               hi_x = std::clamp(std::max(k.a.x, k.b.x) + r, -1.0, p.width() + 1.0);
    const auto lo_y = std::clamp(std::min(k.a.y, k.b.y) - r, -1.0, p.height() + 1.0),
               hi_y = std::clamp(std::max(k.a.y, k.b.y) + r, -1.0, p.height() + 1.0);
    const PixelRect kr{static_cast<int>(std::floor(lo_x)), static_cast<int>(std::floor(lo_y)),
                       static_cast<int>(std::ceil(hi_x)), static_cast<int>(std::ceil(hi_y))};
    reach = any ? PixelRect{std::min(reach.x0, kr.x0), std::min(reach.y0, kr.y0), std::max(reach.x1, kr.x1),
                            std::max(reach.y1, kr.y1)}
                : kr;
    any = true;
  }
  if (any) {
    Mask m(reach, p.width(), p.height());
    for (int layer = -1; layer <= 3; ++layer) {
      m.clear();
      for (const auto& k : strokes)
        if (layer < 0)
          stamp_segment(m, k.a, k.b, k.hw + halo_extra, k.alpha);
        else if (k.layer == layer)
          stamp_segment(m, k.a, k.b, k.hw, k.alpha);
      if (layer < 0)
        m.composite(p, st.halo, st.halo_alpha);
      else
        m.composite(p, layer == 0 ? st.ink : kAxisColour[layer - 1], 1.0f);
    }
  }
  const int margin = std::max(2, s);
  for (size_t a = 0; a < 3; ++a) {
    if (!tips[a].ok) continue;
    const auto sz = text_size(rq.axis_names[a], s);
    const Vec2 d = dirs[a];
    const double gap = 3.0 * s + std::abs(d.x) * 0.5 * sz[0] + std::abs(d.y) * 0.5 * sz[1];
    int x = static_cast<int>(std::lround(tips[a].tip.x + gap * d.x - 0.5 * sz[0]));
    int y = static_cast<int>(std::lround(tips[a].tip.y + gap * d.y - 0.5 * sz[1]));
    x = std::clamp(x, margin, std::max(margin, p.width() - margin - sz[0]));
    y = std::clamp(y, margin, std::max(margin, p.height() - margin - sz[1]));
    InkGroup g(text_rect(x, y, rq.axis_names[a], s), p.width(), p.height(), halo_radius(st));
    g.text(x, y, rq.axis_names[a], s);
    g.composite(p, st);
  }
}

template <class P>
void draw_legend(const P& p, const LegendLayout& L, const LegendField& F, const OverlayStyle& st) {
  const int s = st.scale, fw = std::max(1, s / 2);
  const PixelRect bar{L.graph.x0, L.graph.y0, L.strip.x1, L.strip.y1};
  const PixelRect frame = grow(bar, fw);
  auto inside = [&](int x, int y) { return L.graph.contains(x, y) || L.strip.contains(x, y); };
  // Backing: the graph's empty part and the frame read against any volume behind them.
  for (int y = frame.y0; y < frame.y1; ++y)
    for (int x = frame.x0; x < frame.x1; ++x) p.over(x, y, st.halo, st.halo_alpha);
  const int gh = L.graph.y1 - L.graph.y0;
  for (int x = L.strip.x0; x < L.strip.x1; ++x) {
    const auto c = F.tf(L.value_at(x));
    const Rgb rgb{c[0], c[1], c[2]};
    for (int y = L.strip.y0; y < L.strip.y1; ++y) p.over(x, y, rgb, 1.0f);
    const double level = std::clamp(static_cast<double>(c[3]), 0.0, 1.0) * gh;
    for (int j = 0; j < gh; ++j) {
      const double cov = std::clamp(level - j, 0.0, 1.0);
      if (cov > 0) p.over(x, L.graph.y1 - 1 - j, rgb, static_cast<float>(cov));
    }
  }
  for (int y = frame.y0; y < frame.y1; ++y)
    for (int x = frame.x0; x < frame.x1; ++x)
      if (!inside(x, y)) p.over(x, y, st.ink, 1.0f);
  InkGroup g(L.box, p.width(), p.height(), halo_radius(st));
  g.text(L.title_x, L.title_y, L.title, s);
  const int tick_y0 = L.strip.y1 + fw, tick_y1 = tick_y0 + 2 * s, label_y = tick_y1 + s;
  for (size_t i = 0; i < L.ticks.size(); ++i) {
    const int tx = L.tick_x[i] - (fw - 1) / 2;
    g.block(tx, tick_y0, tx + fw, tick_y1);
    if (L.tick_labels[i].empty()) continue;
    const int w = text_size(L.tick_labels[i], s)[0];
    const int lx = std::clamp(L.tick_x[i] - w / 2, L.box.x0, std::max(L.box.x0, L.box.x1 - w));
    g.text(lx, label_y, L.tick_labels[i], s);
  }
  g.composite(p, st);
}

template <class P>
OverlayRegions draw_all(P& p, const OverlayRequest& rq, const OverlayStyle& st) {
  OverlayRegions out;
  const int margin = std::max(4, 4 * st.scale);
  if (rq.axes) {
    p.touched = &out.axes;
    draw_axes(p, rq, st);
  }
  if (!rq.legend.empty()) {
    const auto layouts = legend_layout(p.width(), p.height(), rq.legend, st);
    out.legend.resize(layouts.size());
    for (size_t i = 0; i < layouts.size(); ++i) {
      p.touched = &out.legend[i];
      draw_legend(p, layouts[i], rq.legend[i], st);
    }
  }
  if (!rq.label.empty()) {
    p.touched = &out.label;
    InkGroup g(text_rect(margin, margin, rq.label, st.scale), p.width(), p.height(), halo_radius(st));
    g.text(margin, margin, rq.label, st.scale);
    g.composite(p, st);
  }
  p.touched = nullptr;
  return out;
}

Status check_request(int width, int height, const OverlayRequest& rq, const OverlayStyle& st) {
  if (st.scale < 1 || st.scale > 1024) return Error{ErrorCode::bad_argument, "overlay scale must lie in 1..1024"};
  if (!rq.axes) return {};
  if (rq.camera.width != width || rq.camera.height != height)
    return Error{ErrorCode::bad_argument, "overlay axes: the camera is " + std::to_string(rq.camera.width) + "x" +
                                              std::to_string(rq.camera.height) + " pixels, the image " +
                                              std::to_string(width) + "x" + std::to_string(height)};
  if (auto s = validate_camera(rq.camera); !s.ok()) return s;
  for (int a = 0; a < 3; ++a)
    if (!std::isfinite(rq.box_lo[a]) || !std::isfinite(rq.box_hi[a]))
      return Error{ErrorCode::bad_argument, "overlay axes: the box corners must be finite"};
  return {};
}

double nice_number(double x, bool round) {
  const double e = std::floor(std::log10(x)), p = std::pow(10.0, e), f = x / p;
  double n;
  if (round)
    n = f < 1.5 ? 1 : f < 3 ? 2 : f < 7 ? 5 : 10;
  else
    n = f <= 1 ? 1 : f <= 2 ? 2 : f <= 5 ? 5 : 10;
  return n * p;
}

}  // namespace

std::array<int, 2> text_size(std::string_view text, int scale) {
  const auto n = static_cast<int>(std::min(decode_utf8(text).size(), kMaxOverlayChars));
  if (n == 0) return {0, 0};
  return {(n * kGlyphAdvance - 1) * scale, kGlyphRows * scale};
}

OverlayStyle overlay_style(int width, int height, const std::array<float, 3>& bg, bool opaque) {
  OverlayStyle st;
  st.scale = std::max(1, static_cast<int>(std::lround(std::min(width, height) / 340.0)));
  const double lum = 0.2126 * bg[0] + 0.7152 * bg[1] + 0.0722 * bg[2];
  if (opaque && lum >= 0.18) {
    st.ink = {0.01f, 0.01f, 0.01f};
    st.halo = {1.0f, 1.0f, 1.0f};
  }
  return st;
}

NiceTicks nice_ticks(double lo, double hi, int count) {
  NiceTicks t;
  if (!std::isfinite(lo) || !std::isfinite(hi)) lo = 0, hi = 1;
  if (!(hi - lo > 1e-12 * std::max(std::abs(lo), std::abs(hi)))) {
    const double d = lo != 0 ? 0.1 * std::abs(lo) : 1.0;
    hi = lo + d;
    lo = lo - d;
  }
  count = std::max(2, count);
  const double span = hi - lo;
  if (!std::isfinite(span)) {  // beyond double's range: the two ends alone
    t.window_lo = lo;
    t.window_hi = hi;
    t.step = hi;
    t.values = {lo, hi};
    return t;
  }
  t.step = nice_number(nice_number(span, false) / (count - 1), true);
  t.window_lo = std::floor(lo / t.step) * t.step;
  t.window_hi = std::ceil(hi / t.step) * t.step;
  for (int k = 0; k <= count + 4; ++k) {
    double v = t.window_lo + k * t.step;
    if (v > t.window_hi + 1e-9 * t.step) break;
    if (std::abs(v) < 1e-9 * t.step) v = 0;
    t.values.push_back(v);
  }
  return t;
}

std::vector<std::string> format_ticks(const std::vector<double>& values, double step) {
  std::vector<std::string> out;
  if (!(step > 0) || !std::isfinite(step)) step = 1;
  // The decimal place of the step's last significant digit (2.5e7: 6), up to 6 digits deep.
  int e = static_cast<int>(std::floor(std::log10(step) + 1e-9));
  for (int k = 0; k < 6; ++k, --e) {
    const double m = step / std::pow(10.0, e);
    if (std::abs(m - std::round(m)) <= 1e-6 * m) break;
  }
  double maxabs = 0;
  for (double v : values) maxabs = std::max(maxabs, std::abs(v));
  const bool fixed = e >= -3 && maxabs < 1e5;
  char buf[64];
  for (double v : values) {
    if (!std::isfinite(v)) {
      out.emplace_back(std::isnan(v) ? "nan" : v > 0 ? "inf" : "-inf");
      continue;
    }
    if (std::abs(v) <= step * 1e-6) {
      out.emplace_back("0");
      continue;
    }
    if (fixed) {
      std::snprintf(buf, sizeof buf, "%.*f", std::max(0, -e), v);
    } else {
      int E = static_cast<int>(std::floor(std::log10(std::abs(v))));
      const int decimals = std::clamp(E - e, 0, 6);
      double m = v / std::pow(10.0, E);
      std::snprintf(buf, sizeof buf, "%.*f", decimals, m);
      if (std::abs(std::strtod(buf, nullptr)) >= 10.0) {  // 9.99 rounded up to 10.0
        ++E;
        m = v / std::pow(10.0, E);
        std::snprintf(buf, sizeof buf, "%.*f", std::clamp(E - e, 0, 6), m);
      }
      const std::string mant = buf;
      std::snprintf(buf, sizeof buf, "%se%d", mant.c_str(), E);
    }
    out.emplace_back(buf);
  }
  return out;
}

std::string step_label(size_t step, const std::vector<double>& times) {
  std::string out = "step " + std::to_string(step);
  if (step >= times.size()) return out;
  out += "/" + std::to_string(times.size() - 1);
  int decimals = -1;
  bool representable = true;
  for (double t : times) representable = representable && std::isfinite(t) && std::abs(t) < 1e7;
  for (int d = 0; representable && d <= 6 && decimals < 0; ++d) {
    const double p = std::pow(10.0, d);
    bool all = true;
    for (double t : times) all = all && std::abs(t * p - std::round(t * p)) <= 1e-6;
    if (all) decimals = d;
  }
  char buf[64];
  const double t = times[step] + 0.0;  // no "-0"
  if (decimals >= 0)
    std::snprintf(buf, sizeof buf, "%.*f", decimals, t);
  else
    std::snprintf(buf, sizeof buf, "%.6g", t);
  return out + "  t = " + buf;
}

std::optional<std::array<double, 2>> project_point(const Camera& cam, const std::array<double, 3>& p) {
  if (!validate_camera(cam).ok()) return std::nullopt;
  const auto q = project(make_view(cam), to_glm(p));
  if (!q) return std::nullopt;
  return std::array<double, 2>{q->x, q->y};
}

double LegendLayout::value_at(int x) const {
  const int w = strip.x1 - strip.x0;
  return w > 0 ? v0 + (x + 0.5 - strip.x0) / w * (v1 - v0) : v0;
}

std::vector<LegendLayout> legend_layout(int width, int height, const std::vector<LegendField>& fields,
                                        const OverlayStyle& st) {
  const int s = std::max(1, st.scale), adv = kGlyphAdvance * s, fw = std::max(1, s / 2), hr = halo_radius(st);
  const int margin = std::max(4, 4 * s);
  const int graph_h = 10 * s, strip_h = 5 * s, tick_h = 2 * s;
  const int height_one = kGlyphRows * s + s + fw + graph_h + fw + strip_h + fw + tick_h + s + kGlyphAscent * s;
  // One bar width for all: a quarter of the image's width, kept where labels of about six
  // characters fit beside it.
  int bw = std::clamp(static_cast<int>(std::lround(0.25 * width)), 40 * s, 150 * s);
  bw = std::max(8, std::min(bw, width - 2 * margin - 2 * fw - 6 * adv));
  std::vector<LegendLayout> out(fields.size());
  int pad_l = fw, pad_r = fw;
  for (size_t i = 0; i < fields.size(); ++i) {
    const LegendField& F = fields[i];
    LegendLayout& L = out[i];
    double lo = F.lo, hi = F.hi;
    if (const auto& pts = F.tf.points(); !pts.empty() && pts.back().value > pts.front().value) {
      lo = pts.front().value;
      hi = pts.back().value;
    }
    NiceTicks ticks;
    std::vector<std::string> labels;
    bool fits = false;
    for (int n = 7; n >= 2 && !fits; --n) {
      ticks = nice_ticks(lo, hi, n);
      labels = format_ticks(ticks.values, ticks.step);
      int widest = 0;
      for (const auto& l : labels) widest = std::max(widest, text_size(l, s)[0]);
      const double spacing = ticks.step / (ticks.window_hi - ticks.window_lo) * bw;
      fits = ticks.values.size() < 2 || spacing >= widest + adv;
    }
    if (!fits)  // too narrow for every label: the ends name the window
      for (size_t k = 1; k + 1 < labels.size(); ++k) labels[k].clear();
    L.v0 = ticks.window_lo;
    L.v1 = ticks.window_hi;
    L.ticks = ticks.values;
    L.tick_labels = labels;
    L.title = F.units.empty() ? F.name : F.name + " [" + F.units + "]";
    if (!labels.empty()) {
      pad_l = std::max(pad_l, (text_size(labels.front(), s)[0] + 1) / 2);
      pad_r = std::max(pad_r, (text_size(labels.back(), s)[0] + 1) / 2);
    }
  }
  // Stacked upwards from the bottom margin, the last field lowest; strips share their columns.
  int bottom = height - margin;
  for (size_t i = fields.size(); i-- > 0;) {
    LegendLayout& L = out[i];
    const int top = bottom - height_one;
    L.strip.x1 = width - margin - pad_r;
    L.strip.x0 = L.strip.x1 - bw;
    const int title_w = text_size(L.title, s)[0];
    L.title_x = std::max(margin, std::min(L.strip.x0, width - margin - title_w));
    L.title_y = top;
    L.graph = {L.strip.x0, top + kGlyphRows * s + s + fw, L.strip.x1, 0};
    L.graph.y1 = L.graph.y0 + graph_h;
    L.strip.y0 = L.graph.y1 + fw;  // an ink rule between them
    L.strip.y1 = L.strip.y0 + strip_h;
    for (double v : L.ticks) {
      const double X = L.strip.x0 + (v - L.v0) / (L.v1 - L.v0) * bw;
      L.tick_x.push_back(std::clamp(static_cast<int>(std::floor(X)), L.strip.x0, L.strip.x1 - 1));
    }
    L.box = {std::min({L.title_x, L.strip.x0 - pad_l, L.strip.x0 - fw}) - hr, top - hr,
             std::max({L.title_x + title_w, L.strip.x1 + pad_r, L.strip.x1 + fw}) + hr, bottom + hr};
    bottom = top - 4 * s;
  }
  return out;
}

Result<OverlayRegions> draw_overlay(formats::ImageRGBA& img, const OverlayRequest& rq, const OverlayStyle& st) {
  if (img.width < 0 || img.height < 0 ||
      img.pixels.size() != static_cast<size_t>(img.width) * static_cast<size_t>(img.height) * 4)
    return Error{ErrorCode::bad_argument, "overlay: the image's pixels are not width x height x 4 floats"};
  if (auto s = check_request(img.width, img.height, rq, st); !s.ok()) return s.error();
  Painter<FloatCanvas> p{{img.pixels.data(), img.width, img.height}};
  return draw_all(p, rq, st);
}

Result<OverlayRegions> draw_overlay_rgba8(std::span<uint8_t> rgba, int width, int height, const OverlayRequest& rq,
                                          const OverlayStyle& st) {
  if (width < 0 || height < 0 || rgba.size() != static_cast<size_t>(width) * static_cast<size_t>(height) * 4)
    return Error{ErrorCode::bad_argument, "overlay: the image's bytes are not width x height x 4"};
  if (auto s = check_request(width, height, rq, st); !s.ok()) return s.error();
  std::array<float, 256> decode;
  for (int i = 0; i < 256; ++i) decode[static_cast<size_t>(i)] = formats::srgb_decode(static_cast<float>(i) / 255.0f);
  Painter<Rgba8Canvas> p{{rgba.data(), width, height, &decode}};
  return draw_all(p, rq, st);
}

PixelRect draw_text(formats::ImageRGBA& img, int x, int y, std::string_view text, const OverlayStyle& st) {
  PixelRect touched;
  if (img.width < 0 || img.height < 0 ||
      img.pixels.size() != static_cast<size_t>(img.width) * static_cast<size_t>(img.height) * 4 || st.scale < 1 ||
      st.scale > 1024)
    return touched;
  Painter<FloatCanvas> p{{img.pixels.data(), img.width, img.height}, &touched};
  InkGroup g(text_rect(x, y, text, st.scale), img.width, img.height, halo_radius(st));
  g.text(x, y, text, st.scale);
  g.composite(p, st);
  return touched;
}

}  // namespace tvz::render
