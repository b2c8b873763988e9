// Driver of decode_block.comp: packs a batch into one payload upload with one descriptor per
// block, dispatches one work group per block (fewer for B = 32, whose work groups loop over
// the batch so the scratch stays bounded), and reads back the per-block status (and samples).
// TSP residual blocks whose parent brick is decoded by the same call go in a later dispatch:
// requests are ordered by their depth in the call's parent chains (own and parents outside the
// call first), one dispatch per depth, a memory barrier between.
// Uploads: with buffer storage, descriptors and payload are packed straight into a persistently
// mapped coherent ring; each call's region is fenced after its dispatches and written again only
// once that fence signals (glClientWaitSync), so the CPU never overwrites bytes a dispatch still
// reads even when calls are not separated by glFinish.
#include "gpu/block_decoder.hpp"

#include <algorithm>
#include <chrono>
#include <cstring>
#include <string>
#include <type_traits>
#include <unordered_map>

#include "codec/block_codec.hpp"
#include "codec/decoder.hpp"
#include "gpu/context.hpp"
#include "gpu/layout.hpp"

namespace tvz::gpu {
namespace {

using Clock = std::chrono::steady_clock;

double ms_since(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

// Binding points of decode_block.comp.
constexpr GLuint kParamsBinding = 0, kBlocksBinding = 1, kPayloadBinding = 2, kStatusBinding = 3,
                 kOutputBinding = 4, kScratchBinding = 5, kAtlasUnit = 0;
constexpr uint32_t kMaxDispatchGroups = 65535;  // GL's minimum for max work group count x

size_t voxels(int block_size) { return static_cast<size_t>(block_size) * block_size * block_size; }

static_assert(kNoParentSlot == TVZ_NO_PARENT, "the C++ and GLSL markers of a block without parent");

}  // namespace

Result<std::unique_ptr<GpuBlockDecoder>> GpuBlockDecoder::create(ShaderCache& cache, const BlockDecoderOptions& options) {
  if (!context_is_current())
    return Error{ErrorCode::unsupported, "GpuBlockDecoder: no OpenGL context is current on this thread"};
  if (options.max_scratch_groups == 0)
    return Error{ErrorCode::bad_argument, "GpuBlockDecoder: max_scratch_groups must be at least 1"};
  return std::unique_ptr<GpuBlockDecoder>(new GpuBlockDecoder(cache, options));
}

GpuBlockDecoder::GpuBlockDecoder(ShaderCache& cache, const BlockDecoderOptions& options)
    : cache_(cache), options_(options) {
  glCreateBuffers(1, &params_);
  glNamedBufferData(params_, sizeof(DecodeParams), nullptr, GL_DYNAMIC_DRAW);
  persistent_ = options_.persistent_upload && (epoxy_gl_version() >= 44 || epoxy_has_gl_extension("GL_ARB_buffer_storage"));
  GLint align = 4;
  glGetIntegerv(GL_SHADER_STORAGE_BUFFER_OFFSET_ALIGNMENT, &align);
  ring_align_ = static_cast<size_t>(std::max(align, 4));
}

GpuBlockDecoder::~GpuBlockDecoder() {
  if (!context_is_current()) return;  // the buffers die with their context
  ring_release_all();
  if (ring_ != 0) {
    glUnmapNamedBuffer(ring_);
    glDeleteBuffers(1, &ring_);
  }
  const GLuint buffers[] = {params_, blocks_, payload_, status_, output_, scratch_};
  for (GLuint b : buffers)
    if (b != 0) glDeleteBuffers(1, &b);
}

namespace {
size_t align_up(size_t v, size_t a) { return (v + a - 1) / a * a; }
// Waits until the GPU has passed `fence` (flushing it first so it can signal at all).
void wait_fence(GLsync fence) {
  for (;;) {
    const GLenum r = glClientWaitSync(fence, GL_SYNC_FLUSH_COMMANDS_BIT, GLuint64{1000000000});
    if (r == GL_ALREADY_SIGNALED || r == GL_CONDITION_SATISFIED) return;
    if (r == GL_WAIT_FAILED) {  // a lost or broken fence: the whole pipeline drained is as safe
      glFinish();
      return;
    }
  }
}
}  // namespace

void GpuBlockDecoder::ring_release_all() {
  for (RingRegion& r : in_flight_) {
    wait_fence(r.fence);
    glDeleteSync(r.fence);
  }
  in_flight_.clear();
}

size_t GpuBlockDecoder::ring_reserve(size_t bytes, double* wait_ms) {
  const auto t0 = Clock::now();
  bytes = align_up(std::max<size_t>(bytes, 4), ring_align_);
  if (ring_ == 0 || bytes > ring_cap_ / 2) {
    // Too small for a batch and the next one behind it: drain, reallocate twice the need.
    ring_release_all();
    if (ring_ != 0) {
      glUnmapNamedBuffer(ring_);
      glDeleteBuffers(1, &ring_);
      ring_ = 0;
      ring_ptr_ = nullptr;
    }
    const size_t cap = align_up(std::max({options_.ring_bytes, 2 * bytes, ring_cap_ * 2}), ring_align_);
    constexpr GLbitfield kFlags = GL_MAP_WRITE_BIT | GL_MAP_PERSISTENT_BIT | GL_MAP_COHERENT_BIT;
    glCreateBuffers(1, &ring_);
    glNamedBufferStorage(ring_, static_cast<GLsizeiptr>(cap), nullptr, kFlags);
    ring_ptr_ = static_cast<uint8_t*>(glMapNamedBufferRange(ring_, 0, static_cast<GLsizeiptr>(cap), kFlags));
    ring_cap_ = ring_ptr_ ? cap : 0;
    ring_head_ = 0;
    if (!ring_ptr_) {  // the driver refused the mapping: buffer updates from here on
      glDeleteBuffers(1, &ring_);
      ring_ = 0;
      persistent_ = false;
      return SIZE_MAX;
    }
  }
  size_t start = align_up(ring_head_, ring_align_);
  if (start + bytes > ring_cap_) start = 0;
  const size_t end = start + bytes;
  // Regions are handed out in ring order, so the ones in the way are the oldest; wait for each.
  std::erase_if(in_flight_, [&](RingRegion& r) {
    if (r.end <= start || r.begin >= end) return false;
    wait_fence(r.fence);
    glDeleteSync(r.fence);
    return true;
  });
  ring_head_ = end;
  if (wait_ms) *wait_ms += ms_since(t0);
  return start;
}

void GpuBlockDecoder::ring_fence(size_t begin, size_t end) {
  in_flight_.push_back({begin, end, glFenceSync(GL_SYNC_GPU_COMMANDS_COMPLETE, 0)});
}

void GpuBlockDecoder::ensure(GLuint& buffer, size_t& capacity, size_t bytes) {
  bytes = std::max<size_t>(bytes, 16);
  if (buffer != 0 && capacity >= bytes) return;
  if (buffer != 0) glDeleteBuffers(1, &buffer);
  // Grow geometrically so that a stream of similar batches does not reallocate every call.
  capacity = std::max(bytes, capacity + capacity / 2);
  glCreateBuffers(1, &buffer);
  glNamedBufferData(buffer, static_cast<GLsizeiptr>(capacity), nullptr, GL_DYNAMIC_DRAW);
}

Result<DecodeResult> GpuBlockDecoder::decode_to_buffer(std::span<const BlockRequest> requests) {
  return run(requests, Target::buffer, nullptr);
}

Result<DecodeResult> GpuBlockDecoder::decode_to_atlas(std::span<const BlockRequest> requests, const AtlasTarget& atlas) {
  const Target target = atlas.format == AtlasFormat::r16ui ? Target::r16ui : Target::unorm16;
  return run(requests, target, &atlas);
}

Result<DecodeResult> GpuBlockDecoder::run(std::span<const BlockRequest> requests, Target target, const AtlasTarget* atlas) {
  const auto t_start = Clock::now();
  DecodeResult result;
  const size_t n = requests.size();
  result.status.assign(n, ErrorCode::ok);
  result.offsets.assign(n + 1, 0);
  if (n == 0) return result;
  const int b = requests[0].block_size;
  if (!codec::is_valid_block_size(b))
    return Error{ErrorCode::bad_argument, "GpuBlockDecoder: block size must be 8, 16 or 32, got " + std::to_string(b)};
  for (size_t i = 0; i < n; ++i) {
    if (requests[i].block_size != b)
      return Error{ErrorCode::bad_argument, "GpuBlockDecoder: request " + std::to_string(i) + " has block size " +
                                                std::to_string(requests[i].block_size) + ", request 0 has " +
                                                std::to_string(b) + " (one block size per call)"};
    if (requests[i].data == nullptr && requests[i].size > 0)
      return Error{ErrorCode::bad_argument, "GpuBlockDecoder: request " + std::to_string(i) + " has null data"};
    if (requests[i].sample_bits != requests[0].sample_bits)
      return Error{ErrorCode::bad_argument, "GpuBlockDecoder: request " + std::to_string(i) + " has sample width " +
                                                std::to_string(requests[i].sample_bits) + ", request 0 has " +
                                                std::to_string(requests[0].sample_bits) + " (one width per call)"};
  }
  const int w = requests[0].sample_bits;
  const bool wide = w > 16;
  if (!codec::is_valid_sample_bits(w))
    return Error{ErrorCode::bad_argument, "GpuBlockDecoder: sample width must be 16..24, got " + std::to_string(w)};
  if (wide)
    for (size_t i = 0; i < n; ++i)
      if (requests[i].parent_slot != kNoParentSlot)
        return Error{ErrorCode::bad_argument, "GpuBlockDecoder: request " + std::to_string(i) +
                                                  " is a TSP residual block of " + std::to_string(w) +
                                                  "-bit samples; residual blocks are 16-bit only"};
  GLint64 max_block = 0;
  glGetInteger64v(GL_MAX_SHADER_STORAGE_BLOCK_SIZE, &max_block);
  if (n > (uint64_t{1} << 30) / sizeof(BlockDescriptor) ||
      static_cast<int64_t>((n + 1) * sizeof(BlockDescriptor)) > max_block)
    return Error{ErrorCode::too_large, "GpuBlockDecoder: " + std::to_string(n) + " requests exceed the buffer limit"};

  // Parents decoded by this call: request i's parent is the request whose output slot is its
  // parent_slot (buffer target: request parent_slot itself, nothing else exists there).
  constexpr size_t kNone = SIZE_MAX;
  std::vector<size_t> parent_req(n, kNone);
  {
    std::unordered_map<uint32_t, size_t> by_slot;
    if (target != Target::buffer)
      for (size_t i = 0; i < n; ++i) by_slot.emplace(requests[i].atlas_slot, i);
    for (size_t i = 0; i < n; ++i) {
      const uint32_t ps = requests[i].parent_slot;
      if (ps == kNoParentSlot) continue;
      size_t j = kNone;
      if (target == Target::buffer) {
        if (ps >= n)
          return Error{ErrorCode::bad_argument, "GpuBlockDecoder: request " + std::to_string(i) + " names parent " + std::to_string(ps) +
                                                    ", but the buffer target holds only the " + std::to_string(n) + " requests of the call"};
        j = ps;
      } else if (auto it = by_slot.find(ps); it != by_slot.end()) {
        j = it->second;
      }
      if (j == i)
        return Error{ErrorCode::bad_argument, "GpuBlockDecoder: request " + std::to_string(i) + " names its own slot as its parent's"};
      parent_req[i] = j;
    }
  }
  // Depth of each request in the call's chains (0: no parent in the call); a cycle is a caller
  // defect, found by bounding the walk.
  std::vector<uint32_t> depth(n, 0);
  uint32_t max_depth = 0;
  for (size_t i = 0; i < n; ++i) {
    uint32_t d = 0;
    for (size_t j = parent_req[i]; j != kNone; j = parent_req[j])
      if (++d > n) return Error{ErrorCode::bad_argument, "GpuBlockDecoder: the parents of request " + std::to_string(i) + " form a cycle"};
    depth[i] = d;
    max_depth = std::max(max_depth, d);
  }
  // Descriptor k decodes request order[k]; descriptors of one depth are contiguous.
  std::vector<size_t> order(n), pos(n);
  for (size_t i = 0; i < n; ++i) order[i] = i;
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t c) { return depth[a] < depth[c]; });
  for (size_t k = 0; k < n; ++k) pos[order[k]] = k;

