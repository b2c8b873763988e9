#pragma once
// Driver of the GLSL block decoder (gpu/shaders/decode_block.comp): decodes many compressed
// blocks (codec/README.md bitstream) in one dispatch, one work group per block, bit-identical
// to codec::decode_block. The compressed bytes of a batch go up in one SSBO upload (each trimmed
// to the prefix its level needs when the header says so), and the samples either come back to
// the CPU (decode_to_buffer, for tests and tools) or stay on the GPU in a brick-atlas texture
// (decode_to_atlas). Needs the GL context it was created with to be current on every call.
//
// TSP residual blocks (archive::BlockMode::residual) decode against their parent's brick at the
// same level: the output is archive::apply_residual(parent, r) per sample, r this stream's
// decoding, exactly what archive::reconstruct_block computes. The parent brick is the one in
// `parent_slot`: decoded by an earlier call, or by this call (a request whose slot it is), in
// which case it is decoded first (one dispatch per depth of the call's parent chains) and its
// error, if any, is the residual's too (the CPU reconstruction stops at the failing parent).
//
// Untrusted input: the block bytes may be anything. The GPU checks every byte range, never
// reads outside a block's bytes, never writes outside that block's destination, and reports per
// block the ErrorCode the CPU decoder would return (bad_argument, bad_version, truncated,
// corrupt); a block with an error writes no samples. The calls themselves fail only for
// requests the GPU cannot take at all (see each function).
#include <epoxy/gl.h>

#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>
#include <vector>

#include "core/status.hpp"
#include "gpu/shader.hpp"

namespace tvz::gpu {

inline constexpr uint32_t kNoParentSlot = 0xFFFFFFFFu;

// One block to decode.
struct BlockRequest {
  const uint8_t* data = nullptr;  // the block stream (a whole block or at least the level's prefix)
  size_t size = 0;
  int block_size = 16;            // 8, 16 or 32; the same for every request of one call
  int level = 16;                 // 1, 2, 4, ..., block_size
  uint32_t atlas_slot = 0;        // decode_to_atlas: linear slot index (x fastest); else unused
  // A residual block: the slot of its parent's brick at this level (decode_to_buffer: the index
  // of the request that decodes the parent). kNoParentSlot: a block coded on its own.
  uint32_t parent_slot = kNoParentSlot;
  // Sample width of the stream, 16 .. 24 (codec/README.md, "Sample width"); the same for every
  // request of one call. Wide requests decode to full-width codes in DecodeResult::wide_samples
  // (buffer target) or, in an atlas, to the 16-bit code they stand for, codec::narrow_to_16.
  // TSP residual requests must be 16-bit (bad_argument otherwise).
  int sample_bits = 16;
};

// Wall-clock milliseconds of one call, measured with the CPU clock around glFinish (GL timer
// queries read 0 for compute on llvmpipe).
struct DecodeTimes {
  double upload_ms = 0;    // packing + buffer uploads, finished
  double decode_ms = 0;    // dispatch until glFinish returns
  double readback_ms = 0;  // status (and samples) back to the CPU
  size_t payload_bytes = 0;     // compressed bytes uploaded (packed, the whole padded to 4 bytes)
  size_t descriptor_bytes = 0;  // block descriptors uploaded
  size_t output_samples = 0;    // samples decoded by the blocks that succeeded
  uint32_t dispatches = 0;      // one per depth of the call's residual chains
  bool persistent = false;      // payload and descriptors went through the persistent mapped ring
  double fence_wait_ms = 0;     // of upload_ms: waiting for the GPU to release a ring region
};

struct DecodeResult {
  // Per request, in request order: ok, or the error the CPU decoder reports for the same bytes.
  std::vector<ErrorCode> status;
  // decode_to_buffer: request i's level³ samples (x fastest) start at offsets[i]; a failed
  // request has none (offsets[i] == offsets[i + 1]). offsets has one entry more than requests.
  // Calls at a width above 16 leave `samples` empty and return the full-width codes here
  // instead, at the same offsets.
  std::vector<uint16_t> samples;
  std::vector<uint32_t> wide_samples;
  std::vector<size_t> offsets;
  DecodeTimes times;
};

// Texel formats of an atlas texture (GL_TEXTURE_3D, one channel).
enum class AtlasFormat {
  r16ui,    // GL_R16UI: the sample as an integer
  unorm16,  // GL_R16: the sample / 65535, filterable
};

struct AtlasTarget {
  GLuint texture = 0;          // GL_TEXTURE_3D of internal format GL_R16UI or GL_R16
  AtlasFormat format = AtlasFormat::r16ui;
  uint32_t slots[3] = {1, 1, 1};  // slots per axis; the texture is at least slots × slot_texels texels
  // Edge of a slot in texels: a power of two from every request's level up to the block size
  // (a level-sized atlas holds a level-λ brick in a λ³ slot); 0: the block size.
  uint32_t slot_texels = 0;
};

struct BlockDecoderOptions {
  // B = 32 decodes in a global scratch buffer of 128 KiB per work group (32³ ints do not fit
  // in shared memory); this many work groups (and scratch slots) at most per dispatch.
  uint32_t max_scratch_groups = 64;
  // Payload and descriptors go through one persistently mapped, coherent upload ring
  // (glBufferStorage with GL_MAP_PERSISTENT_BIT | GL_MAP_COHERENT_BIT): the CPU packs the batch
  // straight into GPU-visible memory, no driver copy, and a region is written again only after
  // the fence of the dispatches that read it has signalled. Needs GL 4.4 or
  // GL_ARB_buffer_storage; without it (or with false) the batch is packed into host memory and
  // uploaded with glNamedBufferSubData. Both give the same samples bit for bit.
  bool persistent_upload = true;
  // Initial ring size; it grows (after draining the GPU) when one batch needs more than half.
  size_t ring_bytes = size_t{8} << 20;
};

class GpuBlockDecoder {
 public:
  // Compiles nothing yet (variants are compiled on first use, through `cache`, which must
  // outlive the decoder). Errors: unsupported when no GL context is current, bad_argument for
  // max_scratch_groups 0. persistent_upload without buffer storage in the context falls back to
  // buffer updates (persistent() says which path runs).
  static Result<std::unique_ptr<GpuBlockDecoder>> create(ShaderCache& cache, const BlockDecoderOptions& options = {});
  ~GpuBlockDecoder();
  GpuBlockDecoder(const GpuBlockDecoder&) = delete;
  GpuBlockDecoder& operator=(const GpuBlockDecoder&) = delete;

