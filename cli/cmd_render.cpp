// tvz render IN.tvz --time T|A:B|all --out frame.{png,exr}: headless images of a compressed
// series. Per frame: the node of the step (with --tau-t, per block the time-averaged TSP node
// that stays within the tolerance: archive::temporal_block_nodes; with --tau-s, time node and level
// cap per block from one traversal with both tolerances: archive::select_blocks), LOD selection from the block statistics, the transfer
// functions and the byte budget (render/lod), decode of the chosen level prefixes
// and ray casting on the CPU reference or on the GPU (cli/render_setup.hpp, FrameRenderer), image
// out.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <optional>
#include <set>

#include "cli/archive_tools.hpp"
#include "cli/common.hpp"
#include "cli/progress.hpp"
#include "cli/render_setup.hpp"
#include "playback/engine.hpp"

namespace tvz::cli {

namespace {

struct RenderArgs {
  std::string archive, time = "0", out, size = "640x360", backend = "cpu", stats, background = "black", state;
  bool legend = false, label = false, axes = false;  // the image overlay (render/overlay.hpp)
  SceneOptions scene;
  std::set<std::string> given;  // options given on the command line (they override --state)
};

// Steps a --time value stands for: "all", one index "T", or an inclusive range "A:B".
std::vector<size_t> parse_steps(const std::string& text, size_t count, const std::string& archive) {
  return parse_step_list(text, count, archive, "--time");
}

// frame.png -> frame_0007.png for step 7 when several frames are written.
std::string frame_path(const std::string& out, size_t step, bool numbered) {
  if (!numbered) return out;
  std::filesystem::path p(out);
  char num[32];
  std::snprintf(num, sizeof num, "_%04zu", step);
  return (p.parent_path() / (p.stem().string() + num + p.extension().string())).string();
}

void run_render(RenderArgs a, const GlobalOptions& g) {
  std::optional<StateFile> state;
  if (!a.state.empty()) {
    state = load_state_file(a.state);
    apply_state(*state, a.scene, a.given);
    if (state->size && !a.given.count("--size")) a.size = std::to_string((*state->size)[0]) + "x" + std::to_string((*state->size)[1]);
    if (state->background && !a.given.count("--background")) a.background = *state->background;
  }
  if (!is_frame_extension(a.out)) throw InputError("--out " + a.out + ": expected a .png or .exr file name");
  const auto size = parse_image_size(a.size);
  if (a.backend != "cpu" && a.backend != "gpu") throw InputError("--backend " + a.backend + ": expected cpu or gpu");
  check_scene_options(a.scene);
  const Background bg = parse_background(a.background);

  auto reader = unwrap(archive::ArchiveReader::open(a.archive));
  const auto info = read_archive_info(*reader, a.archive);
  if (state && state->time && !a.given.count("--time")) {
    if (*state->time >= info.times.size())
      throw InputError(a.state + ": key \"time\": step " + std::to_string(*state->time) + " is out of range, " + a.archive + " has " +
                       std::to_string(info.times.size()) + " steps (0.." + std::to_string(info.times.size() - 1) + ")");
    a.time = std::to_string(*state->time);
  }
  const auto steps = parse_steps(a.time, info.times.size(), a.archive);

  FrameSettings s = make_frame_settings(a.scene, info, a.archive, *reader, size[0], size[1]);

  if (!a.stats.empty()) {
    // Fail before the work, not after it, when the stats file cannot be written.
    if (const auto parent = std::filesystem::path(a.stats).parent_path(); !parent.empty()) {
      std::error_code ec;
      std::filesystem::create_directories(parent, ec);
      if (ec) throw InputError("--stats " + a.stats + ": cannot create the folder " + parent.string() + ": " + ec.message());
    }
    std::ofstream probe(a.stats, std::ios::app);
    if (!probe) throw InputError("--stats " + a.stats + ": cannot write to this file");
  }
  const auto out_parent = std::filesystem::path(a.out).parent_path();
  if (!out_parent.empty()) {
    std::error_code ec;
    std::filesystem::create_directories(out_parent, ec);
    if (ec) throw InputError("--out " + a.out + ": cannot create the folder " + out_parent.string() + ": " + ec.message());
  }

  const bool numbered = steps.size() > 1;
  // The playback engine with every frame waiting for its own step; while one frame renders and is
  // written, the loader reads (and on the CPU decodes) the next ones of a consecutive series.
  playback::EngineOptions eo;
  eo.wait_for_data = true;
  bool consecutive = true;
  for (size_t i = 1; i < steps.size(); ++i) consecutive = consecutive && steps[i] == steps[i - 1] + 1;
  eo.read_ahead_steps = consecutive ? static_cast<int>(std::min<size_t>(steps.size() - 1, 4)) : 0;
  auto engine = unwrap(playback::Engine::create(*reader, info, a.backend == "gpu" ? Backend::gpu : Backend::cpu,
                                                GpuContextSource::headless, eo));
  engine->set_settings(s);
  engine->set_playhead(steps[0], consecutive ? +1 : 0, false);
  nlohmann::json frames = nlohmann::json::array();
  Progress progress("render", static_cast<double>(steps.size()), "frames", g.quiet || steps.size() == 1);
  const auto t_all = std::chrono::steady_clock::now();
  double sum_render = 0, sum_decode = 0, sum_lod = 0;
  for (size_t i = 0; i < steps.size(); ++i) {
    FrameReport rep;
    auto img = unwrap(engine->render(steps[i], &rep));
    std::optional<render::OverlayRegions> regions;
    if (a.legend || a.label || a.axes)
      regions = unwrap(render::draw_overlay(img, overlay_request(s, info, steps[i], a.legend, a.label, a.axes),
                                            render::overlay_style(size[0], size[1], bg.linear, bg.opaque)));
    const std::string path = frame_path(a.out, steps[i], numbered);
    const auto tw = std::chrono::steady_clock::now();
    write_frame(path, img, bg);
    const double write_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - tw).count();
    sum_render += rep.render_ms;
    sum_decode += rep.decode_ms;
    sum_lod += rep.lod_ms;
    auto j = frame_report_json(rep, reader->layout().block_size);
    j["output"] = path;
    j["timings_ms"]["write"] = write_ms;
    if (regions) j["overlay"] = overlay_regions_json(*regions);
    frames.push_back(std::move(j));
    std::printf("%s  step %zu (t = %g)  %s of %s loaded (%.2f:1)  lod %.1f ms  decode %.1f ms  render %.1f ms\n", path.c_str(), steps[i],
                rep.time, format_bytes(static_cast<double>(rep.loaded_bytes)).c_str(), format_bytes(static_cast<double>(rep.full_bytes)).c_str(),
                rep.reduction(), rep.lod_ms, rep.decode_ms, rep.render_ms);
    if (s.tau_t > 0)
      std::printf("  tau_t %g: %lld of %lld bricks from time-averaged nodes%s\n", s.tau_t, static_cast<long long>(rep.bricks_from_inner),
                  static_cast<long long>(rep.bricks_shown),
                  rep.backend == "gpu" ? (", " + format_bytes(static_cast<double>(rep.upload_bytes)) + " uploaded").c_str() : "");
    if (s.tau_s > 0)
      std::printf("  tau_s %g: %lld of %lld visible blocks capped below full resolution\n", s.tau_s,
                  static_cast<long long>(rep.blocks_capped), static_cast<long long>(rep.blocks - rep.blocks_per_level[0]));
    std::fflush(stdout);
    progress.update(static_cast<double>(i + 1));
  }
  progress.finish();
  const double total_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t_all).count();

