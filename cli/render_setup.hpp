#pragma once
// What `tvz render` and `tvz demo` share to turn a .tvz archive into images: parsing of image
// sizes, views (presets fitted to the archive's box, or a strict JSON camera file), transfer
// function choices and backgrounds; frames through the pipeline (LOD selection from block
// statistics + TFs + budget, decode of the chosen level prefixes, ray casting on the CPU
// reference or the GPU) with their counters and timings; and writing a frame as EXR or PNG. Everything that parses user input throws
// InputError (exit 1) with a message naming the option, the file and the key.
//
// Axes of the archives tvz writes from CFD (the built-in boundary layer, the seed's scene):
// x streamwise, y wall-normal (the wall at the lowest y), z spanwise.
#include <array>
#include <cstdint>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "cli/archive_tools.hpp"
#include "formats/archive.hpp"
#include "formats/image.hpp"
#include "render/lod.hpp"
#include "render/raycast.hpp"
#include "render/transfer_function.hpp"

namespace tvz::cli {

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

// One visible field: "FIELD=PRESET" (render::place_preset with the field's statistics over the
// archive's steps, archive_field_statistics; a preset made for another kind of field warns on
// stderr, once), "FIELD=FILE" (tvz TF JSON in the field's values, or a ParaView colour map
// stretched from its own range over the field's data range [min, max], as ParaView applies a
// preset) or "FIELD=FILE:own-range" (a ParaView map at the file's own values). A file whose
// values do not overlap the field's range warns. A value that is a preset name is the preset;
// anything else is read as a file.
struct FieldChoice {
  int field = 0;            // archive field index
  std::string name;         // archive field name
  std::string tf_source;    // preset name or file path, as given
  render::TransferFunction tf;
};
// Parses up to render::kMaxRenderFields specs against the archive's fields (distinct fields).
// Empty `specs`: the first field with the preset its kind suggests (default_preset_for). Throws
// InputError naming the spec, the field or the file.
std::vector<FieldChoice> parse_field_choices(const std::vector<std::string>& specs, const ArchiveInfo& info,
                                             const std::string& archive, const formats::ArchiveReader& reader);
// Preset that fits a field: render::default_preset of render::field_kind(source, name).
std::string default_preset_for(const std::string& field_name, const std::string& source = "");
// The statistics of archive field `field` over the nodes that stand for one step each (every node
// of a per-step archive, the leaves of a TSP tree), from the block statistics alone.
render::FieldStatistics archive_field_statistics(const formats::ArchiveReader& reader, const ArchiveInfo& info, int field);

// PNG background: "black" (default), "white", "grey", "transparent" (keeps alpha), "#rrggbb"
// (sRGB hex) or "r,g,b" (sRGB in [0, 1]). Returns linear RGB and whether it is opaque.
struct Background {
  std::array<float, 3> linear{0, 0, 0};
  bool opaque = true;
};
Background parse_background(const std::string& text);

// Everything about a frame except which step it shows.
struct FrameSettings {
  std::vector<FieldChoice> fields;   // 1..kMaxRenderFields
  double weight = 0.5;               // convex weight of fields[0] when two fields are visible
  uint64_t budget_bytes = UINT64_MAX;
  render::SampleMode mode = render::SampleMode::interblock;
  double step = 0;                   // world units; 0: half the smallest spacing
  bool light = true;                 // ambient + diffuse headlight
  bool adaptive_step = false;
  // Temporal tolerance relative to each field's hi − lo, in [0, 1] (tvz render/view --tau-t): a
  // block keeps showing a time-averaged TSP node while that node is within tau_t · (hi − lo) of
  // every step of its span (render::temporal_block_nodes), so its brick is reused across frames.
  // 0: every block shows the step's own leaf (exactly the step). Per-step archives: no effect.
  double tau_t = 0;
  render::Camera camera;
};

// The scene options `tvz render` and `tvz view` share, as given on the command line (the
// strings are checked by check_scene_options; the *_given flags say whether an option was set).
struct SceneOptions {
  std::vector<std::string> tf;  // FIELD=PRESET|FILE, at most kMaxRenderFields
  std::string view = "diagonal", projection = "perspective", interp = "interblock", light = "on";
  double weight = 0.5, budget_mb = 0, step = 0, fov = 30, tau_t = 0;
  bool adaptive = false;
  bool projection_given = false, fov_given = false, budget_given = false;
};
// Help text of --tau-t (both commands).
inline constexpr const char* kTauTHelp =
    "Temporal tolerance relative to each field's range (hi - lo), in [0, 1]: a block keeps showing a time-averaged node "
    "of the archive's TSP tree while that node is within X (hi - lo) of every step of its span, so its brick is reused "
    "across frames instead of decoded and uploaded again. 0 = every block shows its exact step; above 0 the error grows "
    "to at most X (hi - lo) (plus the archive's error bound). Only TSP archives gain; per-step archives are unaffected";
// Help text of --tf (both commands).
std::string tf_help();
// Checks what can be checked without the archive; throws InputError naming the option.
void check_scene_options(const SceneOptions& o);
// FrameSettings from checked options for an archive (TFs parsed against its fields); the camera
// is fitted to the archive's box at width × height (the view request of `o`).
FrameSettings make_frame_settings(const SceneOptions& o, const ArchiveInfo& info, const std::string& archive,
                                  const formats::ArchiveReader& reader, int width, int height);
// The view request of `o` (preset or camera file, projection, field of view).
ViewRequest view_request(const SceneOptions& o);
// World box of the archive's grid: origin to the last sample along each axis.
void archive_box(const ArchiveInfo& info, std::array<double, 3>* lo, std::array<double, 3>* hi);

// Counters and timings of one frame (what --stats writes).
struct FrameReport {
  size_t step = 0, node = 0;  // node: the step's leaf (with tau_t > 0 blocks may show an ancestor)
  double time = 0;
  double tau_t = 0;                  // FrameSettings::tau_t of the frame
  int64_t bricks_shown = 0;          // (field, block) pairs loaded: level > 0, field in the scene
  int64_t bricks_from_inner = 0;     // of those, shown from an inner (time-averaged) node, not the leaf
  std::string backend = "cpu";
  double lod_ms = 0;     // gathering block statistics and level sizes + select_lod
  double decode_ms = 0;  // reading and decoding the selected block prefixes (GPU: the whole update)
  double render_ms = 0;  // ray casting
  uint64_t upload_bytes = 0;      // bytes sent to a GPU (0 on the CPU backend: nothing is uploaded)
  uint64_t read_bytes = 0;        // bytes read from the archive file for this frame (ArchiveReader::bytes_read)
  uint64_t selected_bytes = 0;    // what the LOD selection accounts for (its budget currency)
  uint64_t loaded_bytes = 0;      // block prefixes read, every loaded field (TSP: parents included)
  uint64_t full_bytes = 0;        // every block at full resolution, every field in the scene (same)
  uint64_t base_bytes = 0;        // level 1 of every visible block
  int64_t blocks = 0;
  std::array<int64_t, formats::kArchiveMaxLevels + 1> blocks_per_level{};  // [0] not loaded, [1 + l] level 2^l
  std::vector<std::string> fields_loaded;  // fields whose TF is not transparent on their range
  render::RenderStats render;
  // GPU only: bricks the selection uses, found resident, decoded, evicted; CPU-clock times of
  // reading prefixes, uploading and decoding (each until glFinish).
  int64_t bricks_needed = 0, cache_hits = 0, cache_misses = 0, evictions = 0;
  double read_ms = 0, upload_ms = 0, gpu_decode_ms = 0;
  double reduction() const { return loaded_bytes > 0 ? static_cast<double>(full_bytes) / static_cast<double>(loaded_bytes) : 0.0; }
};

// Renders frames with one backend and keeps what it holds between frames: for the GPU the
// headless GL context, the compiled shader variants and the brick cache (gpu/volume_renderer),
// so the next frame uploads only bricks not yet resident. The GL context is created with the
// first GPU frame; where none can be created, render() throws InputError saying why (the CPU
// is never used instead).
enum class Backend { cpu, gpu };
// Where the GPU backend's context comes from: a headless EGL context of its own (tvz render), or
// the context current on the calling thread when the first GPU frame renders (tvz view's window,
// through gpu::Context::adopt_current), which the caller keeps owning and current.
enum class GpuContextSource { headless, adopt_current };
class FrameRenderer {
 public:
  explicit FrameRenderer(Backend backend, GpuContextSource source = GpuContextSource::headless);
  ~FrameRenderer();
  FrameRenderer(const FrameRenderer&) = delete;
  FrameRenderer& operator=(const FrameRenderer&) = delete;
  // Renders step `step` of the archive. Throws InputError on damaged archive data, invalid
  // settings or an unavailable backend.
  formats::ImageRGBA render(formats::ArchiveReader& reader, const ArchiveInfo& info, size_t step, const FrameSettings& s,
                            FrameReport* report);

 private:
  struct Gpu;
  Backend backend_;
  GpuContextSource source_;
  std::unique_ptr<Gpu> gpu_;
};

// One frame with the CPU reference ray caster (a FrameRenderer(Backend::cpu) of its own).
formats::ImageRGBA render_frame_cpu(formats::ArchiveReader& reader, const ArchiveInfo& info, size_t step, const FrameSettings& s,
                                    FrameReport* report);

nlohmann::json frame_report_json(const FrameReport& r, int block_size);

// Writes `img` by the path's extension: .exr linear premultiplied RGBA floats as rendered;
// .png composited over `bg` (unless transparent) and sRGB-encoded. Throws InputError.
void write_frame(const std::string& path, const formats::ImageRGBA& img, const Background& bg);
// True for the extensions write_frame knows (.png, .exr, any case).
bool is_frame_extension(const std::string& path);

}  // namespace tvz::cli
