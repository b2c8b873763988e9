#pragma once
// GPU multiresolution volume renderer (issue #6): a brick atlas filled by the GLSL block decoder
// straight from compressed prefixes, a brick index mapping every block to its atlas slot and
// level (thesis fig. 3.6), an LRU brick cache keyed by (time node, field, block, level), and the
// GLSL ray caster gpu/shaders/raycast.comp, which computes what render::raycast computes (same
// inputs, same RenderStats counters, images equal within the tolerance tests/unit/
// test_gl_raycast.cpp states).
//
// Usage (a GL 4.5 context current on this thread for every call, e.g. Context::create_headless):
//   gpu::ShaderCache shaders;
//   auto renderer = gpu::VolumeRenderer::create(shaders, {.cache_bytes = 256 << 20});
//   render::LodSelection lod = render::select_lod(...);          // per block level, field_needed
//   gpu::UpdateStats up;
//   TVZ_TRY((*renderer)->update(reader, node, fields, mappings, origin, spacing, lod, &up));
//   render::RenderStats rs;
//   auto image = (*renderer)->render(camera, scene, options, &rs);  // formats::ImageRGBA
// `fields`, `mappings`, `origin`, `spacing` and `lod` mean what they mean for
// render::load_multires_volume; `scene.tf[f]` refers to fields[f]. Calling update again with
// another node, TF (hence LOD) or budget uploads only the bricks not already cached; bricks are
// cached per reader (update with another ArchiveReader object empties the cache).
//
// Atlas: one GL_R16 3D texture sized by level: a brick of level λ takes a λ³ slot, so the GPU
// memory of the bricks is Σ λ³ × 2 bytes over the bricks at their levels (the thesis's texture
// budget; render::LodOptions::gpu_budget_bytes selects for it). The texture holds one region
// per level, stacked along z from level 1 up, each a grid of λ³ slots with its own LRU pool
// (render::LevelBrickCache). Region sizes follow the update's demand per level (bricks shown
// and TSP chain links), scaled up to fill the memory budget (cache_bytes) so that later frames
// find bricks cached; an update whose demand at some level exceeds its region (or a smaller
// budget, set_memory_budget) lays the atlas out again and moves the resident bricks into it on
// the GPU, least recently used first, so no brick is decoded again. A level-1 brick is the block mean
// (render/raycast.hpp), uploaded as one texel from the block statistics, never decoded.
// TSP archives: every brick is keyed by the node whose block holds its bytes. A block coded on
// its own is decoded from its prefix; a residual block is decoded on the GPU against its
// parent's brick at the same level, which is made resident first (keyed by its own node, so a
// later frame reuses it), through the whole chain (archive::coded_chain); a "same" block's index
// entry points at the brick of its nearest coded ancestor (no upload, no copy). The samples are
// bit for bit archive::reconstruct_block's. Per frame only compressed prefixes, level-1 texels,
// descriptors and the index go to the GPU. All fields share the atlas and its slots
// (gpu/README.md says why one channel and not two interleaved). The cache budget counts the
// bricks at their levels (λ³ × 2 bytes each).
//
// Untrusted input: archive bytes go through the GLSL decoder, which checks every range and
// reports per block the CPU decoder's error code; a failing block fails update() with that code
// and leaves nothing stale in the cache. Selections, mappings and scenes are validated like the
// CPU reference validates them.
#include <epoxy/gl.h>

#include <array>
#include <cstdint>
#include <memory>
#include <vector>

#include "core/status.hpp"
#include "archive/archive.hpp"
#include "formats/image.hpp"
#include "gpu/block_decoder.hpp"
#include "gpu/shader.hpp"
#include "render/brick_cache.hpp"
#include "render/lod.hpp"
#include "render/raycast.hpp"

