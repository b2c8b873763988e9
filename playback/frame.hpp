#pragma once
// The frame pipeline `tvz render`, `tvz view` (and `tvz eval`) share, from an open archive to an
// image: frame planning (the step's time nodes, TF-based LOD selection from the block statistics
// under a byte budget, the fields to load), loading (CPU: decoded multiresolution volume; GPU:
// bricks decoded in GLSL into the atlas, kept resident between frames) and ray casting, with the
// counters and timings of every stage. Library code: errors come back as Result, never thrown;
// parsing of user options and printing stay in cli/.
#include <array>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "archive/archive.hpp"
#include "archive/info.hpp"
#include "core/status.hpp"
#include "formats/image.hpp"
#include "render/field_stats.hpp"
#include "render/lod.hpp"
#include "render/raycast.hpp"
#include "render/transfer_function.hpp"

namespace tvz::playback {

// One visible field and its transfer function (in the field's physical values).
struct FieldChoice {
  int field = 0;            // archive field index
  std::string name;         // archive field name
  std::string tf_source;    // preset name or file path, as given
  render::TransferFunction tf;
};
// The statistics of archive field `field` over the nodes that stand for one step each (every node
// of a per-step archive, the leaves of a TSP tree), from the block statistics alone.
render::FieldStatistics archive_field_statistics(const archive::ArchiveReader& reader, const archive::ArchiveInfo& info, int field);

// GPU memory for bricks when FrameSettings::gpu_memory_bytes sets no limit.
inline constexpr uint64_t kDefaultGpuMemoryBytes = uint64_t{512} << 20;

// Everything about a frame except which step it shows.
struct FrameSettings {
  std::vector<FieldChoice> fields;   // 1..kMaxRenderFields
  double weight = 0.5;               // convex weight of fields[0] when two fields are visible
  uint64_t budget_bytes = UINT64_MAX;  // compressed bytes of the selection (the streaming budget)
  // GPU memory of the selection's bricks at their levels (λ³ × 2 bytes per brick and field; tvz
  // render/view --gpu-memory-mb): the LOD selection stays within it and the GPU backend's atlas
  // is laid out within it. UINT64_MAX: no limit on the selection, the atlas gets
  // kDefaultGpuMemoryBytes.
  uint64_t gpu_memory_bytes = UINT64_MAX;
  // LOD order and level-1 cost (render::LodOptions): by default quality gained per byte, level 1
  // free (it is drawn from the statistics); significance + level1_free = false is the seed's.
  render::LodPriority lod_priority = render::LodPriority::gain_per_byte;
  bool lod_level1_free = true;
  render::SampleMode mode = render::SampleMode::interblock;
  double step = 0;                   // world units; 0: half the smallest spacing
  bool light = true;                 // ambient + diffuse headlight
  render::Slices slices;             // slice planes (render/slices.hpp; tvz render/view --slice)
  bool adaptive_step = false;
  // Temporal tolerance relative to each field's hi − lo, in [0, 1] (tvz render/view --tau-t): a
  // block keeps showing a time-averaged TSP node while that node is within tau_t · (hi − lo) of
  // every step of its span (archive::temporal_block_nodes), so its brick is reused across frames.
  // 0: every block shows the step's own leaf (exactly the step). Per-step archives: no effect.
  double tau_t = 0;
  // GPU per-frame budgets (tvz view --upload-budget-mb, --decode-budget-ms; gpu::FramePolicy):
  // compressed bytes and upload + decode milliseconds one frame may spend on missing bricks; the
  // others are deferred (shown from coarser resident data) and completed by the following calls
  // (FrameReport::bricks_deferred). 0: unlimited, every frame exactly its selection (tvz render).
  uint64_t upload_budget_bytes = 0;
  double decode_budget_ms = 0;
  // GPU: a block whose level drops by one keeps its resident finer brick unless its
  // significance fell by more than gpu::FramePolicy::hysteresis_margin (tvz view: on).
  bool hysteresis = false;
  // Spatial tolerance relative to each field's hi − lo, in [0, 1] (tvz render/view --tau-s): with
  // tau_s > 0 one Shen–Chiang–Ma traversal per field (archive::select_blocks, with tau_s and
  // tau_t) picks each block's time node and a level cap, the level of the octree node whose
  // stored spatial error is within tau_s · (hi − lo); the TF-based LOD then picks levels not
  // above the cap (render::LodField::max_level), so coarser data is loaded where coarser is
  // within the tolerance. With tau_t = 0 the time nodes are the step's leaves. 0: no cap, and
  // the plan is exactly the tau_t-only plan (archive::temporal_block_nodes, whose nodes the
  // traversal gives at tau_s = 0). Per-step archives with measured errors: caps only.
  double tau_s = 0;
  render::Camera camera;
};

// Counters and timings of one frame (what --stats writes).
struct FrameReport {
  size_t step = 0, node = 0;  // node: the step's leaf (with tau_t > 0 blocks may show an ancestor)
  double time = 0;
  double tau_t = 0;                  // FrameSettings::tau_t of the frame
  double tau_s = 0;                  // FrameSettings::tau_s of the frame
  int64_t blocks_capped = 0;         // visible blocks whose level cap (tau_s > 0) is below B
  int64_t bricks_shown = 0;          // (field, block) pairs loaded: level > 0, field in the scene
  int64_t bricks_from_inner = 0;     // of those, shown from an inner (time-averaged) node, not the leaf
  std::string backend = "cpu";
  double lod_ms = 0;     // gathering block statistics and level sizes + select_lod
  double decode_ms = 0;  // reading and decoding the selected block prefixes (GPU: the whole update)
  double render_ms = 0;  // ray casting
  uint64_t upload_bytes = 0;      // bytes sent to a GPU (0 on the CPU backend: nothing is uploaded)
  uint64_t selected_bytes = 0;    // what the LOD selection accounts for (its budget currency)
  uint64_t loaded_bytes = 0;      // block prefixes read, every loaded field (TSP: parents included)
  uint64_t full_bytes = 0;        // every block at full resolution, every field in the scene (same)
  uint64_t base_bytes = 0;        // level 1 of every visible block (0 when level 1 is free)
  uint64_t selected_gpu_bytes = 0;  // GPU memory of the selection's bricks (render::LodSelection::gpu_bytes)
  // GPU only: memory of the bricks the frame uses (TSP parents included) and of the atlas
  // texture, and the budget both are laid out within.
  uint64_t gpu_brick_bytes = 0, gpu_atlas_bytes = 0, gpu_memory_budget = 0;
  int64_t blocks = 0;
  std::array<int64_t, archive::kArchiveMaxLevels + 1> blocks_per_level{};  // [0] not loaded, [1 + l] level 2^l
  std::vector<std::string> fields_loaded;  // fields whose TF is not transparent on their range
  render::RenderStats render;
  // GPU only: bricks the selection uses, found resident, decoded, evicted; CPU-clock times of
  // reading prefixes, uploading and decoding (each until glFinish).
  int64_t bricks_needed = 0, cache_hits = 0, cache_misses = 0, evictions = 0;
  double read_ms = 0, upload_ms = 0, gpu_decode_ms = 0;
  // GPU only: the bricks the frame shows by how they are made: decoded from a block's own
  // prefix, decoded against the parent's brick (TSP residual), the ancestor's brick itself (TSP
  // "same": no upload), the block mean from the statistics (level 1).
  int64_t bricks_own = 0, bricks_residual = 0, bricks_same = 0, bricks_mean = 0;
  // Bytes read from the archive file for this frame (by the read-ahead when it prepared the
  // step, and by this thread while loading), exact: every pread counted, gaps included.
  uint64_t read_bytes = 0;
  // 1 when the step was not ready in memory and the frame shows what was resident instead (the
  // previous frame's bricks with this frame's camera); the stage counters are then zero.
  int64_t stalls = 0;
  // Steps read ahead and ready in memory when the frame was shown (playback::Engine).
  int64_t steps_ready = 0;
  // GPU with FrameSettings budgets: bricks of the plan still shown from coarser data because the
  // budgets ran out (> 0: the frame is not complete; show_resident, or the engine's next render
  // of the same step, goes on decoding them), and bricks kept finer by hysteresis.
  int64_t bricks_deferred = 0;
  int64_t bricks_kept = 0;
  // Blocks whose selected level differs from the previous frame shown (render::changed_blocks;
  // -1 for the first frame): after a TF edit, what the GPU must decode at most (per field), the
  // other bricks being cache hits.
  int64_t blocks_changed = -1;
  double reduction() const { return loaded_bytes > 0 ? static_cast<double>(full_bytes) / static_cast<double>(loaded_bytes) : 0.0; }
};

// What both backends need for a frame: the LOD selection and the fields it loads.
struct FramePlan {
  render::LodSelection load_sel;
  // Per (load field, block) time node when tau_t > 0 or tau_s > 0 (empty: every block shows the
  // step's leaf).
  std::vector<size_t> block_nodes;
  std::vector<int> load_fields;
  std::vector<render::FieldMapping> mappings;
  render::RenderScene scene;  // tf pointers into the FrameSettings the plan was made from
  render::RenderOptions options;
};

// Plans step `step`: the step's leaf node, with tau_t > 0 each block's time node
// (archive::temporal_block_nodes), with tau_s > 0 each block's time node and level cap from
// one traversal with both tolerances (archive::select_blocks), the LOD selection from block
// statistics, per-level byte
// counts along the TSP chains and the settings' transfer functions and budget
// (render::select_lod), and which fields are loaded (those whose TF shows something on their
// range). Fills the planning part of `rep` (step, time, node, lod_ms, bytes, blocks per level,
// bricks shown). Reads only the archive's tables, never a payload. Errors: bad_argument (a step
// outside the series, tau_t or tau_s outside [0, 1], no or too many fields, a field outside the archive),
// corrupt (a TSP chain that reaches an absent block, a broken time tree).
Result<FramePlan> plan_frame(const archive::ArchiveReader& reader, const archive::ArchiveInfo& info, size_t step,
                             const FrameSettings& s, FrameReport& rep);

// A frame prepared ahead of showing it: planned, its compressed bytes read into the reader's
// cache (and on the CPU backend decoded), so showing it touches no file. Made by
// prepare_frame on any thread; shown by FrameRenderer::show on the render thread.
struct PreparedFrame {
  size_t step = 0;
  std::shared_ptr<const FrameSettings> settings;  // plan.scene points into it
  FramePlan plan;
  FrameReport report;                          // the planning part, read_bytes and read_ms of the preparation
  std::optional<render::MultiresVolume> volume;  // CPU backend: the decoded volume
  uint64_t needed_bytes = 0;                   // compressed bytes the frame's bricks take (along TSP chains)
  std::array<double, 3> origin{0, 0, 0}, spacing{1, 1, 1};  // the archive's grid
};

// Every read that loading `plan` for leaf `node` takes: the own and residual links of the TSP
// chain of each (loaded field, block with level ≥ 2) at that level (level-1 blocks come from
// the statistics). Errors: corrupt for a chain that reaches an absent block.
Result<std::vector<archive::BlockRef>> frame_reads(const archive::ArchiveReader& reader, const FramePlan& plan, size_t node);

// Plans step `step` (plan_frame) and reads what it needs into the reader's payload cache in one
// gathered pass (archive::ArchiveReader::prefetch); with `decode` (the CPU backend) also decodes
// the multiresolution volume. Thread-safe (the reader is); touches no GL. Errors: plan_frame's,
// and reading or decoding's.
Result<PreparedFrame> prepare_frame(archive::ArchiveReader& reader, const archive::ArchiveInfo& info, size_t step,
                                    std::shared_ptr<const FrameSettings> settings, bool decode);

// Renders frames with one backend and keeps what it holds between frames: for the GPU the
// headless GL context, the compiled shader variants and the brick cache (gpu/volume_renderer),
// so the next frame uploads only bricks not yet resident. The GL context is created with the
// first GPU frame; where none can be created, render() fails with unsupported saying why (the
// CPU is never used instead).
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
  // Renders step `step` of the archive (step < info.times.size()). Errors: bad_argument for
  // invalid settings or a step outside the series, unsupported for an unavailable backend, and
  // what reading and decoding damaged archive data reports (truncated, corrupt, ...; the message
  // names node, field and block).
  Result<formats::ImageRGBA> render(archive::ArchiveReader& reader, const archive::ArchiveInfo& info, size_t step, const FrameSettings& s,
                            FrameReport* report);
  // Shows a prepared frame with `camera` (GPU: makes the resident bricks match its plan, uploads
  // and decodes the missing ones; CPU: casts its volume) and keeps it as the resident set.
  // Errors as render.
  Result<formats::ImageRGBA> show(archive::ArchiveReader& reader, PreparedFrame&& frame, const render::Camera& camera,
                                  FrameReport* report);
  // Shows the resident set again with `camera`: the same step seen from elsewhere, or, with
  // `stalled`, a frame whose own step is not ready (report->stalls = 1; report->step says which
  // step it shows). Nothing is read or uploaded, unless the last GPU frame left bricks deferred
  // (FrameReport::bricks_deferred): then its plan is updated again under the same budgets, which
  // decodes the next most significant of them (report->bricks_deferred says how many remain).
  // Errors: bad_argument before any frame was shown; while refining, those of show.
  Result<formats::ImageRGBA> show_resident(const render::Camera& camera, bool stalled, FrameReport* report);
  bool has_resident() const { return resident_ != nullptr; }
  // GPU: whether frames are read back into the returned images (default on; gpu::VolumeRenderer::
  // set_read_back). Off, an image has its size but no pixels and the frame is in
  // gpu_image_texture() (tvz view shows it from there).
  void set_gpu_read_back(bool on);
  // GPU: the texture of the last frame rendered (0 before the first GPU frame).
  unsigned gpu_image_texture() const;

 private:
  struct Gpu;
  Status ensure_gpu();
  // GPU: applies the frame's budgets and hysteresis and makes the resident bricks match its
  // plan; fills the GPU part of `rep` and resident_deferred_.
  Status gpu_update(archive::ArchiveReader& reader, const PreparedFrame& frame, FrameReport& rep);
  Backend backend_;
  GpuContextSource source_;
  std::unique_ptr<Gpu> gpu_;
  std::unique_ptr<PreparedFrame> resident_;  // the last frame shown (its settings, plan, CPU volume)
  archive::ArchiveReader* resident_reader_ = nullptr;  // what resident_ was shown from
  int64_t resident_deferred_ = 0;                      // its bricks still deferred (GPU)
  bool gpu_read_back_ = true;
};

// One frame with the CPU reference ray caster (a FrameRenderer(Backend::cpu) of its own).
Result<formats::ImageRGBA> render_frame_cpu(archive::ArchiveReader& reader, const archive::ArchiveInfo& info, size_t step, const FrameSettings& s,
                                    FrameReport* report);

}  // namespace tvz::playback
