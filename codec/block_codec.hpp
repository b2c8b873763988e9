#pragma once
// Shared contract of the block codec: one B³ block of one field, 16-bit samples, coded
// independently and progressively (level 1 → 2 → 4 → ... → B). The bitstream is specified in
// codec/README.md; this header holds what both the encoder and the decoder need.
//
// "Level λ" of a version-1 block is the λ³ point samples at voxel positions (i·s, j·s, k·s),
// s = B/λ, 0 ≤ i, j, k < λ (no averaging). Decoding level λ gives those samples within the
// tolerance q the block was encoded with, bit-identical to the same voxels of a full decode.
// In version 2, a coarse level λ < B decodes to the means of the cells [i·s, i·s + s)³ instead,
// within the block's coarse tolerance; the full level is the same as in version 1.
#include <array>
#include <cstddef>
#include <cstdint>

#include "core/status.hpp"

namespace tvz::codec {

// Block edge lengths the format supports.
inline constexpr int kMinBlockSize = 8;
inline constexpr int kMaxBlockSize = 32;
// Levels 1, 2, 4, ..., 32 at most.
inline constexpr int kMaxLevels = 6;
// Tolerances above this are treated as this (any 16-bit block then fits in a few bits).
inline constexpr uint32_t kMaxTolerance = 65535;

// True for B = 8, 16 or 32.
bool is_valid_block_size(int block_size);

// Number of levels of a block of edge B: log2(B) + 1 (4, 5 or 6); 0 for an invalid B.
int level_count(int block_size);

// Position of `level` in the level list 1, 2, 4, ..., B (0 for level 1), or -1 when `level` is
// not a power of two between 1 and B, or B is invalid.
int level_index(int block_size, int level);

// Byte length of the stream prefix needed for each level: end[i] is the number of bytes from the
// start of the block that decode level 2^i (end[0] covers the block header and the level-1
// sample). Non-decreasing; end[count - 1] is the whole encoded block.
struct LevelOffsets {
  int count = 0;
  std::array<uint32_t, kMaxLevels> end{};
};

// Largest number of bytes encode_block can produce for one block of edge B in stream `version`
// (1 or 2), whatever the samples and tolerance (meshoptimizer's ...Bound habit); 0 for an
// invalid B or version.
size_t encode_bound(int block_size, int version = 1);

// Integer tolerance q (in 16-bit sample units) that guarantees |decoded − original| ≤ error in
// physical units, for samples quantized to `bits`-bit unorm over [lo, hi] by rounding to the
// nearest code: the quantization step is Δ = (hi − lo)/(2^bits − 1), rounding costs at most Δ/2
// and the codec at most q·Δ, so q is the largest integer with (q + ½)·Δ ≤ error
// (q = floor(error/Δ − ½), checked against rounding). A constant field (hi == lo) returns
// kMaxTolerance. Errors: bad_argument when error, lo or hi is not finite, error < 0, hi < lo,
// bits outside 1..16, or error < Δ/2 (the quantization alone already exceeds the bound).
Result<uint32_t> integer_tolerance(double error, double lo, double hi, int bits = 16);

// The physical bound that tolerance q guarantees under the same rule: (q + ½)·Δ; 0 when hi == lo.
double tolerance_error(uint32_t q, double lo, double hi, int bits = 16);

}  // namespace tvz::codec
