#include "render/raycast.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <limits>
#include <numbers>
#include <string>

#include "codec/decoder.hpp"
#include "core/parallel.hpp"
#include "archive/archive.hpp"
#include "formats/dataset.hpp"
#include "render/lod.hpp"
#include "archive/tsp.hpp"
#include "render/vec3.hpp"

namespace tvz::render {

namespace {

using Vec3 = std::array<double, 3>;

bool finite3(const Vec3& a) { return std::isfinite(a[0]) && std::isfinite(a[1]) && std::isfinite(a[2]); }
bool is_pow2(int64_t v) { return v > 0 && (v & (v - 1)) == 0; }

// Positions this far (in voxels) outside the box still sample its face: ray marching computes
// points on the box's faces with rounding error.
constexpr double kBoxSlack = 1e-6;

}  // namespace

// ---------------------------------------------------------------------------------------------
// MultiresVolume

Result<MultiresVolume> MultiresVolume::make(const std::array<int64_t, 3>& dims, const std::array<double, 3>& origin,
                                            const std::array<double, 3>& spacing, int block_size,
                                            std::vector<FieldMapping> fields) {
  for (int a = 0; a < 3; ++a)
    if (dims[a] < 1 || dims[a] > formats::kMaxVoxels)
      return Error{ErrorCode::bad_dims, "multiresolution volume: dimension " + std::to_string(a) + " is " +
                                            std::to_string(dims[a]) + ", expected 1.." + std::to_string(formats::kMaxVoxels)};
  if (dims[0] > formats::kMaxVoxels / dims[1] || dims[0] * dims[1] > formats::kMaxVoxels / dims[2])
    return Error{ErrorCode::bad_dims, "multiresolution volume: voxel count exceeds kMaxVoxels"};
  for (int a = 0; a < 3; ++a) {
    if (!std::isfinite(origin[a])) return Error{ErrorCode::bad_argument, "multiresolution volume: origin not finite"};
    if (!(std::isfinite(spacing[a]) && spacing[a] > 0))
      return Error{ErrorCode::bad_argument, "multiresolution volume: spacing along axis " + std::to_string(a) + " must be finite and > 0"};
  }
  if (!is_pow2(block_size) || block_size > 64)
    return Error{ErrorCode::bad_argument, "multiresolution volume: block size " + std::to_string(block_size) + ", expected a power of two in 1..64"};
  if (fields.empty() || fields.size() > static_cast<size_t>(kMaxRenderFields))
    return Error{ErrorCode::bad_argument, "multiresolution volume: " + std::to_string(fields.size()) + " fields, expected 1.." +
                                              std::to_string(kMaxRenderFields)};
  for (size_t f = 0; f < fields.size(); ++f) {
    const auto& m = fields[f];
    if (!(std::isfinite(m.lo) && std::isfinite(m.hi) && m.lo <= m.hi) || m.bits < 1 || m.bits > 16)
      return Error{ErrorCode::bad_argument, "multiresolution volume: field " + std::to_string(f) +
                                                " mapping needs finite lo <= hi and bits in 1..16"};
  }
  MultiresVolume v;
  v.dims_ = dims;
  v.origin_ = origin;
  v.spacing_ = spacing;
  v.block_size_ = block_size;
  for (int a = 0; a < 3; ++a) v.block_grid_[a] = (dims[a] + block_size - 1) / block_size;
  const int64_t nb = v.block_grid_[0] * v.block_grid_[1] * v.block_grid_[2];  // ≤ kMaxVoxels: no overflow
  if (nb > kMaxRenderBlocks)
    return Error{ErrorCode::too_large, "multiresolution volume: " + std::to_string(nb) + " blocks, at most " +
                                           std::to_string(kMaxRenderBlocks) + " are supported"};
  v.fields_ = std::move(fields);
  v.levels_.assign(static_cast<size_t>(nb), 0);
  v.samples_.resize(static_cast<size_t>(nb) * v.fields_.size());
  return v;
}

std::array<double, 3> MultiresVolume::box_upper() const {
  Vec3 u;
  for (int a = 0; a < 3; ++a) u[a] = origin_[a] + static_cast<double>(dims_[a] - 1) * spacing_[a];
  return u;
}

Status MultiresVolume::set_block(int64_t block, int level, std::span<const std::span<const uint16_t>> samples) {
  if (block < 0 || block >= block_count())
    return Error{ErrorCode::bad_argument, "set_block: block " + std::to_string(block) + " outside 0.." + std::to_string(block_count() - 1)};
  const size_t nf = fields_.size(), nb = static_cast<size_t>(block_count()), b = static_cast<size_t>(block);
  if (level == 0) {
    levels_[b] = 0;
    for (size_t f = 0; f < nf; ++f) std::vector<uint16_t>().swap(samples_[f * nb + b]);
    return {};
  }
  if (level < 0 || level > block_size_ || !is_pow2(level))
    return Error{ErrorCode::bad_argument, "set_block: block " + std::to_string(block) + " level " + std::to_string(level) +
                                              ", expected 0 or a power of two up to " + std::to_string(block_size_)};
  if (samples.size() != nf)
    return Error{ErrorCode::bad_argument, "set_block: " + std::to_string(samples.size()) + " sample arrays for " +
                                              std::to_string(nf) + " fields"};
  const size_t count = static_cast<size_t>(level) * static_cast<size_t>(level) * static_cast<size_t>(level);
  for (size_t f = 0; f < nf; ++f) {
    if (samples[f].size() != count)
      return Error{ErrorCode::bad_argument, "set_block: field " + std::to_string(f) + " has " + std::to_string(samples[f].size()) +
                                                " samples, level " + std::to_string(level) + " needs " + std::to_string(count)};
    const uint32_t max_code = (1u << fields_[f].bits) - 1u;
    for (size_t i = 0; i < count; ++i)
      if (samples[f][i] > max_code)
        return Error{ErrorCode::bad_argument, "set_block: field " + std::to_string(f) + " sample " + std::to_string(i) + " is " +
                                                  std::to_string(samples[f][i]) + ", above " + std::to_string(max_code)};
  }
  for (size_t f = 0; f < nf; ++f) samples_[f * nb + b].assign(samples[f].begin(), samples[f].end());
  levels_[b] = static_cast<uint8_t>(level);
  return {};
}

Status MultiresVolume::set_block_from_full(int64_t block, int level, std::span<const uint16_t* const> full) {
  if (block < 0 || block >= block_count())
    return Error{ErrorCode::bad_argument, "set_block_from_full: block " + std::to_string(block) + " out of range"};
  if (level == 0) return set_block(block, 0, {});
  if (level < 0 || level > block_size_ || !is_pow2(level))
    return Error{ErrorCode::bad_argument, "set_block_from_full: level " + std::to_string(level) + " is not a power of two up to B"};
  if (full.size() != fields_.size())
    return Error{ErrorCode::bad_argument, "set_block_from_full: " + std::to_string(full.size()) + " volumes for " +
                                              std::to_string(fields_.size()) + " fields"};
  const int64_t bx = block % block_grid_[0], by = (block / block_grid_[0]) % block_grid_[1], bz = block / (block_grid_[0] * block_grid_[1]);
  const int64_t s = block_size_ / level;
  std::vector<std::vector<uint16_t>> out(full.size(), std::vector<uint16_t>(static_cast<size_t>(level) * level * level));
  if (level == 1) {
    // The block mean as preprocess::block_stats stores it: over the voxels inside the grid,
    // rounded half up (what load_multires_volume reads from BlockStats).
    const int64_t x0 = bx * block_size_, y0 = by * block_size_, z0 = bz * block_size_;
    const int64_t x1 = std::min(x0 + block_size_, dims_[0]), y1 = std::min(y0 + block_size_, dims_[1]),
                  z1 = std::min(z0 + block_size_, dims_[2]);
    const uint64_t n = static_cast<uint64_t>((x1 - x0) * (y1 - y0) * (z1 - z0));
    for (size_t f = 0; f < full.size(); ++f) {
      uint64_t sum = 0;
      for (int64_t z = z0; z < z1; ++z)
        for (int64_t y = y0; y < y1; ++y)
          for (int64_t x = x0; x < x1; ++x) sum += full[f][static_cast<size_t>(x + dims_[0] * (y + dims_[1] * z))];
      out[f][0] = static_cast<uint16_t>((sum + n / 2) / n);
    }
    std::vector<std::span<const uint16_t>> spans(out.begin(), out.end());
    return set_block(block, level, spans);
  }
  for (int k = 0; k < level; ++k)
    for (int j = 0; j < level; ++j)
      for (int i = 0; i < level; ++i) {
        const int64_t x = std::min(bx * block_size_ + i * s, dims_[0] - 1);
        const int64_t y = std::min(by * block_size_ + j * s, dims_[1] - 1);
        const int64_t z = std::min(bz * block_size_ + k * s, dims_[2] - 1);
        const size_t src = static_cast<size_t>(x + dims_[0] * (y + dims_[1] * z));
        for (size_t f = 0; f < full.size(); ++f)
          out[f][static_cast<size_t>(i + level * (j + level * k))] = full[f][src];
      }
  std::vector<std::span<const uint16_t>> spans(out.begin(), out.end());
  return set_block(block, level, spans);
}

double MultiresVolume::code_to_value(int field, double code) const {
  const auto& m = fields_[static_cast<size_t>(field)];
  return m.lo + (m.hi - m.lo) * (code / static_cast<double>((1u << m.bits) - 1u));
}

double MultiresVolume::block_value(int64_t block, int field, const std::array<double, 3>& v,
                                   const std::array<int64_t, 3>& bc) const {
  const int level = levels_[static_cast<size_t>(block)];
  const uint16_t* d = samples_[static_cast<size_t>(field) * static_cast<size_t>(block_count()) + static_cast<size_t>(block)].data();
  if (level == 1) return d[0];
  const double s = static_cast<double>(block_size_ / level);
  int i0[3];
  double fr[3];
  for (int a = 0; a < 3; ++a) {
    // Clamped to the block's own sample extent [0, λ − 1] (in sample units).
    const double u = std::clamp((v[a] - static_cast<double>(bc[a] * block_size_)) / s, 0.0, static_cast<double>(level - 1));
    i0[a] = std::min(static_cast<int>(u), level - 2);
    fr[a] = u - i0[a];
  }
  const auto at = [&](int i, int j, int k) {
    return static_cast<double>(d[static_cast<size_t>((i0[0] + i) + level * ((i0[1] + j) + level * (i0[2] + k)))]);
  };
  const double c00 = at(0, 0, 0) + fr[0] * (at(1, 0, 0) - at(0, 0, 0));
  const double c10 = at(0, 1, 0) + fr[0] * (at(1, 1, 0) - at(0, 1, 0));
  const double c01 = at(0, 0, 1) + fr[0] * (at(1, 0, 1) - at(0, 0, 1));
  const double c11 = at(0, 1, 1) + fr[0] * (at(1, 1, 1) - at(0, 1, 1));
  const double c0 = c00 + fr[1] * (c10 - c00), c1 = c01 + fr[1] * (c11 - c01);
  return c0 + fr[2] * (c1 - c0);
}

FieldSample MultiresVolume::sample(const std::array<double, 3>& p, SampleMode mode, unsigned fields) const {
  FieldSample out;
  if (!finite3(p) || levels_.empty()) return out;
  Vec3 v;
  std::array<int64_t, 3> c;
  const int64_t B = block_size_;
  for (int a = 0; a < 3; ++a) {
    const double hi = static_cast<double>(dims_[a] - 1);
    v[a] = (p[a] - origin_[a]) / spacing_[a];
    if (!(v[a] >= -kBoxSlack && v[a] <= hi + kBoxSlack)) return out;
    v[a] = std::clamp(v[a], 0.0, hi);
    c[a] = std::min(static_cast<int64_t>(v[a]) / B, block_grid_[a] - 1);
  }
  const auto index = [&](int64_t x, int64_t y, int64_t z) { return x + block_grid_[0] * (y + block_grid_[1] * z); };
  const int64_t b0 = index(c[0], c[1], c[2]);
  const int l0 = levels_[static_cast<size_t>(b0)];
  if (l0 == 0) return out;
  out.valid = true;
  const int nf = field_count();
  const double s0 = static_cast<double>(B / l0);

  // Per axis: is the point in the gap between the containing block's last sample plane and its
  // upper face? If not along any axis, the block's own trilinear value is exact (fast path).
  bool gap = false;
  if (mode == SampleMode::interblock)
    for (int a = 0; a < 3; ++a) gap |= v[a] > static_cast<double>((c[a] + 1) * B) - s0;
  if (!gap) {
    for (int f = 0; f < nf; ++f)
      if (fields & (1u << f)) out.value[static_cast<size_t>(f)] = code_to_value(f, block_value(b0, f, v, c));
    return out;
  }

  // Interblock: the 2×2×2 neighbourhood c + {0,1}³, k = bit0 (x) | bit1 (y) | bit2 (z).
  std::array<int64_t, 8> blk{};
  std::array<std::array<int64_t, 3>, 8> bcs{};
  std::array<bool, 8> present{};
  std::array<double, 8> sp{};
  for (int k = 0; k < 8; ++k) {
    std::array<int64_t, 3> bc{c[0] + (k & 1), c[1] + ((k >> 1) & 1), c[2] + ((k >> 2) & 1)};
    bcs[static_cast<size_t>(k)] = bc;
    const bool inside = bc[0] < block_grid_[0] && bc[1] < block_grid_[1] && bc[2] < block_grid_[2];
    blk[static_cast<size_t>(k)] = inside ? index(bc[0], bc[1], bc[2]) : -1;
    const int l = inside ? levels_[static_cast<size_t>(blk[static_cast<size_t>(k)])] : 0;
    present[static_cast<size_t>(k)] = l > 0;
    sp[static_cast<size_t>(k)] = l > 0 ? static_cast<double>(B / l) : s0;
  }
  // Edge weight along axis a from lower block k: a ramp over the lower block's gap, 0 at its last
  // sample plane, 1 on the face where the upper block's first sample plane lies.
  const auto edge = [&](int k, int a) {
    const double s = sp[static_cast<size_t>(k)];
    return std::clamp((v[a] - (static_cast<double>((c[a] + 1) * B) - s)) / s, 0.0, 1.0);
  };
  // Nested form: x within each row, the y weight of a layer interpolated between its two rows'
  // y edges by the lower row's x weight, the z weight interpolated between the four z edges by
  // the lower layer's weights. A point inside the containing block's sample extent then gets
  // exactly that block's value, and on every face both neighbourhoods agree (continuity).
  std::array<double, 8> w{};
  const double ex[4] = {edge(0, 0), edge(2, 0), edge(4, 0), edge(6, 0)};  // rows (y, z) = 00, 10, 01, 11
  const double ey_lo = (1 - ex[0]) * edge(0, 1) + ex[0] * edge(1, 1);
  const double ey_hi = (1 - ex[2]) * edge(4, 1) + ex[2] * edge(5, 1);
  w[0] = (1 - ex[0]) * (1 - ey_lo);
  w[1] = ex[0] * (1 - ey_lo);
  w[2] = (1 - ex[1]) * ey_lo;
  w[3] = ex[1] * ey_lo;
  const double ez = w[0] * edge(0, 2) + w[1] * edge(1, 2) + w[2] * edge(2, 2) + w[3] * edge(3, 2);
  for (int k = 0; k < 4; ++k) w[static_cast<size_t>(k)] *= 1 - ez;
  w[4] = (1 - ex[2]) * (1 - ey_hi) * ez;
  w[5] = ex[2] * (1 - ey_hi) * ez;
  w[6] = (1 - ex[3]) * ey_hi * ez;
  w[7] = ex[3] * ey_hi * ez;
  double sum = 0;
  for (int k = 0; k < 8; ++k) {
    if (!present[static_cast<size_t>(k)]) w[static_cast<size_t>(k)] = 0;
    sum += w[static_cast<size_t>(k)];
  }
  for (int f = 0; f < nf; ++f) {
    if (!(fields & (1u << f))) continue;
    double acc = 0;
    if (sum > 1e-12) {
      for (int k = 0; k < 8; ++k)
        if (w[static_cast<size_t>(k)] > 0)
          acc += w[static_cast<size_t>(k)] * block_value(blk[static_cast<size_t>(k)], f, v, bcs[static_cast<size_t>(k)]);
      acc /= sum;
    } else {
      acc = block_value(b0, f, v, c);  // all weight on unloaded neighbours: only at the face, by rounding
    }
    out.value[static_cast<size_t>(f)] = code_to_value(f, acc);
  }
  return out;
}

Result<uint16_t> level1_block_mean(const archive::ArchiveReader& reader, size_t node, int field, int64_t block) {
  const auto& l = reader.layout();
  if (node >= reader.nodes().size() || field < 0 || field >= l.fields || block < 0 || block >= l.block_count())
    return Error{ErrorCode::bad_argument, "level1_block_mean: no node " + std::to_string(node) + " field " + std::to_string(field) +
                                              " block " + std::to_string(block)};
  // The parent chain is checked as archive::reconstruct_block checks it (modes only, no payload),
  // so a block that cannot be reconstructed at other levels fails at level 1 too: the level
  // never decides whether a selection loads.
  if (auto chain = reader.block_chain(node, field, block); !chain) return chain.error();
  return reader.stats(node, field, block).mean;
}

Result<MultiresVolume> load_multires_volume(archive::ArchiveReader& reader, size_t node, const std::vector<int>& fields,
                                            const std::vector<FieldMapping>& mappings, const std::array<double, 3>& origin,
                                            const std::array<double, 3>& spacing, const LodSelection& lod,
                                            const std::vector<size_t>* block_nodes) {
  const auto& layout = reader.layout();
  if (node >= reader.nodes().size())
    return Error{ErrorCode::bad_argument, "load_multires_volume: node " + std::to_string(node) + " of " + std::to_string(reader.nodes().size())};
  if (fields.size() != mappings.size())
    return Error{ErrorCode::bad_argument, "load_multires_volume: one mapping per field is needed"};
  for (int f : fields)
    if (f < 0 || f >= layout.fields)
      return Error{ErrorCode::bad_argument, "load_multires_volume: archive has no field " + std::to_string(f)};
  auto made = MultiresVolume::make(layout.dims, origin, spacing, layout.block_size, mappings);
  if (!made) return made.error();
  MultiresVolume vol = std::move(made).value();
  if (static_cast<int64_t>(lod.level.size()) != vol.block_count())
    return Error{ErrorCode::bad_argument, "load_multires_volume: selection has " + std::to_string(lod.level.size()) + " blocks, archive " +
                                              std::to_string(vol.block_count())};
  const size_t nb = static_cast<size_t>(vol.block_count());
  if (block_nodes) {
    if (block_nodes->size() != fields.size() * nb)
      return Error{ErrorCode::bad_argument, "load_multires_volume: node table has " + std::to_string(block_nodes->size()) +
                                                " entries, expected " + std::to_string(fields.size() * nb) + " (fields x blocks)"};
    for (size_t n : *block_nodes)
      if (n >= reader.nodes().size())
        return Error{ErrorCode::bad_argument, "load_multires_volume: node table names node " + std::to_string(n) + " of " +
                                                  std::to_string(reader.nodes().size())};
  }
  const auto node_of = [&](size_t i, int64_t b) { return block_nodes ? (*block_nodes)[i * nb + static_cast<size_t>(b)] : node; };
  // The frame's reads in one pass over the file, all fields and TSP parents together, before
  // the blocks are reconstructed one by one (level-1 blocks read nothing).
  std::vector<archive::BlockRef> reads;
  for (int64_t b = 0; b < vol.block_count(); ++b)
    if (lod.level[static_cast<size_t>(b)] > 1)
      for (size_t i = 0; i < fields.size(); ++i) reads.push_back({node_of(i, b), fields[i], b, lod.level[static_cast<size_t>(b)]});
  TVZ_TRY(prefetch_blocks(reader, reads));
  std::vector<std::vector<uint16_t>> decoded(fields.size());
  std::vector<std::span<const uint16_t>> spans(fields.size());
  for (int64_t b = 0; b < vol.block_count(); ++b) {
    const int level = lod.level[static_cast<size_t>(b)];
    if (level == 0) continue;
    for (size_t i = 0; i < fields.size(); ++i) {
      if (level == 1) {
        auto mean = level1_block_mean(reader, node_of(i, b), fields[i], b);
        if (!mean) return mean.error();
        decoded[i].assign(1, *mean);
      } else {
        // Through the TSP parent chain (per-step archives: the block itself).
        auto rec = archive::reconstruct_block(reader, node_of(i, b), fields[i], b, level);
        if (!rec) return rec.error();
        decoded[i] = std::move(*rec);
      }
      spans[i] = decoded[i];
    }
    TVZ_TRY(vol.set_block(b, level, spans));
  }
  return vol;
}

// ---------------------------------------------------------------------------------------------
// Camera, intersection, compositing

Status validate_camera(const Camera& cam) {
  if (!finite3(cam.eye) || !finite3(cam.target) || !finite3(cam.up))
    return Error{ErrorCode::bad_argument, "camera: eye, target and up must be finite"};
  const glm::dvec3 f = to_glm(cam.target) - to_glm(cam.eye), up = to_glm(cam.up);
  if (!(glm::length(f) > 0)) return Error{ErrorCode::bad_argument, "camera: eye and target coincide"};
  if (!(glm::length(up) > 0) || glm::length(glm::cross(normalize_or_zero(f), normalize_or_zero(up))) < 1e-9)
    return Error{ErrorCode::bad_argument, "camera: up vector is zero or parallel to the view direction"};
  if (cam.projection == Projection::perspective && !(cam.fov_y_degrees > 0 && cam.fov_y_degrees < 180))
    return Error{ErrorCode::bad_argument, "camera: fov_y_degrees must lie in (0, 180)"};
  if (cam.projection == Projection::orthographic && !(std::isfinite(cam.ortho_height) && cam.ortho_height > 0))
    return Error{ErrorCode::bad_argument, "camera: ortho_height must be finite and > 0"};
  if (cam.width < 0 || cam.height < 0) return Error{ErrorCode::bad_argument, "camera: negative image size"};
  if (static_cast<int64_t>(cam.width) * cam.height > kMaxImagePixels)
    return Error{ErrorCode::too_large, "camera: " + std::to_string(cam.width) + "x" + std::to_string(cam.height) + " exceeds " +
                                           std::to_string(kMaxImagePixels) + " pixels"};
  return {};
}

Ray camera_ray(const Camera& cam, int x, int y) {
  // Right-handed view basis: r = f × up points right in the image, u = r × f up.
  const glm::dvec3 f = glm::normalize(to_glm(cam.target) - to_glm(cam.eye));
  const glm::dvec3 r = glm::normalize(glm::cross(f, to_glm(cam.up)));
  const glm::dvec3 u = glm::cross(r, f);
  const double aspect = cam.height > 0 ? static_cast<double>(cam.width) / cam.height : 1.0;
  const double px = (2.0 * (x + 0.5) / std::max(1, cam.width) - 1.0) * aspect;
  const double py = 1.0 - 2.0 * (y + 0.5) / std::max(1, cam.height);
  Ray ray;
  if (cam.projection == Projection::perspective) {
    const double half = std::tan(cam.fov_y_degrees * (std::numbers::pi / 360.0));
    ray.origin = cam.eye;
    ray.dir = to_array(glm::normalize(f + (r * (px * half) + u * (py * half))));
  } else {
    const double half = 0.5 * cam.ortho_height;
    ray.origin = to_array(to_glm(cam.eye) + (r * (px * half) + u * (py * half)));
    ray.dir = to_array(f);
  }
  return ray;
}

BoxHit intersect_box(const Ray& ray, const std::array<double, 3>& lo, const std::array<double, 3>& hi) {
  double t0 = 0, t1 = std::numeric_limits<double>::infinity();
  for (int a = 0; a < 3; ++a) {
    const double o = ray.origin[a], d = ray.dir[a];
    if (!std::isfinite(o) || std::isnan(d)) return {};
    if (d == 0) {
      // Parallel to the slab: 0·inf would give NaN, so decide by the origin alone.
      if (o < lo[a] || o > hi[a]) return {};
      continue;
    }
    // Dividing (not multiplying by 1/d) keeps (face − o) = 0 at 0 even for subnormal d.
    double ta = (lo[a] - o) / d, tb = (hi[a] - o) / d;
    if (ta > tb) std::swap(ta, tb);
    t0 = std::max(t0, ta);
    t1 = std::min(t1, tb);
    if (t0 > t1) return {};
  }
  if (!std::isfinite(t1)) return {};  // zero direction: no ray
  return {true, t0, t1};
}

double opacity_correction(double alpha, double ratio) {
  if (!(alpha > 0) || !(ratio > 0)) return 0;
  if (alpha >= 1) return 1;
  if (ratio == 1) return alpha;
  return -std::expm1(ratio * std::log1p(-alpha));
}

void composite_front_to_back(std::array<double, 4>& dst, const std::array<double, 4>& src) {
  const double t = 1.0 - dst[3];
  for (int c = 0; c < 4; ++c) dst[static_cast<size_t>(c)] += t * src[static_cast<size_t>(c)];
}

// ---------------------------------------------------------------------------------------------
// Rendering

namespace {

struct Counters {
  int64_t rays_hit = 0, samples = 0, field_samples = 0, gradients = 0, skipped = 0, terminated = 0;
};

struct Renderer {
  const MultiresVolume& vol;
  const RenderScene& scene;
  const RenderOptions& opt;
  double step = 0, unit = 0;
  int active[kMaxRenderFields] = {0, 0};
  double weight[kMaxRenderFields] = {0, 0};
  int active_count = 0;
  unsigned mask = 0;
  glm::dvec3 light{0, 0, 0};
  bool headlight = true;