  // Descriptors and one payload: each block's bytes, trimmed to what its level needs when the
  // header parses (the GPU never reads past that), packed without gaps (the shader reads at any
  // byte offset), the whole padded to 4 bytes.
  std::vector<BlockDescriptor> desc(n);
  size_t total = 0;
  for (size_t k = 0; k < n; ++k) {
    const size_t i = order[k];
    const BlockRequest& r = requests[i];
    size_t size = r.size;
    if (auto need = codec::block_level_size(r.data, r.size, b, r.level, w)) size = std::min(size, *need);
    if (total + size > static_cast<size_t>(std::min<int64_t>(max_block, int64_t{1} << 31)) - 4)
      return Error{ErrorCode::too_large, "GpuBlockDecoder: the batch holds more than " + std::to_string(max_block) +
                                             " compressed bytes (request " + std::to_string(i) + ")"};
    desc[k].payload_offset = static_cast<uint32_t>(total);
    desc[k].payload_size = static_cast<uint32_t>(size);
    // A level outside 1..B is passed through: the GPU reports bad_argument like the CPU does.
    desc[k].level = static_cast<uint32_t>(std::clamp(r.level, 0, 1 << 16));
    desc[k].atlas_slot = target == Target::buffer ? static_cast<uint32_t>(i) : r.atlas_slot;
    desc[k].parent_slot = r.parent_slot;
    desc[k].parent_index = parent_req[i] == kNone ? kNoParentSlot : static_cast<uint32_t>(pos[parent_req[i]]);
    total += size;
  }
  const size_t unpadded = total;
  total = (total + 3) & ~size_t{3};
  const size_t payload_span = std::max<size_t>(total, 4);
  const size_t desc_bytes = n * sizeof(BlockDescriptor);

