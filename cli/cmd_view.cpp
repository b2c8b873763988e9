// tvz view IN.tvz: the interactive viewer. A GLFW window (viewer/window) whose OpenGL context
// the GPU backend of the render pipeline adopts (cli/render_setup.hpp, FrameRenderer with
// GpuContextSource::adopt_current), an orbit camera (viewer/orbit), playback of the series
// (viewer/playback) and the presenter that shows each frame as `tvz render` would write it
// (viewer/presenter). A frame is rendered only when something it depends on changed (camera,
// step, TF weight, budget, interpolation, light, window size); otherwise the viewer sleeps in
// the window system's event wait, so an idle viewer uses no CPU.
//
// Scene options mean what they mean for `tvz render` and fail with the same messages; the
// scripted options (--frames, --screenshot, --play, --hidden, --stats) make it testable under
// xvfb-run and usable for captures.
#include <algorithm>
#include <chrono>
#include <tuple>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <optional>
#include <sstream>
#include <set>

#include "cli/archive_tools.hpp"
#include "cli/common.hpp"
#include "cli/render_setup.hpp"
#include "viewer/orbit.hpp"
#include "viewer/playback.hpp"
#include "playback/engine.hpp"
#include "viewer/panel.hpp"
#include "viewer/presenter.hpp"
#include "viewer/ui.hpp"
#include "viewer/window.hpp"

