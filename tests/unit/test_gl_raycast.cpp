// GPU ray caster (gpu/volume_renderer.hpp, gpu/shaders/raycast.comp) against the CPU reference
// (render::raycast) on the same archive, node and LOD selection: both decode the same lossless
// prefixes (the GLSL decoder is bit-identical to the CPU one), so the images differ only by float
// versus double arithmetic and hardware trilinear filtering.
//
// What is compared: each premultiplied RGBA image composited over the fixed background
// kBackground (c + (1 − α)·bg), clamped to [0, 1], taken as linear sRGB to CIELUV (D65,
// render/color.hpp), and CIE76 ΔE per pixel; mean ≤ 0.5 and 99th percentile ≤ 2. A failing
// comparison writes actual, expected and a difference image (PNG) and prints their paths.
// Counters: the GPU's RenderStats against the CPU's, and the cache counters of update().
// Skips without a headless OpenGL 4.5 context unless TVZ_REQUIRE_GL=1.
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <functional>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "codec/encoder.hpp"
#include "archive/archive.hpp"
#include "formats/image.hpp"
#include "gpu/context.hpp"
#include "gpu/shader.hpp"
#include "gpu/volume_renderer.hpp"
#include "preprocess/blocks.hpp"
#include "eval/metrics.hpp"
#include "render/color.hpp"
#include "render/lod.hpp"
#include "render/raycast.hpp"
#include "archive/tsp.hpp"
#include "tests/support/support.hpp"

namespace tvz::gpu {
namespace {

namespace fs = std::filesystem;
using render::Camera;
using render::FieldMapping;
using render::LodSelection;
using render::Projection;
using render::RenderOptions;
using render::RenderScene;
using render::RenderStats;
using render::SampleMode;
using render::TransferFunction;
using Vec3 = std::array<double, 3>;
using CodeFn = std::function<double(size_t node, int field, int64_t x, int64_t y, int64_t z)>;

constexpr float kBackground[3] = {0.15f, 0.15f, 0.2f};

// Archives are written beside other temporary files under a name unique to this process and
// removed once opened; a folder is made only for the images of a failing comparison.
std::string temp_file(const std::string& name) {
  return (fs::temp_directory_path() / ("tvz_test_gl_raycast_" + std::to_string(::getpid()) + "_" + name)).string();
}
fs::path failure_dir() {
  const fs::path d = fs::temp_directory_path() / ("tvz_test_gl_raycast_" + std::to_string(::getpid()));
  fs::create_directories(d);
  return d;
}

// A lossless archive of `nodes` nodes and `fields` fields whose codes are code(node, f, x, y, z),
// in block bitstream `version` (2: coarse levels are cell means, rendered cell-centred).
std::unique_ptr<archive::ArchiveReader> make_archive(const std::string& name, const std::array<int64_t, 3>& dims, int B, int fields,
                                                     size_t nodes, const CodeFn& code, int version = 1) {
  archive::ArchiveLayout layout;
  layout.dims = dims;
  layout.block_size = B;
  layout.group_size = 2;
  layout.fields = fields;
  const std::string path = temp_file(name);
  auto w = archive::ArchiveWriter::create(path, layout, "{}");
  EXPECT_TRUE(w.ok()) << w.error().message;
  if (!w.ok()) return nullptr;
  const auto grid = preprocess::block_grid(dims, B);
  const size_t voxels = static_cast<size_t>(dims[0] * dims[1] * dims[2]);
  for (size_t n = 0; n < nodes; ++n) {
    std::vector<std::vector<archive::BlockPayload>> blocks(static_cast<size_t>(fields));
    for (int f = 0; f < fields; ++f) {
      std::vector<uint16_t> full(voxels);
      for (int64_t z = 0; z < dims[2]; ++z)
        for (int64_t y = 0; y < dims[1]; ++y)
          for (int64_t x = 0; x < dims[0]; ++x)
            full[static_cast<size_t>(x + dims[0] * (y + dims[1] * z))] =
                static_cast<uint16_t>(std::clamp(std::lround(code(n, f, x, y, z)), 0L, 65535L));
      for (int64_t bz = 0; bz < grid[2]; ++bz)
        for (int64_t by = 0; by < grid[1]; ++by)
          for (int64_t bx = 0; bx < grid[0]; ++bx) {
            std::vector<uint16_t> block(static_cast<size_t>(B) * B * B);
            const auto extent = preprocess::extract_block(full.data(), dims, B, bx, by, bz, block.data());
            archive::BlockPayload p;
            codec::LevelOffsets ends;
            codec::EncodeOptions eo;
            eo.version = version;
            EXPECT_TRUE(codec::encode_block(block.data(), B, 0, eo, p.bytes, &ends).ok());
            for (int i = 0; i < ends.count; ++i) p.level_ends[static_cast<size_t>(i)] = ends.end[static_cast<size_t>(i)];
            p.stats = preprocess::block_stats(block.data(), B, extent);
            blocks[static_cast<size_t>(f)].push_back(std::move(p));
          }
    }
    EXPECT_TRUE((*w)->add_node({}, blocks).ok());
  }
  EXPECT_TRUE((*w)->finish().ok());
  auto r = archive::ArchiveReader::open(path);
  EXPECT_TRUE(r.ok()) << r.error().message;
  fs::remove(path);  // the reader keeps the file open
  return r.ok() ? std::move(r).value() : nullptr;
}

// Smooth blobs and a wave: structure at every scale of an 8-voxel block.
double blob_code(size_t node, int field, int64_t x, int64_t y, int64_t z) {
  const double t = static_cast<double>(node);
  const double fx = static_cast<double>(x), fy = static_cast<double>(y), fz = static_cast<double>(z);
  double v;
  if (field == 0) {
    const double a = std::exp(-((fx - 14 - t) * (fx - 14 - t) + (fy - 18) * (fy - 18) + (fz - 12) * (fz - 12)) / 60.0);
    const double b = std::exp(-((fx - 32) * (fx - 32) + (fy - 12) * (fy - 12) + (fz - 20 + t) * (fz - 20 + t)) / 40.0);
    v = 0.9 * a + 0.8 * b + 0.12 * std::sin(0.35 * fx + 0.2 * fy) * std::cos(0.3 * fz);
  } else {
    v = 0.5 + 0.45 * std::sin(0.21 * fx + 0.5) * std::sin(0.27 * fy + 0.3 * t) * std::cos(0.19 * fz);
  }
  return std::clamp(v, 0.0, 1.0) * 65535.0;
}

TransferFunction tf_warm() {
  return TransferFunction::make({{0.0, {0.0f, 0.0f, 0.0f, 0.0f}},
                                 {0.25, {0.2f, 0.4f, 0.9f, 0.0f}},
                                 {0.5, {0.9f, 0.6f, 0.2f, 0.25f}},
                                 {0.8, {1.0f, 0.9f, 0.7f, 0.6f}},
                                 {1.0, {1.0f, 1.0f, 1.0f, 0.8f}}})
      .value();
}
TransferFunction tf_cool() {
  return TransferFunction::make({{0.0, {0.1f, 0.9f, 0.3f, 0.3f}}, {0.35, {0.1f, 0.6f, 0.3f, 0.0f}}, {0.65, {0.1f, 0.6f, 0.3f, 0.0f}},
                                 {1.0, {0.9f, 0.2f, 0.6f, 0.35f}}})
      .value();
}
TransferFunction tf_transparent() { return render::preset("transparent", 0, 1).value(); }

Camera perspective(const Vec3& eye, const Vec3& target, int W, int H, double fov = 40) {
  Camera c;
  c.projection = Projection::perspective;
  c.eye = eye;
  c.target = target;
  c.up = {0, 1, 0};
  c.fov_y_degrees = fov;
  c.width = W;
  c.height = H;
  return c;
}
Camera orthographic(const Vec3& eye, const Vec3& target, const Vec3& up, double height, int W, int H) {
  Camera c;
  c.projection = Projection::orthographic;
  c.eye = eye;
  c.target = target;
  c.up = up;
  c.ortho_height = height;
  c.width = W;
  c.height = H;
  return c;
}

struct Comparison {
  double mean = 0, p99 = 0, max = 0;
  double covered = 0;  // fraction of pixels with expected opacity > 0.02
};

// ΔE over kBackground (eval::ImageDeltaE, what tvz eval reports), the coverage of the expected
// image, and with `diff` a grey image of the differences (white at ΔE 4).
Comparison compare(const formats::ImageRGBA& actual, const formats::ImageRGBA& expected, formats::ImageRGBA* diff) {
  Comparison out;
  eval::ImageDeltaE de({kBackground[0], kBackground[1], kBackground[2]});
  if (!de.add(actual, expected)) {
    out.mean = out.p99 = out.max = 1e9;
    return out;
  }
  const size_t n = de.pixels();
  size_t covered = 0;
  for (size_t i = 0; i < n; ++i) covered += expected.pixels[4 * i + 3] > 0.02f;
  if (diff) {
    diff->width = expected.width;
    diff->height = expected.height;
    diff->pixels.assign(n * 4, 1.0f);
    for (size_t i = 0; i < n; ++i)
      diff->pixels[4 * i] = diff->pixels[4 * i + 1] = diff->pixels[4 * i + 2] = static_cast<float>(std::min(1.0, de.values()[i] / 4.0));
  }
  out.mean = de.mean();
  out.p99 = de.quantile(0.99);
  out.max = de.max();
  out.covered = n ? static_cast<double>(covered) / static_cast<double>(n) : 0;
  return out;
}

// Checks the ΔE bounds; on failure writes the three images and names them.
void expect_images_agree(const formats::ImageRGBA& actual, const formats::ImageRGBA& expected, const std::string& name,
                         double min_covered = 0.1) {
  ASSERT_EQ(actual.width, expected.width);
  ASSERT_EQ(actual.height, expected.height);
  formats::ImageRGBA diff;
  const Comparison c = compare(actual, expected, &diff);
  EXPECT_GE(c.covered, min_covered) << name << ": the scene must show something for the comparison to mean anything";
  const bool ok = c.mean <= 0.5 && c.p99 <= 2.0;
  EXPECT_TRUE(ok) << name << ": mean ΔE " << c.mean << " (≤ 0.5), p99 " << c.p99 << " (≤ 2), max " << c.max;
  if (!ok) {
    const fs::path d = failure_dir();
    const std::string a = (d / (name + "_actual.png")).string(), e = (d / (name + "_expected.png")).string(),
                      f = (d / (name + "_diff.png")).string();
    (void)formats::write_png(a, actual);
    (void)formats::write_png(e, expected);
    (void)formats::write_png(f, diff);
    ADD_FAILURE() << "wrote " << a << ", " << e << ", " << f;
  }
  std::printf("[ image    ] %-28s mean ΔE %.4f  p99 %.4f  max %.3f  covered %.2f\n", name.c_str(), c.mean, c.p99, c.max, c.covered);
}

// Counters that depend on where samples fall agree within a fraction (float vs double positions
// move a few samples across block faces); `exact` ones must be equal.
void expect_counters_close(const RenderStats& gpu, const RenderStats& cpu, const std::string& name) {
  EXPECT_EQ(gpu.rays, cpu.rays) << name;
  const auto close = [&](int64_t g, int64_t c, const char* what) {
    const double tol = std::max(2.0, 0.01 * static_cast<double>(c));
    EXPECT_NEAR(static_cast<double>(g), static_cast<double>(c), tol) << name << ": " << what;
  };
  close(gpu.rays_hit, cpu.rays_hit, "rays_hit");
  close(gpu.samples, cpu.samples, "samples");
  close(gpu.field_samples, cpu.field_samples, "field_samples");
  close(gpu.gradient_evaluations, cpu.gradient_evaluations, "gradient_evaluations");
  close(gpu.blocks_skipped, cpu.blocks_skipped, "blocks_skipped");
  close(gpu.rays_terminated, cpu.rays_terminated, "rays_terminated");
}

class GlRaycast : public ::testing::Test {
 protected:
  void SetUp() override {
    auto ctx = Context::create_headless();
    TVZ_SKIP_OR_FAIL_WITHOUT_GL(ctx);
    ctx_ = std::move(ctx).value();
    shaders_ = std::make_unique<ShaderCache>();
  }
  void TearDown() override {
    renderer_.reset();
    shaders_.reset();
    ctx_.reset();
  }
  std::unique_ptr<VolumeRenderer> make_renderer(uint64_t cache_bytes = uint64_t{64} << 20) {
    VolumeRendererOptions o;
    o.cache_bytes = cache_bytes;
    auto r = VolumeRenderer::create(*shaders_, o);
    EXPECT_TRUE(r.ok()) << r.error().message;
    return r.ok() ? std::move(r).value() : nullptr;
  }

