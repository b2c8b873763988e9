#pragma once
// What `tvz render`, `tvz view` and `tvz demo` share to turn a .tvz archive into images: parsing of
// image sizes, views (presets fitted to the archive's box, or a strict JSON camera file), transfer
// function choices and backgrounds into playback::FrameSettings (the frame pipeline itself is
// playback/frame.hpp); the --stats JSON of a frame; and writing a frame as EXR or PNG. Everything that parses user input throws
// InputError (exit 1) with a message naming the option, the file and the key.
//
// Axes of the archives tvz writes from CFD (the built-in boundary layer, the seed's scene):
// x streamwise, y wall-normal (the wall at the lowest y), z spanwise.
#include <array>
#include <cstdint>
#include <memory>
#include <optional>
#include <set>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "cli/archive_tools.hpp"
#include "cli/common.hpp"
#include "archive/archive.hpp"
#include "formats/image.hpp"
#include "render/lod.hpp"
#include "render/overlay.hpp"
#include "render/raycast.hpp"
#include "render/transfer_function.hpp"
#include "playback/frame.hpp"

namespace tvz::cli {

// The frame pipeline lives in playback/; the subcommands name its types unqualified.
using playback::archive_field_statistics;
using playback::Backend;
using playback::FieldChoice;
using playback::FrameRenderer;
using playback::FrameReport;
using playback::FrameSettings;
using playback::GpuContextSource;
using playback::render_frame_cpu;

// "WxH" (also "W,H"), each in 1..16384 with W·H ≤ render::kMaxImagePixels. Throws InputError
// naming `option` and the text.
std::array<int, 2> parse_image_size(const std::string& text, const std::string& option = "--size");

// View of a box: a preset name or a JSON camera file.
//   front     looking along −z (spanwise) at the x–y plane: streamwise x to the right, y up
//   top       looking down along −y onto the wall: x to the right, z towards the bottom
//   diagonal  from upstream, above and beside the box (direction (−0.6, 0.7, 1) from its centre),
//             y up
// Presets are fitted so the whole box shows with a small margin for the image's aspect ratio,
// with `projection` and `fov_degrees` (perspective: full vertical angle, in (0, 180)).
// A camera file is a JSON object with exactly these keys:
//   "eye": [x, y, z], "target": [x, y, z] (required), "up": [x, y, z] (default [0, 1, 0]),
//   "projection": "perspective" | "orthographic" (default perspective),
//   "fov": degrees in (0, 180) (perspective only, default 30),
//   "ortho_height": world height > 0 (orthographic only, required there).
// Unknown keys, wrong types, non-finite numbers and degenerate cameras (eye = target, up
// parallel to the view direction) are InputErrors naming the file and the key. Files larger
// than 1 MB are refused before reading.
struct ViewRequest {
  std::string view = "diagonal";
  render::Projection projection = render::Projection::perspective;
  double fov_degrees = 30;
  bool projection_given = false, fov_given = false;  // a camera file must not be combined with them
};
bool is_view_preset(const std::string& view);
std::string view_preset_names();
render::Camera make_camera(const ViewRequest& request, const std::array<double, 3>& box_lo, const std::array<double, 3>& box_hi,
                           int width, int height);
render::Camera fit_camera(const std::array<double, 3>& dir, const std::array<double, 3>& up, render::Projection projection,
                          double fov_degrees, const std::array<double, 3>& box_lo, const std::array<double, 3>& box_hi, int width,
                          int height);
// Reads a camera file as described above (width and height come from --size).
render::Camera load_camera_file(const std::string& path, int width, int height);
// The camera of a JSON object with the camera file's keys and checks; messages name `path` and
// each key as prefix + key (a state file's "camera." keys). Throws InputError.
render::Camera camera_from_json(const nlohmann::json& j, const std::string& path, const std::string& prefix, int width, int height);
// The camera file's JSON object of `cam` (camera_from_json reads it back bit for bit).
nlohmann::json camera_json(const render::Camera& cam);

// One visible field: "FIELD=PRESET" (render::place_preset with the field's statistics over the
// archive's steps, archive_field_statistics; a preset made for another kind of field warns on
// stderr, once), "FIELD=FILE" (tvz TF JSON in the field's values, or a ParaView colour map
// stretched from its own range over the field's data range [min, max], as ParaView applies a
// preset) or "FIELD=FILE:own-range" (a ParaView map at the file's own values). A file whose
// values do not overlap the field's range warns. A value that is a preset name is the preset;
// anything else is read as a file.
// Parses up to render::kMaxRenderFields specs against the archive's fields (distinct fields).
// Empty `specs`: the first field with the preset its kind suggests (default_preset_for). Throws
// InputError naming the spec, the field or the file.
std::vector<FieldChoice> parse_field_choices(const std::vector<std::string>& specs, const ArchiveInfo& info,
                                             const std::string& archive, const archive::ArchiveReader& reader);
// Preset that fits a field: render::default_preset of render::field_kind(source, name).
std::string default_preset_for(const std::string& field_name, const std::string& source = "");
// PNG background: "black" (default), "white", "grey", "transparent" (keeps alpha), "#rrggbb"
// (sRGB hex) or "r,g,b" (sRGB in [0, 1]). Returns linear RGB and whether it is opaque.
struct Background {
  std::array<float, 3> linear{0, 0, 0};
  bool opaque = true;
};
Background parse_background(const std::string& text);

// The scene options `tvz render` and `tvz view` share, as given on the command line (the
// strings are checked by check_scene_options; the *_given flags say whether an option was set).
struct SceneOptions {
  std::vector<std::string> tf;  // FIELD=PRESET|FILE, at most kMaxRenderFields
  std::string view = "diagonal", projection = "perspective", interp = "interblock", light = "on", lod_select = "gain-per-byte";
  double weight = 0.5, budget_mb = 0, step = 0, fov = 30, tau_t = 0, tau_s = 0, gpu_memory_mb = 0;
  // Step growing with the block's level (step x B/level), the default: bench_render's LOD goal
  // table measured it at +0.013 mean / +0.25 p99 dE for 1.9x faster budgeted frames; at full
  // resolution it changes nothing. --fixed-step turns it off (it wins over --adaptive-step).
  bool adaptive = true;
  bool fixed_step = false;
  std::string slice = "none";  // --slice: slice planes (render::parse_slices)
  bool projection_given = false, fov_given = false, budget_given = false, gpu_memory_given = false;
  // Set by apply_state from a --state file: the camera (used unless --view was given) and the
  // fields with their transfer functions (used unless --tf was given), named as in the file.
  std::optional<render::Camera> state_camera;
  struct StateField {
    std::string name;
    render::TransferFunction tf;
  };
  std::vector<StateField> state_fields;
  std::string state_path;  // the file they came from, for messages
};
// Help text of --lod-select (both commands).
inline constexpr const char* kLodSelectHelp =
    "LOD order: gain-per-byte (refine the block whose significance gain per byte of its next level is largest, level 1 "
    "free since it is drawn from the block statistics; Ljung et al.'s high-quality-first with cost) or seed (the "
    "seed's: most significant block first, level 1 charged its compressed prefix)";
// Help text of --slice (both commands).
inline constexpr const char* kSliceHelp =
    "Axis-aligned slice planes through the volume, coloured by the transfer functions (the field's TF colour, unlit) and "
    "composited in depth order with it: comma-separated x=POS, y=POS, z=POS (POS in [0, 1] across the box) and "
    "opacity=A of the planes (default 1, opaque), e.g. x=0.5,z=0.25,opacity=0.8; none: no plane. Blocks a plane passes "
    "through are loaded at least at level 1 (the block mean, no payload), so where the TF culls them the plane shows "
    "their mean";
// Help text of --gpu-memory-mb (both commands).
inline constexpr const char* kGpuMemoryHelp =
    "GPU-memory budget in MB (10^6 bytes) of the decoded bricks at their levels (a level-L brick takes L^3 x 2 bytes per "
    "field; the thesis's texture budget): the LOD selection refines, by quality gained per byte, while the bricks fit, "
    "and the GPU backend's atlas is laid out within it. Combines with --budget (compressed bytes, the streaming budget); "
    "default: no limit on the selection, a 512 MiB atlas";
// Help text of --tau-t (both commands).
inline constexpr const char* kTauTHelp =
    "Temporal tolerance relative to each field's range (hi - lo), in [0, 1]: a block keeps showing a time-averaged node "
    "of the archive's TSP tree while that node is within X (hi - lo) of every step of its span, so its brick is reused "
    "across frames instead of decoded and uploaded again. 0 = every block shows its exact step; above 0 the error grows "
    "to at most X (hi - lo) (plus the archive's error bound). Only TSP archives gain; per-step archives are unaffected";
// Help text of --tau-s (both commands).
inline constexpr const char* kTauSHelp =
    "Spatial tolerance relative to each field's range (hi - lo), in [0, 1]: one traversal of the archive's TSP tree with "
    "both tolerances caps each block's level at the coarsest octree level whose stored spatial error is within X (hi - lo), "
    "and the LOD never loads a block finer than its cap, so smooth regions load fewer bytes. 0 = no cap (the levels the "
    "transfer function and --budget choose); above 0 the coarse data differs from full resolution by at most X (hi - lo) "
    "where the cap applies. Archives without measured spatial errors (version 1) are unaffected";
// Help text of --tf (both commands).
std::string tf_help();
// Checks what can be checked without the archive; throws InputError naming the option.
void check_scene_options(const SceneOptions& o);
// FrameSettings from checked options for an archive (TFs parsed against its fields); the camera
// is fitted to the archive's box at width × height (the view request of `o`).
FrameSettings make_frame_settings(const SceneOptions& o, const ArchiveInfo& info, const std::string& archive,
                                  const archive::ArchiveReader& reader, int width, int height);
// The view request of `o` (preset or camera file, projection, field of view).
ViewRequest view_request(const SceneOptions& o);
// The camera `o` asks for at width × height: its state camera (o.state_camera, at that size)
// or make_camera of its view request, fitted to the box lo..hi.
render::Camera scene_camera(const SceneOptions& o, const std::array<double, 3>& lo, const std::array<double, 3>& hi, int width, int height);
// World box of the archive's grid: origin to the last sample along each axis.
void archive_box(const ArchiveInfo& info, std::array<double, 3>* lo, std::array<double, 3>* hi);

// ---------------------------------------------------------------------------------------------
// State files: what a view shows, written by `tvz view --save-state F.json` (and its w key) and
// read by `tvz view --state F.json` and `tvz render --state F.json`. A JSON object:
//   "tvz_state": 1 (required: the format version; newer versions are refused),
//   "archive": "name.tvz" (informational: the archive the state was saved from),
//   "size": [W, H], "time": step index, "background": as --background,
//   "camera": {camera file keys}, "fields": [{"name": FIELD, "tf": tvz TF JSON or a ParaView map}, ...],
//   "weight", "budget_mb" (number or null: no limit), "step", "adaptive_step", "interp", "light",
//   "tau_t", "tau_s" (as the options of the same names),
//   "viewer": {"fps", "loop", "upload_budget_mb", "decode_budget_ms", "hysteresis"} (tvz view only;
//   tvz render checks and ignores it: its frames are always complete).
// Every key but "tvz_state" is optional (missing ones keep the command line's values). Options
// given on the command line beside --state override the file's keys. Unknown keys, wrong types
// and values the options would reject are InputErrors naming the file and the key; files larger
// than 16 MB are refused before reading. Transfer functions keep their points exactly (no
// preset is placed again), so a state renders the same on any machine.
struct StateFile {
  std::string path;
  std::optional<std::array<int, 2>> size;
  std::optional<size_t> time;
  std::optional<std::string> background, interp, light, slice;
  std::optional<nlohmann::json> camera;  // checked by camera_from_json when applied
  std::vector<SceneOptions::StateField> fields;
  std::optional<double> weight, step, tau_t, tau_s;
  std::optional<std::optional<double>> budget_mb;  // set: the key was there; inner nullopt: null (no limit)
  std::optional<bool> adaptive_step;
  // "viewer"
  std::optional<double> fps, upload_budget_mb, decode_budget_ms;
  std::optional<bool> loop, hysteresis;
};
inline constexpr int kStateVersion = 1;
// Reads and checks a state file (no archive needed: field names are checked when applied).
StateFile load_state_file(const std::string& path);
// Copies the scene keys of `st` into `o` except those whose options are in `given` (long names
// as "--weight"), and the state's camera and fields into o.state_camera / o.state_fields (unless
// --view / --tf were given). With a state camera and no --view, --projection or --fov are an
// InputError (the camera sets them).
void apply_state(const StateFile& st, SceneOptions& o, const std::set<std::string>& given);
// Long names of the options of `cmd` that were given on its command line.
std::set<std::string> given_options(const CLI::App& cmd);
// The state file's JSON of a frame: settings `s` (camera, fields with their TFs, weight, budget,
// step, interpolation, light, τt, τs), framebuffer `size`, step index `time`, `background` as
// given, the archive's file name and the viewer's extras (may be null).
nlohmann::json state_json(const FrameSettings& s, const std::array<int, 2>& size, size_t time, const std::string& background,
                          const std::string& archive_name, const nlohmann::json& viewer);
// Writes state_json's object to `path` (creating its folder). Throws InputError naming `option`.
void write_state_file(const std::string& option, const std::string& path, const nlohmann::json& state);

nlohmann::json frame_report_json(const FrameReport& r, int block_size);

// What `tvz render --legend --label --axes` draws on the frame of `step` (render/overlay.hpp): a
// legend per shown field (its transfer function, the archive's name and units), the label
// "step S/LAST  t = T" from the archive's time values, the box and axes seen by s.camera.
render::OverlayRequest overlay_request(const FrameSettings& s, const ArchiveInfo& info, size_t step, bool legend, bool label, bool axes);
// The regions an overlay changed, for --stats: {"label": [x0, y0, x1, y1] or null, "legend": [...],
// "axes": [...] or null}, half-open pixel rectangles.
nlohmann::json overlay_regions_json(const render::OverlayRegions& r);

// Writes `img` by the path's extension: .exr linear premultiplied RGBA floats as rendered;
// .png composited over `bg` (unless transparent) and sRGB-encoded. Throws InputError.
void write_frame(const std::string& path, const formats::ImageRGBA& img, const Background& bg);
// True for the extensions write_frame knows (.png, .exr, any case).
bool is_frame_extension(const std::string& path);

}  // namespace tvz::cli