  // Gradient of field f at p by central differences of the sampling function, one voxel apart;
  // one-sided where a neighbour has no value (box faces, unloaded blocks).
  glm::dvec3 gradient(const Vec3& p, int f, double centre) const {
    glm::dvec3 g{0, 0, 0};
    for (int a = 0; a < 3; ++a) {
      const double h = vol.spacing()[a];
      Vec3 pp = p, pm = p;
      pp[a] += h;
      pm[a] -= h;
      const FieldSample sp = vol.sample(pp, opt.mode, 1u << f), sm = vol.sample(pm, opt.mode, 1u << f);
      const double vp = sp.valid ? sp.value[static_cast<size_t>(f)] : centre;
      const double vm = sm.valid ? sm.value[static_cast<size_t>(f)] : centre;
      const double span = (sp.valid ? h : 0) + (sm.valid ? h : 0);
      g[a] = span > 0 ? (vp - vm) / span : 0;
    }
    return g;
  }

  // Shaded colour of one field's classified sample.
  std::array<double, 3> shade(const std::array<float, 4>& rgba, const Vec3& p, int f, double value, const glm::dvec3& view,
                              Counters& cnt) const {
    std::array<double, 3> c{rgba[0], rgba[1], rgba[2]};
    const Lighting& L = scene.lighting;
    if (!L.enabled) return c;
    ++cnt.gradients;
    const glm::dvec3 g = gradient(p, f, value);
    const double gn = glm::length(g);
    const glm::dvec3 l = headlight ? view : light;
    double diffuse = 1, spec = 0;  // no gradient (homogeneous region): lit as if facing the light
    if (gn > 0 && std::isfinite(gn)) {
      const glm::dvec3 n = g * (1.0 / gn);
      diffuse = std::abs(glm::dot(n, l));  // two-sided: iso-surfaces are lit from either side
      if (L.specular > 0) spec = std::pow(std::abs(glm::dot(n, normalize_or_zero(l + view))), L.shininess);
    }
    for (auto& x : c) x = std::clamp(x * (L.ambient + L.diffuse * diffuse) + L.specular * spec, 0.0, 1.0);
    return c;
  }