  // Decodes every request and returns the samples. Errors (the whole call): bad_argument for a
  // block size other than 8/16/32, block sizes that differ between requests, a null `data`
  // with a non-zero size, a parent_slot that is no other request of the call or parents that
  // form a cycle; too_large when the batch exceeds the GPU's buffer limits; syntax when the
  // shader does not compile (a build defect). Per-block problems are in DecodeResult.status; a
  // residual's parent must have the residual's level (not checked: the samples would be wrong).
  Result<DecodeResult> decode_to_buffer(std::span<const BlockRequest> requests);

  // Decodes every request into its slot of `atlas`: the level³ samples at the slot's corner
  // texels (slot s at ((s mod sx), (s / sx) mod sy, s / (sx·sy)) × slot edge), leaving the rest
  // of the slot as it was. DecodeResult.samples stays empty. Errors: those of
  // decode_to_buffer, and bad_argument when the texture is not a 3D texture of the named format
  // at least slots × slot edge texels large, for a slot edge that is no power of two up to the
  // block size, or two requests name the same slot. A request whose level exceeds the slot edge
  // gets out_of_range (nothing written).
  // A request whose slot (or parent_slot) lies outside the atlas gets out_of_range. A parent
  // slot that no request of the call decodes must already hold the parent brick at the
  // request's level; bad_argument for a request naming its own slot as its parent's.
  Result<DecodeResult> decode_to_atlas(std::span<const BlockRequest> requests, const AtlasTarget& atlas);

  // Whether uploads go through the persistent mapped ring (options and the context allow it).
  bool persistent() const { return persistent_; }
  // Current size of the upload ring in bytes (0 without it).
  size_t ring_capacity() const { return ring_cap_; }

 private:
  GpuBlockDecoder(ShaderCache& cache, const BlockDecoderOptions& options);
  enum class Target { buffer, r16ui, unorm16 };
  Result<DecodeResult> run(std::span<const BlockRequest> requests, Target target, const AtlasTarget* atlas);
  void ensure(GLuint& buffer, size_t& capacity, size_t bytes);
  // A ring region of `bytes` (offset aligned for SSBO binding) whose earlier readers have
  // finished; grows the ring (draining the GPU) when it is too small. Returns the offset.
  size_t ring_reserve(size_t bytes, double* wait_ms);
  // Fences the region [begin, end) just handed to the GPU.
  void ring_fence(size_t begin, size_t end);
  void ring_release_all();

  struct RingRegion {
    size_t begin = 0, end = 0;
    GLsync fence = nullptr;
  };

  ShaderCache& cache_;
  BlockDecoderOptions options_;
  GLuint params_ = 0, blocks_ = 0, payload_ = 0, status_ = 0, output_ = 0, scratch_ = 0;
  size_t blocks_cap_ = 0, payload_cap_ = 0, status_cap_ = 0, output_cap_ = 0, scratch_cap_ = 0;
  std::vector<uint8_t> staging_;
  // Persistent mapped upload ring (options_.persistent_upload and buffer storage available).
  bool persistent_ = false;
  GLuint ring_ = 0;
  uint8_t* ring_ptr_ = nullptr;
  size_t ring_cap_ = 0, ring_head_ = 0, ring_align_ = 4;
  std::vector<RingRegion> in_flight_;  // oldest first
};

}  // namespace tvz::gpu
