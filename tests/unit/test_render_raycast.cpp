// CPU reference ray caster (render/raycast.hpp): the numerical-stability catalogue (axis-parallel,
// grazing and inside-starting rays, zero-size viewport, opacity correction at the extremes,
// compositing order), analytic opacity of constant fields, interblock continuity across blocks of
// different levels, and the "only what the scene calls for" counters (gradients, transparent
// fields, unloaded blocks).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <functional>
#include <random>
#include <unistd.h>

#include "codec/encoder.hpp"
#include "archive/archive.hpp"
#include "preprocess/blocks.hpp"
#include "render/lod.hpp"
#include "render/raycast.hpp"

using namespace tvz;
using namespace tvz::render;

namespace {

using Vec3 = std::array<double, 3>;

// A one- or two-field volume whose codes are code(x, y, z) at voxel (x, y, z), every block at
// level_of(block) (point samples of the full-resolution volume, as a lossless decode gives).
MultiresVolume make_volume(const std::array<int64_t, 3>& dims, int B, const std::function<double(int, int64_t, int64_t, int64_t)>& code,
                           const std::function<int(int64_t)>& level_of, int fields = 1, Vec3 spacing = {1, 1, 1},
                           Vec3 origin = {0, 0, 0}) {
  std::vector<FieldMapping> maps(static_cast<size_t>(fields), FieldMapping{0, 65535, 16});
  auto v = MultiresVolume::make(dims, origin, spacing, B, maps);
  EXPECT_TRUE(v.ok()) << v.error().message;
  std::vector<std::vector<uint16_t>> full(static_cast<size_t>(fields), std::vector<uint16_t>(static_cast<size_t>(dims[0] * dims[1] * dims[2])));
  for (int f = 0; f < fields; ++f)
    for (int64_t z = 0; z < dims[2]; ++z)
      for (int64_t y = 0; y < dims[1]; ++y)
        for (int64_t x = 0; x < dims[0]; ++x)
          full[static_cast<size_t>(f)][static_cast<size_t>(x + dims[0] * (y + dims[1] * z))] =
              static_cast<uint16_t>(std::lround(code(f, x, y, z)));
  std::vector<const uint16_t*> ptr;
  for (auto& f : full) ptr.push_back(f.data());
  for (int64_t b = 0; b < v->block_count(); ++b) EXPECT_TRUE(v->set_block_from_full(b, level_of(b), ptr).ok());
  return std::move(v).value();
}

TransferFunction constant_tf(std::array<float, 4> rgba) { return TransferFunction::make({{0, rgba}}).value(); }

Camera ortho_along(int axis, const MultiresVolume& vol, int W, int H, double height) {
  const Vec3 lo = vol.box_lower(), hi = vol.box_upper();
  Vec3 c;
  for (int a = 0; a < 3; ++a) c[a] = 0.5 * (lo[a] + hi[a]);
  Camera cam;
  cam.projection = Projection::orthographic;
  cam.target = c;
  cam.eye = c;
  cam.eye[static_cast<size_t>(axis)] += 100;
  cam.up = axis == 1 ? Vec3{0, 0, 1} : Vec3{0, 1, 0};
  cam.ortho_height = height;
  cam.width = W;
  cam.height = H;
  return cam;
}

double path_length(const Ray& r, const MultiresVolume& vol) {
  const BoxHit h = intersect_box(r, vol.box_lower(), vol.box_upper());
  return h.hit ? h.t_far - h.t_near : 0.0;
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// Opacity correction and compositing

TEST(RaycastOpacity, CorrectionIsExactAtTheExtremesAndEqualsAlphaAtTheReferenceStep) {
  for (double r : {1e-300, 1e-12, 0.5, 1.0, 3.0, 1e12}) {
    EXPECT_EQ(opacity_correction(0.0, r), 0.0) << r;
    EXPECT_EQ(opacity_correction(1.0, r), 1.0) << r;
  }
  for (double a : {1e-300, 1e-9, 0.1, 0.5, 0.999, 1 - 1e-15}) {
    EXPECT_EQ(opacity_correction(a, 1.0), a);
    EXPECT_EQ(opacity_correction(a, 0.0), 0.0);
    // Continuous through the reference step.
    EXPECT_NEAR(opacity_correction(a, 1.0 + 1e-12), a, 1e-11);
  }
  EXPECT_EQ(opacity_correction(std::nan(""), 1.0), 0.0);
  EXPECT_EQ(opacity_correction(0.5, std::nan("")), 0.0);
}

TEST(RaycastOpacity, CorrectionStaysAccurateForAlphaNearOneAndTinySteps) {
  // α → 1: 1 − (1 − α)^r with 1 − α = 1e-15 and r = 0.5 is 1 − 3.16e-8.
  const double a = 1 - 1e-15;
  const long double ref = 1.0L - std::sqrt(1.0L - static_cast<long double>(a));  // 1 − a is exact in long double
  EXPECT_NEAR(opacity_correction(a, 0.5), static_cast<double>(ref), 1e-15);
  // Δs → 0: α' ≈ −r·log(1 − α); the naive pow form loses every digit at r = 1e-17.
  for (double r : {1e-6, 1e-12, 1e-17}) {
    const double alpha = 0.3;
    const double ref_small = -r * std::log1p(-alpha);  // the next term is O(r²)
    const double got = opacity_correction(alpha, r);
    EXPECT_GT(got, 0.0);
    EXPECT_NEAR(got / ref_small, 1.0, 1e-6) << r;
  }
  EXPECT_EQ(1 - std::pow(1 - 0.3, 1e-17), 0.0) << "the cancellation the log1p form avoids";
  // Two half steps compose to one full step, also for α close to 1.
  for (double alpha : {0.2, 0.9, 1 - 1e-12}) {
    const double h = opacity_correction(alpha, 0.5);
    EXPECT_NEAR(1 - (1 - h) * (1 - h), alpha, 1e-15) << alpha;
  }
}

TEST(RaycastCompositing, IdenticalSamplesMatchTheClosedForm) {
  const double alpha = 0.07, colour = 0.6;
  for (int n : {1, 2, 10, 100, 1000}) {
    std::array<double, 4> acc{0, 0, 0, 0};
    for (int i = 0; i < n; ++i) composite_front_to_back(acc, {colour * alpha, 0, colour * alpha * 0.5, alpha});
    const double A = 1 - std::pow(1 - alpha, n);
    EXPECT_NEAR(acc[3], A, 1e-12) << n;
    EXPECT_NEAR(acc[0], colour * A, 1e-12) << n;
    EXPECT_NEAR(acc[2], 0.5 * colour * A, 1e-12) << n;
    EXPECT_EQ(acc[1], 0.0);
  }
}

TEST(RaycastCompositing, FrontToBackEqualsBackToFrontReferenceAndOrderMatters) {
  std::mt19937 rng(12345);
  std::uniform_real_distribution<double> u(0, 1);
  for (int trial = 0; trial < 50; ++trial) {
    const int n = 1 + static_cast<int>(rng() % 40);
    std::vector<std::array<double, 4>> s(static_cast<size_t>(n));
    for (auto& x : s) {
      x[3] = u(rng);
      for (int c = 0; c < 3; ++c) x[static_cast<size_t>(c)] = x[3] * u(rng);  // premultiplied: colour ≤ alpha
    }
    std::array<double, 4> ftb{0, 0, 0, 0};
    for (const auto& x : s) composite_front_to_back(ftb, x);
    std::array<double, 4> btf{0, 0, 0, 0};  // back to front: dst = src + (1 − src.a)·dst
    for (auto it = s.rbegin(); it != s.rend(); ++it)
      for (int c = 0; c < 4; ++c) btf[static_cast<size_t>(c)] = (*it)[static_cast<size_t>(c)] + (1 - (*it)[3]) * btf[static_cast<size_t>(c)];
    for (int c = 0; c < 4; ++c) EXPECT_NEAR(ftb[static_cast<size_t>(c)], btf[static_cast<size_t>(c)], 1e-12);
  }
  // Opacity does not depend on order, colour does: red in front of blue is not blue in front of red.
  std::array<double, 4> rb{0, 0, 0, 0}, br{0, 0, 0, 0};
  const std::array<double, 4> red{0.5, 0, 0, 0.5}, blue{0, 0, 0.5, 0.5};
  composite_front_to_back(rb, red);
  composite_front_to_back(rb, blue);
  composite_front_to_back(br, blue);
  composite_front_to_back(br, red);
  EXPECT_DOUBLE_EQ(rb[3], br[3]);
  EXPECT_DOUBLE_EQ(rb[0], 0.5);
  EXPECT_DOUBLE_EQ(br[0], 0.25);
}

// ---------------------------------------------------------------------------------------------
// Ray-box intersection

TEST(RaycastBox, AxisParallelRaysHitExactlyAndMissCleanly) {
  const Vec3 lo{0, 0, 0}, hi{4, 2, 3};
  for (int a = 0; a < 3; ++a)
    for (double sgn : {1.0, -1.0}) {
      Ray r;
      r.origin = {1, 1, 1.5};
      r.origin[static_cast<size_t>(a)] = sgn > 0 ? -5 : hi[static_cast<size_t>(a)] + 5;
      r.dir = {0, 0, 0};
      r.dir[static_cast<size_t>(a)] = sgn;
      const BoxHit h = intersect_box(r, lo, hi);
      ASSERT_TRUE(h.hit) << a;
      EXPECT_EQ(h.t_near, 5.0);
      EXPECT_EQ(h.t_far, 5.0 + hi[static_cast<size_t>(a)]);
      // Shift the origin outside the slab of another axis: a miss, not NaN.
      Ray m = r;
      m.origin[static_cast<size_t>((a + 1) % 3)] = -0.5;
      EXPECT_FALSE(intersect_box(m, lo, hi).hit);
    }
}

TEST(RaycastBox, RaysStartingInsideGrazingAndTinyComponents) {
  const Vec3 lo{0, 0, 0}, hi{4, 2, 3};
  const BoxHit in = intersect_box({{1, 1, 1}, {1, 0, 0}}, lo, hi);
  ASSERT_TRUE(in.hit);
  EXPECT_EQ(in.t_near, 0.0);
  EXPECT_EQ(in.t_far, 3.0);
  // In the plane of the face y = 2, travelling along x: a closed box is hit over its full width.
  const BoxHit face = intersect_box({{-1, 2, 1}, {1, 0, 0}}, lo, hi);
  ASSERT_TRUE(face.hit);
  EXPECT_EQ(face.t_near, 1.0);
  EXPECT_EQ(face.t_far, 5.0);
  EXPECT_FALSE(intersect_box({{-1, std::nextafter(2.0, 3.0), 1}, {1, 0, 0}}, lo, hi).hit);
  // Touching one edge: a zero-length hit.
  const double s = std::sqrt(0.5);
  const BoxHit edge = intersect_box({{-1, 1, 1}, {s, s, 0}}, lo, hi);  // touches (0, 2) and leaves
  if (edge.hit) {
    EXPECT_NEAR(edge.t_far - edge.t_near, 0.0, 1e-12);
  }
  // Subnormal direction components divide to ±inf, never NaN.
  const BoxHit tiny = intersect_box({{-1, 1, 1}, {1, 1e-310, -1e-310}}, lo, hi);
  ASSERT_TRUE(tiny.hit);
  EXPECT_EQ(tiny.t_near, 1.0);
  EXPECT_EQ(tiny.t_far, 5.0);
  const BoxHit tiny_face = intersect_box({{-1, 0, 0}, {1, 1e-310, 0}}, lo, hi);  // starts on the face plane
  ASSERT_TRUE(tiny_face.hit);
  EXPECT_TRUE(std::isfinite(tiny_face.t_near) && std::isfinite(tiny_face.t_far));
  EXPECT_FALSE(intersect_box({{-1, 1, 1}, {-1, 0, 0}}, lo, hi).hit);  // pointing away
  EXPECT_FALSE(intersect_box({{1, 1, 1}, {0, 0, 0}}, lo, hi).hit);    // no direction
}

// ---------------------------------------------------------------------------------------------
// Whole renders of constant fields: analytic opacity for each ray's path length

TEST(RaycastRender, ConstantFieldGivesUniformImageWithAnalyticOpacityAlongEachAxis) {
  // Box extents 8 x 4 x 6 voxels (dims 9 x 5 x 7), spacing 1; one block per axis of B = 16.
  auto vol = make_volume({9, 5, 7}, 16, [](int, int64_t, int64_t, int64_t) { return 30000.0; }, [](int64_t) { return 16; });
  const auto tf = constant_tf({0.2f, 0.4f, 0.8f, 0.1f});
  RenderScene scene;
  scene.tf[0] = &tf;
  RenderOptions opt;
  opt.termination = 2;  // no early stop: the full path counts
  opt.step = 0.3;       // does not divide the path lengths: partial last steps are corrected
  const double extent[3] = {8, 4, 6};
  for (SampleMode mode : {SampleMode::nearest_block, SampleMode::interblock})
    for (int axis = 0; axis < 3; ++axis) {
      opt.mode = mode;
      const Camera cam = ortho_along(axis, vol, 8, 6, 1.5);  // the view lies inside the box's cross-section
      RenderStats st;
      auto img = raycast(vol, cam, scene, opt, &st);
      ASSERT_TRUE(img.ok()) << img.error().message;
      const double A = 1 - std::pow(0.9, extent[axis]);
      for (size_t i = 0; i < img->pixels.size(); i += 4) {
        EXPECT_NEAR(img->pixels[i + 3], A, 2e-6) << "axis " << axis << " pixel " << i / 4;
        EXPECT_NEAR(img->pixels[i + 0], 0.2 * A, 2e-6);
        EXPECT_NEAR(img->pixels[i + 2], 0.8 * A, 2e-6);
      }
      EXPECT_EQ(st.rays, 48);
      EXPECT_EQ(st.rays_hit, 48);
      EXPECT_EQ(st.samples, 48 * static_cast<int64_t>(std::ceil(extent[axis] / 0.3 - 1e-9)));
    }
}

TEST(RaycastRender, PerspectiveAndInsideStartingRaysMatchTheirOwnPathLengths) {
  auto vol = make_volume({9, 9, 9}, 8, [](int, int64_t, int64_t, int64_t) { return 1000.0; }, [](int64_t b) { return b % 2 ? 4 : 8; },
                         1, {0.5, 0.25, 1.0}, {-2, -1, -4});
  const auto tf = constant_tf({1, 1, 1, 0.05f});
  RenderScene scene;
  scene.tf[0] = &tf;
  RenderOptions opt;
  opt.termination = 2;
  opt.opacity_unit = 0.4;
  for (bool inside : {false, true}) {
    Camera cam;
    cam.target = {0, 0, 0};
    cam.eye = inside ? Vec3{-0.3, 0.2, 1.5} : Vec3{3, 4, 9};
    cam.fov_y_degrees = inside ? 120 : 40;
    cam.width = 17;
    cam.height = 13;
    RenderStats st;
    auto img = raycast(vol, cam, scene, opt, &st);
    ASSERT_TRUE(img.ok());
    int hit = 0;
    for (int y = 0; y < cam.height; ++y)
      for (int x = 0; x < cam.width; ++x) {
        const double L = path_length(camera_ray(cam, x, y), vol);
        hit += L > 0;
        const double A = 1 - std::pow(0.95, L / 0.4);
        EXPECT_NEAR(img->pixels[static_cast<size_t>(4 * (y * cam.width + x) + 3)], A, 3e-6) << inside << " " << x << " " << y;
      }
    EXPECT_GT(hit, 20);
    if (inside) {
      EXPECT_EQ(st.rays_hit, 17 * 13) << "every ray from inside the box hits it";
    }
  }
}

TEST(RaycastRender, GrazingRaysAlongAFaceAreFiniteAndClosedBoxed) {
  auto vol = make_volume({5, 5, 5}, 8, [](int, int64_t, int64_t, int64_t) { return 50.0; }, [](int64_t) { return 8; });
  const auto tf = constant_tf({1, 0, 0, 0.2f});
  RenderScene scene;
  scene.tf[0] = &tf;
  RenderOptions opt;
  opt.termination = 2;
  Camera cam;
  cam.projection = Projection::orthographic;
  cam.eye = {2, 4, 20};  // y = 4 is the top face; the middle row (y = 1 of 3) lies in its plane
  cam.target = {2, 4, 0};
  cam.ortho_height = 0.5;
  cam.width = 3;
  cam.height = 3;
  auto img = raycast(vol, cam, scene, opt);
  ASSERT_TRUE(img.ok());
  for (float p : img->pixels) EXPECT_TRUE(std::isfinite(p));
  const double A = 1 - std::pow(0.8, 4.0);
  for (int x = 0; x < 3; ++x) {
    EXPECT_EQ(img->pixels[static_cast<size_t>(4 * x + 3)], 0.0f) << "row above the face misses";
    EXPECT_NEAR(img->pixels[static_cast<size_t>(4 * (3 + x) + 3)], A, 2e-6) << "row in the face plane hits its full length";
    EXPECT_NEAR(img->pixels[static_cast<size_t>(4 * (6 + x) + 3)], A, 2e-6);
  }
}

TEST(RaycastRender, ZeroSizeViewportGivesEmptyImageWithoutError) {
  auto vol = make_volume({4, 4, 4}, 8, [](int, int64_t, int64_t, int64_t) { return 1.0; }, [](int64_t) { return 1; });
  const auto tf = constant_tf({1, 1, 1, 1});
  RenderScene scene;
  scene.tf[0] = &tf;
  for (auto wh : {std::pair{0, 10}, std::pair{10, 0}, std::pair{0, 0}}) {
    Camera cam;
    cam.width = wh.first;
    cam.height = wh.second;
    RenderStats st;
    st.rays = 99;
    auto img = raycast(vol, cam, scene, {}, &st);
    ASSERT_TRUE(img.ok()) << img.error().message;
    EXPECT_EQ(img->width, wh.first);
    EXPECT_EQ(img->height, wh.second);
    EXPECT_TRUE(img->pixels.empty());
    EXPECT_EQ(st.rays, 0);
    EXPECT_EQ(st.samples, 0);
  }
  Camera bad;
  bad.eye = bad.target;
  EXPECT_EQ(raycast(vol, bad, scene, {}).code(), ErrorCode::bad_argument);
  Camera up_parallel;
  up_parallel.up = {0, 0, 3};
  EXPECT_EQ(raycast(vol, up_parallel, scene, {}).code(), ErrorCode::bad_argument);
  Camera huge;
  huge.width = huge.height = 1 << 20;
  EXPECT_EQ(raycast(vol, huge, scene, {}).code(), ErrorCode::too_large);
  RenderOptions zero_step;
  zero_step.step = -1;
  EXPECT_EQ(raycast(vol, Camera{}, scene, zero_step).code(), ErrorCode::bad_argument);
}

// ---------------------------------------------------------------------------------------------
// Sampling: nearest block vs interblock interpolation

TEST(RaycastSampling, InterblockIsContinuousOnARampAcrossLevelsWhereNearestBlockJumps) {
  // 16 x 4 x 4, B = 8: block 0 at level 2 (samples at x = 0, 4), block 1 at level 8 (every voxel).
  auto vol = make_volume({16, 4, 4}, 8, [](int, int64_t x, int64_t, int64_t) { return 1000.0 * static_cast<double>(x); },
                         [](int64_t b) { return b == 0 ? 2 : 8; });
  const auto at = [&](double x, SampleMode m) {
    const FieldSample s = vol.sample({x, 1.3, 2.1}, m);
    EXPECT_TRUE(s.valid);
    return s.value[0];
  };
  const double eps = 1e-9;
  const double jump_nearest = at(8 + eps, SampleMode::nearest_block) - at(8 - eps, SampleMode::nearest_block);
  const double jump_inter = at(8 + eps, SampleMode::interblock) - at(8 - eps, SampleMode::interblock);
  EXPECT_NEAR(jump_nearest, 4000.0, 1e-3) << "the coarse block holds its last sample (x = 4) up to the face";
  EXPECT_LT(std::abs(jump_inter), 1e-4);
  // Over the whole line the interblock field is the ramp itself (linear between exact samples).
  double max_err = 0, max_step_inter = 0, max_step_nearest = 0;
  const double h = 1e-3;
  for (double x = 0; x <= 15; x += h) {
    max_err = std::max(max_err, std::abs(at(x, SampleMode::interblock) - 1000 * x));
    if (x + h <= 15) {
      max_step_inter = std::max(max_step_inter, std::abs(at(x + h, SampleMode::interblock) - at(x, SampleMode::interblock)));
      max_step_nearest = std::max(max_step_nearest, std::abs(at(x + h, SampleMode::nearest_block) - at(x, SampleMode::nearest_block)));
    }
  }
  EXPECT_LT(max_err, 1e-6);
  EXPECT_LT(max_step_inter, 1000 * h * 1.001);
  EXPECT_GT(max_step_nearest, 3000.0);
}

TEST(RaycastSampling, InterblockIsContinuousAroundCornersOfEightBlocksAtRandomLevels) {
  // A smooth non-linear field over 2 x 2 x 2 blocks of B = 8; random level per block. Along lines
  // through the shared corner region the largest difference between neighbouring samples must
  // shrink with the spacing h (continuity), while nearest_block keeps a jump of its coarse cells.
  const auto field = [](int, int64_t x, int64_t y, int64_t z) {
    return 20000 + 100.0 * x + 200.0 * y + 300.0 * z + 20.0 * static_cast<double>(x * y) - 10.0 * static_cast<double>(z * z);
  };
  std::mt19937 rng(7);
  for (int config = 0; config < 12; ++config) {
    std::array<int, 8> lv;
    for (auto& l : lv) l = 1 << (rng() % 4);
    lv[static_cast<size_t>(config % 8)] = 1;  // at least one very coarse block next to the others
    lv[static_cast<size_t>((config + 3) % 8)] = 8;
    auto vol = make_volume({16, 16, 16}, 8, field, [&](int64_t b) { return lv[static_cast<size_t>(b)]; });
    const auto max_step = [&](SampleMode m, double h, const Vec3& a, const Vec3& d) {
      double worst = 0, prev = vol.sample(a, m).value[0];
      for (double t = h; t <= 6; t += h) {
        const FieldSample s = vol.sample({a[0] + t * d[0], a[1] + t * d[1], a[2] + t * d[2]}, m);
        EXPECT_TRUE(s.valid);
        worst = std::max(worst, std::abs(s.value[0] - prev));
        prev = s.value[0];
      }
      return worst;
    };
    const std::array<Vec3, 4> dirs{Vec3{1, 0, 0}, Vec3{0, 1, 0}, Vec3{0, 0, 1}, Vec3{0.6, 0.48, 0.64}};
    double inter_coarse = 0, inter_fine = 0, nearest_fine = 0;
    for (const auto& d : dirs)
      for (double off : {0.0, 0.37, 1.9}) {
        const Vec3 a{5 + off * (d[0] == 0), 5.2 + off * (d[1] == 0), 4.9 + off * (d[2] == 0)};
        const Vec3 start{a[0] + (d[0] == 0 ? 2 : 0), a[1] + (d[1] == 0 ? 2 : 0), a[2] + (d[2] == 0 ? 2 : 0)};
        inter_coarse = std::max(inter_coarse, max_step(SampleMode::interblock, 1e-2, start, d));
        inter_fine = std::max(inter_fine, max_step(SampleMode::interblock, 1e-3, start, d));
        nearest_fine = std::max(nearest_fine, max_step(SampleMode::nearest_block, 1e-3, start, d));
      }
    EXPECT_LT(inter_fine, 0.2 * inter_coarse) << "config " << config << ": steps shrink with h (no jump)";
    EXPECT_LT(inter_fine, 20.0) << "config " << config;
    EXPECT_GT(nearest_fine, 1000.0) << "config " << config << ": nearest_block jumps at coarse faces";
  }
}

TEST(RaycastSampling, InterblockIsPlainTrilinearAtEqualLevelsAndExactInsideABlock) {
  const auto field = [](int, int64_t x, int64_t y, int64_t z) { return 500.0 * x + 70.0 * static_cast<double>(y * z) + 3.0 * static_cast<double>(x * x); };
  auto full = make_volume({12, 12, 12}, 4, field, [](int64_t) { return 4; });
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(0, 11);
  for (int i = 0; i < 200; ++i) {
    const Vec3 p{u(rng), u(rng), u(rng)};
    // Reference: trilinear interpolation of the full lattice.
    int i0[3];
    double fr[3];
    for (int a = 0; a < 3; ++a) {
      i0[a] = std::min(static_cast<int>(p[static_cast<size_t>(a)]), 10);
      fr[a] = p[static_cast<size_t>(a)] - i0[a];
    }
    double ref = 0;
    for (int k = 0; k < 8; ++k) {
      const int dx = k & 1, dy = (k >> 1) & 1, dz = k >> 2;
      const double w = (dx ? fr[0] : 1 - fr[0]) * (dy ? fr[1] : 1 - fr[1]) * (dz ? fr[2] : 1 - fr[2]);
      ref += w * std::round(field(0, i0[0] + dx, i0[1] + dy, i0[2] + dz));
    }
    EXPECT_NEAR(full.sample(p, SampleMode::interblock).value[0], ref, 1e-7);
  }
  // Mixed levels: inside a block's own sample extent the value is that block's alone.
  auto mixed = make_volume({12, 12, 12}, 4, field, [](int64_t b) { return b == 13 ? 4 : 1; });  // block (1,1,1) fine, all others level 1
  for (int i = 0; i < 100; ++i) {
    std::uniform_real_distribution<double> in(4, 7);
    const Vec3 p{in(rng), in(rng), in(rng)};
    EXPECT_EQ(mixed.sample(p, SampleMode::interblock).value[0], mixed.sample(p, SampleMode::nearest_block).value[0]);
  }
}

// ---------------------------------------------------------------------------------------------
// What the scene calls for, and nothing else

TEST(RaycastRender, UnlitSceneEvaluatesNoGradientsLitSceneDoes) {
  auto vol = make_volume({16, 16, 16}, 8, [](int, int64_t x, int64_t y, int64_t) { return 2000.0 * static_cast<double>(x + y); },
                         [](int64_t b) { return b % 3 ? 8 : 4; });
  const auto tf = preset("grey", 0, 65535).value();
  RenderScene scene;
  scene.tf[0] = &tf;
  Camera cam;
  cam.eye = {20, 12, 30};
  cam.target = {7.5, 7.5, 7.5};
  cam.width = cam.height = 16;
  RenderStats unlit_stats, lit_stats;
  auto unlit = raycast(vol, cam, scene, {}, &unlit_stats);
  scene.lighting.enabled = true;
  scene.lighting.specular = 0.3;
  scene.lighting.direction = {0, 0, 1};
  auto lit = raycast(vol, cam, scene, {}, &lit_stats);
  ASSERT_TRUE(unlit.ok() && lit.ok());
  EXPECT_EQ(unlit_stats.gradient_evaluations, 0);
  EXPECT_GT(unlit_stats.samples, 1000);
  EXPECT_GT(lit_stats.gradient_evaluations, 1000);
  EXPECT_LE(lit_stats.gradient_evaluations, lit_stats.samples);
  double diff = 0;
  for (size_t i = 0; i < lit->pixels.size(); ++i) diff = std::max(diff, static_cast<double>(std::abs(lit->pixels[i] - unlit->pixels[i])));
  EXPECT_GT(diff, 0.01) << "lighting changes the image";
}

TEST(RaycastRender, FullyTransparentSecondFieldChangesNothingAndIsNeverSampled) {
  const auto code = [](int f, int64_t x, int64_t y, int64_t z) {
    return f == 0 ? 2000.0 * static_cast<double>(x) + 100.0 * static_cast<double>(y + z) : 60000.0 - 3000.0 * static_cast<double>(z);
  };
  const auto levels = [](int64_t b) { return b % 2 ? 2 : 8; };
  auto one = make_volume({16, 12, 12}, 8, code, levels, 1);
  auto two = make_volume({16, 12, 12}, 8, code, levels, 2);
  const auto tf0 = preset("grey", 0, 65535).value();
  const auto clear = preset("transparent", 0, 65535).value();
  const auto red = constant_tf({1, 0, 0, 0.3f});
  Camera cam;
  cam.eye = {30, 20, 25};
  cam.target = {7.5, 5.5, 5.5};
  cam.width = cam.height = 12;
  RenderScene s1;
  s1.tf[0] = &tf0;
  s1.lighting.enabled = true;
  RenderScene s2 = s1;
  s2.tf[1] = &clear;
  s2.weight = 0.3;  // would halve-ish the first field if the transparent field were blended in
  RenderStats st1, st2;
  auto a = raycast(one, cam, s1, {}, &st1);
  auto b = raycast(two, cam, s2, {}, &st2);
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_EQ(a->pixels, b->pixels);
  EXPECT_EQ(st1.field_samples, st2.field_samples);
  EXPECT_EQ(st1.gradient_evaluations, st2.gradient_evaluations);
  // A visible second field does change the image (so the comparison above can fail).
  s2.tf[1] = &red;
  RenderStats st3;
  auto c = raycast(two, cam, s2, {}, &st3);
  ASSERT_TRUE(c.ok());
  EXPECT_NE(a->pixels, c->pixels);
  EXPECT_GT(st3.field_samples, st1.field_samples);
}

TEST(RaycastRender, TwoFieldsBlendWithTheConvexWeightBeforeCompositing) {
  auto vol = make_volume({5, 5, 5}, 8, [](int f, int64_t, int64_t, int64_t) { return f ? 100.0 : 200.0; }, [](int64_t) { return 8; }, 2);
  const auto red = constant_tf({1, 0, 0, 0.2f}), blue = constant_tf({0, 0, 1, 0.4f});
  RenderScene scene;
  scene.tf = {&red, &blue};
  scene.weight = 0.25;
  RenderOptions opt;
  opt.termination = 2;
  auto img = raycast(vol, ortho_along(2, vol, 4, 4, 1), scene, opt);
  ASSERT_TRUE(img.ok());
  const double alpha = 0.25 * 0.2 + 0.75 * 0.4;
  const double A = 1 - std::pow(1 - alpha, 4.0);  // path length 4 voxels, unit 1
  EXPECT_NEAR(img->pixels[3], A, 2e-6);
  EXPECT_NEAR(img->pixels[0], 0.25 * 0.2 / alpha * A, 2e-6);
  EXPECT_NEAR(img->pixels[2], 0.75 * 0.4 / alpha * A, 2e-6);
  EXPECT_EQ(img->pixels[1], 0.0f);
  scene.weight = 1.5;
  EXPECT_EQ(raycast(vol, ortho_along(2, vol, 4, 4, 1), scene, opt).code(), ErrorCode::bad_argument);
}

TEST(RaycastRender, UnloadedBlocksAreSkippedAndContributeNothing) {
  // 32 x 8 x 8, B = 8: blocks 1 and 2 (x in [8, 24)) not loaded.
  const auto code = [](int, int64_t x, int64_t, int64_t) { return x >= 8 && x < 24 ? 100.0 : 40000.0; };
  auto holes = make_volume({32, 8, 8}, 8, code, [](int64_t b) { return b == 1 || b == 2 ? 0 : 8; });
  auto loaded = make_volume({32, 8, 8}, 8, code, [](int64_t) { return 8; });
  // Opaque enough to see, transparent for the value the middle blocks hold.
  const auto tf = TransferFunction::make({{0, {0, 1, 0, 0}}, {1000, {0, 1, 0, 0}}, {1001, {0, 1, 0, 0.05f}}}).value();
  RenderScene scene;
  scene.tf[0] = &tf;
  RenderOptions opt;
  opt.termination = 2;
  opt.mode = SampleMode::nearest_block;
  const Camera cam = ortho_along(0, holes, 6, 6, 4);
  RenderStats sh, sl;
  auto a = raycast(holes, cam, scene, opt, &sh);
  auto b = raycast(loaded, cam, scene, opt, &sl);
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_EQ(sh.blocks_skipped, 2 * 36);
  EXPECT_EQ(sl.blocks_skipped, 0);
  EXPECT_LT(sh.samples, sl.samples * 2 / 3);
  EXPECT_EQ(a->pixels, b->pixels) << "a transparent loaded block and an unloaded one look the same";
  const double A = 1 - std::pow(0.95, 8.0 + 7.0);  // the loaded blocks' path: [0, 8] and [24, 31]
  EXPECT_NEAR(a->pixels[3], A, 2e-6);
  // Interblock mode: still skipped, still nothing drawn from the holes themselves.
  opt.mode = SampleMode::interblock;
  RenderStats si;
  auto c = raycast(holes, cam, scene, opt, &si);
  ASSERT_TRUE(c.ok());
  EXPECT_EQ(si.blocks_skipped, 2 * 36);
  EXPECT_NEAR(c->pixels[3], A, 2e-6);
  // Every block unloaded: nothing sampled at all.
  auto none = make_volume({32, 8, 8}, 8, code, [](int64_t) { return 0; });
  RenderStats sn;
  auto d = raycast(none, cam, scene, opt, &sn);
  ASSERT_TRUE(d.ok());
  EXPECT_EQ(sn.samples, 0);
  EXPECT_EQ(sn.blocks_skipped, 4 * 36);
  for (float p : d->pixels) EXPECT_EQ(p, 0.0f);
}

TEST(RaycastRender, EarlyTerminationStopsAtTheThresholdAndAdaptiveStepsKeepOpacity) {
  auto vol = make_volume({32, 8, 8}, 8, [](int, int64_t, int64_t, int64_t) { return 9000.0; }, [](int64_t b) { return b < 2 ? 2 : 8; });
  const auto dense = constant_tf({1, 1, 1, 0.5f});
  RenderScene scene;
  scene.tf[0] = &dense;
  const Camera cam = ortho_along(0, vol, 4, 4, 4);
  RenderOptions opt;
  RenderStats early, full;
  auto a = raycast(vol, cam, scene, opt, &early);
  opt.termination = 2;
  auto b = raycast(vol, cam, scene, opt, &full);
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_EQ(early.rays_terminated, 16);
  EXPECT_EQ(full.rays_terminated, 0);
  EXPECT_LT(early.samples * 3, full.samples);
  EXPECT_GE(a->pixels[3], 0.99f);
  EXPECT_LT(a->pixels[3], 0.9999f);
  EXPECT_NEAR(b->pixels[3], 1 - std::pow(0.5, 31.0), 1e-6);
  // Adaptive step: 4x longer steps in the level-2 blocks (B/λ = 4), same analytic opacity.
  const auto thin = constant_tf({1, 1, 1, 0.02f});
  scene.tf[0] = &thin;
  RenderStats fixed_st, adaptive_st;
  auto c = raycast(vol, cam, scene, opt, &fixed_st);
  opt.adaptive_step = true;
  auto d = raycast(vol, cam, scene, opt, &adaptive_st);
  ASSERT_TRUE(c.ok() && d.ok());
  // Default step 0.5: 16 + 16 samples in the coarse blocks, 16 + 14 in the fine ones; adaptive: 4 + 4 + 16 + 14.
  EXPECT_EQ(fixed_st.samples, 16 * (32 + 30));
  EXPECT_EQ(adaptive_st.samples, 16 * (8 + 30));
  const double A = 1 - std::pow(0.98, 31.0);
  EXPECT_NEAR(c->pixels[3], A, 2e-6);
  EXPECT_NEAR(d->pixels[3], A, 2e-6);
}

TEST(RaycastRender, OutputDoesNotDependOnTheThreadCount) {
  auto vol = make_volume({20, 16, 12}, 8, [](int, int64_t x, int64_t y, int64_t z) { return 1500.0 * static_cast<double>(x + y) + 900.0 * static_cast<double>(z); },
                         [](int64_t b) { return 1 << (b % 4); });
  const auto tf = preset("grey", 0, 65535).value();
  RenderScene scene;
  scene.tf[0] = &tf;
  scene.lighting.enabled = true;
  Camera cam;
  cam.eye = {-10, 25, 30};
  cam.target = {10, 8, 6};
  cam.width = 24;
  cam.height = 20;
  const char* old = std::getenv("TVZ_THREADS");
  const std::string saved = old ? old : "";
  setenv("TVZ_THREADS", "1", 1);
  RenderStats s1, s3;
  auto a = raycast(vol, cam, scene, {}, &s1);
  setenv("TVZ_THREADS", "3", 1);
  auto b = raycast(vol, cam, scene, {}, &s3);
  if (old) setenv("TVZ_THREADS", saved.c_str(), 1);
  else unsetenv("TVZ_THREADS");
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_EQ(a->pixels, b->pixels);
  EXPECT_EQ(s1.samples, s3.samples);
  EXPECT_EQ(s1.gradient_evaluations, s3.gradient_evaluations);
  float amax = 0;
  for (size_t i = 3; i < a->pixels.size(); i += 4) amax = std::max(amax, a->pixels[i]);
  EXPECT_GT(amax, 0.1f) << "the scene shows something";
}

// ---------------------------------------------------------------------------------------------
// Construction and the archive loader

TEST(RaycastVolume, RejectsBadConstructionAndBlocks) {
  EXPECT_EQ(MultiresVolume::make({0, 4, 4}, {0, 0, 0}, {1, 1, 1}, 8, {{}}).code(), ErrorCode::bad_dims);
  EXPECT_EQ(MultiresVolume::make({1 << 20, 1 << 20, 1 << 20}, {0, 0, 0}, {1, 1, 1}, 8, {{}}).code(), ErrorCode::bad_dims);
  EXPECT_EQ(MultiresVolume::make({4, 4, 4}, {0, 0, 0}, {1, 1, 1}, 6, {{}}).code(), ErrorCode::bad_argument);
  EXPECT_EQ(MultiresVolume::make({4, 4, 4}, {0, 0, 0}, {1, 0, 1}, 8, {{}}).code(), ErrorCode::bad_argument);
  EXPECT_EQ(MultiresVolume::make({4, 4, 4}, {0, 0, 0}, {1, 1, 1}, 8, {}).code(), ErrorCode::bad_argument);
  EXPECT_EQ(MultiresVolume::make({4, 4, 4}, {0, 0, 0}, {1, 1, 1}, 8, {{1, 0, 16}}).code(), ErrorCode::bad_argument);
  EXPECT_EQ(MultiresVolume::make({1 << 13, 1 << 13, 1 << 13}, {0, 0, 0}, {1, 1, 1}, 1, {{}}).code(), ErrorCode::too_large);
  auto v = MultiresVolume::make({8, 8, 8}, {0, 0, 0}, {1, 1, 1}, 4, {{0, 1, 12}});
  ASSERT_TRUE(v.ok());
  std::vector<uint16_t> eight(8, 7), big(8, 4096);
  std::vector<std::span<const uint16_t>> ok{eight}, wrong{std::span<const uint16_t>(eight).first(7)}, over{big};
  EXPECT_TRUE(v->set_block(3, 2, ok).ok());
  EXPECT_EQ(v->level(3), 2);
  EXPECT_EQ(v->set_block(8, 2, ok).code(), ErrorCode::bad_argument);
  EXPECT_EQ(v->set_block(3, 3, ok).code(), ErrorCode::bad_argument);
  EXPECT_EQ(v->set_block(3, 8, ok).code(), ErrorCode::bad_argument);
  EXPECT_EQ(v->set_block(3, 2, wrong).code(), ErrorCode::bad_argument);
  EXPECT_EQ(v->set_block(3, 2, over).code(), ErrorCode::bad_argument) << "code above 2^12 - 1";
  EXPECT_FALSE(v->sample({std::nan(""), 1, 1}, SampleMode::interblock).valid);
  EXPECT_FALSE(v->sample({-1, 1, 1}, SampleMode::interblock).valid);
  EXPECT_FALSE(v->sample({1, 1, 1}, SampleMode::interblock).valid) << "block 0 is not loaded";
  EXPECT_TRUE(v->set_block(3, 0, {}).ok());
  EXPECT_EQ(v->level(3), 0);
}

TEST(RaycastVolume, AnAbsentBlockFailsToLoadAtLevelOneAsAtEveryOtherLevel) {
  // Two time nodes: node 0 spans steps 0-1 with block 0 absent (stats but no data), node 1 is
  // step 1's leaf coded on its own. Level 1 reads only statistics, yet must not make an absent
  // block loadable.
  archive::ArchiveLayout layout;
  layout.dims = {16, 8, 8};
  layout.block_size = 8;
  layout.group_size = 2;
  layout.fields = 1;
  std::vector<uint16_t> block(512);
  for (size_t i = 0; i < block.size(); ++i) block[i] = static_cast<uint16_t>(1000 + 37 * i);
  const auto own = [&] {
    archive::BlockPayload p;
    codec::LevelOffsets ends;
    EXPECT_TRUE(codec::encode_block(block.data(), 8, 0, p.bytes, &ends).ok());
    for (int i = 0; i < ends.count; ++i) p.level_ends[static_cast<size_t>(i)] = ends.end[static_cast<size_t>(i)];
    p.stats = preprocess::block_stats(block.data(), 8, {8, 8, 8});
    return p;
  };
  std::vector<std::vector<archive::BlockPayload>> n0(1), n1(1);
  archive::BlockPayload absent;
  absent.stats = preprocess::block_stats(block.data(), 8, {8, 8, 8});
  archive::set_block_mode(absent.stats, archive::BlockMode::absent);
  n0[0].push_back(absent);
  n0[0].push_back(own());
  n1[0].push_back(own());
  n1[0].push_back(own());
  archive::TimeNode t0, t1;
  t0.first_step = 0;
  t0.last_step = 1;
  t1.first_step = t1.last_step = 1;
  t1.parent = 0;
  const auto path = (std::filesystem::temp_directory_path() / ("tvz_test_raycast_absent_" + std::to_string(::getpid()) + ".tvz")).string();
  {
    auto w = archive::ArchiveWriter::create(path, layout, "{}");
    ASSERT_TRUE(w.ok()) << w.error().message;
    ASSERT_TRUE((*w)->add_node(t0, n0).ok());
    ASSERT_TRUE((*w)->add_node(t1, n1).ok());
    ASSERT_TRUE((*w)->finish().ok());
  }
  auto reader = archive::ArchiveReader::open(path);
  std::filesystem::remove(path);
  ASSERT_TRUE(reader.ok()) << reader.error().message;
  EXPECT_EQ(level1_block_mean(**reader, 0, 0, 0).code(), ErrorCode::corrupt);
  auto m = level1_block_mean(**reader, 0, 0, 1);
  ASSERT_TRUE(m.ok()) << m.error().message;
  EXPECT_EQ(*m, (*reader)->stats(0, 0, 1).mean);
  for (int level : {1, 2, 8}) {
    LodSelection lod;
    lod.level = {level, level};
    EXPECT_EQ(load_multires_volume(**reader, 0, {0}, {{0, 65535, 16}}, {0, 0, 0}, {1, 1, 1}, lod).code(), ErrorCode::corrupt)
        << "level " << level;
    EXPECT_TRUE(load_multires_volume(**reader, 1, {0}, {{0, 65535, 16}}, {0, 0, 0}, {1, 1, 1}, lod).ok()) << "level " << level;
  }
}

TEST(RaycastVolume, ArchiveLoaderDecodesLevelsAboveOneLikePointSamplingAndLevelOneAsTheBlockMean) {
  // 20 x 16 x 12 (edge blocks in x and z), B = 8, lossless, one node, one field.
  archive::ArchiveLayout layout;
  layout.dims = {20, 16, 12};
  layout.block_size = 8;
  layout.group_size = 2;
  layout.fields = 1;
  const auto code = [](int, int64_t x, int64_t y, int64_t z) { return 300.0 * static_cast<double>(x) + 11.0 * static_cast<double>(y * y) + 97.0 * static_cast<double>(z); };
  std::vector<uint16_t> full(20 * 16 * 12);
  for (int64_t z = 0; z < 12; ++z)
    for (int64_t y = 0; y < 16; ++y)
      for (int64_t x = 0; x < 20; ++x) full[static_cast<size_t>(x + 20 * (y + 16 * z))] = static_cast<uint16_t>(code(0, x, y, z));
  std::vector<std::vector<archive::BlockPayload>> node(1);
  const auto grid = preprocess::block_grid(layout.dims, 8);
  for (int64_t bz = 0; bz < grid[2]; ++bz)
    for (int64_t by = 0; by < grid[1]; ++by)
      for (int64_t bx = 0; bx < grid[0]; ++bx) {
        std::vector<uint16_t> block(512);
        const auto extent = preprocess::extract_block(full.data(), layout.dims, 8, bx, by, bz, block.data());
        archive::BlockPayload p;
        codec::LevelOffsets ends;
        ASSERT_TRUE(codec::encode_block(block.data(), 8, 0, p.bytes, &ends).ok());
        for (int i = 0; i < ends.count; ++i) p.level_ends[static_cast<size_t>(i)] = ends.end[static_cast<size_t>(i)];
        p.stats = preprocess::block_stats(block.data(), 8, extent);
        node[0].push_back(std::move(p));
      }
  const auto path = (std::filesystem::temp_directory_path() / ("tvz_test_raycast_" + std::to_string(::getpid()) + ".tvz")).string();
  {
    auto w = archive::ArchiveWriter::create(path, layout, "{}");
    ASSERT_TRUE(w.ok()) << w.error().message;
    ASSERT_TRUE((*w)->add_node({}, node).ok());
    ASSERT_TRUE((*w)->finish().ok());
  }
  auto reader = archive::ArchiveReader::open(path);
  ASSERT_TRUE(reader.ok()) << reader.error().message;
  LodSelection lod;
  const int64_t nb = grid[0] * grid[1] * grid[2];
  for (int64_t b = 0; b < nb; ++b) lod.level.push_back(b == 4 ? 0 : 1 << (b % 4));
  auto vol = load_multires_volume(**reader, 0, {0}, {{0, 65535, 16}}, {0, 0, 0}, {1, 1, 1}, lod);
  ASSERT_TRUE(vol.ok()) << vol.error().message;
  auto ref = make_volume(layout.dims, 8, code, [&](int64_t b) { return lod.level[static_cast<size_t>(b)]; });
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> ux(0, 19), uy(0, 15), uz(0, 11);
  int compared = 0;
  for (int i = 0; i < 300; ++i) {
    const Vec3 p{ux(rng), uy(rng), uz(rng)};
    const FieldSample a = vol->sample(p, SampleMode::interblock), b = ref.sample(p, SampleMode::interblock);
    ASSERT_EQ(a.valid, b.valid);
    if (a.valid) {
      EXPECT_EQ(a.value[0], b.value[0]);
      ++compared;
    }
  }
  EXPECT_GT(compared, 200);
  // Level-1 blocks (0 and 8; 8 is an edge block in x and z) hold the mean of their voxels inside
  // the grid, rounded, computed here on its own, and not the corner voxel the codec's level 1 is.
  for (int64_t b : {int64_t{0}, int64_t{8}}) {
    ASSERT_EQ(lod.level[static_cast<size_t>(b)], 1);
    const int64_t x0 = (b % 3) * 8, y0 = ((b / 3) % 2) * 8, z0 = (b / 6) * 8;
    uint64_t sum = 0, n = 0;
    for (int64_t z = z0; z < std::min<int64_t>(z0 + 8, 12); ++z)
      for (int64_t y = y0; y < std::min<int64_t>(y0 + 8, 16); ++y)
        for (int64_t x = x0; x < std::min<int64_t>(x0 + 8, 20); ++x, ++n) sum += full[static_cast<size_t>(x + 20 * (y + 16 * z))];
    const double mean = static_cast<double>((sum + n / 2) / n);
    const Vec3 p{static_cast<double>(x0) + 1.5, static_cast<double>(y0) + 2.5, static_cast<double>(z0) + 1.0};
    const FieldSample a = vol->sample(p, SampleMode::nearest_block);
    ASSERT_TRUE(a.valid);
    EXPECT_EQ(a.value[0], mean) << "block " << b;
    EXPECT_GT(std::abs(a.value[0] - full[static_cast<size_t>(x0 + 20 * (y0 + 16 * z0))]), 500.0) << "block " << b << " is not its corner";
    auto m = level1_block_mean(**reader, 0, 0, b);
    ASSERT_TRUE(m.ok());
    EXPECT_EQ(*m, static_cast<uint16_t>(mean));
  }
  EXPECT_EQ(level1_block_mean(**reader, 1, 0, 0).code(), ErrorCode::bad_argument);
  EXPECT_EQ(level1_block_mean(**reader, 0, 1, 0).code(), ErrorCode::bad_argument);
  EXPECT_EQ(level1_block_mean(**reader, 0, 0, nb).code(), ErrorCode::bad_argument);
  lod.level.pop_back();
  EXPECT_EQ(load_multires_volume(**reader, 0, {0}, {{0, 65535, 16}}, {0, 0, 0}, {1, 1, 1}, lod).code(), ErrorCode::bad_argument);
  EXPECT_EQ(load_multires_volume(**reader, 1, {0}, {{0, 65535, 16}}, {0, 0, 0}, {1, 1, 1}, lod).code(), ErrorCode::bad_argument);
  std::filesystem::remove(path);
}

// ---------------------------------------------------------------------------------------------
// Empty-space skipping, tiles, the fast opacity correction

TEST(RaycastOpacity, FastCorrectionMatchesTheLibmFormWithin1e13) {
  double worst = 0;
  for (int i = 0; i <= 4000; ++i)
    for (double ratio : {1e-9, 1e-3, 0.25, 0.4999999, 0.5, 0.73, 1.0 + 1e-12, 1.7, 8.0, 31.0, 1000.0}) {
      // Uniform α and α spread over decades towards 0 and towards 1.
      for (double a : {i / 4000.0, std::pow(10.0, -i / 250.0), 1 - std::pow(10.0, -i / 250.0)}) {
        const double e = opacity_correction(a, ratio), f = opacity_correction_fast(a, ratio);
        ASSERT_TRUE(std::isfinite(f)) << a << " " << ratio;
        worst = std::max(worst, std::abs(e - f));
      }
    }
  EXPECT_LE(worst, 1e-13);
  EXPECT_EQ(opacity_correction_fast(0, 0.5), 0);
  EXPECT_EQ(opacity_correction_fast(1, 0.5), 1);
  EXPECT_EQ(opacity_correction_fast(0.3, 1), 0.3);
  EXPECT_EQ(opacity_correction_fast(0.3, 0), 0);
  EXPECT_EQ(opacity_correction_fast(std::nan(""), 0.5), 0);
  EXPECT_EQ(opacity_correction_fast(0.3, std::nan("")), 0);
  EXPECT_EQ(opacity_correction_fast(1.5, 0.5), 1);
}

namespace {

// Mixed levels 1..8 with some blocks unloaded; deterministic.
int mixed_level(int64_t b) {
  static const int kLevels[] = {8, 4, 8, 2, 1, 8, 0, 4, 8, 8, 2, 4, 1, 8, 4, 0, 8, 2};
  return kLevels[b % 18];
}

}  // namespace

TEST(RaycastSkipping, CodeRangeCoversEveryValueSampledInItsBoxIncludingTheInterblockReach) {
  // Random codes at mixed levels: the range a cell reports must hold sample()'s value at any
  // position in the cell, in both modes (interblock blends neighbours in the gaps).
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> code(0, 65535);
  std::vector<double> noise(40 * 36 * 28);
  for (auto& n : noise) n = code(rng);
  auto vol = make_volume({40, 36, 28}, 8, [&](int, int64_t x, int64_t y, int64_t z) { return noise[static_cast<size_t>(x + 40 * (y + 36 * z))]; },
                         mixed_level);
  std::uniform_real_distribution<double> unit(0, 1);
  int checked = 0, unloaded = 0;
  for (SampleMode mode : {SampleMode::interblock, SampleMode::nearest_block})
    for (int64_t cz = 0; cz < 7; ++cz)
      for (int64_t cy = 0; cy < 9; ++cy)
        for (int64_t cx = 0; cx < 10; ++cx) {
          const std::array<int64_t, 3> lo{cx * 4, cy * 4, cz * 4};
          const std::array<int64_t, 3> hi{std::min<int64_t>(lo[0] + 4, 39), std::min<int64_t>(lo[1] + 4, 35), std::min<int64_t>(lo[2] + 4, 27)};
          const auto r = vol.code_range(0, lo, hi, mode);
          for (int k = 0; k < 40; ++k) {
            Vec3 p;
            for (int a = 0; a < 3; ++a)
              p[static_cast<size_t>(a)] = static_cast<double>(lo[static_cast<size_t>(a)]) +
                                          unit(rng) * static_cast<double>(hi[static_cast<size_t>(a)] - lo[static_cast<size_t>(a)]);
            if (k == 0) p = {static_cast<double>(hi[0]) - 1e-9, static_cast<double>(hi[1]) - 1e-9, static_cast<double>(hi[2]) - 1e-9};
            const FieldSample s = vol.sample(p, mode);
            if (!r.any) {
              EXPECT_FALSE(s.valid) << "an unloaded cell has no value";
              ++unloaded;
              continue;
            }
            if (!s.valid) continue;
            EXPECT_GE(s.value[0], vol.value_of_code(0, r.min) - 1e-6) << cx << " " << cy << " " << cz;
            EXPECT_LE(s.value[0], vol.value_of_code(0, r.max) + 1e-6) << cx << " " << cy << " " << cz;
            ++checked;
          }
        }
  EXPECT_GT(checked, 20000);
  EXPECT_GT(unloaded, 0);
  // The reach across a face: a block of zeros below a block of 60000, the lower one coarse (its
  // gap is wide). The lower block's last cell reads only zeros itself, but interblock blends the
  // upper block in: its range must include 60000, nearest_block's must not.
  auto step = make_volume({32, 8, 8}, 16, [](int, int64_t x, int64_t, int64_t) { return x < 16 ? 0.0 : 60000.0; },
                          [](int64_t b) { return b == 0 ? 2 : 16; });
  const auto ib = step.code_range(0, {12, 0, 0}, {16, 4, 4}, SampleMode::interblock);
  const auto nb = step.code_range(0, {12, 0, 0}, {16, 4, 4}, SampleMode::nearest_block);
  ASSERT_TRUE(ib.any && nb.any);
  EXPECT_EQ(ib.min, 0);
  EXPECT_EQ(ib.max, 60000);
  EXPECT_EQ(nb.max, 0);
  EXPECT_EQ(step.code_range(0, {0, 0, 0}, {4, 4, 4}, SampleMode::interblock).max, 0) << "far from the face: own samples only";
  EXPECT_FALSE(step.code_range(0, {40, 0, 0}, {41, 1, 1}, SampleMode::interblock).any) << "outside the grid";
}

TEST(RaycastSkipping, SkippingEmptyCellsLeavesImageAndCountersBitIdenticalOnSparseScenes) {
  // Two blobs in a large box, mixed levels (some blocks unloaded), and a step whose transition
  // band is visible only through interpolation across block faces; the image size is not a
  // multiple of the 16-pixel tile. Every combination of mode, lighting, adaptive step and one or
  // two fields must give the same pixels and counters with and without skipping, and skipping
  // must pass over most positions.
  const auto blob = [](int f, int64_t x, int64_t y, int64_t z) {
    const double d1 = std::hypot(static_cast<double>(x) - 12, static_cast<double>(y) - 10, static_cast<double>(z) - 9);
    const double d2 = std::hypot(static_cast<double>(x) - 30, static_cast<double>(y) - 24, static_cast<double>(z) - 18);
    const double b = 60000 * std::exp(-0.08 * std::min(d1, d2) * std::min(d1, d2));
    return f == 0 ? b : (x >= 24 ? 50000.0 : 0.0);
  };
  auto vol = make_volume({40, 36, 28}, 8, blob, mixed_level, 2);
  // Visible only well inside the blobs (and, for field 1, in the 20000..30000 band of the step).
  const auto tf0 = TransferFunction::make({{0, {0, 0, 0, 0}}, {30000, {0.2f, 0.7f, 0.3f, 0}}, {50000, {0.9f, 0.6f, 0.1f, 0.8f}}}).value();
  const auto tf1 = TransferFunction::make({{19000, {0.1f, 0.2f, 0.9f, 0}}, {25000, {0.1f, 0.3f, 0.9f, 0.6f}}, {31000, {0.1f, 0.2f, 0.9f, 0}}}).value();
  Camera cam;
  cam.eye = {-14, 40, 52};
  cam.target = {20, 17, 13};
  cam.fov_y_degrees = 45;
  cam.width = 37;
  cam.height = 23;
  int cases = 0;
  for (SampleMode mode : {SampleMode::interblock, SampleMode::nearest_block})
    for (bool lit : {false, true})
      for (bool adaptive : {false, true})
        for (int fields : {1, 2}) {
          SCOPED_TRACE(::testing::Message() << "mode " << static_cast<int>(mode) << " lit " << lit << " adaptive " << adaptive << " fields " << fields);
          RenderScene scene;
          scene.tf[0] = &tf0;
          if (fields == 2) scene.tf[1] = &tf1;
          scene.weight = 0.6;
          scene.lighting.enabled = lit;
          scene.lighting.specular = lit ? 0.3 : 0;
          RenderOptions on, off;
          on.mode = off.mode = mode;
          on.adaptive_step = off.adaptive_step = adaptive;
          off.skip_empty = false;
          RenderStats s_on, s_off;
          auto a = raycast(vol, cam, scene, on, &s_on);
          auto b = raycast(vol, cam, scene, off, &s_off);
          ASSERT_TRUE(a.ok() && b.ok());
          EXPECT_EQ(a->pixels, b->pixels);
          EXPECT_EQ(s_on.samples, s_off.samples);
          EXPECT_EQ(s_on.field_samples, s_off.field_samples);
          EXPECT_EQ(s_on.gradient_evaluations, s_off.gradient_evaluations);
          EXPECT_EQ(s_on.rays_terminated, s_off.rays_terminated);
          EXPECT_EQ(s_on.rays_hit, s_off.rays_hit);
          EXPECT_EQ(s_off.samples_skipped, 0);
          EXPECT_GT(s_on.samples_skipped, s_on.samples / 3) << "most of the box is transparent";
          float amax = 0;
          for (size_t i = 3; i < a->pixels.size(); i += 4) amax = std::max(amax, a->pixels[i]);
          EXPECT_GT(amax, 0.2f) << "the blobs are drawn";
          ++cases;
        }
  EXPECT_EQ(cases, 16);
}

TEST(RaycastSkipping, TheInterblockBandAcrossAFaceIsDrawnWithSkipping) {
  // A field that is 0 in the lower (coarse) block and 60000 in the upper one, a TF opaque only
  // around 30000: the only visible values are blends in the lower block's gap, in cells whose own
  // samples are all 0. Skipping must keep them: the image is not empty and equals the unskipped.
  auto vol = make_volume({32, 16, 16}, 16, [](int, int64_t x, int64_t, int64_t) { return x < 16 ? 0.0 : 60000.0; },
                         [](int64_t b) { return b == 0 ? 2 : 16; });
  const auto tf = TransferFunction::make({{25000, {1, 0.5f, 0, 0}}, {30000, {1, 0.5f, 0, 0.9f}}, {35000, {1, 0.5f, 0, 0}}}).value();
  RenderScene scene;
  scene.tf[0] = &tf;
  const Camera cam = ortho_along(2, vol, 40, 20, 18);
  RenderOptions on, off;
  off.skip_empty = false;
  RenderStats s_on;
  auto a = raycast(vol, cam, scene, on, &s_on);
  auto b = raycast(vol, cam, scene, off);
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_EQ(a->pixels, b->pixels);
  float amax = 0;
  for (size_t i = 3; i < a->pixels.size(); i += 4) amax = std::max(amax, a->pixels[i]);
  EXPECT_GT(amax, 0.5f) << "the blend band in the gap is visible";
  EXPECT_GT(s_on.samples_skipped, 0);
}

// ---------------------------------------------------------------------------------------------
// Slice planes (render/slices.hpp)

TEST(RaycastSlices, ParseFormatRoundTripAndErrorsNameTheItem) {
  auto s = parse_slices("x=0.5,z=0.25,opacity=0.8");
  ASSERT_TRUE(s.ok()) << s.error().message;
  EXPECT_TRUE(s->plane[0].on && !s->plane[1].on && s->plane[2].on);
  EXPECT_EQ(s->plane[2].position, 0.25);
  EXPECT_EQ(s->opacity, 0.8);
  EXPECT_EQ(format_slices(*s), "x=0.5,z=0.25,opacity=0.80000000000000004");
  auto back = parse_slices(format_slices(*s));
  ASSERT_TRUE(back.ok());
  EXPECT_EQ(back->plane[2].position, 0.25);
  EXPECT_EQ(back->opacity, s->opacity);
  EXPECT_FALSE(parse_slices("none")->any());
  EXPECT_EQ(format_slices({}), "none");
  for (const char* bad : {"w=0.5", "x=1.5", "x=", "x=0.5,opacity=2", "y=nan", "x=0.5x"}) {
    auto r = parse_slices(bad);
    ASSERT_FALSE(r.ok()) << bad;
    EXPECT_EQ(r.error().code, ErrorCode::bad_argument);
  }
}

TEST(RaycastSlices, CrossingsAreSortedAndParallelRaysMissThePlane) {
  Slices s = parse_slices("x=0.5,y=0.25,z=0.75").value();
  // A ray along (1, 1, 1) from the origin of a box [0, 8]^3.
  const auto c = slice_crossings(s, {0, 0, 0}, {1, 1, 1}, {8, 8, 8}, 0, 8);
  ASSERT_EQ(c.count, 3);
  EXPECT_EQ(c.axis[0], 1);
  EXPECT_EQ(c.axis[1], 0);
  EXPECT_EQ(c.axis[2], 2);
  EXPECT_DOUBLE_EQ(c.t[0], 2);
  EXPECT_DOUBLE_EQ(c.t[1], 4);
  EXPECT_DOUBLE_EQ(c.t[2], 6);
  const auto p = slice_crossings(s, {1, 1, 1}, {1, 0, 0}, {8, 8, 8}, 0, 7);
  ASSERT_EQ(p.count, 1) << "a ray along x crosses only the x plane";
  EXPECT_EQ(p.axis[0], 0);
  EXPECT_EQ(slice_crossings(s, {0, 0, 0}, {1, 1, 1}, {8, 8, 8}, 4.5, 5.5).count, 0) << "crossings outside [t_near, t_far]";
}

TEST(RaycastSlices, ATranslucentPlaneIsCompositedBetweenTheSamplesInFrontAndBehindIt) {
  // Constant field, box 8 voxels along x; seen along -x, the plane x = 4 lies halfway: 8 samples
  // of step 0.5 in front (alpha 1 - 0.9^4 together), the plane (TF colour, opacity 0.5), 8 behind.
  auto vol = make_volume({9, 5, 7}, 16, [](int, int64_t, int64_t, int64_t) { return 30000.0; }, [](int64_t) { return 16; });
  const auto tf = constant_tf({0.2f, 0.4f, 0.8f, 0.1f});
  RenderScene scene;
  scene.tf[0] = &tf;
  scene.slices = parse_slices("x=0.5,opacity=0.5").value();
  RenderOptions opt;
  opt.termination = 2;
  opt.step = 0.5;
  const Camera cam = ortho_along(0, vol, 8, 6, 1.5);
  auto img = raycast(vol, cam, scene, opt);
  ASSERT_TRUE(img.ok()) << img.error().message;
  const double A = 1 - std::pow(0.9, 4.0), o = 0.5;
  const double alpha = A + (1 - A) * o + (1 - A) * (1 - o) * A;
  const double red = 0.2 * A + (1 - A) * o * 0.2 + (1 - A) * (1 - o) * 0.2 * A;
  for (size_t i = 0; i < img->pixels.size(); i += 4) {
    EXPECT_NEAR(img->pixels[i + 3], alpha, 1e-5) << "pixel " << i / 4;
    EXPECT_NEAR(img->pixels[i + 0], red, 1e-5);
  }
  // An opaque plane ends the ray there: early termination counts it.
  scene.slices.opacity = 1;
  opt.termination = 0.99;
  RenderStats st;
  auto opaque = raycast(vol, cam, scene, opt, &st);
  ASSERT_TRUE(opaque.ok());
  EXPECT_NEAR(opaque->pixels[3], 1.0, 1e-6);
  EXPECT_NEAR(opaque->pixels[0], 0.2, 1e-6);
  EXPECT_EQ(st.rays_terminated, 48);
  // No plane: the samples alone (the scene without slices is the plain caster).
  scene.slices = {};
  auto plain = raycast(vol, cam, scene, opt);
  ASSERT_TRUE(plain.ok());
  EXPECT_NEAR(plain->pixels[3], 1 - std::pow(0.9, 8.0), 1e-5);
}

TEST(RaycastSlices, SliceBlocksAreTheBlocksAPlanePassesThroughAndTheirFaceNeighbours) {
  // 40 x 32 x 24 voxels, B = 8: 5 x 4 x 3 blocks. x = 0.5 lies at voxel 19.5: block column 2 only
  // (voxels 18.5..20.5); z = 0 at voxel 0: layer 0; x = 0.2 at 7.8: columns 0 and 1 (the face at 8).
  const std::array<int64_t, 3> dims{40, 32, 24};
  auto col = [](const std::vector<int64_t>& v, int64_t gx) {
    std::vector<int64_t> xs;
    for (int64_t b : v) xs.push_back(b % gx);
    std::sort(xs.begin(), xs.end());
    xs.erase(std::unique(xs.begin(), xs.end()), xs.end());
    return xs;
  };
  const auto a = slice_blocks(parse_slices("x=0.5").value(), dims, 8);
  EXPECT_EQ(a.size(), 12u);
  EXPECT_EQ(col(a, 5), std::vector<int64_t>{2});
  const auto b = slice_blocks(parse_slices("x=0.2").value(), dims, 8);
  EXPECT_EQ(col(b, 5), (std::vector<int64_t>{0, 1}));
  const auto c = slice_blocks(parse_slices("z=0").value(), dims, 8);
  EXPECT_EQ(c.size(), 20u);
  for (int64_t k : c) EXPECT_LT(k, 20) << "layer z = 0 only";
  EXPECT_TRUE(slice_blocks(Slices{}, dims, 8).empty());
  const auto both = slice_blocks(parse_slices("x=0.5,z=0").value(), dims, 8);
  EXPECT_EQ(both.size(), 12u + 20u - 4u) << "each block once";
  EXPECT_TRUE(std::is_sorted(both.begin(), both.end()));
}