  std::unique_ptr<Context> ctx_;
  std::unique_ptr<ShaderCache> shaders_;
  std::unique_ptr<VolumeRenderer> renderer_;
};

constexpr std::array<int64_t, 3> kDims{40, 32, 24};  // B = 8: 5 × 4 × 3 blocks
const Vec3 kOrigin{-1.0, 0.5, 2.0};
const Vec3 kSpacing{0.05, 0.05, 0.0625};  // anisotropic
const Vec3 kCentre{kOrigin[0] + 39 * 0.05 / 2, kOrigin[1] + 31 * 0.05 / 2, kOrigin[2] + 23 * 0.0625 / 2};

// Mixed levels: every level of B = 8 and some unloaded blocks.
LodSelection mixed_levels(int64_t nb, bool holes = true) {
  LodSelection lod;
  for (int64_t b = 0; b < nb; ++b) {
    const int64_t h = (b * 7 + 3) % 11;
    lod.level.push_back(holes && h == 0 ? 0 : 1 << (h % 4));
  }
  return lod;
}
LodSelection full_levels(int64_t nb, int B) {
  LodSelection lod;
  lod.level.assign(static_cast<size_t>(nb), B);
  return lod;
}

struct Scene {
  std::string name;
  int fields = 1;
  bool second_tf = false;
  bool lit = false;
  bool mixed = true;
  SampleMode mode = SampleMode::interblock;
  bool adaptive = false;
  Camera camera;
  int bitstream = 1;  // of the scene archive; 2: cell-centred coarse levels
  int min_level = 0;  // mixed levels below it raised to it (a coarsest level other than 1)
};

std::vector<Scene> all_scenes() {
  const Vec3 far_eye{kCentre[0] + 2.2, kCentre[1] + 1.4, kCentre[2] + 3.0};
  std::vector<Scene> v = {
      {"nearest_full_perspective", 1, false, false, false, SampleMode::nearest_block, false, perspective(far_eye, kCentre, 64, 64)},
      // Full resolution, interblock: every gap is between equal levels (the shader's
      // blend_equal_levels path), lit and unlit.
      {"interblock_full_perspective", 1, false, false, false, SampleMode::interblock, false, perspective(far_eye, kCentre, 64, 64)},
      {"interblock_full_lit_two_fields", 2, true, true, false, SampleMode::interblock, false, perspective(far_eye, kCentre, 64, 64)},
      {"interblock_mixed_perspective", 1, false, false, true, SampleMode::interblock, false, perspective(far_eye, kCentre, 96, 72)},
      {"nearest_mixed_perspective", 1, false, false, true, SampleMode::nearest_block, false, perspective(far_eye, kCentre, 64, 64)},
      {"interblock_mixed_ortho", 1, false, false, true, SampleMode::interblock, false,
       orthographic({kCentre[0] - 2, kCentre[1] + 1.5, kCentre[2] + 2.5}, kCentre, {0, 1, 0}, 2.6, 64, 64)},
      {"interblock_axis_parallel_ortho", 1, false, false, true, SampleMode::interblock, false,
       orthographic({kCentre[0], kCentre[1], kCentre[2] + 5}, kCentre, {0, 1, 0}, 1.9, 64, 48)},
      {"two_fields_weighted", 2, true, false, true, SampleMode::interblock, false, perspective(far_eye, kCentre, 64, 64)},
      {"lit_one_field", 1, false, true, true, SampleMode::interblock, false, perspective(far_eye, kCentre, 64, 64)},
      {"lit_two_fields_nearest", 2, true, true, true, SampleMode::nearest_block, false, perspective(far_eye, kCentre, 64, 64)},
      {"camera_inside", 1, false, false, true, SampleMode::interblock, false,
       perspective({kCentre[0] - 0.3, kCentre[1] + 0.1, kCentre[2] + 0.2}, {kCentre[0] + 1, kCentre[1], kCentre[2] - 0.3}, 64, 64, 70)},
      {"adaptive_step_mixed", 1, false, false, true, SampleMode::interblock, true, perspective(far_eye, kCentre, 64, 64)},
  };
  // The same scenes over a bitstream-v2 archive: coarse samples at cell centres, the
  // interblock neighbourhood reaching down, on both casters.
  for (const char* n : {"interblock_mixed_perspective", "nearest_mixed_perspective", "interblock_mixed_ortho",
                        "interblock_axis_parallel_ortho", "two_fields_weighted", "lit_one_field", "camera_inside",
                        "adaptive_step_mixed"})
    for (const Scene& s : std::vector<Scene>(v))
      if (s.name == n) {
        Scene c = s;
        c.name += "_v2";
        c.bitstream = 2;
        v.push_back(c);
        if (c.name == "interblock_mixed_perspective_v2") {
          c.name = "interblock_mixed_from_level2_v2";  // the neighbourhood reaches down less
          c.min_level = 2;
          v.push_back(c);
        }
      }
  return v;
}

// The two-field archive every scene renders, written once per test program and bitstream.
archive::ArchiveReader* scene_archive(int bitstream = 1) {
  static std::unique_ptr<archive::ArchiveReader> reader = make_archive("scenes.tvz", kDims, 8, 2, 1, blob_code);
  static std::unique_ptr<archive::ArchiveReader> reader_v2 = make_archive("scenes_v2.tvz", kDims, 8, 2, 1, blob_code, 2);
  return bitstream == 2 ? reader_v2.get() : reader.get();
}

class GlRaycastScene : public GlRaycast, public ::testing::WithParamInterface<Scene> {};

TEST_P(GlRaycastScene, ImageAndCountersMatchTheCpuReference) {
  archive::ArchiveReader* reader = scene_archive(GetParam().bitstream);
  ASSERT_TRUE(reader);
  ASSERT_EQ(render::archive_cell_centred(*reader), GetParam().bitstream == 2);
  const int64_t nb = reader->layout().block_count();
  const TransferFunction warm = tf_warm(), cool = tf_cool();
  renderer_ = make_renderer();
  ASSERT_TRUE(renderer_);
  {
    const Scene& s = GetParam();
    SCOPED_TRACE(s.name);
    const std::vector<int> fields = s.fields == 2 ? std::vector<int>{0, 1} : std::vector<int>{0};
    const std::vector<FieldMapping> maps(fields.size(), FieldMapping{0.0, 1.0, 16});
    LodSelection lod = s.mixed ? mixed_levels(nb) : full_levels(nb, 8);
    for (auto& l : lod.level)
      if (l > 0) l = std::max(l, s.min_level);
    auto cpu_vol = render::load_multires_volume(*reader, 0, fields, maps, kOrigin, kSpacing, lod);
    ASSERT_TRUE(cpu_vol.ok()) << cpu_vol.error().message;
    ASSERT_TRUE(renderer_->update(*reader, 0, fields, maps, kOrigin, kSpacing, lod).ok());
    RenderScene scene;
    scene.tf[0] = &warm;
    if (s.second_tf) scene.tf[1] = &cool;
    scene.weight = 0.3;
    scene.lighting.enabled = s.lit;
    scene.lighting.specular = s.lit ? 0.25 : 0;
    scene.lighting.direction = s.fields == 2 ? Vec3{0.3, 0.8, 0.5} : Vec3{0, 0, 0};
    RenderOptions opt;
    opt.mode = s.mode;
    opt.adaptive_step = s.adaptive;
    RenderStats cs, gs;
    auto expected = render::raycast(*cpu_vol, s.camera, scene, opt, &cs);
    ASSERT_TRUE(expected.ok()) << expected.error().message;
    auto actual = renderer_->render(s.camera, scene, opt, &gs);
    ASSERT_TRUE(actual.ok()) << actual.error().message;
    expect_images_agree(*actual, *expected, s.name);
    expect_counters_close(gs, cs, s.name);
    {
      // Empty-space skipping passes over samples that would composite nothing: the image is
      // bit for bit the one without it, and so are the sample counts.
      RenderOptions no_skip = opt;
      no_skip.skip_empty = false;
      RenderStats ns;
      auto plain = renderer_->render(s.camera, scene, no_skip, &ns);
      ASSERT_TRUE(plain.ok()) << plain.error().message;
      EXPECT_TRUE(plain->pixels == actual->pixels) << s.name << ": skipping changed the GPU image";
      EXPECT_EQ(ns.samples, gs.samples);
      EXPECT_EQ(ns.field_samples, gs.field_samples);
      EXPECT_EQ(ns.samples_skipped, 0);
      if (cs.samples_skipped > 0) {
        EXPECT_GT(gs.samples_skipped, 0) << s.name << ": the CPU skips samples here, the GPU none";
      }
      std::printf("[ skip     ] %-28s samples skipped: GPU %lld, CPU %lld of %lld\n", s.name.c_str(),
                  static_cast<long long>(gs.samples_skipped), static_cast<long long>(cs.samples_skipped), static_cast<long long>(cs.samples));
    }
    if (s.lit) {
      EXPECT_GT(gs.gradient_evaluations, 0);
    } else {
      EXPECT_EQ(gs.gradient_evaluations, 0) << "an unlit scene evaluates no gradients";
    }
    if (s.mixed) {
      EXPECT_GT(gs.blocks_skipped, 0) << "unloaded blocks are crossed and skipped";
    }
    if (s.bitstream == 2) {
      // The tolerance tells the placements apart: the same v2 volume rendered corner-sampled
      // (v1's placement) must fail the comparison the GPU's cell-centred image passes.
      render::MultiresVolume corner = *cpu_vol;
      ASSERT_TRUE(corner.cell_centred());
      corner.set_cell_centred(false);
      auto wrong = render::raycast(corner, s.camera, scene, opt);
      ASSERT_TRUE(wrong.ok());
      const Comparison c = compare(*actual, *wrong, nullptr);
      EXPECT_TRUE(c.mean > 0.5 || c.p99 > 2.0) << s.name << ": corner vs cell-centred differ only by mean " << c.mean << ", p99 " << c.p99;
      std::printf("[ image    ] %-28s vs CPU corner-sampled: mean ΔE %.3f  p99 %.3f (must exceed the tolerance)\n", s.name.c_str(), c.mean, c.p99);
    }
    if (s.mixed && s.mode == SampleMode::interblock && !s.adaptive) {
      // The tolerance tells the sampling modes apart: the CPU's nearest-block image of the same
      // scene must fail the comparison that the GPU's interblock image passes.
      RenderOptions other = opt;
      other.mode = SampleMode::nearest_block;
      auto nearest = render::raycast(*cpu_vol, s.camera, scene, other);
      ASSERT_TRUE(nearest.ok());
      const Comparison c = compare(*actual, *nearest, nullptr);
      EXPECT_TRUE(c.mean > 0.5 || c.p99 > 2.0) << s.name << ": nearest vs interblock differ only by mean " << c.mean << ", p99 " << c.p99;
      std::printf("[ image    ] %-28s vs CPU nearest_block: mean ΔE %.3f  p99 %.3f (must exceed the tolerance)\n", s.name.c_str(), c.mean, c.p99);
    }
  }
}

INSTANTIATE_TEST_SUITE_P(Scenes, GlRaycastScene, ::testing::ValuesIn(all_scenes()),
                         [](const ::testing::TestParamInfo<Scene>& info) { return info.param.name; });

TEST_F(GlRaycast, EarlyTerminationAndGrazingAxisParallelRaysMatchTheCpu) {
  // Opaque field: rays stop early; an orthographic view along x whose rays run exactly in the
  // box's faces (y = 0 plane row, z on the upper face) must agree too.
  auto reader = make_archive("opaque.tvz", {16, 16, 16}, 8, 1, 1,
                             [](size_t, int, int64_t x, int64_t y, int64_t z) { return 20000.0 + 1500.0 * static_cast<double>((x + y + z) % 9); });
  ASSERT_TRUE(reader);
  const auto tf = TransferFunction::make({{0.0, {0.8f, 0.3f, 0.2f, 0.5f}}, {1.0, {0.2f, 0.3f, 0.9f, 0.9f}}}).value();
  renderer_ = make_renderer();
  ASSERT_TRUE(renderer_);
  const std::vector<FieldMapping> maps{{0.0, 1.0, 16}};
  const LodSelection lod = mixed_levels(8, false);
  ASSERT_TRUE(renderer_->update(*reader, 0, {0}, maps, {0, 0, 0}, {1, 1, 1}, lod).ok());
  auto vol = render::load_multires_volume(*reader, 0, {0}, maps, {0, 0, 0}, {1, 1, 1}, lod);
  ASSERT_TRUE(vol.ok());
  RenderScene scene;
  scene.tf[0] = &tf;
  RenderOptions opt;
  // Pixel rows/columns land on integer y and z: rays exactly in the faces y = 0 and z = 15.
  const Camera along_x = orthographic({30, 7.5, 7.5}, {7.5, 7.5, 7.5}, {0, 1, 0}, 16, 16, 16);
  RenderStats cs, gs;
  auto e = render::raycast(*vol, along_x, scene, opt, &cs);
  auto a = renderer_->render(along_x, scene, opt, &gs);
  ASSERT_TRUE(e.ok() && a.ok());
  expect_images_agree(*a, *e, "opaque_along_x", 0.5);
  EXPECT_GT(cs.rays_terminated, 0);
  EXPECT_EQ(gs.rays_terminated, cs.rays_terminated);
  EXPECT_EQ(gs.rays_hit, cs.rays_hit);
  for (float v : a->pixels) ASSERT_TRUE(std::isfinite(v));
}

TEST_F(GlRaycast, TransparentFieldIsNeitherUploadedNorSampled) {
  auto reader = make_archive("transparent.tvz", kDims, 8, 2, 1, blob_code);
  ASSERT_TRUE(reader);
  const int64_t nb = reader->layout().block_count();
  const TransferFunction warm = tf_warm(), clear = tf_transparent();
  const std::vector<FieldMapping> maps2(2, FieldMapping{0.0, 1.0, 16}), maps1(1, FieldMapping{0.0, 1.0, 16});
  LodSelection lod = mixed_levels(nb);
  lod.field_needed = {true, false};  // what select_lod gives for a transparent second TF
  renderer_ = make_renderer();
  ASSERT_TRUE(renderer_);
  UpdateStats two, one;
  ASSERT_TRUE(renderer_->update(*reader, 0, {0, 1}, maps2, kOrigin, kSpacing, lod, &two).ok());
  auto fresh = make_renderer();
  ASSERT_TRUE(fresh);
  LodSelection lod1 = lod;
  lod1.field_needed = {true};
  ASSERT_TRUE(fresh->update(*reader, 0, {0}, maps1, kOrigin, kSpacing, lod1, &one).ok());
  EXPECT_GT(one.bytes_uploaded, 0u);
  EXPECT_EQ(two.bytes_uploaded, one.bytes_uploaded) << "the transparent field adds no byte";
  EXPECT_EQ(two.bricks_needed, one.bricks_needed);
  const Camera cam = perspective({kCentre[0] + 2.2, kCentre[1] + 1.4, kCentre[2] + 3.0}, kCentre, 48, 48);
  RenderScene s2, s1;
  s2.tf = {&warm, &clear};
  s1.tf = {&warm, nullptr};
  RenderStats g2, g1;
  auto a = renderer_->render(cam, s2, {}, &g2);
  auto b = fresh->render(cam, s1, {}, &g1);
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_EQ(g2.field_samples, g1.field_samples) << "the transparent field is never sampled";
  EXPECT_EQ(a->pixels, b->pixels);
  // Making it visible without a new selection is refused: its bricks are not there.
  const TransferFunction cool = tf_cool();
  s2.tf = {&warm, &cool};
  EXPECT_EQ(renderer_->render(cam, s2, {}).code(), ErrorCode::bad_argument);
}

// Per-block statistics and level sizes of one node for select_lod.
struct LodInputs {
  std::vector<archive::BlockStats> stats;
  std::vector<uint64_t> level_bytes;
};
LodInputs lod_inputs(archive::ArchiveReader& r, size_t node, int field) {
  LodInputs in;
  const int64_t nb = r.layout().block_count();
  const int levels = r.layout().levels();
  for (int64_t b = 0; b < nb; ++b) {
    in.stats.push_back(r.stats(node, field, b));
    for (int l = 0; l < levels; ++l) in.level_bytes.push_back(r.level_size(node, field, b, 1 << l).value());
  }
  return in;
}

// Slice planes (render/slices.hpp, the SLICES variant): one, two and three planes, opaque and
// translucent, one and two fields, lit and not, over mixed levels with unloaded blocks; the GPU
// image equals the CPU's within the scenes' ΔE and the counters agree; the planes change the
// image (the comparison would prove nothing otherwise), and an opaque plane facing the camera
// hides what lies behind it.
TEST_F(GlRaycast, SlicePlanesMatchTheCpuReference) {
  archive::ArchiveReader* reader = scene_archive();
  ASSERT_TRUE(reader);
  const int64_t nb = reader->layout().block_count();
  const TransferFunction warm = tf_warm(), cool = tf_cool();
  renderer_ = make_renderer();
  ASSERT_TRUE(renderer_);
  const std::vector<int> fields{0, 1};
  const std::vector<FieldMapping> maps(2, FieldMapping{0.0, 1.0, 16});
  const LodSelection lod = mixed_levels(nb);
  auto vol = render::load_multires_volume(*reader, 0, fields, maps, kOrigin, kSpacing, lod);
  ASSERT_TRUE(vol.ok()) << vol.error().message;
  ASSERT_TRUE(renderer_->update(*reader, 0, fields, maps, kOrigin, kSpacing, lod).ok());
  const Vec3 far_eye{kCentre[0] + 2.2, kCentre[1] + 1.4, kCentre[2] + 3.0};
  struct Case {
    std::string name, slices;
    bool two, lit;
  };
  const Case cases[] = {{"slice_x_opaque", "x=0.5", false, false},
                        {"slice_xz_translucent_lit", "x=0.3,z=0.6,opacity=0.5", false, true},
                        {"slice_xyz_two_fields", "x=0.7,y=0.4,z=0.2,opacity=0.8", true, false},
                        {"slice_y_two_fields_lit", "y=0.55", true, true}};
  for (const Case& k : cases) {
    SCOPED_TRACE(k.name);
    RenderScene scene;
    scene.tf[0] = &warm;
    if (k.two) scene.tf[1] = &cool;
    scene.weight = 0.3;
    scene.lighting.enabled = k.lit;
    scene.slices = render::parse_slices(k.slices).value();
    const Camera cam = perspective(far_eye, kCentre, 64, 64);
    RenderStats cs, gs;
    auto e = render::raycast(*vol, cam, scene, {}, &cs);
    auto g = renderer_->render(cam, scene, {}, &gs);
    ASSERT_TRUE(e.ok() && g.ok());
    expect_images_agree(*g, *e, k.name);
    expect_counters_close(gs, cs, k.name);
    RenderScene plain = scene;
    plain.slices = {};
    auto without = render::raycast(*vol, cam, plain, {});
    ASSERT_TRUE(without.ok());
    const Comparison c = compare(*e, *without, nullptr);
    EXPECT_GT(c.mean, 0.5) << k.name << ": the planes must change the image";
  }
  // An opaque plane x = const seen head-on along -x covers the box's cross-section: every ray
  // that meets it in a loaded block is opaque there.
  RenderScene scene;
  scene.tf[0] = &warm;
  scene.slices = render::parse_slices("x=0.9").value();
  const Camera head_on = orthographic({kCentre[0] + 5, kCentre[1], kCentre[2]}, kCentre, {0, 1, 0}, 1.0, 32, 32);
  auto e = render::raycast(*vol, head_on, scene, {});
  auto g = renderer_->render(head_on, scene, {});
  ASSERT_TRUE(e.ok() && g.ok());
  expect_images_agree(*g, *e, "slice_head_on", 0.5);
  // Bad planes are refused by both.
  scene.slices.plane[1] = {true, 1.5};
  EXPECT_EQ(render::raycast(*vol, head_on, scene, {}).error().code, ErrorCode::bad_argument);
  EXPECT_EQ(renderer_->render(head_on, scene, {}).error().code, ErrorCode::bad_argument);
}

TEST_F(GlRaycast, TfChangeUploadsOnlyChangedBlocksAndARepeatedFrameUploadsNothing) {
  auto reader = make_archive("tfchange.tvz", kDims, 8, 1, 1, blob_code);
  ASSERT_TRUE(reader);
  const int64_t nb = reader->layout().block_count();
  const LodInputs in = lod_inputs(*reader, 0, 0);
  const TransferFunction warm = tf_warm();
  // A second TF that sees only high values: many blocks become invisible or change level.
  const auto high = TransferFunction::make({{0.0, {0, 0, 0, 0}}, {0.6, {0, 0, 0, 0}}, {0.8, {1.0f, 0.5f, 0.2f, 0.7f}}}).value();
  const auto select = [&](const TransferFunction& tf, uint64_t budget) {
    render::LodField f{&tf, 0.0, 1.0, 16, in.stats.data(), in.level_bytes.data()};
    render::LodOptions o;
    o.budget_bytes = budget;
    return render::select_lod({f}, nb, 8, o);
  };
  uint64_t full = 0;
  for (int64_t b = 0; b < nb; ++b) full += in.level_bytes[static_cast<size_t>(b * 4 + 3)];
  const LodSelection a = select(warm, full / 3), b = select(high, full / 3);
  const auto changed = render::changed_blocks(a, b);
  ASSERT_FALSE(changed.empty());
  ASSERT_LT(changed.size(), static_cast<size_t>(nb)) << "some blocks keep their level";
  int64_t expect_misses = 0, expect_means = 0;
  uint64_t expect_bytes = 0;
  for (int64_t blk : changed) {
    const int l = b.level[static_cast<size_t>(blk)];
    if (l == 0) continue;
    ++expect_misses;
    if (l == 1) {  // the block mean from the statistics: one 16-bit texel, no payload
      ++expect_means;
      expect_bytes += sizeof(uint16_t);
    } else {
      expect_bytes += (reader->level_size(0, 0, blk, l).value() + 3) & ~uint64_t{3};
    }
  }
  renderer_ = make_renderer();
  ASSERT_TRUE(renderer_);
  const std::vector<FieldMapping> maps{{0.0, 1.0, 16}};
  UpdateStats first, second, third;
  ASSERT_TRUE(renderer_->update(*reader, 0, {0}, maps, kOrigin, kSpacing, a, &first).ok());
  ASSERT_TRUE(renderer_->update(*reader, 0, {0}, maps, kOrigin, kSpacing, b, &second).ok());
  EXPECT_EQ(second.cache_misses, expect_misses) << "only blocks whose level changed are decoded";
  EXPECT_EQ(second.bytes_uploaded, expect_bytes);
  EXPECT_EQ(second.cache_hits, second.bricks_needed - expect_misses);
  int64_t decoded = 0;
  for (int64_t d : second.blocks_decoded) decoded += d;
  EXPECT_EQ(second.blocks_from_stats, expect_means);
  EXPECT_EQ(decoded, expect_misses - expect_means);
  EXPECT_EQ(second.blocks_decoded[0], 0) << "level-1 bricks are never decoded";
  ASSERT_TRUE(renderer_->update(*reader, 0, {0}, maps, kOrigin, kSpacing, b, &third).ok());
  EXPECT_EQ(third.bytes_uploaded, 0u) << "an identical second frame uploads nothing";
  EXPECT_EQ(third.cache_misses, 0);
  EXPECT_EQ(third.cache_hits, third.bricks_needed);
  EXPECT_GT(third.bricks_needed, 0);
  // The image after the TF change equals the CPU reference of the new selection.
  RenderScene scene;
  scene.tf[0] = &high;
  const Camera cam = perspective({kCentre[0] + 2.2, kCentre[1] + 1.4, kCentre[2] + 3.0}, kCentre, 48, 48);
  auto vol = render::load_multires_volume(*reader, 0, {0}, maps, kOrigin, kSpacing, b);
  ASSERT_TRUE(vol.ok());
  auto e = render::raycast(*vol, cam, scene, {});
  auto g = renderer_->render(cam, scene, {});
  ASSERT_TRUE(e.ok() && g.ok());
  expect_images_agree(*g, *e, "after_tf_change", 0.02);
}

TEST_F(GlRaycast, LevelOneBlocksRenderAsTheirBlockMeanOnGpuAndCpu) {
  // Every block at level 1: each is one value, its BlockStats mean (render/raycast.hpp), taken
  // from the statistics on both sides, not the codec's level-1 sample (the corner voxel).
  auto reader = make_archive("level1.tvz", kDims, 8, 1, 1, blob_code);
  ASSERT_TRUE(reader);
  const int64_t nb = reader->layout().block_count();
  const std::vector<FieldMapping> maps{{0.0, 1.0, 16}};
  const LodSelection lod = full_levels(nb, 1);
  renderer_ = make_renderer();
  ASSERT_TRUE(renderer_);
  UpdateStats st;
  ASSERT_TRUE(renderer_->update(*reader, 0, {0}, maps, kOrigin, kSpacing, lod, &st).ok());
  EXPECT_EQ(st.blocks_from_stats, nb);
  EXPECT_EQ(st.bytes_uploaded, static_cast<uint64_t>(nb) * sizeof(uint16_t)) << "one texel per block, no payload";
  for (int64_t d : st.blocks_decoded) EXPECT_EQ(d, 0);
  // Two CPU volumes built by hand: the block means from the statistics, and the corner samples
  // the codec decodes at level 1. They differ in most blocks of this field.
  auto means = render::MultiresVolume::make(kDims, kOrigin, kSpacing, 8, maps);
  auto corners = render::MultiresVolume::make(kDims, kOrigin, kSpacing, 8, maps);
  ASSERT_TRUE(means.ok() && corners.ok());
  int differ = 0;
  for (int64_t b = 0; b < nb; ++b) {
    const std::vector<uint16_t> m{reader->stats(0, 0, b).mean};
    auto c = archive::reconstruct_block(*reader, 0, 0, b, 1);
    ASSERT_TRUE(c.ok()) << c.error().message;
    differ += std::abs(int{m[0]} - int{(*c)[0]}) > 1000;
    const std::vector<std::span<const uint16_t>> sm{m}, sc{*c};
    ASSERT_TRUE(means->set_block(b, 1, sm).ok());
    ASSERT_TRUE(corners->set_block(b, 1, sc).ok());
  }
  ASSERT_GT(differ, nb / 2) << "the scene must tell the block mean from the corner sample";
  auto loaded = render::load_multires_volume(*reader, 0, {0}, maps, kOrigin, kSpacing, lod);
  ASSERT_TRUE(loaded.ok()) << loaded.error().message;
  for (int64_t b = 0; b < nb; ++b) {
    const int64_t bx = b % 5, by = (b / 5) % 4, bz = b / 20;
    const Vec3 p{kOrigin[0] + (8.0 * bx + 3.5) * kSpacing[0], kOrigin[1] + (8.0 * by + 3.5) * kSpacing[1],
                 kOrigin[2] + (8.0 * bz + 3.5) * kSpacing[2]};
    EXPECT_EQ(loaded->sample(p, SampleMode::nearest_block).value[0], means->sample(p, SampleMode::nearest_block).value[0]) << "block " << b;
  }
  const TransferFunction warm = tf_warm();
  RenderScene scene;
  scene.tf[0] = &warm;
  const Camera cam = perspective({kCentre[0] + 2.2, kCentre[1] + 1.4, kCentre[2] + 3.0}, kCentre, 64, 64);
  for (SampleMode mode : {SampleMode::nearest_block, SampleMode::interblock}) {
    RenderOptions o;
    o.mode = mode;
    const std::string name = mode == SampleMode::interblock ? "level1_mean_interblock" : "level1_mean_nearest";
    auto e = render::raycast(*means, cam, scene, o);
    auto g = renderer_->render(cam, scene, o);
    auto corner_image = render::raycast(*corners, cam, scene, o);
    ASSERT_TRUE(e.ok() && g.ok() && corner_image.ok());
    expect_images_agree(*g, *e, name);
    const Comparison c = compare(*g, *corner_image, nullptr);
    EXPECT_TRUE(c.mean > 0.5 || c.p99 > 2.0) << name << " vs corner samples: mean " << c.mean << ", p99 " << c.p99;
  }
}

TEST_F(GlRaycast, BricksAreKeyedByTimeNodeAndEvictedLeastRecentlyUsedUnderABudget) {
  auto reader = make_archive("nodes.tvz", {16, 16, 16}, 8, 1, 3, blob_code);
  ASSERT_TRUE(reader);
  const std::vector<FieldMapping> maps{{0.0, 1.0, 16}};
  const LodSelection lod = full_levels(8, 8);
  const uint64_t slot = 8 * 8 * 8 * 2;
  renderer_ = make_renderer(16 * slot);  // two nodes' worth of bricks
  ASSERT_TRUE(renderer_);
  EXPECT_EQ(renderer_->atlas_slots(), 0u);
  UpdateStats s;
  ASSERT_TRUE(renderer_->update(*reader, 0, {0}, maps, {0, 0, 0}, {1, 1, 1}, lod, &s).ok());
  EXPECT_EQ(renderer_->atlas_slots(), 16u);
  EXPECT_EQ(s.cache_misses, 8);
  EXPECT_EQ(s.blocks_decoded[3], 8) << "eight bricks at level 8";
  ASSERT_TRUE(renderer_->update(*reader, 1, {0}, maps, {0, 0, 0}, {1, 1, 1}, lod, &s).ok());
  EXPECT_EQ(s.cache_misses, 8) << "another node is another brick";
  EXPECT_EQ(s.evictions, 0);
  ASSERT_TRUE(renderer_->update(*reader, 0, {0}, maps, {0, 0, 0}, {1, 1, 1}, lod, &s).ok());
  EXPECT_EQ(s.cache_hits, 8) << "node 0 is still resident";
  EXPECT_EQ(s.bytes_uploaded, 0u);
  ASSERT_TRUE(renderer_->update(*reader, 2, {0}, maps, {0, 0, 0}, {1, 1, 1}, lod, &s).ok());
  EXPECT_EQ(s.evictions, 8) << "node 1, the least recently used, makes room for node 2";
  ASSERT_TRUE(renderer_->update(*reader, 0, {0}, maps, {0, 0, 0}, {1, 1, 1}, lod, &s).ok());
  EXPECT_EQ(s.cache_hits, 8) << "node 0 survived";
  // Each node renders as the CPU renders it, from the bricks in cache.
  const auto tf = tf_warm();
  RenderScene scene;
  scene.tf[0] = &tf;
  const Camera cam = perspective({20, 14, 30}, {7.5, 7.5, 7.5}, 48, 48);
  for (size_t node : {size_t{2}, size_t{0}}) {
    ASSERT_TRUE(renderer_->update(*reader, node, {0}, maps, {0, 0, 0}, {1, 1, 1}, lod, &s).ok());
    EXPECT_EQ(s.cache_misses, 0);
    auto vol = render::load_multires_volume(*reader, node, {0}, maps, {0, 0, 0}, {1, 1, 1}, lod);
    ASSERT_TRUE(vol.ok());
    auto e = render::raycast(*vol, cam, scene, {});
    auto g = renderer_->render(cam, scene, {});
    ASSERT_TRUE(e.ok() && g.ok());
    expect_images_agree(*g, *e, "node_" + std::to_string(node), 0.02);
  }
  // A selection larger than the budget fails cleanly and render refuses until an update works.
  auto small = make_renderer(4 * slot);
  ASSERT_TRUE(small);
  EXPECT_EQ(small->update(*reader, 0, {0}, maps, {0, 0, 0}, {1, 1, 1}, lod).code(), ErrorCode::too_large);
  EXPECT_EQ(small->render(cam, scene, {}).code(), ErrorCode::bad_argument);
  EXPECT_EQ(small->cache().resident(), 0u) << "bricks assigned but never decoded leave the cache";
}

// Two time nodes: node 0 (steps 0-1) codes every block on its own; node 1 (step 1, parent 0)
// codes blocks as residuals against node 0, as "same", or on its own, by block number.
std::unique_ptr<archive::ArchiveReader> make_tsp_archive(const std::string& name, const std::array<int64_t, 3>& dims, int B) {
  archive::ArchiveLayout layout;
  layout.dims = dims;
  layout.block_size = B;
  layout.group_size = 2;
  layout.fields = 1;
  const std::string path = temp_file(name);
  auto w = archive::ArchiveWriter::create(path, layout, "{}");
  EXPECT_TRUE(w.ok()) << w.error().message;
  if (!w.ok()) return nullptr;
  const auto grid = preprocess::block_grid(dims, B);
  const size_t voxels = static_cast<size_t>(dims[0] * dims[1] * dims[2]);
  std::vector<uint16_t> full0(voxels), full1(voxels);
  for (int64_t z = 0; z < dims[2]; ++z)
    for (int64_t y = 0; y < dims[1]; ++y)
      for (int64_t x = 0; x < dims[0]; ++x) {
        const size_t i = static_cast<size_t>(x + dims[0] * (y + dims[1] * z));
        full0[i] = static_cast<uint16_t>(std::lround(blob_code(0, 0, x, y, z)));
        full1[i] = static_cast<uint16_t>(std::lround(blob_code(2, 0, x, y, z)));
      }
  const auto encode = [&](const std::vector<uint16_t>& block, archive::BlockPayload& p) {
    codec::LevelOffsets ends;
    EXPECT_TRUE(codec::encode_block(block.data(), B, 0, p.bytes, &ends).ok());
    for (int i = 0; i < ends.count; ++i) p.level_ends[static_cast<size_t>(i)] = ends.end[static_cast<size_t>(i)];
  };
  std::vector<std::vector<archive::BlockPayload>> n0(1), n1(1);
  int64_t b = 0;
  for (int64_t bz = 0; bz < grid[2]; ++bz)
    for (int64_t by = 0; by < grid[1]; ++by)
      for (int64_t bx = 0; bx < grid[0]; ++bx, ++b) {
        const size_t n = static_cast<size_t>(B) * B * B;
        std::vector<uint16_t> a(n), c(n);
        const auto extent = preprocess::extract_block(full0.data(), dims, B, bx, by, bz, a.data());
        preprocess::extract_block(full1.data(), dims, B, bx, by, bz, c.data());
        archive::BlockPayload p0, p1;
        encode(a, p0);
        p0.stats = preprocess::block_stats(a.data(), B, extent);
        n0[0].push_back(std::move(p0));
        if (b % 3 == 0) {  // same: node 1 shows node 0's samples
          p1.stats = preprocess::block_stats(a.data(), B, extent);
          archive::set_block_mode(p1.stats, archive::BlockMode::same);
        } else if (b % 3 == 1) {  // residual, lossless: node 1 = node 0 + (r − 32768)
          std::vector<uint16_t> r(n);
          for (size_t i = 0; i < n; ++i) r[i] = static_cast<uint16_t>(std::clamp(int{c[i]} - int{a[i]} + 32768, 0, 65535));
          encode(r, p1);
          p1.stats = preprocess::block_stats(c.data(), B, extent);
          archive::set_block_mode(p1.stats, archive::BlockMode::residual);
        } else {
          encode(c, p1);
          p1.stats = preprocess::block_stats(c.data(), B, extent);
        }
        n1[0].push_back(std::move(p1));
      }
  archive::TimeNode t0, t1;
  t0.first_step = 0;
  t0.last_step = 1;
  t1.first_step = t1.last_step = 1;
  t1.parent = 0;
  EXPECT_TRUE((*w)->add_node(t0, n0).ok());
  const Status st = (*w)->add_node(t1, n1);
  EXPECT_TRUE(st.ok()) << st.message();
  EXPECT_TRUE((*w)->finish().ok());
  auto r = archive::ArchiveReader::open(path);
  EXPECT_TRUE(r.ok()) << r.error().message;
  fs::remove(path);  // the reader keeps the file open
  return r.ok() ? std::move(r).value() : nullptr;
}

TEST_F(GlRaycast, TspBlocksCodedAgainstTheirParentRenderLikeTheCpuReference) {
  auto reader = make_tsp_archive("tsp.tvz", kDims, 8);
  ASSERT_TRUE(reader);
  const int64_t nb = reader->layout().block_count();
  const std::vector<FieldMapping> maps{{0.0, 1.0, 16}};
  const LodSelection lod = mixed_levels(nb, false);
  renderer_ = make_renderer();
  ASSERT_TRUE(renderer_);
  UpdateStats st;
  ASSERT_TRUE(renderer_->update(*reader, 1, {0}, maps, kOrigin, kSpacing, lod, &st).ok());
  int64_t level1 = 0, own = 0, residual = 0, same = 0;
  for (int64_t b = 0; b < nb; ++b) {
    if (lod.level[static_cast<size_t>(b)] == 1) ++level1;
    else if (reader->mode(1, 0, b) == archive::BlockMode::own) ++own;
    else if (reader->mode(1, 0, b) == archive::BlockMode::residual) ++residual;
    else ++same;
  }
  ASSERT_GT(level1, 0);
  ASSERT_GT(residual, 0);
  ASSERT_GT(same, 0);
  EXPECT_EQ(st.blocks_from_stats, level1) << "level-1 bricks, whatever their mode, are node 1's block means";
  EXPECT_EQ(st.bricks.mean, level1);
  EXPECT_EQ(st.bricks.own, own);
  EXPECT_EQ(st.bricks.residual, residual);
  EXPECT_EQ(st.bricks.same, same);
  EXPECT_EQ(st.parent_bricks, residual) << "each residual block brings in its parent's brick (node 0, coded on its own)";
  int64_t decoded = 0;
  for (int64_t d : st.blocks_decoded) decoded += d;
  EXPECT_EQ(decoded, own + 2 * residual + same)
      << "own blocks, residual blocks and their parents, and the coded ancestors that same blocks show are all decoded on the GPU";
  auto vol = render::load_multires_volume(*reader, 1, {0}, maps, kOrigin, kSpacing, lod);
  ASSERT_TRUE(vol.ok()) << vol.error().message;
  const TransferFunction warm = tf_warm();
  RenderScene scene;
  scene.tf[0] = &warm;
  const Camera cam = perspective({kCentre[0] + 2.2, kCentre[1] + 1.4, kCentre[2] + 3.0}, kCentre, 64, 64);
  auto e = render::raycast(*vol, cam, scene, {});
  auto g = renderer_->render(cam, scene, {});
  ASSERT_TRUE(e.ok() && g.ok());
  expect_images_agree(*g, *e, "tsp_node_1");
  // Node 1 really differs from its parent: its image fails against node 0's.
  auto vol0 = render::load_multires_volume(*reader, 0, {0}, maps, kOrigin, kSpacing, lod);
  ASSERT_TRUE(vol0.ok());
  auto e0 = render::raycast(*vol0, cam, scene, {});
  ASSERT_TRUE(e0.ok());
  const Comparison c = compare(*g, *e0, nullptr);
  EXPECT_TRUE(c.mean > 0.5 || c.p99 > 2.0) << "node 1 vs node 0: mean " << c.mean << ", p99 " << c.p99;
}

TEST_F(GlRaycast, DamagedBlockStreamsFailTheUpdateWithTheCpuDecodersCode) {
  // An archive whose block 3 holds bytes that are no codec stream (the container does not
  // interpret payloads, so they pass its checksums): the GPU decoder must report what the CPU
  // decoder reports, and nothing half-decoded may stay in the cache.
  archive::ArchiveLayout layout;
  layout.dims = {16, 16, 16};
  layout.block_size = 8;
  layout.group_size = 2;
  layout.fields = 1;
  const std::string path = temp_file("damaged.tvz");
  {
    auto w = archive::ArchiveWriter::create(path, layout, "{}");
    ASSERT_TRUE(w.ok());
    std::vector<std::vector<archive::BlockPayload>> node(1);
    for (int64_t b = 0; b < 8; ++b) {
      std::vector<uint16_t> block(512, static_cast<uint16_t>(1000 * (b + 1)));
      archive::BlockPayload p;
      codec::LevelOffsets ends;
      ASSERT_TRUE(codec::encode_block(block.data(), 8, 0, p.bytes, &ends).ok());
      for (int i = 0; i < ends.count; ++i) p.level_ends[static_cast<size_t>(i)] = ends.end[static_cast<size_t>(i)];
      if (b == 3) {
        p.bytes.assign(40, 0);
        for (size_t i = 0; i < p.bytes.size(); ++i) p.bytes[i] = static_cast<uint8_t>(0xA7u * (i + 3) ^ 0x5Cu);
        p.level_ends = {5, 10, 20, 40, 0, 0};
      }
      p.stats = preprocess::block_stats(block.data(), 8, {8, 8, 8});
      node[0].push_back(std::move(p));
    }
    ASSERT_TRUE((*w)->add_node({}, node).ok());
    ASSERT_TRUE((*w)->finish().ok());
  }
  auto reader = archive::ArchiveReader::open(path);
  ASSERT_TRUE(reader.ok()) << reader.error().message;
  fs::remove(path);
  const std::vector<FieldMapping> maps{{0.0, 1.0, 16}};
  const LodSelection lod = full_levels(8, 8);
  auto cpu = render::load_multires_volume(**reader, 0, {0}, maps, {0, 0, 0}, {1, 1, 1}, lod);
  ASSERT_FALSE(cpu.ok());
  renderer_ = make_renderer();
  ASSERT_TRUE(renderer_);
  const Status st = renderer_->update(**reader, 0, {0}, maps, {0, 0, 0}, {1, 1, 1}, lod);
  ASSERT_FALSE(st.ok());
  EXPECT_EQ(st.code(), cpu.code()) << st.message() << " / " << cpu.error().message;
  EXPECT_NE(st.message().find("block 3"), std::string::npos) << st.message();
  EXPECT_EQ(renderer_->cache().resident(), 0u);
  const auto tf = tf_warm();
  RenderScene scene;
  scene.tf[0] = &tf;
  EXPECT_EQ(renderer_->render(perspective({20, 14, 30}, {7.5, 7.5, 7.5}, 8, 8), scene, {}).code(), ErrorCode::bad_argument);
  // Without the damaged block the same renderer works.
  LodSelection skip = lod;
  skip.level[3] = 0;
  EXPECT_TRUE(renderer_->update(**reader, 0, {0}, maps, {0, 0, 0}, {1, 1, 1}, skip).ok());
}

TEST_F(GlRaycast, RejectsBadRequestsLikeTheCpuReference) {
  auto reader = make_archive("reject.tvz", {16, 16, 16}, 8, 1, 1, blob_code);
  ASSERT_TRUE(reader);
  renderer_ = make_renderer();
  ASSERT_TRUE(renderer_);
  const std::vector<FieldMapping> maps{{0.0, 1.0, 16}};
  const LodSelection lod = full_levels(8, 8);
  const auto tf = tf_warm();
  RenderScene scene;
  scene.tf[0] = &tf;
  const Camera cam = perspective({20, 14, 30}, {7.5, 7.5, 7.5}, 16, 16);
  EXPECT_EQ(renderer_->render(cam, scene, {}).code(), ErrorCode::bad_argument) << "no update yet";
  EXPECT_EQ(renderer_->update(*reader, 1, {0}, maps, {0, 0, 0}, {1, 1, 1}, lod).code(), ErrorCode::bad_argument);
  EXPECT_EQ(renderer_->update(*reader, 0, {1}, maps, {0, 0, 0}, {1, 1, 1}, lod).code(), ErrorCode::bad_argument);
  EXPECT_EQ(renderer_->update(*reader, 0, {0}, {}, {0, 0, 0}, {1, 1, 1}, lod).code(), ErrorCode::bad_argument);
  EXPECT_EQ(renderer_->update(*reader, 0, {0}, maps, {0, 0, 0}, {1, 0, 1}, lod).code(), ErrorCode::bad_argument);
  LodSelection bad = lod;
  bad.level[3] = 3;
  EXPECT_EQ(renderer_->update(*reader, 0, {0}, maps, {0, 0, 0}, {1, 1, 1}, bad).code(), ErrorCode::bad_argument);
  bad.level.pop_back();
  EXPECT_EQ(renderer_->update(*reader, 0, {0}, maps, {0, 0, 0}, {1, 1, 1}, bad).code(), ErrorCode::bad_argument);
  ASSERT_TRUE(renderer_->update(*reader, 0, {0}, maps, {0, 0, 0}, {1, 1, 1}, lod).ok());
  Camera same = cam;
  same.target = same.eye;
  EXPECT_EQ(renderer_->render(same, scene, {}).code(), ErrorCode::bad_argument);
  RenderScene heavy = scene;
  heavy.weight = 1.5;
  EXPECT_EQ(renderer_->render(cam, heavy, {}).code(), ErrorCode::bad_argument);
  RenderScene extra = scene;
  extra.tf[1] = &tf;
  EXPECT_EQ(renderer_->render(cam, extra, {}).code(), ErrorCode::bad_argument) << "the volume has one field";
  RenderOptions tiny;
  tiny.step = 1e-9;
  EXPECT_EQ(renderer_->render(cam, scene, tiny).code(), ErrorCode::bad_argument);
  Camera empty = cam;
  empty.width = 0;
  RenderStats st;
  auto img = renderer_->render(empty, scene, {}, &st);
  ASSERT_TRUE(img.ok());
  EXPECT_EQ(img->pixels.size(), 0u);
  EXPECT_EQ(st.rays, 0);
}

// Per-update budgets and hysteresis (gpu::FramePolicy).
// The shown level of (field, block): the cube root of the samples the brick index shows.
int shown_level(const VolumeRenderer& r, size_t field, int64_t block) {
  auto s = r.brick_samples(field, block);
  if (!s.ok()) return 0;
  int l = 1;
  while (static_cast<size_t>(l) * l * l < s->size()) l *= 2;
  return l;
}
float max_abs_diff(const formats::ImageRGBA& a, const formats::ImageRGBA& b) {
  if (a.pixels.size() != b.pixels.size()) return 1e30f;
  float m = 0;
  for (size_t i = 0; i < a.pixels.size(); ++i) m = std::max(m, std::abs(a.pixels[i] - b.pixels[i]));
  return m;
}
bool bit_equal(const formats::ImageRGBA& a, const formats::ImageRGBA& b) {
  return a.width == b.width && a.height == b.height && a.pixels.size() == b.pixels.size() &&
         std::memcmp(a.pixels.data(), b.pixels.data(), a.pixels.size() * sizeof(float)) == 0;
}

TEST_F(GlRaycast, UploadBudgetDecodesTheMostSignificantBricksFirstAndConvergesToTheUnbudgetedBricksBitForBit) {
  archive::ArchiveReader* reader = scene_archive();
  ASSERT_TRUE(reader);
  const int64_t nb = reader->layout().block_count();
  const TransferFunction warm = tf_warm(), cool = tf_cool();
  const LodInputs in0 = lod_inputs(*reader, 0, 0), in1 = lod_inputs(*reader, 0, 1);
  render::LodField f0{&warm, 0.0, 1.0, 16, in0.stats.data(), in0.level_bytes.data()};
  render::LodField f1{&cool, 0.0, 1.0, 16, in1.stats.data(), in1.level_bytes.data()};
  const LodSelection lod = render::select_lod({f0, f1}, nb, 8, {});
  const std::vector<int> fields{0, 1};
  const std::vector<FieldMapping> maps(2, FieldMapping{0.0, 1.0, 16});
  RenderScene scene;
  scene.tf[0] = &warm;
  scene.tf[1] = &cool;
  const Camera cam = perspective({kCentre[0] + 2.2, kCentre[1] + 1.4, kCentre[2] + 3.0}, kCentre, 64, 64);

  renderer_ = make_renderer();
  ASSERT_TRUE(renderer_);
  UpdateStats full;
  ASSERT_TRUE(renderer_->update(*reader, 0, fields, maps, kOrigin, kSpacing, lod, &full).ok());
  EXPECT_EQ(full.bricks_deferred, 0) << "no budget, nothing deferred";
  auto want = renderer_->render(cam, scene, {});
  ASSERT_TRUE(want.ok());
  std::vector<std::vector<uint16_t>> want_bricks;
  uint64_t largest = 0;
  for (size_t f = 0; f < 2; ++f)
    for (int64_t b = 0; b < nb; ++b) {
      const int l = lod.level[static_cast<size_t>(b)];
      want_bricks.push_back(l > 0 ? renderer_->brick_samples(f, b).value() : std::vector<uint16_t>{});
      if (l > 1) largest = std::max(largest, reader->level_size(0, fields[f], b, l).value());
    }
  ASSERT_GT(full.bytes_payload, 0u);

  VolumeRendererOptions o;
  o.policy.upload_budget_bytes = full.bytes_payload / 4;
  auto budgeted = VolumeRenderer::create(*shaders_, o);
  ASSERT_TRUE(budgeted.ok());
  VolumeRenderer& r = **budgeted;
  UpdateStats first;
  ASSERT_TRUE(r.update(*reader, 0, fields, maps, kOrigin, kSpacing, lod, &first).ok());
  EXPECT_GT(first.bricks_deferred, 0);
  EXPECT_LE(first.bytes_payload, o.policy.upload_budget_bytes + largest + 4) << "at most the budget plus one brick";
  EXPECT_EQ(first.cache_hits + first.cache_misses, first.bricks_needed);
  // Deferred bricks show the block mean (nothing coarser is resident yet), and every decoded
  // brick is at least as significant as every deferred one.
  double min_decoded = 1e300, max_deferred = -1;
  int64_t deferred = 0;
  for (size_t f = 0; f < 2; ++f)
    for (int64_t b = 0; b < nb; ++b) {
      const int l = lod.level[static_cast<size_t>(b)];
      if (l < 2) continue;
      const int got = shown_level(r, f, b);
      if (got == l) {
        min_decoded = std::min(min_decoded, lod.significance[static_cast<size_t>(b)]);
        continue;
      }
      ++deferred;
      EXPECT_EQ(got, 1) << "field " << f << " block " << b;
      max_deferred = std::max(max_deferred, lod.significance[static_cast<size_t>(b)]);
      EXPECT_EQ(r.brick_samples(f, b).value(), std::vector<uint16_t>{render::level1_block_mean(*reader, 0, fields[f], b).value()});
    }
  EXPECT_EQ(deferred, first.bricks_deferred);
  EXPECT_GE(min_decoded, max_deferred);
  auto partial = r.render(cam, scene, {});
  ASSERT_TRUE(partial.ok());
  EXPECT_FALSE(bit_equal(*partial, *want)) << "a frame with deferred bricks differs from the complete one";
  // Progressive refinement: the same selection again until nothing is deferred.
  int frames = 1;
  for (UpdateStats st = first; st.bricks_deferred > 0 && frames < 20; ++frames) {
    ASSERT_TRUE(r.update(*reader, 0, fields, maps, kOrigin, kSpacing, lod, &st).ok());
    EXPECT_LE(st.bytes_payload, o.policy.upload_budget_bytes + largest + 4);
    EXPECT_LE(st.bricks_deferred, first.bricks_deferred);
  }
  EXPECT_GT(frames, 2);
  EXPECT_LT(frames, 20) << "the deferred bricks never all arrived";
  size_t k = 0;
  for (size_t f = 0; f < 2; ++f)
    for (int64_t b = 0; b < nb; ++b, ++k)
      if (lod.level[static_cast<size_t>(b)] > 0) {
        EXPECT_EQ(r.brick_samples(f, b).value(), want_bricks[k]) << "field " << f << " block " << b;
      }
  auto done = r.render(cam, scene, {});
  ASSERT_TRUE(done.ok());
  // The bricks are bit for bit the unbudgeted ones. The image also depends on where in the atlas
  // each brick lies (hardware texture coordinates round differently at other slot offsets), and
  // the budgeted renderer filled its slots in significance order: the same bricks in the same
  // slots give the same image bit for bit (a second unbudgeted renderer), in other slots one
  // within float rounding of it (measured on llvmpipe: 2.7e-5 at most).
  EXPECT_LE(max_abs_diff(*done, *want), 1e-4f);
  expect_images_agree(*done, *want, "budget_converged");
  auto unbudgeted = make_renderer();
  ASSERT_TRUE(unbudgeted);
  ASSERT_TRUE(unbudgeted->update(*reader, 0, fields, maps, kOrigin, kSpacing, lod).ok());
  auto same_slots = unbudgeted->render(cam, scene, {});
  ASSERT_TRUE(same_slots.ok());
  EXPECT_TRUE(bit_equal(*same_slots, *want));
}

TEST_F(GlRaycast, DeferredBricksShowTheirCoarserResidentBrickAndADecodeTimeBudgetConverges) {
  archive::ArchiveReader* reader = scene_archive();
  ASSERT_TRUE(reader);
  const int64_t nb = reader->layout().block_count();
  const std::vector<FieldMapping> maps{{0.0, 1.0, 16}};
  VolumeRendererOptions o;
  o.policy.decode_budget_ms = 1e-6;  // spent by the first brick: one brick per update
  auto created = VolumeRenderer::create(*shaders_, o);
  ASSERT_TRUE(created.ok());
  VolumeRenderer& r = **created;
  LodSelection coarse = full_levels(nb, 8);
  coarse.level.assign(static_cast<size_t>(nb), 2);
  coarse.significance.assign(static_cast<size_t>(nb), 1.0);
  // Level 2 everywhere, one brick per update.
  UpdateStats st;
  int frames = 0;
  do {
    ASSERT_TRUE(r.update(*reader, 0, {0}, maps, kOrigin, kSpacing, coarse, &st).ok());
    ++frames;
    if (frames == 1) {
      EXPECT_EQ(st.bricks_deferred, nb - 1);
    }
  } while (st.bricks_deferred > 0 && frames <= nb);
  EXPECT_EQ(frames, nb) << "one brick per update under a tiny decode-time budget";
  // Level 8 now: the level-2 bricks stand in for the deferred level-8 ones.
  const LodSelection fine = full_levels(nb, 8);
  ASSERT_TRUE(r.update(*reader, 0, {0}, maps, kOrigin, kSpacing, fine, &st).ok());
  EXPECT_EQ(st.bricks_deferred, nb - 1);
  int at8 = 0, at2 = 0;
  for (int64_t b = 0; b < nb; ++b) {
    const int l = shown_level(r, 0, b);
    at8 += l == 8;
    at2 += l == 2;
  }
  EXPECT_EQ(at8, 1);
  EXPECT_EQ(at2, nb - 1) << "a deferred brick shows the finest coarser brick of its block still resident";
}

TEST_F(GlRaycast, HysteresisKeepsTheFinerBrickOfABlockWhoseLevelDropsByOne) {
  archive::ArchiveReader* reader = scene_archive();
  ASSERT_TRUE(reader);
  const int64_t nb = reader->layout().block_count();
  const std::vector<FieldMapping> maps{{0.0, 1.0, 16}};
  LodSelection a = full_levels(nb, 8);
  a.significance.assign(static_cast<size_t>(nb), 1.0);
  LodSelection b = a;  // block 7 one level coarser, block 9 two levels coarser
  b.level[7] = 4;
  b.level[9] = 2;
  LodSelection c = b;  // block 7's significance fell by half
  c.significance[7] = 0.5;
  for (const bool hysteresis : {false, true}) {
    SCOPED_TRACE(hysteresis ? "hysteresis on" : "hysteresis off");
    VolumeRendererOptions o;
    o.policy.hysteresis = hysteresis;
    auto created = VolumeRenderer::create(*shaders_, o);
    ASSERT_TRUE(created.ok());
    VolumeRenderer& r = **created;
    UpdateStats st;
    ASSERT_TRUE(r.update(*reader, 0, {0}, maps, kOrigin, kSpacing, a, &st).ok());
    const std::vector<uint16_t> finer = r.brick_samples(0, 7).value();
    ASSERT_TRUE(r.update(*reader, 0, {0}, maps, kOrigin, kSpacing, b, &st).ok());
    EXPECT_EQ(shown_level(r, 0, 7), hysteresis ? 8 : 4);
    EXPECT_EQ(shown_level(r, 0, 9), 2) << "a drop by two levels is not held";
    EXPECT_EQ(st.bricks_kept, hysteresis ? 1 : 0);
    if (hysteresis) {
      EXPECT_EQ(r.brick_samples(0, 7).value(), finer);
      EXPECT_EQ(st.bytes_payload, ((reader->level_size(0, 0, 9, 2).value() + 3) & ~uint64_t{3})) << "only block 9 is decoded";
    }
    // Held again while the significance stays (frame after frame: no flicker back and forth).
    ASSERT_TRUE(r.update(*reader, 0, {0}, maps, kOrigin, kSpacing, b, &st).ok());
    EXPECT_EQ(shown_level(r, 0, 7), hysteresis ? 8 : 4);
    ASSERT_TRUE(r.update(*reader, 0, {0}, maps, kOrigin, kSpacing, a, &st).ok());
    ASSERT_TRUE(r.update(*reader, 0, {0}, maps, kOrigin, kSpacing, b, &st).ok());
    EXPECT_EQ(shown_level(r, 0, 7), hysteresis ? 8 : 4);
    // A significance drop beyond the margin releases the finer brick.
    ASSERT_TRUE(r.update(*reader, 0, {0}, maps, kOrigin, kSpacing, c, &st).ok());
    EXPECT_EQ(shown_level(r, 0, 7), 4);
    EXPECT_EQ(st.bricks_kept, 0);
  }
}


// The level-sized atlas (issue #13): every brick of a mixed-level selection reads back bit for
// bit what the CPU decoder makes of the same prefix (archive::reconstruct_block; level 1: the
// block mean from the statistics), the bricks take λ³ × 2 bytes each, and a layout change (here
// a smaller budget) moves the resident bricks without decoding them again.
TEST_F(GlRaycast, LevelSizedAtlasRoundTripsMixedLevelsBitIdenticallyAndKeepsThemOnRelayout) {
  archive::ArchiveReader* reader = scene_archive();
  ASSERT_TRUE(reader);
  const int64_t nb = reader->layout().block_count();
  const std::vector<FieldMapping> maps(2, FieldMapping{0.0, 1.0, 16});
  const LodSelection lod = mixed_levels(nb);
  renderer_ = make_renderer();
  ASSERT_TRUE(renderer_);
  UpdateStats up;
  ASSERT_TRUE(renderer_->update(*reader, 0, {0, 1}, maps, kOrigin, kSpacing, lod, &up).ok());
  uint64_t bricks = 0;
  for (int64_t b = 0; b < nb; ++b) bricks += lod.level[static_cast<size_t>(b)] > 0 ? 2 * render::brick_gpu_bytes(lod.level[static_cast<size_t>(b)]) : 0;
  EXPECT_EQ(up.gpu_brick_bytes, bricks) << "GPU memory is the sum of the bricks at their levels";
  EXPECT_LE(up.gpu_atlas_bytes, uint64_t{64} << 20);
  const auto check_bricks = [&](const char* when) {
    for (size_t f = 0; f < 2; ++f)
      for (int64_t b = 0; b < nb; ++b) {
        const int level = lod.level[static_cast<size_t>(b)];
        if (level == 0) continue;
        auto got = renderer_->brick_samples(f, b);
        ASSERT_TRUE(got.ok()) << got.error().message;
        std::vector<uint16_t> want;
        if (level == 1) {
          auto mean = render::level1_block_mean(*reader, 0, static_cast<int>(f), b);
          ASSERT_TRUE(mean.ok());
          want = {*mean};
        } else {
          auto r = archive::reconstruct_block(*reader, 0, static_cast<int>(f), b, level);
          ASSERT_TRUE(r.ok()) << r.error().message;
          want = std::move(r).value();
        }
        ASSERT_EQ(*got, want) << when << ": field " << f << " block " << b << " level " << level;
      }
  };
  check_bricks("first layout");
  // A budget just above the bricks: the atlas is laid out again, tighter, and the bricks move.
  const uint64_t atlas_before = renderer_->atlas_bytes();
  renderer_->set_memory_budget(bricks + bricks / 8);
  ASSERT_TRUE(renderer_->update(*reader, 0, {0, 1}, maps, kOrigin, kSpacing, lod, &up).ok());
  EXPECT_TRUE(up.atlas_laid_out);
  EXPECT_LT(up.gpu_atlas_bytes, atlas_before);
  EXPECT_LE(up.gpu_atlas_bytes, bricks + bricks / 8);
  EXPECT_EQ(up.cache_misses, 0) << "the resident bricks moved to the new layout";
  EXPECT_EQ(up.bytes_uploaded, 0u);
  check_bricks("after the relayout");
  // And it still renders what the CPU renders.
  const auto tf = tf_warm();
  RenderScene scene;
  scene.tf[0] = &tf;
  auto vol = render::load_multires_volume(*reader, 0, {0, 1}, maps, kOrigin, kSpacing, lod);
  ASSERT_TRUE(vol.ok());
  const Camera cam = perspective({kCentre[0] + 2.2, kCentre[1] + 1.4, kCentre[2] + 3.0}, kCentre, 64, 64);
  auto e = render::raycast(*vol, cam, scene, {});
  auto g = renderer_->render(cam, scene, {});
  ASSERT_TRUE(e.ok() && g.ok());
  expect_images_agree(*g, *e, "level_sized_atlas_relayout", 0.02);
}

// A GPU-memory budget given to the selection (render::LodOptions::gpu_budget_bytes) and to the
// renderer is never exceeded by the bricks the update pins, whatever the budget; the GPU's
// count equals the selection's.
TEST_F(GlRaycast, GpuMemoryBudgetIsNeverExceededByTheBricksOfAnUpdate) {
  archive::ArchiveReader* reader = scene_archive();
  ASSERT_TRUE(reader);
  const auto& layout = reader->layout();
  const int64_t nb = layout.block_count();
  const int levels = layout.levels();
  const std::vector<FieldMapping> maps(2, FieldMapping{0.0, 1.0, 16});
  const auto warm = tf_warm(), cool = tf_cool();
  std::vector<archive::BlockStats> stats[2];
  std::vector<uint64_t> bytes[2];
  for (int f = 0; f < 2; ++f)
    for (int64_t b = 0; b < nb; ++b) {
      stats[f].push_back(reader->stats(0, f, b));
      for (int l = 0; l < levels; ++l) bytes[f].push_back(reader->level_size(0, f, b, 1 << l).value());
    }
  const std::vector<render::LodField> fields{{&warm, 0.0, 1.0, 16, stats[0].data(), bytes[0].data()},
                                             {&cool, 0.0, 1.0, 16, stats[1].data(), bytes[1].data()}};
  const LodSelection full = render::select_lod(fields, nb, layout.block_size, render::LodOptions::quality_per_byte());
  ASSERT_GT(full.gpu_bytes, full.base_gpu_bytes) << "the scene must have blocks to refine";
  int64_t tried = 0, mixed = 0;
  for (double fraction : {0.05, 0.1, 0.2, 0.3, 0.45, 0.6, 0.8, 1.0}) {
    const uint64_t budget = std::max<uint64_t>(full.base_gpu_bytes, static_cast<uint64_t>(fraction * static_cast<double>(full.gpu_bytes)));
    render::LodOptions o = render::LodOptions::quality_per_byte();
    o.gpu_budget_bytes = budget;
    const LodSelection sel = render::select_lod(fields, nb, layout.block_size, o);
    ASSERT_LE(sel.gpu_bytes, budget);
    VolumeRendererOptions ro;
    ro.cache_bytes = budget;
    auto made = VolumeRenderer::create(*shaders_, ro);
    ASSERT_TRUE(made.ok());
    UpdateStats up;
    const Status st = (*made)->update(*reader, 0, {0, 1}, maps, kOrigin, kSpacing, sel, &up);
    ASSERT_TRUE(st.ok()) << "budget " << budget << ": " << st.message();
    EXPECT_LE(up.gpu_brick_bytes, budget) << "fraction " << fraction;
    EXPECT_EQ(up.gpu_brick_bytes, sel.gpu_bytes) << "fraction " << fraction;
    // The atlas adds at most one partly used slab per level to the bricks (here less than one
    // full-level brick per level).
    EXPECT_LE(up.gpu_atlas_bytes, std::max(budget, sel.gpu_bytes + static_cast<uint64_t>(levels) * render::brick_gpu_bytes(layout.block_size)))
        << "fraction " << fraction;
    ++tried;
    int finest = 0, coarsest = layout.block_size;
    for (int64_t b = 0; b < nb; ++b)
      if (const int l = sel.level[static_cast<size_t>(b)]; l > 0) {
        finest = std::max(finest, l);
        coarsest = std::min(coarsest, l);
      }
    mixed += finest > coarsest;
  }
  EXPECT_EQ(tried, 8);
  EXPECT_GT(mixed, 2) << "budgets between the extremes must give mixed levels";
}

}  // namespace
}  // namespace tvz::gpu