  const size_t out_bytes = target == Target::buffer ? n * voxels(b) * (wide ? 4 : 2) : 0;
  if (static_cast<int64_t>(out_bytes) > max_block)
    return Error{ErrorCode::too_large, "GpuBlockDecoder: " + std::to_string(n) + " blocks of " + std::to_string(b) +
                                           "³ samples exceed the buffer limit of " + std::to_string(max_block) +
                                           " bytes; decode in smaller batches"};
  // Work groups of the largest dispatch (one depth of the chains).
  std::vector<size_t> depth_begin(max_depth + 2, n);
  for (size_t k = n; k-- > 0;) depth_begin[depth[order[k]]] = k;
  size_t widest = 0;
  for (uint32_t d = 0; d <= max_depth; ++d) widest = std::max(widest, depth_begin[d + 1] - depth_begin[d]);
  uint32_t groups = static_cast<uint32_t>(std::min<size_t>(widest, kMaxDispatchGroups));
  if (b == 32) groups = std::min(groups, options_.max_scratch_groups);
  const size_t scratch_bytes = b == 32 ? static_cast<size_t>(groups) * voxels(b) * 4 : 0;
  if (static_cast<int64_t>(scratch_bytes) > max_block)
    return Error{ErrorCode::too_large, "GpuBlockDecoder: scratch of " + std::to_string(groups) + " work groups exceeds the buffer limit"};

