#pragma once
// The durable state of an interrupted `tvz convert --temporal tsp` ("<out>.tsp.state",
// FORMAT.md "Conversion state"): a record log whose key names the run (command line, input
// files) and whose records say how far it got: the value ranges once the range pass is done,
// every step whose quantized features are fully spilled (after the spill is fsynced), every
// block whose TSP coding is complete in the payload spill, and that coding is complete. A
// resumed run starts after the last of them, and its archive is byte-identical to an
// uninterrupted run's (every later step is deterministic given these).
#include <optional>
#include <string>
#include <vector>

#include "core/status.hpp"
#include "formats/record_log.hpp"
#include "preprocess/preprocess.hpp"
#include "preprocess/tsp.hpp"

namespace tvz::preprocess {

// What the summary of a run needs from one spilled step, per feature.
struct StepTally {
  uint64_t step = 0;
  std::vector<uint64_t> clamped, voxels;  // voxels outside [lo, hi]; voxels
  std::vector<double> quant_err;          // max |dequantized − clamped value|
  std::vector<double> quant_err_all;      // max |dequantized − value| (clipped voxels included)
};

class ConvertState {
 public:
  // A new state at `path` (truncated) for the run described by `key`. Errors: io.
  static Result<ConvertState> create(const std::string& path, const std::string& key);
  // Reads the state an interrupted run left (cutting off a torn last record). Errors: those of
  // formats::RecordLog::open, and corrupt for records that do not fit together (ranges twice or
  // after other records, steps out of order, a block record that does not parse).
  static Result<ConvertState> open(const std::string& path);

  const std::string& path() const { return log_.path(); }
  const std::string& key() const { return log_.key(); }
  const std::optional<std::vector<Quantizer>>& ranges() const { return ranges_; }
  const std::vector<StepTally>& steps() const { return steps_; }  // steps 0, 1, ... in order
  const std::vector<CodedBlock>& blocks() const { return blocks_; }
  bool coding_complete() const { return coding_complete_; }

  // Each appends one record and fsyncs (what it records must be durable before: the caller
  // syncs the spill first). The in-memory lists above are those open() read; records added
  // here are not added to them. Errors: io.
  Status record_ranges(const std::vector<Quantizer>& q);
  Status record_step(const StepTally& t);
  Status record_blocks(const std::vector<CodedBlock>& blocks);
  Status record_coding_complete();

 private:
  explicit ConvertState(formats::RecordLog log) : log_(std::move(log)) {}
  formats::RecordLog log_;
  std::optional<std::vector<Quantizer>> ranges_;
  std::vector<StepTally> steps_;
  std::vector<CodedBlock> blocks_;
  bool coding_complete_ = false;
};

}  // namespace tvz::preprocess