  if (!a.stats.empty()) {
    nlohmann::json fields = nlohmann::json::array();
    for (const auto& f : s.fields) fields.push_back({{"name", f.name}, {"tf", f.tf_source}});
    const auto& cam = s.camera;
    nlohmann::json j = {
        {"archive", a.archive},
        {"backend", a.backend},
        {"size", {size[0], size[1]}},
        {"view", a.scene.state_camera ? "state " + a.state : a.scene.view},
        {"camera",
         {{"projection", cam.projection == render::Projection::perspective ? "perspective" : "orthographic"},
          {"eye", cam.eye},
          {"target", cam.target},
          {"up", cam.up},
          {cam.projection == render::Projection::perspective ? "fov" : "ortho_height",
           cam.projection == render::Projection::perspective ? cam.fov_y_degrees : cam.ortho_height}}},
        {"fields", fields},
        {"weight", a.scene.weight},
        {"budget_bytes", a.scene.budget_given ? nlohmann::json(s.budget_bytes) : nlohmann::json(nullptr)},
        {"gpu_memory_bytes", a.scene.gpu_memory_given ? nlohmann::json(s.gpu_memory_bytes) : nlohmann::json(nullptr)},
        {"lod_select", a.scene.lod_select},
        {"interp", a.scene.interp},
        {"light", s.light},
        {"step", a.scene.step},
        {"adaptive_step", a.scene.adaptive && !a.scene.fixed_step},
        {"tau_t", a.scene.tau_t},
        {"tau_s", a.scene.tau_s},
        {"frames", frames},
        {"totals_ms", {{"all", total_ms}, {"lod", sum_lod}, {"decode", sum_decode}, {"render", sum_render}}},
    };
    std::ofstream out(a.stats, std::ios::trunc);
    out << j.dump(2) << "\n";
    if (!out) throw InputError("--stats " + a.stats + ": writing failed");
  }
}

}  // namespace