  uint32_t slots[3] = {1, 1, 1};
  uint32_t slot_edge = static_cast<uint32_t>(b);
  if (atlas) {
    slot_edge = atlas->slot_texels == 0 ? static_cast<uint32_t>(b) : atlas->slot_texels;
    if (slot_edge > static_cast<uint32_t>(b) || (slot_edge & (slot_edge - 1)) != 0)
      return Error{ErrorCode::bad_argument, "GpuBlockDecoder: atlas slot edge " + std::to_string(atlas->slot_texels) +
                                                ", expected a power of two up to the block size " + std::to_string(b)};
    const GLenum want = atlas->format == AtlasFormat::r16ui ? GL_R16UI : GL_R16;
    GLint target_kind = 0, w = 0, h = 0, d = 0, fmt = 0;
    if (atlas->texture == 0 || !glIsTexture(atlas->texture))
      return Error{ErrorCode::bad_argument, "GpuBlockDecoder: atlas texture " + std::to_string(atlas->texture) + " does not exist"};
    glGetTextureParameteriv(atlas->texture, GL_TEXTURE_TARGET, &target_kind);
    glGetTextureLevelParameteriv(atlas->texture, 0, GL_TEXTURE_WIDTH, &w);
    glGetTextureLevelParameteriv(atlas->texture, 0, GL_TEXTURE_HEIGHT, &h);
    glGetTextureLevelParameteriv(atlas->texture, 0, GL_TEXTURE_DEPTH, &d);
    glGetTextureLevelParameteriv(atlas->texture, 0, GL_TEXTURE_INTERNAL_FORMAT, &fmt);
    if (target_kind != GL_TEXTURE_3D || static_cast<GLenum>(fmt) != want)
      return Error{ErrorCode::bad_argument, std::string("GpuBlockDecoder: the atlas must be a GL_TEXTURE_3D of format ") +
                                                (want == GL_R16UI ? "GL_R16UI" : "GL_R16")};
    const GLint dims[3] = {w, h, d};
    for (int a = 0; a < 3; ++a) {
      slots[a] = atlas->slots[a];
      if (slots[a] == 0 || static_cast<uint64_t>(slots[a]) * slot_edge > static_cast<uint64_t>(dims[a]))
        return Error{ErrorCode::bad_argument, "GpuBlockDecoder: atlas of " + std::to_string(w) + "×" + std::to_string(h) +
                                                  "×" + std::to_string(d) + " texels has no room for " +
                                                  std::to_string(atlas->slots[a]) + " slots of " + std::to_string(slot_edge) +
                                                  " along axis " + std::to_string(a)};
    }
    std::vector<uint32_t> used(n);
    for (size_t i = 0; i < n; ++i) used[i] = requests[i].atlas_slot;
    std::sort(used.begin(), used.end());
    if (std::adjacent_find(used.begin(), used.end()) != used.end())
      return Error{ErrorCode::bad_argument, "GpuBlockDecoder: two requests name atlas slot " +
                                                std::to_string(*std::adjacent_find(used.begin(), used.end()))};
  }

