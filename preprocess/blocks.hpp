#pragma once
// Flat blocking (seed thesis §3.3): a quantized uniform volume cut into B³ blocks, edge blocks
// padded by clamping (repeating the last sample, which the codec codes almost for free) and
// flagged; per block min, max, mean and the simplified histogram, over the real voxels only.
#include <array>
#include <cstdint>
#include <vector>

#include "archive/archive.hpp"

namespace tvz::preprocess {

// Blocks per axis of a volume of `dims` voxels: ceil(dims / B).
std::array<int64_t, 3> block_grid(const std::array<int64_t, 3>& dims, int block_size);

// Real voxels of block (bx, by, bz) along each axis: B for interior blocks, fewer at the far
// faces of a volume of `dims` voxels.
std::array<int, 3> block_extent(const std::array<int64_t, 3>& dims, int block_size, int64_t bx, int64_t by, int64_t bz);

// Copies block (bx, by, bz) of `volume` (dims voxels, x fastest) into `out` (B³ samples, x
// fastest); samples beyond the volume repeat the nearest real one. Returns the real extent of
// the block along each axis (B for interior blocks).
std::array<int, 3> extract_block(const uint16_t* volume, const std::array<int64_t, 3>& dims, int block_size,
                                 int64_t bx, int64_t by, int64_t bz, uint16_t* out);

// Statistics of the real voxels (extent) of one block of B³ samples. The simplified histogram
// follows the seed: the 256-bin histogram (bin = value >> 8) between the min and max bins is cut
// into at most 32 segments of equal width, and adjacent segments are merged, cheapest first
// (the merge that adds the least squared error to the piecewise-constant approximation), until
// at most kHistogramSegments remain. Deterministic (ties break towards the lower bin).
archive::BlockStats block_stats(const uint16_t* block, int block_size, const std::array<int, 3>& extent);

// The simplified histogram's estimate of the fraction of the block's voxels in `bin` (0..255).
double histogram_fraction(const archive::BlockStats& s, int bin);

}  // namespace tvz::preprocess
