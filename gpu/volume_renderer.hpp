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
// Atlas: one GL_R16 3D texture whose slots each hold B³ texels; a brick of level λ fills the
// λ³ corner of its slot. A level-1 brick is the block mean (render/raycast.hpp), uploaded as one
// texel from the block statistics, never decoded. All fields share the atlas and its slots
// (gpu/README.md says why one channel and not two interleaved). The cache budget counts whole
// slots (B³ × 2 bytes each).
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

struct VolumeRendererOptions {
  // GPU memory for decoded bricks, all fields together; also capped by what the archive can
  // need (blocks × fields) and by GL_MAX_3D_TEXTURE_SIZE.
  uint64_t cache_bytes = uint64_t{512} << 20;
  // Compressed bytes per decode dispatch (bounds the payload buffer).
  uint64_t max_batch_bytes = uint64_t{32} << 20;
  BlockDecoderOptions decoder;
};

// What one update() did.
struct UpdateStats {
  uint64_t bytes_uploaded = 0;   // bytes sent to the GPU: compressed payloads (each block 4-aligned)
                                 // plus the samples of CPU-reconstructed and level-1 (mean) bricks
  std::array<int64_t, archive::kArchiveMaxLevels> blocks_decoded{};  // [l]: bricks GPU-decoded at level 2^l
  int64_t blocks_reconstructed = 0;  // TSP residual/same bricks reconstructed on the CPU, uploaded as samples
  int64_t blocks_from_stats = 0;     // level-1 bricks: the block mean from BlockStats, one texel, no payload read
  int64_t bricks_needed = 0;     // bricks the selection uses (blocks with level > 0 × needed fields)
  int64_t cache_hits = 0;        // of those, already resident
  int64_t cache_misses = 0;      // decoded by this update
  int64_t evictions = 0;         // misses that reused another brick's slot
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
  // uploaded compressed and decoded on the GPU; least recently used bricks of earlier updates are
  // evicted when the budget requires. Errors: bad_argument (node, fields, mappings, geometry or
  // selection that do not fit the archive; block size other than 8/16/32), too_large (the
  // selection needs more bricks than the budget holds), and whatever reading or decoding a
  // block reports (truncated, corrupt, ...; the message names node, field and block). After an
  // error render() refuses until an update succeeds.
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

  const render::BrickCache& cache() const { return cache_; }
  // Slots of the atlas (0 before the first update).
  uint32_t atlas_slots() const { return cache_.slot_count(); }

 private:
  VolumeRenderer(ShaderCache& shaders, const VolumeRendererOptions& options, std::unique_ptr<GpuBlockDecoder> decoder);
  // (Re)creates the atlas and empties the cache when the archive's layout differs from the last
  // one. Slots: the budget's, at most `archive_bricks` (all the archive has) and what
  // GL_MAX_3D_TEXTURE_SIZE allows.
  Status ensure_atlas(const archive::ArchiveLayout& layout, uint64_t archive_bricks);
  // What a brick is made from, the one place update() turns a key into data: a level-1 brick is
  // its block mean from the statistics (render::level1_block_mean, the rule render/raycast.hpp
  // states), one texel; otherwise a block coded on its own gives its compressed prefix (decoded
  // on the GPU); a TSP block coded against its parent time node (residual, same) gives samples
  // reconstructed on the CPU (archive::reconstruct_block), uploaded as texels.
  struct BrickSource {
    bool compressed = false;
    bool from_stats = false;
    std::vector<uint8_t> bytes;
    std::vector<uint16_t> samples;
  };
  static Result<BrickSource> brick_source(archive::ArchiveReader& reader, const render::BrickKey& key);

  ShaderCache& shaders_;
  VolumeRendererOptions options_;
  std::unique_ptr<GpuBlockDecoder> decoder_;
  render::BrickCache cache_;

  // Atlas.
  GLuint atlas_ = 0;
  uint32_t atlas_slots_[3] = {0, 0, 0};
  int block_size_ = 0;
  std::array<int64_t, 3> dims_{0, 0, 0};
  int archive_fields_ = 0;
  uint64_t archive_bricks_ = 0;
  const archive::ArchiveReader* reader_ = nullptr;  // whose bricks the cache holds

  // State of the last successful update.
  bool valid_ = false;
  std::array<double, 3> origin_{0, 0, 0}, spacing_{1, 1, 1};
  std::vector<render::FieldMapping> mappings_;
  std::vector<bool> loaded_;      // per volume field: bricks resident
  std::vector<uint32_t> index_;   // per (volume field, block): level | slot x, y, z << 8, 16, 24
  GLuint index_tex_ = 0;  // r32ui: block grid, fields stacked along z
  std::array<int64_t, 3> index_dims_{0, 0, 0};

  // Ray casting.
  GLuint params_ = 0, counters_ = 0, image_ = 0, tf_tex_ = 0;
  int image_w_ = 0, image_h_ = 0;
};

}  // namespace tvz::gpu