  VariantKey key;
  (void)key.define("BLOCK_SIZE", b);
  if (wide) (void)key.define("SAMPLE_BITS", w);  // absent at 16: the 16-bit variant as before
  (void)key.define(target == Target::buffer ? "OUTPUT_BUFFER" : target == Target::r16ui ? "ATLAS_R16UI" : "ATLAS_UNORM16");
  auto program = cache_.program("decode_block.comp", key);
  TVZ_TRY(program);

  DecodeParams params{};
  params.atlas_slots = {slots[0], slots[1], slots[2], slot_edge};
  params.block_count = static_cast<uint32_t>(depth_begin[1]);
  params.first_block = 0;
  params.channel = 0;
  params.value_range = {0.0f, 1.0f};
  params.channel_count = 1;
  params.payload_bytes = static_cast<uint32_t>(total);
  ensure(status_, status_cap_, (n + 1) * 4);
  glNamedBufferSubData(params_, 0, sizeof(params), &params);
  // One region: descriptors, then the payload at the next binding-aligned offset.
  const size_t payload_at = align_up(desc_bytes, ring_align_);
  size_t region = SIZE_MAX;
  if (persistent_) region = ring_reserve(payload_at + payload_span, &result.times.fence_wait_ms);
  const bool mapped = region != SIZE_MAX;
  if (mapped) {
    uint8_t* base = ring_ptr_ + region;
    std::memcpy(base, desc.data(), desc_bytes);
    uint8_t* pay = base + payload_at;
    for (size_t k = 0; k < n; ++k)
      if (desc[k].payload_size > 0) std::memcpy(pay + desc[k].payload_offset, requests[order[k]].data, desc[k].payload_size);
    std::memset(pay + unpadded, 0, payload_span - unpadded);
  } else {
    staging_.assign(payload_span, 0);
    for (size_t k = 0; k < n; ++k)
      if (desc[k].payload_size > 0) std::memcpy(staging_.data() + desc[k].payload_offset, requests[order[k]].data, desc[k].payload_size);
    ensure(blocks_, blocks_cap_, desc_bytes);
    ensure(payload_, payload_cap_, staging_.size());
    glNamedBufferSubData(blocks_, 0, static_cast<GLsizeiptr>(desc_bytes), desc.data());
    glNamedBufferSubData(payload_, 0, static_cast<GLsizeiptr>(staging_.size()), staging_.data());
  }
  const uint32_t zero = 0;
  glClearNamedBufferSubData(status_, GL_R32UI, 0, static_cast<GLsizeiptr>((n + 1) * 4), GL_RED_INTEGER, GL_UNSIGNED_INT, &zero);
  // GLSL sizes the unsized arrays by the bound range, so bind exactly what this batch uses.
  glBindBufferBase(GL_SHADER_STORAGE_BUFFER, kParamsBinding, params_);
  if (mapped) {
    glBindBufferRange(GL_SHADER_STORAGE_BUFFER, kBlocksBinding, ring_, static_cast<GLintptr>(region), static_cast<GLsizeiptr>(desc_bytes));
    glBindBufferRange(GL_SHADER_STORAGE_BUFFER, kPayloadBinding, ring_, static_cast<GLintptr>(region + payload_at),
                      static_cast<GLsizeiptr>(payload_span));
  } else {
    glBindBufferRange(GL_SHADER_STORAGE_BUFFER, kBlocksBinding, blocks_, 0, static_cast<GLsizeiptr>(desc_bytes));
    glBindBufferRange(GL_SHADER_STORAGE_BUFFER, kPayloadBinding, payload_, 0, static_cast<GLsizeiptr>(payload_span));
  }
  glBindBufferRange(GL_SHADER_STORAGE_BUFFER, kStatusBinding, status_, 0, static_cast<GLsizeiptr>((n + 1) * 4));
  if (out_bytes > 0) {
    ensure(output_, output_cap_, out_bytes);
    glBindBufferRange(GL_SHADER_STORAGE_BUFFER, kOutputBinding, output_, 0, static_cast<GLsizeiptr>(out_bytes));
  }
  if (scratch_bytes > 0) {
    ensure(scratch_, scratch_cap_, scratch_bytes);
    glBindBufferRange(GL_SHADER_STORAGE_BUFFER, kScratchBinding, scratch_, 0, static_cast<GLsizeiptr>(scratch_bytes));
  }
  // Read-write: residual blocks read their parent's texels.
  if (atlas)
    glBindImageTexture(kAtlasUnit, atlas->texture, 0, GL_TRUE, 0, GL_READ_WRITE,
                       atlas->format == AtlasFormat::r16ui ? GL_R16UI : GL_R16);
  glFinish();
  result.times.upload_ms = ms_since(t_start);
  result.times.payload_bytes = total;
  result.times.descriptor_bytes = desc_bytes;
  result.times.dispatches = max_depth + 1;
  result.times.persistent = mapped;

