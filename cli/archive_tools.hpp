#pragma once
// What several subcommands do with a .tvz archive: read its metadata, decode a field of a node
// at a level into physical units, and compare against reference values.
#include <array>
#include <cstdint>
#include <limits>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "formats/archive.hpp"
#include "formats/dataset.hpp"

namespace tvz::cli {

struct ArchiveField {
  std::string name, units, source;
  double lo = 0, hi = 0;
  int bits = 16;
  uint32_t tolerance = 0;    // codec tolerance, sample units
  double error_bound = 0;    // guaranteed |decoded − feature| in physical units (quantization included)
  std::string mode;          // "lossless" or "error-bounded"
  // How convert chose [lo, hi] ("full", "values", "percentiles") and the voxels clipped to the
  // range, the max error inside it and over every voxel, measured on every step; "", −1 and
  // NaN in archives of earlier tvz versions, which lack the keys.
  std::string range_kind, range_spec;
  int64_t clipped_voxels = -1;
  double max_error_in_range = std::numeric_limits<double>::quiet_NaN();
  double max_error_all_voxels = std::numeric_limits<double>::quiet_NaN();
};

struct ArchiveInfo {
  nlohmann::json meta;
  formats::Grid grid;        // uniform, from the metadata
  std::vector<ArchiveField> fields;
  std::vector<double> times;
};

// Parses the metadata every tvz archive carries (throws InputError naming the archive when a
// key is missing or has the wrong type).
ArchiveInfo read_archive_info(const formats::ArchiveReader& r, const std::string& path);

// A decoded volume: `dims` samples, x fastest, physical units, on a uniform grid.
struct DecodedVolume {
  formats::Grid grid;
  std::vector<float> values;
  uint64_t compressed_bytes = 0;  // bytes read from the archive for it
};

// Decodes field `field` of node `node` at `level` (1, 2, ..., B; B = full resolution). A coarse
// level is the point samples at stride B/level, so its grid has ceil(dims·level/B) samples with
// spacing × B/level. Blocks are reconstructed through their TSP parent chain (render/tsp.hpp).
// Runs on all cores. Throws InputError on damaged data or a node with absent blocks.
DecodedVolume decode_volume(formats::ArchiveReader& r, const ArchiveInfo& info, size_t node, int field, int level);

// The node whose span is exactly [step, step]: per-step archives node == step, TSP archives the
// time tree's leaf. Throws InputError when there is none.
size_t node_for_step(const formats::ArchiveReader& r, size_t step);

}  // namespace tvz::cli