  std::array<double, 4> cast(const Ray& ray, Counters& cnt) const {
    std::array<double, 4> acc{0, 0, 0, 0};
    const BoxHit hit = intersect_box(ray, vol.box_lower(), vol.box_upper());
    if (!hit.hit) return acc;
    ++cnt.rays_hit;
    if (active_count == 0) return acc;
    const auto& org = vol.origin();
    const auto& spc = vol.spacing();
    const auto& nb = vol.block_grid();
    const int64_t B = vol.block_size();
    const glm::dvec3 origin = to_glm(ray.origin), dir = to_glm(ray.dir);
    // The ray in voxel units.
    const glm::dvec3 ov = (origin - to_glm(org)) / to_glm(spc), dv = dir / to_glm(spc);
    const glm::dvec3 view = -dir;
    std::array<int64_t, 3> c;
    for (int a = 0; a < 3; ++a) {
      const double v = std::clamp(ov[a] + hit.t_near * dv[a], 0.0, static_cast<double>(vol.dims()[a] - 1));
      c[a] = std::min(static_cast<int64_t>(v) / B, nb[a] - 1);
    }
    double t = hit.t_near;
    // Block-by-block traversal (3D DDA over the block grid): every crossing moves one axis one
    // block, so the loop is bounded by the block grid's extent.
    const int64_t max_iter = nb[0] + nb[1] + nb[2] + 4;
    for (int64_t it = 0; it < max_iter; ++it) {
      double tn[3];
      for (int a = 0; a < 3; ++a) {
        if (dv[a] > 0) tn[a] = (static_cast<double>((c[a] + 1) * B) - ov[a]) / dv[a];
        else if (dv[a] < 0) tn[a] = (static_cast<double>(c[a] * B) - ov[a]) / dv[a];
        else tn[a] = std::numeric_limits<double>::infinity();
      }
      const double tmin = std::min({tn[0], tn[1], tn[2]});
      const double t1 = std::clamp(tmin, t, hit.t_far);
      const double len = t1 - t;
      if (len > 0) {
        const int level = vol.level(c[0], c[1], c[2]);
        if (level == 0) {
          ++cnt.skipped;
        } else {
          const double h = opt.adaptive_step ? step * static_cast<double>(B / level) : step;
          const int64_t n = std::max<int64_t>(1, static_cast<int64_t>(std::ceil(len / h * (1 - 1e-12))));
          const double ds = len / static_cast<double>(n), ratio = ds / unit;
          for (int64_t i = 0; i < n; ++i) {
            const double tm = t + (static_cast<double>(i) + 0.5) * ds;
            const Vec3 p = to_array(origin + dir * tm);
            ++cnt.samples;
            const FieldSample s = vol.sample(p, opt.mode, mask);
            if (!s.valid) continue;
            cnt.field_samples += active_count;
            double premult[3] = {0, 0, 0}, alpha = 0;
            for (int j = 0; j < active_count; ++j) {
              const int f = active[j];
              const double value = s.value[static_cast<size_t>(f)];
              const auto rgba = (*scene.tf[static_cast<size_t>(f)])(value);
              if (!(rgba[3] > 0)) continue;
              const auto col = shade(rgba, p, f, value, view, cnt);
              const double wa = weight[j] * rgba[3];
              for (int k = 0; k < 3; ++k) premult[k] += wa * col[static_cast<size_t>(k)];
              alpha += wa;
            }
            if (!(alpha > 0)) continue;
            const double a1 = opacity_correction(alpha, ratio);
            const double k = a1 / alpha;
            composite_front_to_back(acc, {premult[0] * k, premult[1] * k, premult[2] * k, a1});
            if (acc[3] >= opt.termination) {
              ++cnt.terminated;
              return acc;
            }
          }
        }
      }
      if (t1 >= hit.t_far) break;
      for (int a = 0; a < 3; ++a)
        if (tn[a] == tmin) c[a] += dv[a] > 0 ? 1 : -1;
      if (c[0] < 0 || c[1] < 0 || c[2] < 0 || c[0] >= nb[0] || c[1] >= nb[1] || c[2] >= nb[2]) break;
      t = t1;
    }
    return acc;
  }
};

}  // namespace

Result<formats::ImageRGBA> raycast(const MultiresVolume& volume, const Camera& camera, const RenderScene& scene,
                                  const RenderOptions& options, RenderStats* stats) {
  const auto start = std::chrono::steady_clock::now();
  TVZ_TRY(validate_camera(camera));
  if (!(scene.weight >= 0 && scene.weight <= 1)) return Error{ErrorCode::bad_argument, "raycast: field weight must lie in [0, 1]"};
  const double min_spacing = std::min({volume.spacing()[0], volume.spacing()[1], volume.spacing()[2]});
  Renderer r{volume, scene, options};
  r.step = options.step == 0 ? 0.5 * min_spacing : options.step;
  r.unit = options.opacity_unit == 0 ? min_spacing : options.opacity_unit;
  // A lower bound on the step keeps the sample count of a ray bounded.
  if (!(std::isfinite(r.step) && r.step >= 1e-4 * min_spacing))
    return Error{ErrorCode::bad_argument, "raycast: step must be finite and at least 1e-4 of the voxel spacing"};
  if (!(std::isfinite(r.unit) && r.unit > 0)) return Error{ErrorCode::bad_argument, "raycast: opacity_unit must be finite and > 0"};
  if (!(options.termination > 0) || std::isnan(options.termination))
    return Error{ErrorCode::bad_argument, "raycast: termination must be > 0"};
  const Lighting& L = scene.lighting;
  if (L.enabled) {
    if (!(std::isfinite(L.ambient) && std::isfinite(L.diffuse) && std::isfinite(L.specular) && std::isfinite(L.shininess) &&
          L.ambient >= 0 && L.diffuse >= 0 && L.specular >= 0 && L.shininess >= 0) ||
        !finite3(L.direction))
      return Error{ErrorCode::bad_argument, "raycast: lighting coefficients must be finite and >= 0"};
    r.headlight = glm::length(to_glm(L.direction)) == 0;
    r.light = normalize_or_zero(to_glm(L.direction));
  }
  for (int f = 0; f < kMaxRenderFields; ++f) {
    const TransferFunction* tf = scene.tf[static_cast<size_t>(f)];
    if (!tf) continue;
    if (f >= volume.field_count())
      return Error{ErrorCode::bad_argument, "raycast: transfer function for field " + std::to_string(f) + " but the volume has " +
                                                std::to_string(volume.field_count())};
    if (tf->points().empty()) return Error{ErrorCode::bad_argument, "raycast: transfer function of field " + std::to_string(f) + " is empty"};
    const auto& m = volume.mapping(f);
    if (tf->transparent_on(m.lo, m.hi)) continue;  // invisible everywhere: never sampled
    r.active[r.active_count++] = f;
    r.mask |= 1u << f;
  }
  if (r.active_count == 1) r.weight[0] = 1;
  if (r.active_count == 2) {
    r.weight[0] = r.active[0] == 0 ? scene.weight : 1 - scene.weight;
    r.weight[1] = 1 - r.weight[0];
  }

  formats::ImageRGBA img;
  img.width = camera.width;
  img.height = camera.height;
  img.pixels.assign(static_cast<size_t>(camera.width) * static_cast<size_t>(camera.height) * 4, 0.0f);
  std::atomic<int64_t> rays_hit{0}, samples{0}, field_samples{0}, gradients{0}, skipped{0}, terminated{0};
  if (camera.width > 0 && camera.height > 0) {
    parallel_for(camera.height, 1, [&](int64_t y0, int64_t y1) {
      Counters cnt;
      for (int64_t y = y0; y < y1; ++y)
        for (int x = 0; x < camera.width; ++x) {
          const auto px = r.cast(camera_ray(camera, x, static_cast<int>(y)), cnt);
          float* out = &img.pixels[(static_cast<size_t>(y) * static_cast<size_t>(camera.width) + static_cast<size_t>(x)) * 4];
          for (int c = 0; c < 4; ++c) out[c] = static_cast<float>(px[static_cast<size_t>(c)]);
        }
      rays_hit += cnt.rays_hit;
      samples += cnt.samples;
      field_samples += cnt.field_samples;
      gradients += cnt.gradients;
      skipped += cnt.skipped;
      terminated += cnt.terminated;
    });
  }
  if (stats) {
    stats->rays = static_cast<int64_t>(camera.width) * camera.height;
    stats->rays_hit = rays_hit;
    stats->samples = samples;
    stats->field_samples = field_samples;
    stats->gradient_evaluations = gradients;
    stats->blocks_skipped = skipped;
    stats->rays_terminated = terminated;
    stats->wall_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  }
  return img;
}

}  // namespace tvz::render