  const auto t_decode = Clock::now();
  glUseProgram(*program);
  for (uint32_t d = 0; d <= max_depth; ++d) {
    const size_t first = depth_begin[d], count = depth_begin[d + 1] - first;
    if (d > 0) {
      params.first_block = static_cast<uint32_t>(first);
      params.block_count = static_cast<uint32_t>(count);
      glNamedBufferSubData(params_, 0, sizeof(params), &params);
      // The parents' texels (or words) and statuses of the previous depth are visible to this one.
      glMemoryBarrier(GL_SHADER_IMAGE_ACCESS_BARRIER_BIT | GL_SHADER_STORAGE_BARRIER_BIT);
    }
    glDispatchCompute(static_cast<GLuint>(std::min<size_t>(groups, count)), 1, 1);
  }
  if (mapped) ring_fence(region, region + payload_at + payload_span);
  glMemoryBarrier(GL_BUFFER_UPDATE_BARRIER_BIT | GL_SHADER_IMAGE_ACCESS_BARRIER_BIT | GL_TEXTURE_FETCH_BARRIER_BIT |
                  GL_TEXTURE_UPDATE_BARRIER_BIT | GL_SHADER_STORAGE_BARRIER_BIT);
  glFinish();
  result.times.decode_ms = ms_since(t_decode);

  const auto t_read = Clock::now();
  std::vector<uint32_t> status(n + 1);
  glGetNamedBufferSubData(status_, 0, static_cast<GLsizeiptr>((n + 1) * 4), status.data());
  for (size_t i = 0; i < n; ++i) result.status[i] = static_cast<ErrorCode>(status[pos[i] + 1]);
  size_t samples = 0;
  for (size_t i = 0; i < n; ++i) {
    result.offsets[i] = samples;
    const uint32_t level = desc[pos[i]].level;
    if (result.status[i] == ErrorCode::ok) samples += static_cast<size_t>(level) * level * level;
  }
  result.offsets[n] = samples;
  result.times.output_samples = samples;
  // The buffer holds every block at B³ words of its sample type; packed out at each block's level.
  const auto gather = [&](auto& dst) {
    std::vector<typename std::decay_t<decltype(dst)>::value_type> all(n * voxels(b));
    glGetNamedBufferSubData(output_, 0, static_cast<GLsizeiptr>(out_bytes), all.data());
    dst.resize(samples);
    for (size_t i = 0; i < n; ++i)
      std::copy_n(all.data() + i * voxels(b), result.offsets[i + 1] - result.offsets[i], dst.data() + result.offsets[i]);
  };
  if (target == Target::buffer) {
    if (wide) gather(result.wide_samples);
    else gather(result.samples);
  }
  result.times.readback_ms = ms_since(t_read);
  glUseProgram(0);
  return result;
}

}  // namespace tvz::gpu
