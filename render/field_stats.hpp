#pragma once
// A field's global statistics (mean, standard deviation, range) from the archive's per-block
// statistics alone: no payload is decoded. Presets place their thresholds with them
// (render/transfer_function.hpp), so "a vortex core" means the same multiple of the field's
// spread on any data set, and ParaView colour maps are rescaled to the field's range.
#include <array>
#include <cstdint>
#include <vector>

#include "formats/archive.hpp"

namespace tvz::render {

struct FieldStatistics {
  int64_t voxels = 0;   // real voxels counted, over every block of every node given (0: none)
  double min = 0;       // physical units: the smallest block minimum
  double max = 0;       // the largest block maximum
  double mean = 0;      // the blocks' stored means, weighted by their real voxels
  double stddev = 0;    // standard deviation about `mean` (see field_statistics)
};

// Statistics of one field over `nodes`, each pointing at the layout's block_count() BlockStats
// of that field in one time node (ArchiveReader::stats(node, field, 0) onwards; callers pass the
// steps' own nodes). `dims` and `block_size` give each block's real voxel count (edge blocks
// count only the voxels inside the grid, as their statistics do); `lo`, `hi`, `bits` are the
// field's quantization mapping (code 0 → lo, 2^bits − 1 → hi).
//
// The variance follows the law of total variance: the within-block variance of each block from
// its simplified histogram (each bin's share spread uniformly over the bin's codes that lie in
// the block's [min, max]), plus the spread of the block means about the global mean. Exact for
// the mean (up to the stored rounding of block means), an estimate for the deviation: spreading
// each histogram segment evenly over its bins flattens skewed blocks, which overstates the
// deviation by a few per cent (5 % on the heavy-tailed field of the unit test).
//
// Untrusted statistics are tolerated, never trusted for memory: null node pointers and blocks
// with no histogram segments are skipped, segment counts are capped at kHistogramSegments,
// min > max is treated as the swapped pair, means are clamped to [min, max], and histograms whose
// fractions do not sum to one are normalised. A layout with non-positive dims or block size,
// bits outside 1..16 or a non-finite mapping give an all-zero result (voxels = 0).
FieldStatistics field_statistics(const std::vector<const formats::BlockStats*>& nodes, const std::array<int64_t, 3>& dims,
                                 int block_size, double lo, double hi, int bits);

}  // namespace tvz::render
