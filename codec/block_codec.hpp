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

// Sample widths the codec takes (codec/README.md, "Sample width"): 16 (the default, and every
// stream before widths existed) up to 24 bits. The width is not stored in a block; a container
// records it per field and passes it to the decoder, as it does the block size.
inline constexpr int kDefaultSampleBits = 16;
inline constexpr int kMaxSampleBits = 24;
bool is_valid_sample_bits(int sample_bits);

// Largest number of bytes encode_block can produce for one block of edge B in stream `version`
// (1 or 2) at `sample_bits`, whatever the samples and tolerance (meshoptimizer's ...Bound
// habit); 0 for an invalid B, version or width.
size_t encode_bound(int block_size, int version = 1, int sample_bits = kDefaultSampleBits);

// Largest code of the quantization grid of `bits`-bit samples: 2^bits − 1 up to 16 bits;
// 65535·2^(bits−16) above, so that a wide grid refines the 16-bit grid by exactly 2^(bits−16)
// (a wide code c and the 16-bit code (c + 2^(bits−17)) >> (bits − 16) stand for the same value
// within half a 16-bit step; the renderer's 16-bit atlas relies on it). 0 for bits outside 1..24.
uint32_t sample_levels(int bits);

// The 16-bit code a w-bit sample stands for: round(c / 2^(w−16)), at most 65535 (a decoded
// sample may exceed the grid's top code by up to q). w = 16: c itself.
inline uint16_t narrow_to_16(uint32_t c, int sample_bits) {
  if (sample_bits <= 16) return static_cast<uint16_t>(c);
  const uint32_t v = (c + (1u << (sample_bits - 17))) >> (sample_bits - 16);
  return static_cast<uint16_t>(v > 65535u ? 65535u : v);
}

// Integer tolerance q (in sample units) that guarantees |decoded − original| ≤ error in
// physical units, for samples quantized to `bits`-bit codes over [lo, hi] by rounding to the
// nearest code: the quantization step is Δ = (hi − lo)/sample_levels(bits), rounding costs at
// most Δ/2 and the codec at most q·Δ, so q is the largest integer with (q + ½)·Δ ≤ error
// (q = floor(error/Δ − ½), checked against rounding), at most max_tolerance(bits). A constant
// field (hi == lo) returns kMaxTolerance. Errors: bad_argument when error, lo or hi is not
// finite, error < 0, hi < lo, bits outside 1..24, or error < Δ/2 (the quantization alone
// already exceeds the bound).
Result<uint32_t> integer_tolerance(double error, double lo, double hi, int bits = 16);

// The physical bound that tolerance q guarantees under the same rule: (q + ½)·Δ; 0 when hi == lo.
double tolerance_error(uint32_t q, double lo, double hi, int bits = 16);

// Largest tolerance a block of `sample_bits`-bit samples stores: 2^w − 1 (kMaxTolerance at 16).
uint32_t max_tolerance(int sample_bits);

// The smallest sample width w in 16..24 whose grid over the full range [lo, hi] meets `error`
// (integer_tolerance(error, lo, hi, w) succeeds), so that no voxel needs clipping. Errors:
// bad_argument as integer_tolerance, and when even 24 bits are too coarse: the message names
// the smallest bound possible, tolerance_error(0, lo, hi, 24).
Result<int> choose_sample_bits(double error, double lo, double hi);

}  // namespace tvz::codec