namespace tvz::gpu {

// Per-update limits and hysteresis (the viewer's; tvz render keeps the defaults, so every
// update shows exactly its selection). Time-critical LOD after Li & Shen 2002: when the bricks an
// update misses exceed a budget, the most significant (render::LodSelection::significance) are
// decoded first and the rest are deferred, shown from what is resident (the finest coarser brick
// of the same block and node, else the level-1 block mean, which costs two bytes and no decode);
// later updates with the same selection decode them, so the image converges to the unbudgeted
// one bit for bit. Hysteresis after thesis §6.2.2: a block whose selected level is half the level
// it showed in the previous update keeps its finer brick while that brick is resident (for this
// update's node) and the block's significance is at least (1 − hysteresis_margin) times its
// significance when the finer level was selected; keeping a resident brick uploads nothing.
struct FramePolicy {
  uint64_t upload_budget_bytes = 0;  // compressed bytes of missing bricks per update; 0: unlimited.
                                     // Strict priority order; at least one brick per update.
  double decode_budget_ms = 0;       // upload + decode time per update, measured per batch (1, 1,
                                     // 2, 4, ... 32 bricks; overrun: at most one batch); 0: unlimited
  bool hysteresis = false;
  double hysteresis_margin = 0.25;   // relative drop of significance that releases a kept brick
};

struct VolumeRendererOptions {
  // GPU memory for decoded bricks at their levels (λ³ × 2 bytes each), all fields together:
  // the atlas texture is laid out within it (plus at most one partly used slab per level where
  // the frame's own bricks fill the budget); also capped by what the archive can need (nodes ×
  // blocks × fields per level) and by GL_MAX_3D_TEXTURE_SIZE.
  uint64_t cache_bytes = uint64_t{512} << 20;
  // Compressed bytes per decode dispatch (bounds the payload buffer).
  uint64_t max_batch_bytes = uint64_t{32} << 20;
  BlockDecoderOptions decoder;
  FramePolicy policy;  // initial per-update policy (set_policy changes it)
};

// What one update() did.
// Needed bricks (blocks with level > 0 × needed fields) by what shows them.
struct BrickKinds {
  int64_t own = 0;       // level >= 2, block coded on its own
  int64_t residual = 0;  // level >= 2, TSP residual: decoded on the GPU against its parent's brick
  int64_t same = 0;      // level >= 2, TSP "same": its nearest coded ancestor's brick
  int64_t mean = 0;      // level 1: the block mean from the statistics, whatever the mode
};

struct UpdateStats {
  uint64_t bytes_uploaded = 0;   // bytes sent to the GPU for bricks: bytes_payload plus 2 per
                                 // level-1 (mean) brick uploaded
  uint64_t bytes_payload = 0;    // compressed prefixes uploaded (packed; each batch padded to 4 bytes)
  uint64_t bytes_tables = 0;     // block descriptors, dispatch parameters and the brick index
  BrickKinds bricks;             // needed bricks by kind (hits and misses)
  std::array<int64_t, archive::kArchiveMaxLevels> blocks_decoded{};  // [l]: bricks GPU-decoded at level 2^l
  int64_t parent_bricks = 0;     // of those, TSP chain links decoded only as some residual's parent
  int64_t blocks_from_stats = 0;     // level-1 bricks: the block mean from BlockStats, one texel, no payload read
  int64_t bricks_needed = 0;     // bricks the selection uses (blocks with level > 0 × needed fields)
  int64_t cache_hits = 0;        // of those, already resident (for "same": the ancestor's brick)
  int64_t cache_misses = 0;      // the others, filled by this update (parent_bricks come on top)
  int64_t evictions = 0;         // misses (parents included) that reused another brick's slot
  // GPU memory: of the bricks this update shows or uses as TSP parents (λ³ × 2 bytes each, at
  // most VolumeRendererOptions::cache_bytes), and of the atlas texture as laid out.
  uint64_t gpu_brick_bytes = 0;
  uint64_t gpu_atlas_bytes = 0;
  bool atlas_laid_out = false;   // this update (re)laid the atlas out for its demand per level
  // FramePolicy: bricks of the selection not decoded in this update for lack of budget (each
  // shows a coarser resident brick or its block mean, and is counted under what shows it), and
  // bricks kept at the finer level of the previous update by hysteresis (counted as hits).
  int64_t bricks_deferred = 0;
  int64_t bricks_kept = 0;
  double read_ms = 0;            // reading prefixes from the archive (CPU)
  double upload_ms = 0;          // payload and descriptor uploads, finished (CPU clock around glFinish)
  double decode_ms = 0;          // decode dispatches until glFinish returns
  double total_ms = 0;
};

class VolumeRenderer {
 public:
  // Errors: unsupported when no GL context is current; bad_argument for a zero batch size.
  static Result<std::unique_ptr<VolumeRenderer>> create(ShaderCache& shaders, const VolumeRendererOptions& options = {});
  ~VolumeRenderer();
  VolumeRenderer(const VolumeRenderer&) = delete;
  VolumeRenderer& operator=(const VolumeRenderer&) = delete;

