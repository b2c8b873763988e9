// The archive's metadata schema (archive/info.hpp), frame planning (playback/frame.hpp) and the
// streaming engine (playback/engine.hpp) on small TSP and per-step archives written in the test:
// what a plan loads against an independent count along the parent chains, the budget, the reads
// a plan takes, images of the engine against the synchronous pipeline, stalls and read-ahead.
#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <string>
#include <thread>

#include "archive/info.hpp"
#include "archive/tsp.hpp"
#include "playback/engine.hpp"
#include "playback/frame.hpp"
#include "tests/support/code_series.hpp"

namespace fs = std::filesystem;
using namespace tvz;

namespace {

constexpr int kB = 8;

// 24×16×16 voxels (3×2×2 blocks of 8), `steps` steps: a travelling wave in some blocks, constant
// blocks elsewhere, so the TSP tree holds own, residual and same blocks.
test::CodeSeries wave_series(size_t steps) {
  test::CodeSeries s;
  s.dims = {24, 16, 16};
  s.steps.assign(steps, std::vector<uint16_t>(s.voxels()));
  for (size_t t = 0; t < steps; ++t)
    for (int64_t z = 0; z < 16; ++z)
      for (int64_t y = 0; y < 16; ++y)
        for (int64_t x = 0; x < 24; ++x) {
          const bool moving = x < 16;
          const double v = moving ? 30000 + 20000 * std::sin(0.4 * x + 0.3 * y + 0.2 * z + 0.15 * static_cast<double>(t)) : 12000 + 100 * z;
          s.at(t, x, y, z) = static_cast<uint16_t>(v);
        }
  return s;
}

// tvz's metadata for a code series: one field "f" over [0, 65535] at 16 bits.
std::string tvz_metadata(const test::CodeSeries& s, const std::string& extra_field_keys = "") {
  std::string times;
  for (size_t t = 0; t < s.steps.size(); ++t) times += (t ? "," : "") + std::to_string(0.5 * static_cast<double>(t));
  return R"({"grid": {"dims": [24, 16, 16], "origin": [0, 0, 0], "spacing": [1, 1, 1]},
             "fields": [{"name": "f", "units": "code", "lo": 0, "hi": 65535, "bits": 16, "tolerance": 2,
                         "error_bound": 2.5, "mode": "error-bounded")" +
         extra_field_keys + R"(}], "times": [)" + times + "]}";
}

fs::path write_archive(const std::string& name, const test::CodeSeries& s, bool tsp, const std::string& metadata) {
  const fs::path dir = fs::temp_directory_path() / ("tvz_test_playback_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  const fs::path path = dir / name;
  archive::ArchiveLayout layout;
  auto o = test::code_series_options(s, kB, 2, tsp, layout);
  o.metadata = [metadata](const preprocess::TemporalSummary&) { return metadata; };
  auto r = preprocess::write_temporal_archive(path.string(), layout, o);
  EXPECT_TRUE(r.ok()) << (r.ok() ? "" : r.error().message);
  return path;
}

std::unique_ptr<archive::ArchiveReader> open_ok(const fs::path& p) {
  auto r = archive::ArchiveReader::open(p.string());
  EXPECT_TRUE(r.ok()) << (r.ok() ? "" : r.error().message);
  return r.ok() ? std::move(r).value() : nullptr;
}

playback::FrameSettings settings_for(const archive::ArchiveInfo& info) {
  playback::FrameSettings s;
  auto tf = render::TransferFunction::make({{0, {0, 0, 1, 0.0f}}, {20000, {0, 1, 0, 0.3f}}, {65535, {1, 0, 0, 0.8f}}});
  EXPECT_TRUE(tf.ok());
  s.fields.push_back({0, info.fields[0].name, "test", *tf});
  s.light = false;
  s.camera.eye = {60, 40, 70};
  s.camera.target = {11.5, 7.5, 7.5};
  s.camera.width = 40;
  s.camera.height = 30;
  return s;
}

// Compressed bytes the plan's selection loads, counted independently of plan_frame: the level
// prefix of every own or residual link of every loaded block's chain.
uint64_t chain_bytes_of(const archive::ArchiveReader& r, const playback::FramePlan& plan, size_t node, bool include_level1) {
  uint64_t total = 0;
  const int64_t nb = r.layout().block_count();
  for (size_t v = 0; v < plan.load_fields.size(); ++v)
    for (int64_t b = 0; b < nb; ++b) {
      const int level = plan.load_sel.level[static_cast<size_t>(b)];
      if (level == 0 || (level == 1 && !include_level1)) continue;
      const size_t n = plan.block_nodes.empty() ? node : plan.block_nodes[v * static_cast<size_t>(nb) + static_cast<size_t>(b)];
      for (size_t c = n;;) {
        const auto m = r.mode(c, plan.load_fields[v], b);
        if (m != archive::BlockMode::same) total += r.level_size(c, plan.load_fields[v], b, level).value();
        if (m == archive::BlockMode::own) break;
        c = r.nodes()[c].parent;
      }
    }
  return total;
}

bool same_pixels(const formats::ImageRGBA& a, const formats::ImageRGBA& b) {
  return a.width == b.width && a.height == b.height && a.pixels == b.pixels;
}

}  // namespace

TEST(ArchiveInfo, ReadsGridFieldsTimesAndOptionalKeys) {
  const auto s = wave_series(4);
  const auto path = write_archive("info.tvz", s, true, tvz_metadata(s, R"(, "range_kind": "full", "clipped_voxels": 0)"));
  auto r = open_ok(path);
  ASSERT_TRUE(r);
  auto info = archive::read_info(*r, path.string());
  ASSERT_TRUE(info.ok()) << info.error().message;
  EXPECT_EQ(info->grid.dims, (std::array<int64_t, 3>{24, 16, 16}));
  ASSERT_EQ(info->fields.size(), 1u);
  EXPECT_EQ(info->fields[0].name, "f");
  EXPECT_EQ(info->fields[0].range_kind, "full");
  EXPECT_EQ(info->fields[0].clipped_voxels, 0);
  EXPECT_TRUE(std::isnan(info->fields[0].max_error_in_range));  // absent key
  EXPECT_EQ(info->times.size(), 4u);
  for (size_t t = 0; t < 4; ++t) {
    auto leaf = archive::node_for_step(*r, t);
    ASSERT_TRUE(leaf.ok());
    EXPECT_EQ(r->nodes()[*leaf].first_step, t);
    EXPECT_EQ(r->nodes()[*leaf].last_step, t);
  }
  EXPECT_EQ(archive::node_for_step(*r, 4).error().code, ErrorCode::out_of_range);
}

TEST(ArchiveInfo, RejectsMissingKeysWrongTypesAndMetadataThatDisagreesWithTheHeader) {
  const auto s = wave_series(2);
  struct Case {
    std::string name, metadata;
    ErrorCode code;
  };
  const std::string ok = tvz_metadata(s);
  auto replace = [&](std::string from, std::string to) {
    std::string m = ok;
    m.replace(m.find(from), from.size(), to);
    return m;
  };
  const Case cases[] = {
      {"no_grid.tvz", replace(R"("grid")", R"("grix")"), ErrorCode::syntax},
      {"lo_string.tvz", replace(R"("lo": 0)", R"("lo": "0")"), ErrorCode::syntax},
      {"dims.tvz", replace("[24, 16, 16]", "[24, 16, 8]"), ErrorCode::corrupt},
      {"range.tvz", replace(R"("lo": 0, "hi": 65535)", R"("lo": 5, "hi": 1)"), ErrorCode::corrupt},
      {"bits.tvz", replace(R"("bits": 16)", R"("bits": 17)"), ErrorCode::corrupt},
      {"times.tvz", replace("[0.000000,0.500000]", "[0.000000]"), ErrorCode::corrupt},
      {"not_json.tvz", "{\"grid\": ", ErrorCode::syntax},
  };
  for (const auto& c : cases) {
    const auto path = write_archive(c.name, s, true, c.metadata);
    auto r = open_ok(path);
    ASSERT_TRUE(r) << c.name;
    auto info = archive::read_info(*r, path.string());
    ASSERT_FALSE(info.ok()) << c.name;
    EXPECT_EQ(info.error().code, c.code) << c.name << ": " << info.error().message;
    EXPECT_NE(info.error().message.find(path.string()), std::string::npos) << "the message names the archive: " << info.error().message;
  }
}

TEST(PlanFrame, UnlimitedBudgetLoadsEveryVisibleBlockAtFullResolutionAndCountsItsChainBytes) {
  const auto s = wave_series(6);
  for (bool tsp : {true, false}) {
    const auto path = write_archive(tsp ? "plan_tsp.tvz" : "plan_step.tvz", s, tsp, tvz_metadata(s));
    auto r = open_ok(path);
    ASSERT_TRUE(r);
    auto info = archive::read_info(*r, path.string());
    ASSERT_TRUE(info.ok());
    const auto settings = settings_for(*info);
    for (size_t step = 0; step < 6; ++step) {
      playback::FrameReport rep;
      auto plan = playback::plan_frame(*r, *info, step, settings, rep);
      ASSERT_TRUE(plan.ok()) << plan.error().message;
      EXPECT_EQ(rep.step, step);
      EXPECT_EQ(rep.node, archive::node_for_step(*r, step).value());
      for (int level : plan->load_sel.level) EXPECT_EQ(level, kB);
      EXPECT_EQ(rep.loaded_bytes, chain_bytes_of(*r, *plan, rep.node, true));
      EXPECT_EQ(rep.full_bytes, rep.loaded_bytes);
      // The reads a plan takes are exactly those bytes (no level-1 block here).
      auto reads = playback::frame_reads(*r, *plan, rep.node);
      ASSERT_TRUE(reads.ok());
      uint64_t read_total = 0;
      for (const auto& ref : *reads) read_total += r->level_size(ref.node, ref.field, ref.block, ref.level).value();
      EXPECT_EQ(read_total, rep.loaded_bytes);
    }
  }
}

TEST(PlanFrame, BudgetBoundsTheSelectionAndLevelOneBlocksAreNotRead) {
  const auto s = wave_series(4);
  const auto path = write_archive("budget.tvz", s, true, tvz_metadata(s));
  auto r = open_ok(path);
  ASSERT_TRUE(r);
  auto info = archive::read_info(*r, path.string());
  ASSERT_TRUE(info.ok());
  auto settings = settings_for(*info);
  playback::FrameReport full;
  ASSERT_TRUE(playback::plan_frame(*r, *info, 2, settings, full).ok());
  settings.budget_bytes = full.selected_bytes / 3;
  playback::FrameReport rep;
  auto plan = playback::plan_frame(*r, *info, 2, settings, rep);
  ASSERT_TRUE(plan.ok());
  EXPECT_LE(rep.selected_bytes, settings.budget_bytes);
  EXPECT_LT(rep.loaded_bytes, full.loaded_bytes);
  auto reads = playback::frame_reads(*r, *plan, rep.node);
  ASSERT_TRUE(reads.ok());
  uint64_t read_total = 0;
  for (const auto& ref : *reads) {
    EXPECT_GE(ref.level, 2) << "a level-1 block comes from the statistics";
    read_total += r->level_size(ref.node, ref.field, ref.block, ref.level).value();
  }
  EXPECT_EQ(read_total, chain_bytes_of(*r, *plan, rep.node, false));
}

TEST(PlanFrame, RejectsBadSettings) {
  const auto s = wave_series(2);
  const auto path = write_archive("bad.tvz", s, true, tvz_metadata(s));
  auto r = open_ok(path);
  ASSERT_TRUE(r);
  auto info = archive::read_info(*r, path.string());
  ASSERT_TRUE(info.ok());
  auto settings = settings_for(*info);
  playback::FrameReport rep;
  EXPECT_EQ(playback::plan_frame(*r, *info, 2, settings, rep).error().code, ErrorCode::bad_argument);
  settings.tau_t = 1.5;
  EXPECT_EQ(playback::plan_frame(*r, *info, 0, settings, rep).error().code, ErrorCode::bad_argument);
  settings.tau_t = 0;
  settings.fields[0].field = 3;
  EXPECT_EQ(playback::plan_frame(*r, *info, 0, settings, rep).error().code, ErrorCode::bad_argument);
  settings.fields.clear();
  EXPECT_EQ(playback::plan_frame(*r, *info, 0, settings, rep).error().code, ErrorCode::bad_argument);
}

namespace {
// Waits (up to 60 s) until the engine has at least `n` steps ready.
bool wait_ready(const playback::Engine& e, int64_t n) {
  const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  while (e.steps_ready() < n) {
    if (std::chrono::steady_clock::now() > until) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  return true;
}
}  // namespace

TEST(Engine, ReadAheadFramesEqualTheSynchronousPipelineWithNoStallAndTheirBytesReadCounted) {
  const auto s = wave_series(6);
  const auto path = write_archive("engine.tvz", s, true, tvz_metadata(s));
  auto r = open_ok(path);
  auto sync_reader = open_ok(path);
  ASSERT_TRUE(r && sync_reader);
  auto info = archive::read_info(*r, path.string());
  ASSERT_TRUE(info.ok());
  const auto settings = settings_for(*info);
  playback::EngineOptions o;
  o.read_ahead_steps = 2;
  auto engine = playback::Engine::create(*r, *info, playback::Backend::cpu, playback::GpuContextSource::headless, o);
  ASSERT_TRUE(engine.ok());
  (*engine)->set_settings(settings);
  (*engine)->set_playhead(0, +1, false);
  playback::FrameRenderer sync(playback::Backend::cpu);
  for (size_t step = 0; step < 6; ++step) {
    if (step > 0) {
      ASSERT_TRUE(wait_ready(**engine, 1)) << "the loader never prepared step " << step;
    }
    playback::FrameReport rep, ref_rep;
    auto img = (*engine)->render(step, &rep);
    ASSERT_TRUE(img.ok()) << img.error().message;
    auto ref = sync.render(*sync_reader, *info, step, settings, &ref_rep);
    ASSERT_TRUE(ref.ok()) << ref.error().message;
    EXPECT_TRUE(same_pixels(*img, *ref)) << "step " << step;
    EXPECT_EQ(rep.stalls, 0) << "step " << step;
    EXPECT_EQ(rep.step, step);
    EXPECT_EQ(rep.loaded_bytes, ref_rep.loaded_bytes);
    // Every byte the frame needs was read once, by the loader or by this thread, and no more
    // than a quarter more than needed (verification units, joined gaps).
    EXPECT_GT(rep.read_bytes, 0u) << "step " << step;
    EXPECT_LE(static_cast<double>(rep.read_bytes), 1.25 * static_cast<double>(rep.loaded_bytes)) << "step " << step;
  }
  const auto c = (*engine)->counters();
  EXPECT_EQ(c.frames, 6);
  EXPECT_EQ(c.stalls, 0);
  EXPECT_GE(c.prepared, 5);
}

TEST(Engine, AStepNotReadyIsShownFromTheResidentFrameAndCountedAsAStall) {
  const auto s = wave_series(8);
  const auto path = write_archive("stall.tvz", s, true, tvz_metadata(s));
  auto r = open_ok(path);
  ASSERT_TRUE(r);
  auto info = archive::read_info(*r, path.string());
  ASSERT_TRUE(info.ok());
  auto settings = settings_for(*info);
  playback::EngineOptions o;
  o.read_ahead_steps = 1;
  auto engine = playback::Engine::create(*r, *info, playback::Backend::cpu, playback::GpuContextSource::headless, o);
  ASSERT_TRUE(engine.ok());
  (*engine)->set_settings(settings);
  (*engine)->set_playhead(0, +1, false);
  playback::FrameReport first;
  auto img0 = (*engine)->render(0, &first);  // nothing resident yet: waits
  ASSERT_TRUE(img0.ok());
  EXPECT_EQ(first.stalls, 0);
  // Step 7 lay outside the read-ahead window {0, 1}: not ready, shown from step 0's bricks.
  playback::FrameReport stalled;
  auto img7 = (*engine)->render(7, &stalled);
  ASSERT_TRUE(img7.ok());
  EXPECT_EQ(stalled.stalls, 1);
  EXPECT_EQ(stalled.step, 0u) << "the frame says which step it shows";
  EXPECT_TRUE(same_pixels(*img7, *img0));
  EXPECT_EQ(stalled.read_bytes, 0u);
  // Once the loader has it, step 7 shows itself.
  ASSERT_TRUE(wait_ready(**engine, 1));
  EXPECT_TRUE((*engine)->is_ready(7));
  EXPECT_FALSE((*engine)->is_ready(3));
  playback::FrameReport rep;
  auto img = (*engine)->render(7, &rep);
  ASSERT_TRUE(img.ok());
  EXPECT_EQ(rep.stalls, 0);
  EXPECT_EQ(rep.step, 7u);
  playback::FrameReport ref_rep;
  auto ref = playback::render_frame_cpu(*r, *info, 7, settings, &ref_rep);
  ASSERT_TRUE(ref.ok());
  EXPECT_TRUE(same_pixels(*img, *ref));
  EXPECT_EQ((*engine)->counters().stalls, 1);
  // Without a loader thread every step is prepared when it is asked for: never a stall.
  o.read_ahead_steps = 0;
  auto no_loader = playback::Engine::create(*r, *info, playback::Backend::cpu, playback::GpuContextSource::headless, o);
  ASSERT_TRUE(no_loader.ok());
  (*no_loader)->set_settings(settings);
  ASSERT_TRUE((*no_loader)->render(0, nullptr).ok());
  playback::FrameReport nl;
  auto img_nl = (*no_loader)->render(7, &nl);
  ASSERT_TRUE(img_nl.ok());
  EXPECT_EQ(nl.stalls, 0);
  EXPECT_EQ(nl.step, 7u);
  EXPECT_TRUE(same_pixels(*img_nl, *ref));
  o.read_ahead_steps = 1;
  // A wait_for_data engine never stalls.
  o.wait_for_data = true;
  auto waiting = playback::Engine::create(*r, *info, playback::Backend::cpu, playback::GpuContextSource::headless, o);
  ASSERT_TRUE(waiting.ok());
  (*waiting)->set_settings(settings);
  ASSERT_TRUE((*waiting)->render(0, nullptr).ok());
  playback::FrameReport w;
  auto img_w = (*waiting)->render(7, &w);
  ASSERT_TRUE(img_w.ok());
  EXPECT_EQ(w.stalls, 0);
  EXPECT_TRUE(same_pixels(*img_w, *ref));
}

TEST(Engine, NewSettingsDropTheStepsReadAheadWithTheOldOnes) {
  const auto s = wave_series(6);
  const auto path = write_archive("settings.tvz", s, true, tvz_metadata(s));
  auto r = open_ok(path);
  ASSERT_TRUE(r);
  auto info = archive::read_info(*r, path.string());
  ASSERT_TRUE(info.ok());
  auto settings = settings_for(*info);
  playback::EngineOptions o;
  o.read_ahead_steps = 3;
  o.wait_for_data = true;
  auto engine = playback::Engine::create(*r, *info, playback::Backend::cpu, playback::GpuContextSource::headless, o);
  ASSERT_TRUE(engine.ok());
  (*engine)->set_settings(settings);
  (*engine)->set_playhead(0, +1, false);
  ASSERT_TRUE((*engine)->render(0, nullptr).ok());
  ASSERT_TRUE(wait_ready(**engine, 1));
  settings.budget_bytes = 200;  // another selection
  (*engine)->set_settings(settings);
  playback::FrameReport rep, ref_rep;
  auto img = (*engine)->render(1, &rep);
  ASSERT_TRUE(img.ok());
  auto ref = playback::render_frame_cpu(*r, *info, 1, settings, &ref_rep);
  ASSERT_TRUE(ref.ok());
  EXPECT_TRUE(same_pixels(*img, *ref)) << "step 1 shows the new settings' selection";
  EXPECT_EQ(rep.selected_bytes, ref_rep.selected_bytes);
  EXPECT_GE((*engine)->counters().discarded, 1);
}

// ---------------------------------------------------------------------------------------------
// Both tolerances (issue #11 item 5): archive::select_blocks and plan_frame with tau_s.

namespace {

// wave_series slowed down (a TSP tree with inner nodes that pass small temporal tolerances):
// the travelling wave moves 0.02 rad a step, the rest is constant.
test::CodeSeries slow_series(size_t steps) {
  test::CodeSeries s = wave_series(steps);
  for (size_t t = 0; t < steps; ++t)
    for (int64_t z = 0; z < 16; ++z)
      for (int64_t y = 0; y < 16; ++y)
        for (int64_t x = 0; x < 16; ++x)
          s.at(t, x, y, z) = static_cast<uint16_t>(30000 + 20000 * std::sin(0.4 * x + 0.3 * y + 0.2 * z + 0.02 * static_cast<double>(t)));
  return s;
}

// Height of octree node `o` in the archive's layout.
int octree_height(const archive::ArchiveLayout& l, int64_t o) {
  int h = 0;
  while (h + 1 < l.octree_heights() && o >= l.octree_offset(h + 1)) ++h;
  return h;
}

}  // namespace

TEST(SelectBlocks, AtTauSZeroGivesTemporalBlockNodesNodesAtFullResolution) {
  const auto s = slow_series(6);
  const auto path = write_archive("sel_zero.tvz", s, true, tvz_metadata(s));
  auto r = open_ok(path);
  ASSERT_TRUE(r);
  ASSERT_GT(r->nodes().size(), 6u) << "the TSP layout is written";
  auto tree = archive::TspTree::make(*r, 6);
  ASSERT_TRUE(tree.ok());
  int64_t inner = 0;
  for (uint32_t t = 0; t < 6; ++t)
    for (double tau : {0.0, 50.0, 500.0, 3000.0, 1e9}) {
      auto want = archive::temporal_block_nodes(*r, *tree, t, {0}, {tau});
      auto got = archive::select_blocks(*r, *tree, t, {0}, {0.0}, {tau});
      ASSERT_TRUE(want.ok() && got.ok());
      EXPECT_EQ(got->node, want->node) << "t " << t << " tau_t " << tau;
      EXPECT_EQ(got->inner, want->inner);
      for (int level : got->level) EXPECT_EQ(level, kB);
      inner += got->inner;
    }
  EXPECT_GT(inner, 0) << "some blocks show inner nodes, so the comparison covers the time descent";
}

TEST(SelectBlocks, BadArgumentsAreRejected) {
  const auto s = wave_series(2);
  const auto path = write_archive("sel_bad.tvz", s, true, tvz_metadata(s));
  auto r = open_ok(path);
  ASSERT_TRUE(r);
  auto tree = archive::TspTree::make(*r, 2);
  ASSERT_TRUE(tree.ok());
  EXPECT_EQ(archive::select_blocks(*r, *tree, 2, {0}, {1.0}, {0.0}).error().code, ErrorCode::bad_argument);
  EXPECT_EQ(archive::select_blocks(*r, *tree, 0, {1}, {1.0}, {0.0}).error().code, ErrorCode::bad_argument);
  EXPECT_EQ(archive::select_blocks(*r, *tree, 0, {0}, {1.0, 2.0}, {0.0}).error().code, ErrorCode::bad_argument);
  EXPECT_EQ(archive::select_blocks(*r, *tree, 0, {0}, {-1.0}, {0.0}).error().code, ErrorCode::bad_argument);
  EXPECT_EQ(archive::select_blocks(*r, *tree, 0, {0}, {NAN}, {0.0}).error().code, ErrorCode::bad_argument);
  EXPECT_EQ(archive::select_blocks(*r, *tree, 0, {0}, {1.0}, {INFINITY}).error().code, ErrorCode::bad_argument);
}

TEST(PlanFrame, TauSZeroIsTheTauTOnlyPlan) {
  const auto s = slow_series(6);
  const auto path = write_archive("taus_zero.tvz", s, true, tvz_metadata(s));
  auto r = open_ok(path);
  ASSERT_TRUE(r);
  auto info = archive::read_info(*r, path.string());
  ASSERT_TRUE(info.ok());
  auto tree = archive::TspTree::make(*r, 6);
  ASSERT_TRUE(tree.ok());
  auto settings = settings_for(*info);
  for (double tau_t : {0.0, 0.005, 0.05})
    for (size_t step = 0; step < 6; ++step) {
      settings.tau_t = tau_t;
      settings.tau_s = 0;
      playback::FrameReport rep;
      auto plan = playback::plan_frame(*r, *info, step, settings, rep);
      ASSERT_TRUE(plan.ok());
      EXPECT_EQ(rep.blocks_capped, 0);
      if (tau_t == 0) {
        EXPECT_TRUE(plan->block_nodes.empty());
      } else {
        EXPECT_EQ(plan->block_nodes, archive::temporal_block_nodes(*r, *tree, static_cast<uint32_t>(step), {0}, {tau_t * 65535.0})->node);
      }
      for (int level : plan->load_sel.level) EXPECT_EQ(level, kB) << "no cap at tau_s = 0";
    }
}

TEST(PlanFrame, TauSCapsEachBlockAtAnOctreeNodeWithinTheSpatialToleranceAndLoadsFewerBytes) {
  const auto s = slow_series(6);
  const auto path = write_archive("taus.tvz", s, true, tvz_metadata(s));
  auto r = open_ok(path);
  ASSERT_TRUE(r);
  auto info = archive::read_info(*r, path.string());
  ASSERT_TRUE(info.ok());
  auto tree = archive::TspTree::make(*r, 6);
  ASSERT_TRUE(tree.ok());
  const auto& l = r->layout();
  const int64_t nb = l.block_count();
  const double range = info->fields[0].hi - info->fields[0].lo;
  auto settings = settings_for(*info);
  int64_t coarse = 0, inner = 0;
  for (double tau_t : {0.0, 0.02})
    for (uint64_t budget : {UINT64_MAX, uint64_t{0}}) {
      for (size_t step = 0; step < 6; ++step) {
        settings.tau_t = tau_t;
        settings.tau_s = 0;
        settings.budget_bytes = UINT64_MAX;
        playback::FrameReport full;
        ASSERT_TRUE(playback::plan_frame(*r, *info, step, settings, full).ok());
        settings.budget_bytes = budget == 0 ? full.selected_bytes / 3 : budget;
        uint64_t previous = UINT64_MAX;
        for (double tau_s : {0.0, 1e-4, 1e-3, 1e-2, 5e-2, 0.2, 1.0}) {
          settings.tau_s = tau_s;
          playback::FrameReport rep;
          auto plan = playback::plan_frame(*r, *info, step, settings, rep);
          ASSERT_TRUE(plan.ok()) << plan.error().message;
          EXPECT_EQ(rep.tau_s, tau_s);
          // Exact accounting: what the selection charges is what loading reads along the chains.
          EXPECT_EQ(rep.loaded_bytes, chain_bytes_of(*r, *plan, rep.node, true)) << "tau_s " << tau_s;
          EXPECT_EQ(rep.selected_bytes, rep.loaded_bytes);
          if (budget == 0) { EXPECT_LE(rep.selected_bytes, std::max(settings.budget_bytes, rep.base_bytes)) << "the budget holds"; }
          if (tau_s == 0) {
            previous = rep.loaded_bytes;
            continue;
          }
          auto sel = archive::select_blocks(*r, *tree, static_cast<uint32_t>(step), {0}, {tau_s * range}, {tau_t * range});
          ASSERT_TRUE(sel.ok());
          ASSERT_EQ(plan->block_nodes.size(), static_cast<size_t>(nb));
          EXPECT_EQ(plan->block_nodes, sel->node) << "the node table comes from the same traversal";
          for (int64_t b = 0; b < nb; ++b) {
            const size_t at = static_cast<size_t>(b);
            const int cap = sel->level[at];
            const int64_t o = sel->octree[at];
            const int h = octree_height(l, o);
            EXPECT_EQ(cap, kB >> h);
            const auto blocks = tree->blocks_of(o);
            EXPECT_NE(std::find(blocks.begin(), blocks.end(), b), blocks.end()) << "the cap's octree node holds the block";
            if (h > 0) {
              EXPECT_LE(static_cast<double>(r->errors(sel->node[at], 0, o).spatial_max_abs), tau_s * range)
                  << "step " << step << " tau_s " << tau_s << " block " << b;
              ++coarse;
            }
            EXPECT_LE(plan->load_sel.level[at], cap) << "never above the cap: step " << step << " tau_s " << tau_s << " block " << b;
            if (tau_t == 0) { EXPECT_EQ(sel->node[at], rep.node) << "tau_t = 0 shows the step's leaf"; }
            inner += sel->node[at] != rep.node;
          }
          // Monotone in tau_s where the time nodes are fixed (the leaves) and the budget does not
          // interfere: coarser caps, fewer bytes.
          if (tau_t == 0 && budget == UINT64_MAX) { EXPECT_LE(rep.loaded_bytes, previous) << "step " << step << " tau_s " << tau_s; }
          if (tau_s == 1.0 && budget == UINT64_MAX) { EXPECT_LT(rep.loaded_bytes, full.loaded_bytes) << "step " << step; }
          previous = rep.loaded_bytes;
        }
      }
    }
  EXPECT_GT(coarse, 0) << "some caps are below full resolution";
  EXPECT_GT(inner, 0) << "with tau_t > 0 some blocks show inner nodes";
}

TEST(PlanFrame, RejectsTauSOutsideZeroToOne) {
  const auto s = wave_series(2);
  const auto path = write_archive("taus_bad.tvz", s, true, tvz_metadata(s));
  auto r = open_ok(path);
  ASSERT_TRUE(r);
  auto info = archive::read_info(*r, path.string());
  ASSERT_TRUE(info.ok());
  auto settings = settings_for(*info);
  playback::FrameReport rep;
  for (double bad : {-1e-9, 1.5, static_cast<double>(NAN), static_cast<double>(INFINITY)}) {
    settings.tau_s = bad;
    auto plan = playback::plan_frame(*r, *info, 0, settings, rep);
    ASSERT_FALSE(plan.ok());
    EXPECT_EQ(plan.error().code, ErrorCode::bad_argument);
    EXPECT_NE(plan.error().message.find("--tau-s"), std::string::npos) << plan.error().message;
  }
}

TEST(SelectBlocks, PerStepArchiveShowsTheStepsOwnNodeAndCapsOnlyWhereItsSpatialErrorsAllow) {
  const auto s = slow_series(4);
  const auto path = write_archive("sel_step.tvz", s, false, tvz_metadata(s));
  auto r = open_ok(path);
  ASSERT_TRUE(r);
  ASSERT_EQ(r->nodes().size(), 4u);
  auto tree = archive::TspTree::make(*r, 4);
  ASSERT_TRUE(tree.ok());
  const auto& l = r->layout();
  for (uint32_t t = 0; t < 4; ++t)
    for (double tau : {0.0, 100.0, 1e9}) {
      auto sel = archive::select_blocks(*r, *tree, t, {0}, {tau}, {tau});
      ASSERT_TRUE(sel.ok());
      EXPECT_EQ(sel->inner, 0);
      for (size_t b = 0; b < sel->node.size(); ++b) {
        EXPECT_EQ(sel->node[b], archive::node_for_step(*r, t).value());
        const int h = octree_height(l, sel->octree[b]);
        EXPECT_EQ(sel->level[b], kB >> h);
        if (h > 0) { EXPECT_LE(static_cast<double>(r->errors(sel->node[b], 0, sel->octree[b]).spatial_max_abs), tau); }
        if (tau == 1e9) { EXPECT_EQ(h, l.octree_heights() - 1) << "every measured error passes a huge tolerance"; }
      }
    }
}