namespace tvz::cli {

namespace {

struct ViewArgs {
  std::string archive, time = "0", size = "640x360", max_size = "1920x1080", background = "black", screenshot, stats;
  SceneOptions scene;
  double fps = 10;
  int frames = 0;
  int read_ahead = 8;
  double read_ahead_mb = 256;
  std::string on_stall;  // "", "wait" or "show-resident"
  double upload_budget_mb = 0, decode_budget_ms = 0;  // per frame; 0: unlimited
  std::string hysteresis = "on";
  bool play = false, hidden = false, no_loop = false, no_vsync = false;
  // The image overlay tvz render draws (render/overlay.hpp), drawn into each frame as shown.
  bool legend = false, label = false, axes = false;
  std::string state, save_state;  // --state F.json read at start, --save-state F.json written at quit (and by w)
  std::string ui_script;          // --ui-script FILE: synthetic panel input, one action a frame (tests, captures)
  bool no_panel = false;
  std::string present = "texture";  // texture: the renderer's texture drawn on the GPU; readback: the frame via the CPU (to measure against)
  std::set<std::string> given;    // options given on the command line (they override --state)
};

constexpr const char* kKeyHelp =
    "keys:\n"
    "  left drag          orbit around the target      right or shift+left drag   pan\n"
    "  wheel              zoom (dolly)                 r                          reset the view\n"
    "  space              play / pause                 left / right               previous / next step\n"
    "  home / end         first / last step\n"
    "  + / -              budget x1.5 / /1.5           b                          budget unlimited <-> last budget\n"
    "  i                  interblock <-> nearest       l                          light on / off\n"
    "  g                  overlay (legend, step and time label, box and axes) on / off\n"
    "  [ / ]              weight of the first field -/+ 0.05 (two fields)\n"
    "  s                  screenshot to tvz_view_NNNN.png   h  this help           q / Esc  quit\n"
    "  tab                show / hide the panel (fields, transfer functions, time, settings)\n"
    "  w                  write the state (camera, fields, TFs, settings) to --save-state, else tvz_view_state_NNNN.json\n";

double now_seconds() {
  using clock = std::chrono::steady_clock;
  static const auto t0 = clock::now();
  return std::chrono::duration<double>(clock::now() - t0).count();
}

size_t parse_start_step(const std::string& text, size_t count, const std::string& archive) {
  if (text.empty() || text.size() > 9 || text.find_first_not_of("0123456789") != std::string::npos)
    throw InputError("--time \"" + text + "\": expected a step index (0.." + std::to_string(count - 1) + ") to start at");
  const size_t v = std::stoul(text);
  if (v >= count)
    throw InputError("--time " + text + ": step " + text + " is out of range, " + archive + " has " + std::to_string(count) + " steps (0.." +
                     std::to_string(count - 1) + ")");
  return v;
}

std::string next_free_path(const char* pattern) {
  for (int i = 1; i < 10000; ++i) {
    char name[64];
    std::snprintf(name, sizeof name, pattern, i);
    if (!std::filesystem::exists(name)) return name;
  }
  throw InputError(std::string("no free file name of the form ") + pattern + " in the current folder (0001..9999 all exist)");
}

std::string next_screenshot_path() {
  for (int i = 1; i < 10000; ++i) {
    char name[32];
    std::snprintf(name, sizeof name, "tvz_view_%04d.png", i);
    if (!std::filesystem::exists(name)) return name;
  }
  throw InputError("screenshot: tvz_view_0001.png .. tvz_view_9999.png all exist in the current folder");
}

void ensure_parent(const std::string& option, const std::string& path) {
  const auto parent = std::filesystem::path(path).parent_path();
  if (parent.empty()) return;
  std::error_code ec;
  std::filesystem::create_directories(parent, ec);
  if (ec) throw InputError(option + " " + path + ": cannot create the folder " + parent.string() + ": " + ec.message());
}

std::string budget_text(uint64_t b) { return b == UINT64_MAX ? "unlimited" : format_bytes(static_cast<double>(b)); }

// One action of a --ui-script: the panel driven as a user would, through ImGui's input.
//   move WIDGET [FX FY]      pointer to the point at fractions FX, FY (default 0.5 0.5) of a widget
//   down | up                left button
//   click WIDGET [FX FY]     move, down, up
//   rclick WIDGET [FX FY]    the same with the right button
//   drag WIDGET FX0 FY0 FX1 FY1   move, down, move in 4 steps, up
//   key NAME                 a key press as from the keyboard (w, s, h, tab, space, left, right, l, i)
//   screenshot PATH          the volume as shown, without the panel (as --screenshot)
//   capture PATH             the whole window, panel included
//   state PATH               write the state file
//   wait N                   N frames with no input
// Blank lines and lines starting with # are skipped. Widget names: those the panel marks
// (field.NAME, weight, tf0.canvas, tf0.preset, tf0.preset.NAME, tf0.invert, tf0.reset,
// time.step, time.play, tau_t, light, save_state, help).
struct UiAction {
  enum class Kind { move, down, up, rdown, rup, key, screenshot, capture, state, wait } kind = Kind::wait;
  std::string widget, text;
  double fx = 0.5, fy = 0.5;
  int line = 0;
};
std::vector<UiAction> parse_ui_script(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw InputError("--ui-script " + path + ": cannot open the file");
  std::vector<UiAction> out;
  std::string text;
  int line = 0;
  while (std::getline(in, text)) {
    ++line;
    std::istringstream ss(text);
    std::string verb;
    if (!(ss >> verb) || verb[0] == '#') continue;
    const std::string where = path + ":" + std::to_string(line);
    auto fractions = [&](UiAction& a, bool required) {
      double fx, fy;
      if (ss >> fx >> fy) {
        if (!(fx >= 0 && fx <= 1 && fy >= 0 && fy <= 1)) throw InputError(where + ": fractions of a widget must lie in [0, 1]");
        a.fx = fx;
        a.fy = fy;
      } else if (required) {
        throw InputError(where + ": \"" + verb + "\" needs a widget and fractions FX FY");
      }
    };
    UiAction a;
    a.line = line;
    if (verb == "move" || verb == "click" || verb == "rclick" || verb == "drag") {
      if (!(ss >> a.widget)) throw InputError(where + ": \"" + verb + "\" needs a widget name");
      a.kind = UiAction::Kind::move;
      if (verb == "drag") {
        fractions(a, true);
        UiAction to = a;
        fractions(to, true);
        out.push_back(a);
        UiAction d = a;
        d.kind = UiAction::Kind::down;
        out.push_back(d);
        for (int k = 1; k <= 4; ++k) {
          UiAction m = a;
          m.fx = a.fx + (to.fx - a.fx) * k / 4;
          m.fy = a.fy + (to.fy - a.fy) * k / 4;
          out.push_back(m);
        }
        d.kind = UiAction::Kind::up;
        out.push_back(d);
        continue;
      }
      fractions(a, false);
      out.push_back(a);
      if (verb == "click" || verb == "rclick") {
        UiAction d = a;
        d.kind = verb == "click" ? UiAction::Kind::down : UiAction::Kind::rdown;
        out.push_back(d);
        d.kind = verb == "click" ? UiAction::Kind::up : UiAction::Kind::rup;
        out.push_back(d);
      }
      continue;
    }
    if (verb == "down" || verb == "up") {
      a.kind = verb == "down" ? UiAction::Kind::down : UiAction::Kind::up;
    } else if (verb == "key" || verb == "screenshot" || verb == "capture" || verb == "state") {
      if (!(ss >> a.text)) throw InputError(where + ": \"" + verb + "\" needs " + (verb == "key" ? "a key name" : "a file name"));
      a.kind = verb == "key" ? UiAction::Kind::key : verb == "screenshot" ? UiAction::Kind::screenshot : verb == "capture" ? UiAction::Kind::capture : UiAction::Kind::state;
    } else if (verb == "wait") {
      int n = 0;
      if (!(ss >> n) || n < 1 || n > 100000) throw InputError(where + ": \"wait\" needs a frame count in 1..100000");
      for (int k = 1; k < n; ++k) out.push_back(a);
    } else {
      throw InputError(where + ": unknown action \"" + verb + "\" (move, down, up, click, drag, key, screenshot, capture, state, wait)");
    }
    out.push_back(a);
  }
  return out;
}

viewer::Key key_by_name(const std::string& name, const std::string& where) {
  using K = viewer::Key;
  static const std::pair<const char*, K> keys[] = {{"w", K::w}, {"s", K::s}, {"h", K::h}, {"tab", K::tab}, {"space", K::space},
                                                   {"left", K::left}, {"right", K::right}, {"l", K::l}, {"i", K::i}, {"r", K::r},
                                                   {"home", K::home}, {"end", K::end}, {"b", K::b}, {"q", K::q}, {"g", K::g}};
  for (const auto& [n, k] : keys)
    if (name == n) return k;
  throw InputError(where + ": unknown key \"" + name + "\" (w, s, h, tab, space, left, right, l, i, r, home, end, b, q, g)");
}

// The HUD's error line for the frame shown: per loaded field, the archive's guaranteed bound
// (quantization included) holds where a block shows its full level; blocks shown coarser carry
// no per-voxel bound ("coarse"), unless tau_s > 0 capped them within tau_s (hi - lo), which is
// then their bound. E.g. "lambda2 <= 0.01545 (full level: 12 of 40 blocks, 28 coarse)"; fields
// are separated by "; ".
std::string error_bound_text(const FrameReport& r, const ArchiveInfo& info, int block_size) {
  int full = 0;
  while ((2 << full) <= block_size) ++full;
  const size_t full_index = static_cast<size_t>(1 + full);
  int64_t shown = 0, at_full = full_index < r.blocks_per_level.size() ? r.blocks_per_level[full_index] : 0;
  for (size_t i = 1; i < r.blocks_per_level.size(); ++i) shown += r.blocks_per_level[i];
  std::string out;
  for (const auto& name : r.fields_loaded) {
    const auto it = std::find_if(info.fields.begin(), info.fields.end(), [&](const ArchiveField& f) { return f.name == name; });
    if (it == info.fields.end()) continue;
    if (!out.empty()) out += "; ";
    out += name + " <= " + format_double(it->error_bound, 4) + (it->units.empty() ? "" : " " + it->units);
    if (at_full < shown) {
      out += " (full level: " + std::to_string(at_full) + " of " + std::to_string(shown) + " blocks, " + std::to_string(shown - at_full) +
             (r.tau_s > 0 ? " coarse <= " + format_double(r.tau_s * (it->hi - it->lo), 4) : std::string(" coarse")) + ")";
    } else {
      out += " (every block at full level)";
    }
  }
  return out;
}

void run_view(ViewArgs a, const GlobalOptions& g) {
  std::optional<StateFile> state;
  if (!a.state.empty()) {
    state = load_state_file(a.state);
    apply_state(*state, a.scene, a.given);
    auto use = [&](const char* option) { return !a.given.count(option); };
    if (state->size && use("--size")) a.size = std::to_string((*state->size)[0]) + "x" + std::to_string((*state->size)[1]);
    if (state->background && use("--background")) a.background = *state->background;
    if (state->fps && use("--fps")) a.fps = *state->fps;
    if (state->loop && use("--no-loop")) a.no_loop = !*state->loop;
    if (state->upload_budget_mb && use("--upload-budget-mb")) a.upload_budget_mb = *state->upload_budget_mb;
    if (state->decode_budget_ms && use("--decode-budget-ms")) a.decode_budget_ms = *state->decode_budget_ms;
    if (state->hysteresis && use("--hysteresis")) a.hysteresis = *state->hysteresis ? "on" : "off";
  }
  if (!a.save_state.empty()) {
    std::string ext = std::filesystem::path(a.save_state).extension().string();
    for (auto& ch : ext) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
    if (ext != ".json") throw InputError("--save-state " + a.save_state + ": expected a .json file name");
    ensure_parent("--save-state", a.save_state);
  }
  // The same checks and messages as tvz render, before any window opens.
  const auto size = parse_image_size(a.size);
  const auto max_size = parse_image_size(a.max_size, "--max-size");
  check_scene_options(a.scene);
  if (!(a.fps > 0 && a.fps <= viewer::kMaxFps))
    throw InputError("--fps " + format_double(a.fps) + ": expected steps per second in (0, " + format_double(viewer::kMaxFps) + "]");
  if (a.frames < 0) throw InputError("--frames " + std::to_string(a.frames) + ": expected a frame count >= 0 (0: until quit)");
  if (a.read_ahead < 0 || a.read_ahead > 1024)
    throw InputError("--read-ahead " + std::to_string(a.read_ahead) + ": expected a step count in 0..1024 (0: no loader thread)");
  if (!(std::isfinite(a.read_ahead_mb) && a.read_ahead_mb >= 1 && a.read_ahead_mb <= 1e6))
    throw InputError("--read-ahead-mb " + format_double(a.read_ahead_mb) + ": expected megabytes in [1, 1e6]");
  if (!(std::isfinite(a.upload_budget_mb) && a.upload_budget_mb >= 0 && a.upload_budget_mb <= 1e6))
    throw InputError("--upload-budget-mb " + format_double(a.upload_budget_mb) + ": expected megabytes in [0, 1e6] (0: unlimited)");
  if (!(std::isfinite(a.decode_budget_ms) && a.decode_budget_ms >= 0 && a.decode_budget_ms <= 1e6))
    throw InputError("--decode-budget-ms " + format_double(a.decode_budget_ms) + ": expected milliseconds in [0, 1e6] (0: unlimited)");
  if (a.hysteresis != "on" && a.hysteresis != "off") throw InputError("--hysteresis " + a.hysteresis + ": expected on or off");
  if (a.present != "texture" && a.present != "readback") throw InputError("--present " + a.present + ": expected texture or readback");
  if (!a.on_stall.empty() && a.on_stall != "wait" && a.on_stall != "show-resident")
    throw InputError("--on-stall " + a.on_stall + ": expected wait or show-resident");
  if (!a.screenshot.empty()) {
    std::string ext = std::filesystem::path(a.screenshot).extension().string();
    for (auto& ch : ext) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
    if (ext != ".png") throw InputError("--screenshot " + a.screenshot + ": expected a .png file name");
    ensure_parent("--screenshot", a.screenshot);
  }
  const Background bg = parse_background(a.background);
  if (!a.stats.empty()) {
    ensure_parent("--stats", a.stats);
    std::ofstream probe(a.stats, std::ios::app);
    if (!probe) throw InputError("--stats " + a.stats + ": cannot write to this file");
  }

  auto reader = unwrap(archive::ArchiveReader::open(a.archive));
  const auto info = read_archive_info(*reader, a.archive);
  if (state && state->time && !a.given.count("--time")) {
    if (*state->time >= info.times.size())
      throw InputError(a.state + ": key \"time\": step " + std::to_string(*state->time) + " is out of range, " + a.archive + " has " +
                       std::to_string(info.times.size()) + " steps (0.." + std::to_string(info.times.size() - 1) + ")");
    a.time = std::to_string(*state->time);
  }
  const size_t start_step = parse_start_step(a.time, info.times.size(), a.archive);

  FrameSettings s = make_frame_settings(a.scene, info, a.archive, *reader, size[0], size[1]);
  s.upload_budget_bytes = static_cast<uint64_t>(a.upload_budget_mb * 1e6);
  if (a.upload_budget_mb > 0 && s.upload_budget_bytes == 0) s.upload_budget_bytes = 1;
  s.decode_budget_ms = a.decode_budget_ms;
  s.hysteresis = a.hysteresis == "on";
  std::array<double, 3> lo, hi;
  archive_box(info, &lo, &hi);
  // Fitted to the requested size, which is the framebuffer's until the window is resized.
  const auto render0 = viewer::fit_render_size(size[0], size[1], max_size[0], max_size[1]);
  viewer::OrbitController orbit(scene_camera(a.scene, lo, hi, render0[0], render0[1]));
  uint64_t saved_budget = s.budget_bytes;  // what 'b' goes back to

  const std::string archive_name = std::filesystem::path(a.archive).filename().string();
  viewer::WindowOptions wo;
  wo.width = size[0];
  wo.height = size[1];
  wo.title = "tvz view: " + archive_name;
  wo.visible = !a.hidden;
  wo.vsync = !a.no_vsync;
  auto window_r = viewer::Window::create(wo);
  if (!window_r) throw InputError(window_r.error().message);
  // Declaration order = reverse destruction order: the renderer's and presenter's GL objects go
  // before the window's context.
  auto window = std::move(window_r).value();
  auto presenter = unwrap(viewer::Presenter::create());
  auto ui = unwrap(viewer::Ui::create(*window));
  std::vector<viewer::PanelField> panel_fields;
  for (size_t f = 0; f < info.fields.size(); ++f)
    panel_fields.push_back({info.fields[f].name, render::field_kind(info.fields[f].source, info.fields[f].name),
                            archive_field_statistics(*reader, info, static_cast<int>(f))});
  viewer::Panel panel(s, std::move(panel_fields));
  panel.visible = !a.no_panel;
  viewer::PanelContext pctx;
  pctx.times = info.times;
  pctx.help_text = kKeyHelp;
  const std::vector<UiAction> script = a.ui_script.empty() ? std::vector<UiAction>{} : parse_ui_script(a.ui_script);
  size_t script_pos = 0;
  uint64_t settings_version = 0;  // bumped by every panel edit
  // The playback engine reads ahead of the playhead on a loader thread; a step not ready yet is
  // shown from the resident bricks (a stall, counted) unless --on-stall wait, the default of
  // scripted runs (--frames), whose screenshots must show their own step.
  playback::EngineOptions eo;
  eo.read_ahead_steps = a.read_ahead;
  eo.read_ahead_bytes = static_cast<uint64_t>(a.read_ahead_mb * 1e6);
  eo.wait_for_data = a.on_stall.empty() ? a.frames > 0 || !script.empty() : a.on_stall == "wait";
  auto engine = unwrap(playback::Engine::create(*reader, info, Backend::gpu, GpuContextSource::adopt_current, eo));
  const bool present_texture = a.present == "texture";
  engine->set_gpu_read_back(!present_texture);
  engine->set_settings(s);
  // The overlay layer's inputs (present texture): the step's label, the TFs of the legend (any
  // panel edit), the camera of the axes, the size; empty: no layer.
  std::vector<double> overlay_layer_key;
  auto overlay_key = [&](size_t step, int w, int h) {
    std::vector<double> k = {static_cast<double>(a.label ? step : 0), static_cast<double>(a.legend ? settings_version : 0),
                             a.legend ? 1.0 : 0.0, a.label ? 1.0 : 0.0, a.axes ? 1.0 : 0.0, static_cast<double>(w), static_cast<double>(h)};
    if (a.axes) {
      const auto& c = s.camera;
      k.insert(k.end(), {c.eye[0], c.eye[1], c.eye[2], c.target[0], c.target[1], c.target[2], c.up[0], c.up[1], c.up[2], c.fov_y_degrees,
                         c.ortho_height, c.projection == render::Projection::orthographic ? 1.0 : 0.0});
    }
    return k;
  };
  // What set_settings last received, but for the camera (which changes every orbit).
  auto scene_key = [&] { return std::make_tuple(s.budget_bytes, s.mode, s.light, s.weight, settings_version); };
  auto applied = scene_key();

  viewer::PlaybackOptions po;
  po.fps = a.fps;
  po.loop = !a.no_loop;
  viewer::Playback playback(info.times.size(), po);
  playback.seek(start_step, now_seconds());
  if (a.play) playback.play(now_seconds());
  if (!g.quiet && a.frames == 0 && script.empty()) std::fprintf(stderr, "tvz view: press h for the keys (in the window)\n");

  const bool scripted = a.frames > 0;
  const std::array<float, 3> bg_display = bg.opaque ? bg.linear : std::array<float, 3>{0, 0, 0};  // a window has no alpha
  bool have_frame = false;  // a frame has been presented: the presenter can draw it again
  FrameReport last_report;
  bool have_report = false;
  std::array<int, 2> last_fb{0, 0};
  bool dirty = true, represent = false;
  bool overlay_asked = a.legend || a.label || a.axes, overlay_on = overlay_asked;
  bool orbiting = false, panning = false;
  bool script_mouse_down = false;
  double script_x = 0, script_y = 0;
  double cursor_x = 0, cursor_y = 0;
  int64_t frames = 0, stalls = 0;
  bool awaiting_step = false;  // the last frame stalled: draw again when its step is ready
  double sum_frame_ms = 0;
  uint64_t total_upload = 0;
  size_t first_step_shown = 0, last_step_shown = 0;
  std::vector<bool> step_shown(info.times.size(), false);
  nlohmann::json frame_stats = nlohmann::json::array();
  double last_frame_ms = 0;

  auto title = [&] {
    char buf[512];
    const double ratio = have_report && last_report.full_bytes > 0
                             ? static_cast<double>(last_report.loaded_bytes) / static_cast<double>(last_report.full_bytes)
                             : 0.0;
    std::snprintf(buf, sizeof buf, "tvz view: %s | step %zu/%zu t=%g%s | %.1f ms | read %s | up %s | loaded %.3f of full | budget %s | %lld stalls",
                  archive_name.c_str(), playback.step(), playback.steps(), info.times.at(playback.step()), playback.playing() ? " (playing)" : "",
                  last_frame_ms, format_bytes(have_report ? static_cast<double>(last_report.read_bytes) : 0.0).c_str(),
                  format_bytes(have_report ? static_cast<double>(last_report.upload_bytes) : 0.0).c_str(), ratio,
                  budget_text(s.budget_bytes).c_str(), static_cast<long long>(stalls));
    window->set_title(buf);
  };
  auto screenshot = [&](const std::string& path) {
    if (!have_frame) throw InputError("screenshot " + path + ": no frame has been rendered");
    const auto fb = window->framebuffer_size();
    check(presenter->redraw(fb[0], fb[1], bg_display));
    auto shot = unwrap(presenter->read_back(fb[0], fb[1]));
    check(formats::write_png(path, shot));
    std::printf("screenshot %s (%dx%d)\n", path.c_str(), fb[0], fb[1]);
    std::fflush(stdout);
  };
  auto say = [&](const std::string& text) {
    if (g.quiet) return;
    std::printf("%s\n", text.c_str());
    std::fflush(stdout);
  };
  // What the window shows now, as a state file: the camera at the framebuffer's size (what a
  // screenshot has), the step under the playhead, the settings as last changed.
  auto save_state = [&](const std::string& path) {
    const auto fb = window->framebuffer_size();
    FrameSettings now = s;
    now.camera = orbit.camera(fb[0], fb[1]);
    const nlohmann::json extras = {{"fps", playback.fps()},
                                   {"loop", playback.loop()},
                                   {"upload_budget_mb", static_cast<double>(s.upload_budget_bytes) / 1e6},
                                   {"decode_budget_ms", s.decode_budget_ms},
                                   {"hysteresis", s.hysteresis}};
    write_state_file(a.save_state.empty() ? "state" : "--save-state", path,
                     state_json(now, fb, playback.step(), a.background, archive_name, extras));
    std::printf("state %s\n", path.c_str());
    std::fflush(stdout);
  };

  // The panel and the HUD over the frame just presented (or presented again), then swap; what
  // the user did in the panel applies to the next frame.
  bool ui_dirty = true;
  std::string capture_path;
  auto draw_ui = [&] {
    pctx.step = playback.step();
    pctx.playing = playback.playing();
    pctx.loop = playback.loop();
    pctx.fps = playback.fps();
    pctx.have_report = have_report;
    if (have_report) pctx.report = last_report;
    pctx.frame_ms = last_frame_ms;
    pctx.stalls = stalls;
    pctx.error_bound = have_report ? error_bound_text(last_report, info, reader->layout().block_size) : std::string();
    ui->begin_frame();
    const auto act = panel.draw(*ui, s, pctx);
    ui->render();
    if (!capture_path.empty()) {
      const auto fb = window->framebuffer_size();
      check(formats::write_png(capture_path, unwrap(presenter->read_back(fb[0], fb[1]))));
      std::printf("capture %s (%dx%d)\n", capture_path.c_str(), fb[0], fb[1]);
      std::fflush(stdout);
      capture_path.clear();
    }
    const double t = now_seconds();
    if (act.settings_changed) {
      ++settings_version;
      dirty = true;
    }
    if (act.seek) dirty |= playback.seek(act.seek_step, t);
    if (act.toggle_play) playback.toggle(t);
    if (act.loop_changed) playback.set_loop(pctx.loop);
    if (act.fps_changed) playback.set_fps(pctx.fps);
    if (act.save_state) save_state(a.save_state.empty() ? next_free_path("tvz_view_state_%04d.json") : a.save_state);
    if (act.screenshot) screenshot(next_screenshot_path());
    if (!act.message.empty()) say(act.message);
    // ImGui settles hover and active states over a frame or two after input.
    ui_dirty = act.settings_changed || act.seek || act.toggle_play;
  };

  bool quit = false;
  while (!quit) {
    const double now = now_seconds();
    bool screenshot_key = false;
    std::vector<viewer::Event> events = window->take_events();
    // The script's next action, as if the user did it.
    bool script_running = script_pos < script.size() && frames > 0;  // widgets are known once a panel was drawn
    if (script_running) {
      const UiAction& act = script[script_pos++];
      const std::string where = a.ui_script + ":" + std::to_string(act.line);
      using UK = UiAction::Kind;
      std::array<float, 4> r{};
      switch (act.kind) {
        case UK::move:
          if (!ui->rect(act.widget, &r)) throw InputError(where + ": no widget \"" + act.widget + "\" is on screen now");
          break;
        case UK::down:
        case UK::up: {
          script_mouse_down = act.kind == UK::down;
          ui->set_scripted_pointer(script_x, script_y, script_mouse_down);
          break;
        }
        case UK::rdown:
        case UK::rup: ui->set_scripted_pointer(script_x, script_y, false, act.kind == UK::rdown); break;
        case UK::key: {
          viewer::Event e;
          e.type = viewer::Event::Type::key;
          e.key = key_by_name(act.text, where);
          events.push_back(e);
          break;
        }
        case UK::screenshot: screenshot(act.text); break;
        case UK::capture: capture_path = act.text; break;
        case UK::state: save_state(act.text); break;
        case UK::wait: break;
      }
      if (act.kind == UK::move) {
        script_x = r[0] + act.fx * (r[2] - r[0]);
        script_y = r[1] + act.fy * (r[3] - r[1]);
        ui->set_scripted_pointer(script_x, script_y, script_mouse_down);
      }
      ui_dirty = true;
    } else if (!script.empty() && !dirty && !awaiting_step) {
      quit = true;  // the script is done and its last frame shown
    }
    if (!events.empty()) ui_dirty = true;
    for (const auto& e : events) {
      // What the panel takes is not the volume's.
      if (e.type == viewer::Event::Type::key && ui->wants_keyboard()) continue;
      if ((e.type == viewer::Event::Type::button_down || e.type == viewer::Event::Type::scroll) && ui->wants_mouse()) continue;
      if (e.type == viewer::Event::Type::cursor && ui->wants_mouse() && !orbiting && !panning) continue;
      using T = viewer::Event::Type;
      using K = viewer::Key;
      switch (e.type) {
        case T::key:
          switch (e.key) {
            case K::space: playback.toggle(now); title(); break;
            case K::right: dirty |= playback.next(now); break;
            case K::left: dirty |= playback.previous(now); break;
            case K::home: dirty |= playback.first(now); break;
            case K::end: dirty |= playback.last(now); break;
            case K::plus:
            case K::minus: {
              const bool plus = e.key == K::plus;
              if (s.budget_bytes == UINT64_MAX) {
                if (plus || !have_report) break;  // unlimited stays unlimited; nothing to scale from yet
                s.budget_bytes = static_cast<uint64_t>(static_cast<double>(last_report.selected_bytes) / 1.5);
              } else {
                const double b = static_cast<double>(s.budget_bytes) * (plus ? 1.5 : 1.0 / 1.5);
                s.budget_bytes = static_cast<uint64_t>(std::min(b, 1e15));
              }
              saved_budget = s.budget_bytes;
              say("budget " + budget_text(s.budget_bytes));
              dirty = true;
              break;
            }
            case K::b:
              if (s.budget_bytes != UINT64_MAX) {
                saved_budget = s.budget_bytes;
                s.budget_bytes = UINT64_MAX;
              } else if (saved_budget != UINT64_MAX) {
                s.budget_bytes = saved_budget;
              } else {
                say("budget unlimited (press - to set one)");
                break;
              }
              say("budget " + budget_text(s.budget_bytes));
              dirty = true;
              break;
            case K::i:
              s.mode = s.mode == render::SampleMode::interblock ? render::SampleMode::nearest_block : render::SampleMode::interblock;
              say(std::string("interpolation ") + (s.mode == render::SampleMode::interblock ? "interblock" : "nearest"));
              dirty = true;
              break;
            case K::l:
              s.light = !s.light;
              say(std::string("light ") + (s.light ? "on" : "off"));
              dirty = true;
              break;
            case K::bracket_left:
            case K::bracket_right:
              s.weight = std::clamp(s.weight + (e.key == K::bracket_right ? 0.05 : -0.05), 0.0, 1.0);
              s.weight = std::round(s.weight * 100) / 100;  // no drift from repeated 0.05 steps
              say("weight of " + s.fields[0].name + " " + format_double(s.weight, 3) +
                  (s.fields.size() < 2 ? " (applies when two --tf fields are shown)" : ""));
              dirty = s.fields.size() >= 2;
              break;
            case K::g:
              // With none asked for on the command line, g shows all three; otherwise it hides and shows those.
              if (!overlay_asked) a.legend = a.label = a.axes = overlay_asked = true;
              overlay_on = !overlay_on;
              say(std::string("overlay ") + (overlay_on ? "on" : "off"));
              dirty = true;
              break;
            case K::s: screenshot_key = true; break;
            case K::w: save_state(a.save_state.empty() ? next_free_path("tvz_view_state_%04d.json") : a.save_state); break;
            case K::h: pctx.show_help = !pctx.show_help; break;
            case K::tab: panel.visible = !panel.visible; break;
            case K::r: orbit.reset(); dirty = true; break;
            case K::q:
            case K::escape: quit = true; break;
            case K::other: break;
          }
          break;
        case T::button_down:
          cursor_x = e.x;
          cursor_y = e.y;
          if (e.button == viewer::MouseButton::left && !e.shift)
            orbiting = true;
          else
            panning = true;
          break;
        case T::button_up: orbiting = panning = false; break;
        case T::cursor: {
          const double dx = e.x - cursor_x, dy = e.y - cursor_y;
          cursor_x = e.x;
          cursor_y = e.y;
          if (orbiting) orbit.orbit(dx, dy);
          if (panning) orbit.pan(dx, dy, std::max(1, window->framebuffer_size()[1]));
          dirty |= (orbiting || panning) && (dx != 0 || dy != 0);
          break;
        }
        case T::scroll:
          orbit.zoom(e.y);
          dirty |= e.y != 0;
          break;
        case T::refresh: represent = true; break;
      }
    }
    if (quit || window->should_close()) break;
    if (awaiting_step) {
      if (engine->is_ready(playback.step())) {
        dirty = true;
      } else {
        playback.seek(playback.step(), now);  // hold the step until it shows
      }
    }
    dirty |= playback.tick(now);
    const auto fb = window->framebuffer_size();
    if (fb[0] < 1 || fb[1] < 1) {  // minimised: nothing to draw into
      window->wait(0.25);
      continue;
    }
    if (fb != last_fb) dirty = true;
    // Scripted runs render every frame they count, unless playback paces them.
    if (scripted && !playback.playing()) dirty = true;

    if (dirty) {
      const auto t0 = std::chrono::steady_clock::now();
      const auto rs = viewer::fit_render_size(fb[0], fb[1], max_size[0], max_size[1]);
      s.camera = orbit.camera(rs[0], rs[1]);
      if (scene_key() != applied) {
        engine->set_settings(s);
        applied = scene_key();
      }
      engine->set_camera(s.camera);
      // Forward even when paused: the next step is the likeliest one asked for (right arrow, play).
      engine->set_playhead(playback.step(), +1, playback.loop());
      FrameReport rep;
      auto img = unwrap(engine->render(playback.step(), &rep));
      const uint64_t presenter_bytes_before = presenter->bytes_uploaded();
      // The overlay of the step shown (a stalled frame shows the previous step: so does its label).
      const auto tp = std::chrono::steady_clock::now();
      if (present_texture) {
        // The overlay as a layer of its own, drawn and uploaded only when what it shows changed;
        // the frame itself stays in the renderer's texture.
        if (overlay_on) {
          const auto key = overlay_key(rep.step, img.width, img.height);
          if (key != overlay_layer_key) {
            formats::ImageRGBA layer;
            layer.width = img.width;
            layer.height = img.height;
            layer.pixels.assign(static_cast<size_t>(img.width) * static_cast<size_t>(img.height) * 4, 0.0f);
            (void)unwrap(render::draw_overlay(layer, overlay_request(s, info, rep.step, a.legend, a.label, a.axes),
                                              render::overlay_style(img.width, img.height, bg.linear, bg.opaque)));
            check(presenter->set_overlay(&layer));
            overlay_layer_key = key;
          }
        } else if (!overlay_layer_key.empty()) {
          check(presenter->set_overlay(nullptr));
          overlay_layer_key.clear();
        }
        check(presenter->present_texture(engine->gpu_image_texture(), img.width, img.height, fb[0], fb[1], bg_display));
      } else {
        if (overlay_on)
          (void)unwrap(render::draw_overlay(img, overlay_request(s, info, rep.step, a.legend, a.label, a.axes),
                                            render::overlay_style(img.width, img.height, bg.linear, bg.opaque)));
        check(presenter->present(img, fb[0], fb[1], bg_display));
      }
      presenter->finish();
      const auto t1 = std::chrono::steady_clock::now();
      last_frame_ms = std::chrono::duration<double, std::milli>(t1 - t0).count();
      const double present_ms = std::chrono::duration<double, std::milli>(t1 - tp).count();
      if (frames == 0) first_step_shown = rep.step;
      last_step_shown = rep.step;
      step_shown[rep.step] = true;
      ++frames;
      stalls += rep.stalls;
      sum_frame_ms += last_frame_ms;
      total_upload += rep.upload_bytes;
      if (!a.stats.empty()) {
        auto j = frame_report_json(rep, reader->layout().block_size);
        j["frame_ms"] = last_frame_ms;
        j["timings_ms"]["present"] = present_ms;
        j["present"] = a.present;
        j["error_bound"] = error_bound_text(rep, info, reader->layout().block_size);
        j["presenter_upload_bytes"] = presenter->bytes_uploaded() - presenter_bytes_before;
        j["render_size"] = {rs[0], rs[1]};
        j["framebuffer_size"] = {fb[0], fb[1]};
        j["budget_bytes"] = s.budget_bytes == UINT64_MAX ? nlohmann::json(nullptr) : nlohmann::json(s.budget_bytes);
        j["playhead_step"] = playback.step();
        frame_stats.push_back(std::move(j));
      }
      last_report = std::move(rep);
      have_report = true;
      have_frame = true;
      last_fb = fb;
      dirty = represent = false;
      // A stalled step is not shown yet: playback holds it (its display time starts when it
      // really shows, so no step is skipped) and the loop draws it once the loader has it. A
      // step whose bricks a per-frame budget deferred is drawn again at once, with the next
      // deferred bricks decoded, and held the same way.
      awaiting_step = rep.stalls > 0;
      if (rep.bricks_deferred > 0) {
        playback.seek(playback.step(), now_seconds());
        dirty = true;
      }
      if (screenshot_key) screenshot(next_screenshot_path());
      screenshot_key = false;
      const bool done = scripted && frames >= a.frames;
      if (done && !a.screenshot.empty()) screenshot(a.screenshot);
      draw_ui();
      window->swap_buffers();
      title();
      if (done) break;
    } else if ((represent || screenshot_key || ui_dirty || !capture_path.empty()) && have_frame) {
      // The frame is unchanged (the panel, a window refresh): drawn again from its texture.
      check(presenter->redraw(fb[0], fb[1], bg_display));
      if (screenshot_key) screenshot(next_screenshot_path());
      draw_ui();
      window->swap_buffers();
      represent = false;
    }

    if ((scripted && !playback.playing()) || script_running || ui_dirty) {
      window->poll();
    } else if (awaiting_step) {
      window->wait(0.005);  // a stalled step: look again for it soon, input still handled
    } else {
      const double due = playback.seconds_until_due(now_seconds());
      window->wait(due < 0 ? 1.0 : due);  // paused: sleep until input (woken by any event)
    }
  }
  // Quit before the --frames count (q, Esc, closing the window): the screenshot still gets the
  // last frame shown.
  if (!a.screenshot.empty() && (!scripted || frames < a.frames) && have_frame) screenshot(a.screenshot);
  if (!a.save_state.empty()) save_state(a.save_state);

  const auto distinct = std::count(step_shown.begin(), step_shown.end(), true);
  const auto ec = engine->counters();
  std::printf("tvz view: %lld frames, mean %.1f ms/frame, %s uploaded in total, %lld distinct steps shown (first %zu, last %zu), "
              "%lld stalls, %s read\n",
              static_cast<long long>(frames), frames > 0 ? sum_frame_ms / static_cast<double>(frames) : 0.0,
              format_bytes(static_cast<double>(total_upload)).c_str(), static_cast<long long>(distinct), first_step_shown, last_step_shown,
              static_cast<long long>(stalls), format_bytes(static_cast<double>(ec.bytes_read)).c_str());
  std::fflush(stdout);
  if (!a.stats.empty()) {
    nlohmann::json j = {
        {"archive", a.archive},
        {"size", {size[0], size[1]}},
        {"tau_t", a.scene.tau_t},
        {"tau_s", a.scene.tau_s},
        {"frames", frame_stats},
        {"totals",
         {{"frames", frames},
          {"mean_frame_ms", frames > 0 ? sum_frame_ms / static_cast<double>(frames) : 0.0},
          {"upload_bytes", total_upload},
          {"read_bytes", ec.bytes_read},
          {"stalls", stalls},
          {"steps_prepared_ahead", ec.prepared},
          {"steps_discarded", ec.discarded}}},
    };
    std::ofstream out(a.stats, std::ios::trunc);
    out << j.dump(2) << "\n";
    if (!out) throw InputError("--stats " + a.stats + ": writing failed");
  }
}

}  // namespace

void add_view_command(CLI::App& app, GlobalOptions& g) {
  auto* cmd = app.add_subcommand(
      "view",
      std::string("Look at a .tvz archive in a window and play the series: the GPU pipeline of `tvz render --backend gpu` (LOD "
                  "under a byte budget, GLSL decode into a brick cache, GLSL ray casting) on the window's OpenGL 4.5 context. A frame "
                  "is rendered only when the camera, step, settings or window size change. Needs a display (X11; under no display "
                  "run it inside xvfb-run, or use tvz render).\n") +
          kKeyHelp);
  auto a = std::make_shared<ViewArgs>();
  cmd->add_option("ARCHIVE", a->archive, "Archive (.tvz)")->required();
  cmd->add_option("--time", a->time, "Step index to start at (0-based, as in `tvz info`)")->capture_default_str();
  cmd->add_option("--size", a->size, "Framebuffer size WxH in pixels of the window (a screenshot has exactly this size)")
      ->capture_default_str();
  cmd->add_option("--max-size", a->max_size,
                  "Largest image rendered, WxH: a bigger window renders at this size (aspect kept) and is scaled up when shown")
      ->capture_default_str();
  cmd->add_option("--view", a->scene.view,
                  "Initial view: front, top, diagonal, or a JSON camera file, as for tvz render (r resets to it)")
      ->capture_default_str();
  auto* projection = cmd->add_option("--projection", a->scene.projection, "perspective or orthographic (preset views)")->capture_default_str();
  auto* fov = cmd->add_option("--fov", a->scene.fov, "Vertical field of view in degrees (perspective preset views)")->capture_default_str();
  cmd->add_option("--tf", a->scene.tf,
                  tf_help())
      ->expected(1)
      ->multi_option_policy(CLI::MultiOptionPolicy::TakeAll);
  cmd->add_option("--weight", a->scene.weight, "Convex weight of the first --tf field when two fields are shown ([ and ] change it)")
      ->capture_default_str();
  auto* gpu_memory = cmd->add_option("--gpu-memory-mb", a->scene.gpu_memory_mb, kGpuMemoryHelp);
  cmd->add_option("--lod-select", a->scene.lod_select, kLodSelectHelp)->capture_default_str();
  auto* budget = cmd->add_option("--budget", a->scene.budget_mb,
                                 "Byte budget of the LOD selection in MB (10^6 bytes); default no limit (+, - and b change it)");
  cmd->add_option("--interp", a->scene.interp, "interblock or nearest (i toggles)")->capture_default_str();
  cmd->add_option("--step", a->scene.step, "Sample distance along rays in world units (0: half the smallest voxel spacing)")->capture_default_str();
  cmd->add_flag("--adaptive-step", a->scene.adaptive,
                "Longer steps in coarse blocks (step x B/level), the default: in a level-l block the step is B/l times --step");
  cmd->add_flag("--fixed-step", a->scene.fixed_step, "The same step in every block whatever its level (turns --adaptive-step off)");
  cmd->add_option("--tau-t", a->scene.tau_t,
                  kTauTHelp)
      ->capture_default_str();
  cmd->add_option("--tau-s", a->scene.tau_s, kTauSHelp)->capture_default_str();
  cmd->add_option("--light", a->scene.light, "on or off (l toggles)")->capture_default_str();
  cmd->add_option("--slice", a->scene.slice, std::string(kSliceHelp) + " (the panel's Slices section changes them)")->capture_default_str();
  cmd->add_option("--background", a->background,
                  "black, white, grey, transparent, #rrggbb or r,g,b (sRGB); the window shows transparent as black")
      ->capture_default_str();
  cmd->add_option("--fps", a->fps, "Playback rate in steps per second; a slow frame or a step not read yet delays the next step, no step is skipped")
      ->capture_default_str();
  cmd->add_flag("--play", a->play, "Start playing");
  cmd->add_flag("--legend", a->legend, "Draw a colour legend per field into the frame, as tvz render --legend (g toggles the overlay)");
  cmd->add_flag("--label", a->label, "Draw the step and time into the frame, as tvz render --label");
  cmd->add_flag("--axes", a->axes, "Draw the box outline and the x, y, z axes into the frame, as tvz render --axes");
  cmd->add_option("--read-ahead", a->read_ahead,
                  "Steps a loader thread reads ahead of the playhead (plans them and reads their compressed bytes, one gathered read "
                  "per step), so playback does not wait for the file; 0: every step is read when it is shown")
      ->capture_default_str();
  cmd->add_option("--read-ahead-mb", a->read_ahead_mb, "RAM for the steps read ahead, in megabytes (10^6 bytes) of compressed data")
      ->capture_default_str();
  cmd->add_option("--on-stall", a->on_stall,
                  "When a step is not read yet: show-resident (draw the bricks on the GPU now, count a stall, show the step as soon "
                  "as it is ready; the default) or wait (block until it is read; the default of scripted --frames runs)");
  cmd->add_option("--upload-budget-mb", a->upload_budget_mb,
                  "Compressed megabytes (10^6 bytes) of missing bricks one frame may upload and decode; the least significant "
                  "others show coarser resident data and are decoded by the following frames (0: unlimited)")
      ->capture_default_str();
  cmd->add_option("--decode-budget-ms", a->decode_budget_ms,
                  "Milliseconds of upload + decode one frame may spend on missing bricks, measured per decode batch; the "
                  "rest as for --upload-budget-mb (0: unlimited)")
      ->capture_default_str();
  cmd->add_option("--hysteresis", a->hysteresis,
                  "on or off: a block whose level drops by one keeps its resident finer brick until its significance falls "
                  "by more than 25%, so levels do not flicker between frames")
      ->capture_default_str();
  cmd->add_flag("--no-loop", a->no_loop, "Stop at the last step instead of wrapping to the first (arrows clamp too)");
  cmd->add_flag("--no-vsync", a->no_vsync, "Swap without waiting for the display's refresh");
  cmd->add_option("--frames", a->frames,
                  "Quit after this many rendered frames (scripted captures; 0: run until quit). Without --play every frame is "
                  "rendered anew, so later ones show the brick cache at work")
      ->capture_default_str();
  cmd->add_option("--screenshot", a->screenshot, "On quit, write the last frame as shown in the window to this PNG");
  cmd->add_flag("--hidden", a->hidden, "Hidden window (scripted runs, e.g. under xvfb-run)");
  cmd->add_option("--stats", a->stats,
                  "Write per-frame counters and timings as JSON (tvz render's frame fields plus frame_ms, present ms, render size)");
  cmd->add_option("--state", a->state,
                  "Start from a state file (written by --save-state or the w key): camera, fields and transfer functions, weight, "
                  "budgets, step size, interpolation, light, tau_t, tau_s, step index, size; options given beside it override it");
  cmd->add_option("--ui-script", a->ui_script,
                  "Drive the panel from a file of synthetic input, one action a frame (move/click/drag WIDGET FX FY, down, up, key "
                  "NAME, screenshot PATH, capture PATH with the panel, state PATH, wait N), then quit: tests and captures");
  cmd->add_flag("--no-panel", a->no_panel, "Start with the panel hidden (Tab shows it)");
  cmd->add_option("--present", a->present,
                  "texture: each frame is drawn to the window from the renderer's GPU texture (no readback, no upload); "
                  "readback: read back to the CPU and uploaded again (the old path, to measure against)")
      ->capture_default_str();
  cmd->add_option("--save-state", a->save_state,
                  "On quit, write the state shown (as --state reads it, and tvz render --state renders it) to this .json file; "
                  "the w key writes it at any time");
  cmd->callback([a, &g, cmd, projection, fov, budget, gpu_memory] {
    a->scene.projection_given = projection->count() > 0;
    a->scene.fov_given = fov->count() > 0;
    a->scene.budget_given = budget->count() > 0;
    a->scene.gpu_memory_given = gpu_memory->count() > 0;
    a->given = given_options(*cmd);
    run_view(*a, g);
  });
}

}  // namespace tvz::cli