void add_render_command(CLI::App& app, GlobalOptions& g) {
  auto* cmd = app.add_subcommand(
      "render",
      "Render frames of a .tvz archive headlessly to PNG or EXR: LOD selection under a byte budget from the block statistics "
      "and transfer functions, decode of the chosen levels, multiresolution ray casting.\n"
      "Axes: x streamwise, y wall-normal (wall at the lowest y), z spanwise.");
  auto a = std::make_shared<RenderArgs>();
  cmd->add_option("ARCHIVE", a->archive, "Archive (.tvz)")->required();
  cmd->add_option("--time", a->time,
                  "Step index (0-based, as in `tvz info`), an inclusive range A:B, or all. Several steps write numbered frames: "
                  "--out frame.png gives frame_0000.png, frame_0001.png, ... (the step index, 4 digits, before the extension)")
      ->capture_default_str();
  cmd->add_option("-o,--out", a->out, "Image file: .png (composited over --background, sRGB, 8 bit) or .exr (linear premultiplied "
                                      "RGBA, 32-bit float)")
      ->required();
  cmd->add_option("--size", a->size, "Image size WxH in pixels")->capture_default_str();
  cmd->add_option("--view", a->scene.view,
                  "front (looking along -z: x right, y up), top (looking down along -y onto the wall: x right, z down), diagonal "
                  "(from upstream, above and beside), or a JSON camera file {\"eye\": [x,y,z], \"target\": [x,y,z], \"up\": [x,y,z], "
                  "\"projection\": \"perspective\"|\"orthographic\", \"fov\": degrees | \"ortho_height\": h} in world units. Presets "
                  "fit the archive's box")
      ->capture_default_str();
  auto* projection = cmd->add_option("--projection", a->scene.projection, "perspective or orthographic (preset views)")->capture_default_str();
  auto* fov = cmd->add_option("--fov", a->scene.fov, "Vertical field of view in degrees (perspective preset views)")->capture_default_str();
  cmd->add_option("--tf", a->scene.tf,
                  tf_help())
      ->expected(1)
      ->multi_option_policy(CLI::MultiOptionPolicy::TakeAll);
  cmd->add_option("--weight", a->scene.weight, "Convex weight of the first --tf field when two fields are shown (colour = w c1 + (1-w) c2)")
      ->capture_default_str();
  auto* budget = cmd->add_option("--budget", a->scene.budget_mb,
                  "Byte budget of the LOD selection in MB (10^6 bytes) of compressed block prefixes; default: no limit (every "
                  "visible block at full resolution). Level 1 of every visible block is always loaded and costs no bytes (it is drawn "
                  "from the block statistics)");
  auto* gpu_memory = cmd->add_option("--gpu-memory-mb", a->scene.gpu_memory_mb, kGpuMemoryHelp);
  cmd->add_option("--lod-select", a->scene.lod_select, kLodSelectHelp)->capture_default_str();
  cmd->add_option("--interp", a->scene.interp, "interblock (continuous across blocks of different levels) or nearest (nearest block, the seed's)")
      ->capture_default_str();
  cmd->add_option("--step", a->scene.step, "Sample distance along rays in world units (0: half the smallest voxel spacing)")->capture_default_str();
  cmd->add_flag("--adaptive-step", a->scene.adaptive,
                "Longer steps in coarse blocks (step x B/level), the default: in a level-l block the step is B/l times --step");
  cmd->add_flag("--fixed-step", a->scene.fixed_step, "The same step in every block whatever its level (turns --adaptive-step off)");
  cmd->add_option("--tau-t", a->scene.tau_t,
                  kTauTHelp)
      ->capture_default_str();
  cmd->add_option("--tau-s", a->scene.tau_s, kTauSHelp)->capture_default_str();
  cmd->add_option("--light", a->scene.light, "on or off: ambient + diffuse headlight from central-difference gradients")->capture_default_str();
  cmd->add_option("--slice", a->scene.slice, kSliceHelp)->capture_default_str();
  cmd->add_option("--background", a->background, "PNG background: black, white, grey, transparent, #rrggbb or r,g,b (sRGB)")
      ->capture_default_str();
  cmd->add_flag("--legend", a->legend,
                "Draw a colour legend per shown field in the bottom-right corner: the transfer function's colour (lower strip) "
                "and opacity (the filled height above it, 0 to 1) over the span of its control points, tick values, the field's "
                "name and the archive's units");
  cmd->add_flag("--label", a->label, "Draw the step and its time in the top-left corner: \"step S/LAST  t = T\" (the archive's time values)");
  cmd->add_flag("--axes", a->axes,
                "Draw the box outline (edges behind the volume fainter) and the axes from its lower corner: x streamwise (red), "
                "y wall-normal (green), z spanwise (blue), with their names. --legend, --label and --axes draw into PNG and EXR "
                "frames alike (EXR: opaque where the overlay covers a pixel); ink is light on dark or transparent backgrounds and "
                "dark on light ones, with a halo, and scales with the image");
  cmd->add_option("--backend", a->backend, "cpu (reference ray caster, multithreaded) or gpu (OpenGL 4.5 compute: GLSL decode into a brick atlas, GLSL ray caster; "
                                             "headless EGL, Mesa llvmpipe where there is no GPU)")->capture_default_str();
  cmd->add_option("--stats", a->stats,
                  "Write per-frame counters and timings as JSON: LOD blocks per level and bytes, bytes loaded vs full resolution "
                  "(reduction), lod/decode/render/write ms, upload bytes, rays, samples, gradient evaluations; with --legend, --label "
                  "or --axes the pixel rectangles [x0, y0, x1, y1) each part changed (\"overlay\")");
  cmd->add_option("--state", a->state,
                  "A state file written by tvz view (--save-state or its w key): camera, fields and their transfer functions, weight, "
                  "budget, step size, interpolation, light, tau_t, tau_s, size, step index and background as saved; options given "
                  "beside it override the file's values (e.g. --time all renders the saved view over the whole series)");
  cmd->callback([a, &g, cmd, projection, fov, budget, gpu_memory] {
    a->scene.projection_given = projection->count() > 0;
    a->scene.fov_given = fov->count() > 0;
    a->scene.budget_given = budget->count() > 0;
    a->scene.gpu_memory_given = gpu_memory->count() > 0;
    a->given = given_options(*cmd);
    run_render(*a, g);
  });
}

}  // namespace tvz::cli