  // Makes the resident bricks match `lod` for archive node `node`: every block with a level > 0
  // gets a brick of that level for every needed field (lod.field_needed[i] for fields[i]; all
  // fields when field_needed is empty). Bricks already cached are reused; the others are read,
  // uploaded compressed and decoded on the GPU (residual blocks with their chain's links, "same"
  // blocks as their coded ancestor's brick; see the top of this file); least recently used
  // bricks of earlier updates are evicted when the budget requires (the chain links a frame
  // uses count against the budget). Errors: bad_argument (node, fields, mappings, geometry or
  // selection that do not fit the archive; block size other than 8/16/32), too_large (the
  // selection's bricks at their levels, chain links included, need more GPU memory than the
  // budget, or more than GL_MAX_3D_TEXTURE_SIZE allows), corrupt for an absent block or a TSP
  // chain that reaches one, and whatever reading or decoding a block reports (truncated,
  // corrupt, ...; the message names node, field and block): along a chain, the error the CPU
  // reconstruction (archive::reconstruct_block) meets first. After an
  // error render() refuses until an update succeeds. Under a FramePolicy budget (set_policy) the
  // misses beyond it are deferred and shown coarser (UpdateStats::bricks_deferred; the same
  // selection again goes on decoding them), bricks are visited in significance order, and of
  // several damaged blocks the one reported is the first in that order; with hysteresis a
  // block may show the finer brick of the previous update (UpdateStats::bricks_kept).
  // `block_nodes`, when not null, overrides `node` per (field, block) as for
  // render::load_multires_volume (entry i · block_count + b for fields[i]; e.g. from
  // archive::temporal_block_nodes): each brick is keyed by its own block's node, so a block that
  // keeps showing one time-averaged node over several steps is a cache hit at each of them.
  // bad_argument for a table of another size or naming a node outside the archive.
  Status update(archive::ArchiveReader& reader, size_t node, const std::vector<int>& fields,
                const std::vector<render::FieldMapping>& mappings, const std::array<double, 3>& origin,
                const std::array<double, 3>& spacing, const render::LodSelection& lod, UpdateStats* stats = nullptr,
                const std::vector<size_t>* block_nodes = nullptr);

  // Ray casts the volume of the last successful update: the same image render::raycast gives
  // for the same volume (linear premultiplied RGBA over transparent black, row 0 at the top) and
  // the same counters, counted on the GPU. Errors: bad_argument as render::raycast, and for a
  // scene field whose TF is visible but which update() did not load (its TF was transparent
  // when the selection was made) or before any successful update; too_large for an image wider
  // or taller than GL_MAX_TEXTURE_SIZE; syntax if a shader variant does not compile (a defect).
  Result<formats::ImageRGBA> render(const render::Camera& camera, const render::RenderScene& scene,
                                    const render::RenderOptions& options, render::RenderStats* stats = nullptr);

  // Whether render() reads its image back into the ImageRGBA it returns (the default). Off (the
  // viewer, which shows image_texture() on the GPU): render() returns an image with its width
  // and height but no pixels, and the counters as before; the frame stays in image_texture().
  void set_read_back(bool on) { read_back_ = on; }
  bool read_back() const { return read_back_; }
  // The GL_RGBA32F 2D texture the last render() wrote (linear premultiplied RGBA, texel row 0
  // the image's top row; 0 before the first render). Valid until the next render() with another
  // image size; sample it through a sampler object of your own (the texture's own sampling state
  // is left at GL's defaults) after glMemoryBarrier(GL_TEXTURE_FETCH_BARRIER_BIT).
  GLuint image_texture() const { return image_; }

  // The level³ samples (x fastest) the brick index shows for fields[field] (of the last
  // successful update) and block `block`, read back from the atlas (tests, tools; slow). Errors:
  // bad_argument before a successful update, for an index outside the update's fields and
  // blocks, or a block the update did not load (level 0 or field not needed).
  Result<std::vector<uint16_t>> brick_samples(size_t field, int64_t block) const;

  // Budgets and hysteresis of the following updates (see FramePolicy). Negative or NaN budgets
  // and margins outside [0, 1] are taken as 0 (unlimited / no margin).
  void set_policy(const FramePolicy& policy);
  const FramePolicy& policy() const { return options_.policy; }
  // Whether the upload ring is persistently mapped (BlockDecoderOptions::persistent_upload).
  bool persistent_uploads() const { return decoder_->persistent(); }

  const render::LevelBrickCache& cache() const { return cache_; }
  // Slots of the atlas, all levels (0 before the first update).
  uint32_t atlas_slots() const { return cache_.slot_count(); }
  // Bytes of the atlas texture (0 before the first update).
  uint64_t atlas_bytes() const;
  // The GPU-memory budget of the following updates (VolumeRendererOptions::cache_bytes); an
  // atlas larger than a new budget is laid out again at the next update.
  void set_memory_budget(uint64_t bytes) { options_.cache_bytes = bytes; }
  uint64_t memory_budget() const { return options_.cache_bytes; }

