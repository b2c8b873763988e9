#pragma once
// Internal to codec/: the parts of the bitstream (codec/README.md) that the encoder and the
// decoder must compute identically — the sample order of each level, the integer predictor and
// the dequantization. The GLSL decoder mirrors exactly these functions.
#include <algorithm>
#include <cstddef>
#include <cstdint>

namespace tvz::codec::detail {

// Block header byte 0: bits 0-1 = log2(B) − 3, bit 2 = an extent field follows (edge block),
// bits 3-7 = stream version. Version 1: coarse levels are point samples. Version 2 (newest, what
// kStreamVersion names): the same point levels plus, per coarse level, a correction that turns
// them into cell means (codec/README.md, "Averaged coarse levels"). Decoders read both.
inline constexpr int kMinStreamVersion = 1;
inline constexpr int kStreamVersion = 2;
inline constexpr uint8_t kTagExtentFlag = 4;
// Residual codes are Rice-coded in groups of this many consecutive codes of one level.
inline constexpr int kGroupSize = 64;
// Each group starts with a 5-bit parameter h:
//   0            every code of the group is zero
//   1 + k        Rice parameter k (0 ≤ k ≤ kMaxRiceK) for every code
//   19 + k       quad mode, k ≤ kMaxQuadK: one flag bit per 4 consecutive codes (0: all four are
//                zero and are not stored), the codes of flagged quads Rice-coded with k.
//                Pays where most codes are zero (coarse tolerances, padding, flat regions)
//   22 .. 31     invalid
inline constexpr int kGroupHeaderBits = 5;
inline constexpr int kMaxRiceK = 17;
inline constexpr int kQuadBase = kMaxRiceK + 2;
inline constexpr int kMaxQuadK = 2;
inline constexpr int kQuad = 4;
// Largest zig-zag code a valid stream holds: |residual code| ≤ 65535 (tolerance 0).
inline constexpr uint32_t kMaxZigzag = 131070;

inline int log2_exact(int v) {
  int l = 0;
  while ((1 << l) < v) ++l;
  return l;
}

inline uint32_t zigzag(int32_t v) { return (static_cast<uint32_t>(v) << 1) ^ static_cast<uint32_t>(v >> 31); }
inline int32_t unzigzag(uint32_t u) { return static_cast<int32_t>(u >> 1) ^ -static_cast<int32_t>(u & 1); }

// Number of residual codes of level L (L ≥ 2): the samples it adds to level L/2.
inline int level_new_samples(int level) { return level * level * level - (level / 2) * (level / 2) * (level / 2); }

inline int32_t clamp16(int32_t v) { return std::clamp(v, int32_t{0}, int32_t{65535}); }

// Prediction of the sample at position `pos` along one axis of a grid of extent `e` (grid
// units), from the samples at
// pos ± u and pos ± 3u, which are known (multiples of 2u). `p` points at the sample, `d` is the
// element step of u along the axis. Interior: cubic (−1, 9, 9, −1)/16; one side short: quadratic
// through the three that exist; right neighbour outside the block: linear extrapolation from the two
// on the left, or a copy when only one exists. Integer only; `>>` of a negative int is floor
// division (C++20 and GLSL agree).
inline int32_t predict(const uint16_t* p, ptrdiff_t d, int pos, int u, int e) {
  const int32_t b = p[-d];
  const bool has_a = pos - 3 * u >= 0;
  if (pos + u < e) {
    const int32_t c = p[d];
    const bool has_d = pos + 3 * u < e;
    if (has_a && has_d) return clamp16((9 * (b + c) - p[-3 * d] - p[3 * d] + 8) >> 4);
    if (has_a) return clamp16((6 * b + 3 * c - p[-3 * d] + 4) >> 3);
    if (has_d) return clamp16((3 * b + 6 * c - p[3 * d] + 4) >> 3);
    return (b + c + 1) >> 1;
  }
  if (has_a) return clamp16((3 * b - p[-3 * d] + 1) >> 1);
  return b;
}

// Last coded position per axis at one level, in grid units (a multiple of that level's u). An
// interior block codes every position (last = n − u). An edge block padded by clamping beyond
// voxel e − 1 codes, per axis, only up to the first level position at or beyond e − 1: every
// later position holds the same original value, so it is set as a copy (fill_padding) and costs
// nothing.
struct LevelLast {
  int last[3];
};

// `extent` in voxels of a block of edge `block_size`, `level` L, for a grid of edge n (the
// level the caller decodes into, n = block_size / st).
inline LevelLast level_last(const int extent[3], int block_size, int level, int n) {
  const int u = block_size / level;  // voxels between level-L samples
  const int st = block_size / n;     // voxels per grid unit
  LevelLast l;
  for (int a = 0; a < 3; ++a) {
    const int first_beyond = (extent[a] - 1 + u - 1) / u * u;
    l.last[a] = std::min(first_beyond, block_size - u) / st;
  }
  return l;
}

// Visits the coded new samples of level L (L >= 2) of a block held in a grid of edge n >= L
// (level L's samples at multiples of u = n / L), in the canonical order of the stream: the x pass
// (x an odd multiple of u, y and z multiples of 2u), then the y pass (y odd, z multiple of 2u,
// any x), then the z pass (z odd, any x, y), each in raster order (z outer, x inner), skipping
// positions beyond `last`. Predictions use only samples up to `last` (those beyond are filled
// after the level, by fill_padding). Within a pass no sample depends on another, so a GPU may do a pass in
// parallel with a barrier between passes. Calls f(index, prediction) and expects it to store the
// decoded sample at v[index] before the next call that may read it.
template <class F>
inline void for_each_new_sample(uint16_t* v, int n, int level, const LevelLast& l, F&& f) {
  const int u = n / level;
  const int s = 2 * u;
  const ptrdiff_t sy = n;
  const ptrdiff_t sz = ptrdiff_t{n} * n;
  const int lx = l.last[0], ly = l.last[1], lz = l.last[2];
  for (int z = 0; z <= lz; z += s)
    for (int y = 0; y <= ly; y += s) {
      uint16_t* row = v + z * sz + y * sy;
      for (int x = u; x <= lx; x += s) f(row + x - v, predict(row + x, u, x, u, lx + 1));
    }
  for (int z = 0; z <= lz; z += s)
    for (int y = u; y <= ly; y += s) {
      uint16_t* row = v + z * sz + y * sy;
      for (int x = 0; x <= lx; x += u) f(row + x - v, predict(row + x, u * sy, y, u, ly + 1));
    }
  for (int z = u; z <= lz; z += s)
    for (int y = 0; y <= ly; y += u) {
      uint16_t* row = v + z * sz + y * sy;
      for (int x = 0; x <= lx; x += u) f(row + x - v, predict(row + x, u * sz, z, u, lz + 1));
    }
}

// Number of codes level L stores (what for_each_new_sample visits).
inline int level_code_count(int n, int level, const LevelLast& l) {
  const int u = n / level;
  int all[3], even[3], odd[3];
  for (int a = 0; a < 3; ++a) {
    all[a] = l.last[a] / u + 1;
    even[a] = l.last[a] / (2 * u) + 1;
    odd[a] = all[a] - even[a];
  }
  return odd[0] * even[1] * even[2] + all[0] * odd[1] * even[2] + all[0] * all[1] * odd[2];
}

// After level L: each new level-L sample beyond `last` becomes a copy of the level-L sample at its
// position clamped to `last` per axis (already decoded). Samples of coarser levels never change,
// so a coarse decode is always the same bits as those voxels of a finer one.
inline void fill_padding(uint16_t* v, int n, int level, const LevelLast& l) {
  const int u = n / level;
  if (l.last[0] == n - u && l.last[1] == n - u && l.last[2] == n - u) return;
  const int coarse_mask = 2 * u - 1;  // u is a power of two: "a multiple of 2u" is a mask test
  for (int z = 0; z < n; z += u)
    for (int y = 0; y < n; y += u) {
      // Inside the coded box in y and z, only x beyond last is padding: start there.
      const bool yz_inside = y <= l.last[1] && z <= l.last[2];
      const bool yz_coarse = ((y | z) & coarse_mask) == 0;
      const uint16_t* src = v + (static_cast<ptrdiff_t>(std::min(z, l.last[2])) * n + std::min(y, l.last[1])) * n;
      uint16_t* dst = v + (static_cast<ptrdiff_t>(z) * n + y) * n;
      for (int x = yz_inside ? l.last[0] + u : 0; x < n; x += u) {
        if (yz_coarse && (x & coarse_mask) == 0) continue;  // a coarser level's sample
        dst[x] = src[std::min(x, l.last[0])];
      }
    }
}

// Decoded sample from a prediction and a residual code: clamp(pred + code·(2q + 1)) to 16 bits.
// The clamp only ever moves a value towards the original (which lies in [0, 65535]), so the
// error bound q survives it.
inline uint16_t reconstruct(int32_t pred, int32_t code, int32_t step) {
  return static_cast<uint16_t>(clamp16(pred + code * step));
}

// Decoder fast path of for_each_new_sample + reconstruct: the same samples, predictions, codes
// and order, so the output is the same bits (tests/unit/test_codec_roundtrip.cpp compares the
// two on random blocks of every size, level and extent). Faster because the predictor case is
// decided once per row where it depends only on the row (y and z passes), and rows of
// contiguous samples (the finest level, u = 1, which holds 7/8 of all codes) are written through
// restrict pointers to rows that the row never reads, which compilers vectorize.
enum class PredictorCase : uint8_t { cubic, no_right_far, no_left_far, two, extrapolate, copy };

inline PredictorCase predictor_case(int pos, int u, int e) {
  const bool has_a = pos - 3 * u >= 0;
  if (pos + u < e) {
    const bool has_d = pos + 3 * u < e;
    if (has_a && has_d) return PredictorCase::cubic;
    if (has_a) return PredictorCase::no_right_far;
    if (has_d) return PredictorCase::no_left_far;
    return PredictorCase::two;
  }
  return has_a ? PredictorCase::extrapolate : PredictorCase::copy;
}

// predict() for a known case; a = p[−3d], b = p[−d], c = p[d], d3 = p[3d] (unused ones ignored).
template <PredictorCase K>
inline int32_t predict_case(int32_t a, int32_t b, int32_t c, int32_t d3) {
  if constexpr (K == PredictorCase::cubic) return clamp16((9 * (b + c) - a - d3 + 8) >> 4);
  if constexpr (K == PredictorCase::no_right_far) return clamp16((6 * b + 3 * c - a + 4) >> 3);
  if constexpr (K == PredictorCase::no_left_far) return clamp16((3 * b + 6 * c - d3 + 4) >> 3);
  if constexpr (K == PredictorCase::two) return (b + c + 1) >> 1;
  if constexpr (K == PredictorCase::extrapolate) return clamp16((3 * b - a + 1) >> 1);
  return b;
}

// One contiguous row of `count` samples predicted along another axis: the source rows (−3d, −d,
// +d, +3d) are other rows of the block, never the destination row.
template <PredictorCase K>
inline void reconstruct_row_contiguous(uint16_t* __restrict dst, const uint16_t* __restrict m3, const uint16_t* __restrict m1,
                                       const uint16_t* __restrict p1, const uint16_t* __restrict p3,
                                       const int32_t* __restrict codes, int count, int32_t step) {
  for (int i = 0; i < count; ++i) {
    int32_t a = 0, c = 0, d3 = 0;
    if constexpr (K == PredictorCase::cubic || K == PredictorCase::no_right_far || K == PredictorCase::extrapolate) a = m3[i];
    if constexpr (K != PredictorCase::extrapolate && K != PredictorCase::copy) c = p1[i];
    if constexpr (K == PredictorCase::cubic || K == PredictorCase::no_left_far) d3 = p3[i];
    dst[i] = static_cast<uint16_t>(clamp16(predict_case<K>(a, m1[i], c, d3) + codes[i] * step));
  }
}

// Same for a row at stride `stride` (> 1: coarse levels).
template <PredictorCase K>
inline void reconstruct_row_strided(uint16_t* p, ptrdiff_t stride, ptrdiff_t d, const int32_t* codes, int count, int32_t step) {
  for (int i = 0; i < count; ++i, p += stride) {
    int32_t a = 0, c = 0, d3 = 0;
    if constexpr (K == PredictorCase::cubic || K == PredictorCase::no_right_far || K == PredictorCase::extrapolate) a = p[-3 * d];
    if constexpr (K != PredictorCase::extrapolate && K != PredictorCase::copy) c = p[d];
    if constexpr (K == PredictorCase::cubic || K == PredictorCase::no_left_far) d3 = p[3 * d];
    *p = static_cast<uint16_t>(clamp16(predict_case<K>(a, p[-d], c, d3) + codes[i] * step));
  }
}

template <PredictorCase K>
inline void reconstruct_row(uint16_t* row, ptrdiff_t stride, ptrdiff_t d, const int32_t* codes, int count, int32_t step) {
  // Rows whose far neighbours would lie outside the block are never asked for them (the case
  // says which exist), so the pointers below are only formed for rows that exist.
  constexpr bool far_left = K == PredictorCase::cubic || K == PredictorCase::no_right_far || K == PredictorCase::extrapolate;
  constexpr bool near_right = K != PredictorCase::extrapolate && K != PredictorCase::copy;
  constexpr bool far_right = K == PredictorCase::cubic || K == PredictorCase::no_left_far;
  if (stride == 1) {
    reconstruct_row_contiguous<K>(row, far_left ? row - 3 * d : row, row - d, near_right ? row + d : row,
                                  far_right ? row + 3 * d : row, codes, count, step);
  } else {
    reconstruct_row_strided<K>(row, stride, d, codes, count, step);
  }
}

inline void reconstruct_row_case(PredictorCase k, uint16_t* row, ptrdiff_t stride, ptrdiff_t d, const int32_t* codes,
                                 int count, int32_t step) {
  switch (k) {
    case PredictorCase::cubic: return reconstruct_row<PredictorCase::cubic>(row, stride, d, codes, count, step);
    case PredictorCase::no_right_far: return reconstruct_row<PredictorCase::no_right_far>(row, stride, d, codes, count, step);
    case PredictorCase::no_left_far: return reconstruct_row<PredictorCase::no_left_far>(row, stride, d, codes, count, step);
    case PredictorCase::two: return reconstruct_row<PredictorCase::two>(row, stride, d, codes, count, step);
    case PredictorCase::extrapolate: return reconstruct_row<PredictorCase::extrapolate>(row, stride, d, codes, count, step);
    case PredictorCase::copy: return reconstruct_row<PredictorCase::copy>(row, stride, d, codes, count, step);
  }
}

// Reconstructs the coded new samples of level L into v (grid of edge n) from `codes` (as many as
// level_code_count), dequantizing with `step` = 2q + 1. Equal, bit for bit, to
//   for_each_new_sample(v, n, L, l, [&](ptrdiff_t at, int32_t pred) { v[at] = reconstruct(pred, *codes++, step); })
inline void reconstruct_level(uint16_t* v, int n, int level, const LevelLast& l, const int32_t* codes, int32_t step) {
  const int u = n / level;
  const int s = 2 * u;
  const ptrdiff_t sy = n;
  const ptrdiff_t sz = ptrdiff_t{n} * n;
  const int lx = l.last[0], ly = l.last[1], lz = l.last[2];
  // x pass: the case changes along the row (x is the predicted axis), so only the interior run
  // x in [3u, lx − 3u] is the cubic case; its two ends go through predict().
  // Cubic where x − 3u ≥ 0 and x + 3u ≤ lx: x from 3u up to the last odd multiple of u ≤ lx − 3u.
  const int cubic_end = lx - 3 * u;  // last x (inclusive) of the cubic run, if ≥ 3u
  for (int z = 0; z <= lz; z += s)
    for (int y = 0; y <= ly; y += s) {
      uint16_t* row = v + z * sz + y * sy;
      int x = u;
      for (; x <= lx && x < 3 * u; x += s) row[x] = reconstruct(predict(row + x, u, x, u, lx + 1), *codes++, step);
      for (; x <= cubic_end; x += s)
        row[x] = reconstruct(predict_case<PredictorCase::cubic>(row[x - 3 * u], row[x - u], row[x + u], row[x + 3 * u]),
                             *codes++, step);
      for (; x <= lx; x += s) row[x] = reconstruct(predict(row + x, u, x, u, lx + 1), *codes++, step);
    }
  const int row_count = lx / u + 1;  // samples per row in the y and z passes
  for (int z = 0; z <= lz; z += s)
    for (int y = u; y <= ly; y += s) {
      reconstruct_row_case(predictor_case(y, u, ly + 1), v + z * sz + y * sy, u, u * sy, codes, row_count, step);
      codes += row_count;
    }
  for (int z = u; z <= lz; z += s) {
    const PredictorCase k = predictor_case(z, u, lz + 1);
    for (int y = 0; y <= ly; y += u) {
      reconstruct_row_case(k, v + z * sz + y * sy, u, u * sz, codes, row_count, step);
      codes += row_count;
    }
  }
}

// ---- Version 2: averaged coarse levels.
//
// Level λ < B of a v2 block decodes to cell means: value (i, j, k) ≈ the mean of the s³ input
// voxels [i·s, i·s + s)³, s = B/λ. The decoder predicts each mean from the decoded level-λ point
// samples and adds a correction code dequantized with step 2·qc + 1 (qc: the block's coarse
// tolerance), so every coded mean is within qc of the encoder's cell mean (rounded to nearest).
// Corrections are never used as predictions, so finer levels are exactly those of version 1.

// Cell mean of the encoder's input rounded to nearest: (sum + s³/2) >> 3·log2(s).
inline uint16_t cell_mean(const uint16_t* v, int block_size, int s, int x0, int y0, int z0) {
  uint32_t sum = 0;
  for (int z = z0; z < z0 + s; ++z)
    for (int y = y0; y < y0 + s; ++y) {
      const uint16_t* row = v + (static_cast<ptrdiff_t>(z) * block_size + y) * block_size + x0;
      for (int x = 0; x < s; ++x) sum += row[x];
    }
  const int shift = 3 * log2_exact(s);
  return static_cast<uint16_t>(shift == 0 ? sum : (sum + (1u << (shift - 1))) >> shift);
}

// One axis of the mean predictor: the value at the cell centre i·s + (s − 1)/2 (t = (s − 1)/2s
// of the way to the next sample) from b = sample i and o = sample i + 1 (kind 1: linear
// interpolation, weights (s + 1, s − 1)/2s) or sample i − 1 (kind 2: linear extrapolation,
// (3s − 1, −(s − 1))/2s, the cell at the block's far edge); kind 0: b alone (one sample per
// axis). Not clamped: only the final mean is (each step at most doubles a magnitude, so the
// intermediates stay below 2^19 and their products with the weights below 2^25).
inline int32_t mean_axis(int32_t b, int32_t o, int kind, int s, int l) {
  if (kind == 1) return (b * (s + 1) + o * (s - 1) + s) >> (l + 1);
  if (kind == 2) return (b * (3 * s - 1) - o * (s - 1) + s) >> (l + 1);
  return b;
}

// Predicted cell mean of cell (x, y, z) of level n (s = B/n voxels per cell, n ≤ B/2) from the
// decoded point grid g (edge n, padding filled): per axis the neighbour i + 1 when it exists,
// else i − 1, else none (n = 1); reduced along x, then y, then z, each step rounded to nearest
// with floor shifts. Integer only (the GLSL decoder has the same function).
inline uint16_t predict_mean(const uint16_t* g, int n, int s, int x, int y, int z) {
  const int l = log2_exact(s);
  int kind[3], off[3];
  const int c[3] = {x, y, z};
  for (int a = 0; a < 3; ++a) {
    kind[a] = c[a] + 1 < n ? 1 : (c[a] > 0 ? 2 : 0);
    off[a] = kind[a] == 1 ? 1 : (kind[a] == 2 ? -1 : 0);
  }
  auto at = [&](int dx, int dy, int dz) -> int32_t {
    return g[(static_cast<ptrdiff_t>(z + dz) * n + (y + dy)) * n + (x + dx)];
  };
  int32_t yz[2][2];
  for (int j = 0; j < 2; ++j)
    for (int k = 0; k < 2; ++k) {
      const int dy = j * off[1], dz = k * off[2];
      yz[j][k] = mean_axis(at(0, dy, dz), at(off[0], dy, dz), kind[0], s, l);
    }
  const int32_t z0 = mean_axis(yz[0][0], yz[1][0], kind[1], s, l);
  const int32_t z1 = mean_axis(yz[0][1], yz[1][1], kind[1], s, l);
  return static_cast<uint16_t>(clamp16(mean_axis(z0, z1, kind[2], s, l)));
}

// Cells of level n whose mean is coded: the box of cells up to `last` per axis (level_last of
// level n on a grid of edge n, the same box as the coded point samples), in raster order.
// Cells beyond it (padding of an edge block) copy the cell at their position clamped to it.
inline int mean_code_count(const LevelLast& l) { return (l.last[0] + 1) * (l.last[1] + 1) * (l.last[2] + 1); }

// Turns the decoded point grid `points` of level n (n ≤ B/2, s = B/n) into cell means in `out`
// (n³ samples): prediction + codes[i]·step for the coded box, then the clamped copy beyond it.
inline void reconstruct_means(const uint16_t* points, int n, int s, const LevelLast& l, const int32_t* codes,
                              int32_t step, uint16_t* out) {
  for (int z = 0; z <= l.last[2]; ++z)
    for (int y = 0; y <= l.last[1]; ++y)
      for (int x = 0; x <= l.last[0]; ++x)
        out[(static_cast<ptrdiff_t>(z) * n + y) * n + x] = reconstruct(predict_mean(points, n, s, x, y, z), *codes++, step);
  if (l.last[0] == n - 1 && l.last[1] == n - 1 && l.last[2] == n - 1) return;
  for (int z = 0; z < n; ++z)
    for (int y = 0; y < n; ++y)
      for (int x = 0; x < n; ++x) {
        if (x <= l.last[0] && y <= l.last[1] && z <= l.last[2]) continue;
        const int cx = std::min(x, l.last[0]), cy = std::min(y, l.last[1]), cz = std::min(z, l.last[2]);
        out[(static_cast<ptrdiff_t>(z) * n + y) * n + x] = out[(static_cast<ptrdiff_t>(cz) * n + cy) * n + cx];
      }
}

}  // namespace tvz::codec::detail
