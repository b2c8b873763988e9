// The GPU side of playback::FrameRenderer and playback::Engine under per-frame budgets
// (FrameSettings::upload_budget_bytes): a frame whose missing bricks exceed the budget reports
// them deferred, the following calls for the same step complete it, and the completed frame is
// the unbudgeted one; without budgets (tvz render) nothing is ever deferred.
// Skips without a headless OpenGL 4.5 context unless TVZ_REQUIRE_GL=1.
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <string>

#include "archive/info.hpp"
#include "gpu/context.hpp"
#include "playback/engine.hpp"
#include "playback/frame.hpp"
#include "tests/support/code_series.hpp"
#include "tests/support/support.hpp"

namespace fs = std::filesystem;
using namespace tvz;

namespace {

// 32×32×16 voxels (4×4×2 blocks of 8), a travelling wave: own, residual and same TSP blocks.
test::CodeSeries wave_series(size_t steps) {
  test::CodeSeries s;
  s.dims = {32, 32, 16};
  s.steps.assign(steps, std::vector<uint16_t>(s.voxels()));
  for (size_t t = 0; t < steps; ++t)
    for (int64_t z = 0; z < 16; ++z)
      for (int64_t y = 0; y < 32; ++y)
        for (int64_t x = 0; x < 32; ++x) {
          const bool moving = x < 24;
          const double v = moving ? 30000 + 20000 * std::sin(0.4 * x + 0.3 * y + 0.2 * z + 0.15 * static_cast<double>(t)) : 12000 + 100 * z;
          s.at(t, x, y, z) = static_cast<uint16_t>(v);
        }
  return s;
}

std::string metadata(const test::CodeSeries& s) {
  std::string times;
  for (size_t t = 0; t < s.steps.size(); ++t) times += (t ? "," : "") + std::to_string(0.5 * static_cast<double>(t));
  return R"({"grid": {"dims": [32, 32, 16], "origin": [0, 0, 0], "spacing": [1, 1, 1]},
             "fields": [{"name": "f", "units": "code", "lo": 0, "hi": 65535, "bits": 16, "tolerance": 2,
                         "error_bound": 2.5, "mode": "error-bounded"}], "times": [)" +
         times + "]}";
}

std::unique_ptr<archive::ArchiveReader> write_and_open(const test::CodeSeries& s) {
  const fs::path dir = fs::temp_directory_path() / ("tvz_test_gl_playback_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  const fs::path path = dir / "budget.tvz";
  archive::ArchiveLayout layout;
  auto o = test::code_series_options(s, 8, 2, true, layout);
  const std::string meta = metadata(s);
  o.metadata = [meta](const preprocess::TemporalSummary&) { return meta; };
  auto w = preprocess::write_temporal_archive(path.string(), layout, o);
  EXPECT_TRUE(w.ok()) << (w.ok() ? "" : w.error().message);
  auto r = archive::ArchiveReader::open(path.string());
  EXPECT_TRUE(r.ok()) << (r.ok() ? "" : r.error().message);
  fs::remove_all(dir);  // the reader keeps the file open
  return r.ok() ? std::move(r).value() : nullptr;
}

playback::FrameSettings settings_for(const archive::ArchiveInfo& info) {
  playback::FrameSettings s;
  auto tf = render::TransferFunction::make({{0, {0, 0, 1, 0.0f}}, {20000, {0, 1, 0, 0.3f}}, {65535, {1, 0, 0, 0.8f}}});
  EXPECT_TRUE(tf.ok());
  s.fields.push_back({0, info.fields[0].name, "test", *tf});
  s.light = false;
  s.camera.eye = {70, 50, 60};
  s.camera.target = {15.5, 15.5, 7.5};
  s.camera.width = 48;
  s.camera.height = 32;
  return s;
}

float max_abs_diff(const formats::ImageRGBA& a, const formats::ImageRGBA& b) {
  if (a.pixels.size() != b.pixels.size()) return 1e30f;
  float m = 0;
  for (size_t i = 0; i < a.pixels.size(); ++i) m = std::max(m, std::abs(a.pixels[i] - b.pixels[i]));
  return m;
}

class GlPlayback : public ::testing::Test {
 protected:
  void SetUp() override {
    auto ctx = gpu::Context::create_headless();
    TVZ_SKIP_OR_FAIL_WITHOUT_GL(ctx);
  }
};

TEST_F(GlPlayback, AFrameOverItsUploadBudgetIsDeferredAndCompletedByTheFollowingCallsForTheSameStep) {
  const auto series = wave_series(4);
  auto reader = write_and_open(series);
  ASSERT_TRUE(reader);
  auto info = archive::read_info(*reader, "budget.tvz");
  ASSERT_TRUE(info.ok());
  const playback::FrameSettings plain = settings_for(*info);
  playback::FrameRenderer ref_renderer(playback::Backend::gpu);
  playback::FrameReport ref_rep;
  auto ref = ref_renderer.render(*reader, *info, 2, plain, &ref_rep);
  ASSERT_TRUE(ref.ok()) << ref.error().message;
  EXPECT_EQ(ref_rep.bricks_deferred, 0) << "no budget: every frame is complete (tvz render)";
  ASSERT_GT(ref_rep.cache_misses, 3);

  playback::FrameSettings budgeted = plain;
  budgeted.upload_budget_bytes = 1;  // one brick (chain) per frame
  playback::FrameRenderer r(playback::Backend::gpu);
  playback::FrameReport rep;
  auto first = r.render(*reader, *info, 2, budgeted, &rep);
  ASSERT_TRUE(first.ok()) << first.error().message;
  const int64_t deferred0 = rep.bricks_deferred;
  EXPECT_GT(deferred0, 0);
  EXPECT_LT(rep.upload_bytes, ref_rep.upload_bytes);
  int calls = 1;
  while (rep.bricks_deferred > 0 && calls < 100) {
    const int64_t before = rep.bricks_deferred;
    auto img = r.show_resident(budgeted.camera, false, &rep);
    ASSERT_TRUE(img.ok()) << img.error().message;
    EXPECT_LT(rep.bricks_deferred, before) << "each call decodes at least one deferred brick";
    EXPECT_GT(rep.upload_bytes, 0u);
    ++calls;
  }
  EXPECT_EQ(rep.bricks_deferred, 0);
  EXPECT_GT(calls, 2);
  auto done = r.show_resident(budgeted.camera, false, &rep);
  ASSERT_TRUE(done.ok());
  EXPECT_EQ(rep.upload_bytes, 0u) << "a complete resident frame is shown again without uploads";
  // Same bricks, other atlas slots: equal within float rounding of the texture coordinates.
  EXPECT_LE(max_abs_diff(*done, *ref), 1e-4f);
}

TEST_F(GlPlayback, TheEngineCompletesADeferredStepWhenItIsRenderedAgain) {
  const auto series = wave_series(4);
  auto reader = write_and_open(series);
  ASSERT_TRUE(reader);
  auto info = archive::read_info(*reader, "budget.tvz");
  ASSERT_TRUE(info.ok());
  playback::FrameSettings s = settings_for(*info);
  s.upload_budget_bytes = 1;
  s.hysteresis = true;
  playback::EngineOptions o;
  o.read_ahead_steps = 0;
  o.wait_for_data = true;
  auto engine = playback::Engine::create(*reader, *info, playback::Backend::gpu, playback::GpuContextSource::headless, o);
  ASSERT_TRUE(engine.ok());
  (*engine)->set_settings(s);
  (*engine)->set_camera(s.camera);
  playback::FrameReport rep;
  ASSERT_TRUE((*engine)->render(1, &rep).ok());
  const int64_t first = rep.bricks_deferred;
  EXPECT_GT(first, 0);
  ASSERT_TRUE((*engine)->render(1, &rep).ok());
  EXPECT_EQ(rep.stalls, 0);
  EXPECT_EQ(rep.step, 1u);
  EXPECT_LT(rep.bricks_deferred, first) << "rendering the same step again refines it";
}

}  // namespace