 private:
  VolumeRenderer(ShaderCache& shaders, const VolumeRendererOptions& options, std::unique_ptr<GpuBlockDecoder> decoder);
  // Forgets the atlas and empties the cache when the archive's layout differs from the last one.
  Status ensure_atlas(const archive::ArchiveLayout& layout, uint64_t archive_bricks);
  // Makes every level's region hold at least demand[l] bricks of level 2^l, laying the atlas
  // out again (resident bricks copied over) when one does not or the atlas exceeds the budget.
  // too_large when the demand exceeds the budget or GL_MAX_3D_TEXTURE_SIZE.
  Status ensure_capacity(const std::vector<uint64_t>& demand, bool* laid_out);
  // The slice planes' uniforms of the SLICES variant (gpu/shaders/slices.glsl); program current.
  void set_slice_uniforms(GLuint program, const render::Slices& slices) const;

  ShaderCache& shaders_;
  VolumeRendererOptions options_;
  std::unique_ptr<GpuBlockDecoder> decoder_;
  render::LevelBrickCache cache_;

  // Atlas: per level l (level 2^l) a region of sx × sy × sz slots of 2^l texels, starting at
  // slot layer z0 of the level's slot grid (texel z = z0 · 2^l).
  struct Region {
    uint32_t sx = 0, sy = 0, sz = 0, z0 = 0;
  };
  GLuint atlas_ = 0;
  std::array<Region, render::LevelBrickCache::kMaxPools> regions_{};
  std::array<uint32_t, 3> atlas_texels_{0, 0, 0};
  int block_size_ = 0;
  std::array<int64_t, 3> dims_{0, 0, 0};
  int archive_fields_ = 0;
  uint64_t archive_bricks_ = 0;
  const archive::ArchiveReader* reader_ = nullptr;  // whose bricks the cache holds

  // State of the last successful update.
  bool valid_ = false;
  std::array<double, 3> origin_{0, 0, 0}, spacing_{1, 1, 1};
  // RaycastParams.flags.w: 0, or for bitstream-v2 coarse levels (samples at cell centres) 2m + 1
  // (raycast.comp).
  uint32_t neighbourhood_code_ = 0;
  std::vector<render::FieldMapping> mappings_;
  std::vector<bool> loaded_;      // per volume field: bricks resident
  std::vector<uint32_t> index_;   // per (volume field, block): level | slot x, y, z << 8, 16, 24 in units of the level
  GLuint index_tex_ = 0;  // r32ui: block grid, fields stacked along z
  // Hysteresis state: per (field, block) of the last successful update, the level shown and the
  // significance of the update that selected it.
  struct Shown {
    int level = 0;
    double ref_significance = 0;
  };
  std::vector<Shown> shown_;
  std::vector<int> shown_fields_;
  const archive::ArchiveReader* shown_reader_ = nullptr;
  std::array<int64_t, 3> index_dims_{0, 0, 0};

  // Empty-space skipping (the GPU twin of render::raycast's per-cell grid): per volume field and
  // cell of kSkipCell³ voxels, the code range [lo, hi] every sample the shader can reconstruct
  // there lies in (the bricks read back after each update, the reach of the trilinear and of the
  // interblock blend included, as render::MultiresVolume::code_range; and for nearest_block), or open = 1 where the
  // cell is never skipped (a brick it reads is not loaded for that field). Classified against
  // the scene's transfer-function tables at each render() into skip_tex_ (r8ui, 1 = every
  // active field is transparent there). Computed lazily at the first render after an update.
  static constexpr int kSkipCell = 4;
  struct CellRanges {
    std::vector<uint16_t> lo, hi;  // interblock
    std::vector<uint8_t> open;
    std::vector<uint16_t> lo_nearest, hi_nearest;  // nearest_block: the containing block's brick alone
    std::vector<uint8_t> open_nearest;
  };
  Status compute_cell_ranges();
  std::vector<CellRanges> cell_ranges_;  // per volume field (empty: not loaded)
  bool cell_ranges_valid_ = false;
  std::array<int64_t, 3> cells_{0, 0, 0};
  GLuint skip_tex_ = 0;
  std::array<int64_t, 3> skip_dims_{0, 0, 0};

  // Ray casting.
  GLuint params_ = 0, counters_ = 0, image_ = 0, tf_tex_ = 0;
  int image_w_ = 0, image_h_ = 0;
  bool read_back_ = true;
};

}  // namespace tvz::gpu
