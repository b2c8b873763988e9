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
  std::string command_line;  // provenance (without --resume/--force, so a resumed run matches)
};

struct ConvertFieldSummary {
  std::string name;
  double lo = 0, hi = 0, error_bound = 0, max_error = 0;
  uint32_t tolerance = 0;
  uint64_t bytes = 0;  // block payloads written in this run
  uint64_t clamped = 0;  // voxels outside [lo, hi], stored as lo or hi (range of interest)
  uint64_t voxels = 0;   // voxels converted in this run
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
  double seconds = 0;
  std::vector<ConvertFieldSummary> fields;
};

// Adapts a dataset to the preprocess pipeline's input (reads go through `ds`).
preprocess::SeriesInput series_input(formats::Dataset& ds);

// Runs the whole conversion; throws InputError on bad input or settings.
ConvertSummary run_convert(const ConvertOptions& o, const GlobalOptions& g);
void print_convert_summary(const ConvertSummary& s, const std::string& output);

}  // namespace tvz::cli
