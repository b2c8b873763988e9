#pragma once
// The conversion pipeline as a function, shared by `tvz convert` and `tvz demo`.
#include <array>
#include <string>
#include <vector>

#include "cli/common.hpp"
#include "formats/dataset.hpp"
#include "preprocess/preprocess.hpp"

namespace tvz::cli {

struct ConvertOptions {
  std::string input, output;
  std::string fields = "lambda2";
  std::string velocity, grid, nan = "reject";
  std::vector<std::string> ranges, errors;
  size_t range_stride = 1;
  int bits = 16, block_size = 16, group_size = 4;
  bool lossless = false, resume = false, force = false;
  // "tsp": TSP tree (time tree per block, coded against decoded parents where that pays);
  // "none": every step on its own, streamed; "auto": tsp when the series has more than one step.
  std::string temporal = "auto";
  // Steps of the input to convert (parse_step_list: "all", "T" or an inclusive "A:B"); the
  // archive numbers them from 0 and records the selection (metadata preprocess.steps).
  std::string steps = "all";
  // Block bitstream version (codec/README.md): 1 point-sample coarse levels, 2 averaged ones.
  int bitstream = 1;
  std::string command_line;  // provenance (without --resume/--force, so a resumed run matches)
};

struct ConvertFieldSummary {
  std::string name;
  double lo = 0, hi = 0, error_bound = 0;
  // Measured on every voxel of this run: against the feature clamped to [lo, hi] (what the
  // bound covers), and against the feature itself, clipped voxels included.
  double max_error = 0, max_error_all = 0;
  uint32_t tolerance = 0;
  uint64_t bytes = 0;  // block payloads written in this run
  uint64_t clamped = 0;  // voxels outside [lo, hi], stored as lo or hi (clipped by a --range)
  uint64_t voxels = 0;   // voxels converted in this run
  std::string range;     // how [lo, hi] was chosen: "full", or the --range asked for ("p0.5:p99.5")
  int sample_bits = 16;  // stored sample width: above 16 where the bound needs a finer grid (codec/README.md)
};

struct ConvertSummary {
  uint64_t archive_bytes = 0;
  // TSP runs: which layout was written, both exact sizes, the node modes.
  bool temporal_tsp_tried = false, temporal_tsp_written = false;
  uint64_t tsp_bytes = 0, per_step_bytes = 0;
  size_t nodes = 0;
  std::array<uint64_t, 4> modes{};
  uint64_t spill_bytes = 0;
  int64_t voxels = 0;
  size_t steps = 0, resumed_steps = 0;
  std::array<int64_t, 3> dims{};
  // Finest and coarsest input spacing per axis, and the uniform output spacing.
  std::array<std::array<double, 2>, 3> input_spacing{};
  std::array<double, 3> output_spacing{};
  bool input_rectilinear = false;
  double seconds = 0;
  std::vector<ConvertFieldSummary> fields;
};

// Adapts a dataset to the preprocess pipeline's input (reads go through `ds`).
preprocess::SeriesInput series_input(formats::Dataset& ds);

// Steps [first, first + count) of `in`, numbered from 0 (what --steps A:B converts).
preprocess::SeriesInput slice_steps(preprocess::SeriesInput in, size_t first, size_t count);

// Runs the whole conversion; throws InputError on bad input or settings, every option and the
// output checked before the first pass over the input (a bound that needs the measured range
// right after the range pass, before reading and coding).
ConvertSummary run_convert(const ConvertOptions& o, const GlobalOptions& g);
// Prints the summary to stdout: per field the range, the bound inside it, the max error inside
// it and over every voxel, and the clipped voxels; the grids' spacing, with a warning naming
// --grid when the uniform grid is more than 2x coarser than the finest input spacing.
void print_convert_summary(const ConvertSummary& s, const std::string& output);
// True when some axis of the output is more than 2x coarser than that axis's finest input spacing.
bool grid_coarser_than_input(const ConvertSummary& s);

}  // namespace tvz::cli
