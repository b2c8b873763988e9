#pragma once
// The metadata schema of the archives tvz writes (archive/FORMAT.md "Metadata"): the grid, the
// fields with their quantization and error bounds, the time values; and the leaf lookup (which
// time node stands for exactly one step). The container (archive.hpp) stores the metadata as
// opaque JSON; this is the one place that gives it meaning, for every reader of an archive
// (tvz info, decode, verify, render, view, playback).
#include <cstddef>
#include <cstdint>
#include <limits>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "archive/archive.hpp"
#include "core/status.hpp"
#include "formats/dataset.hpp"

namespace tvz::archive {

struct ArchiveField {
  std::string name, units, source;
  double lo = 0, hi = 0;
  int bits = 16;
  // Width of the stored samples (FORMAT.md "Sample width"): 16, or 17 .. 24 in a version-5
  // archive where the bound needed a finer grid than 2^bits codes over [lo, hi]. The stored
  // codes c then stand for lo + c·(hi − lo)/codec::sample_levels(sample_bits).
  int sample_bits = 16;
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

// Parses and checks the metadata of an open archive against its header: required keys with
// their types, the grid (formats::validate_grid) equal to the header's dims, one field entry per
// archive field with a valid quantization mapping (finite lo ≤ hi within the float range, bits
// 1..16, finite error bound), a time value for every step a node covers. `path` names the
// archive in messages. Errors: syntax (a key missing or of the wrong type), corrupt (metadata
// that disagrees with the header or with itself). Untrusted input: the metadata is only read.
Result<ArchiveInfo> read_info(const ArchiveReader& reader, const std::string& path);

// The node whose span is exactly [step, step]: per-step archives node == step, TSP archives the
// time tree's leaf. out_of_range when there is none.
Result<size_t> node_for_step(const ArchiveReader& reader, size_t step);

}  // namespace tvz::archive
