#pragma once
// tvz's own simple input: a JSON descriptor (dataset.json) next to raw binary step files.
// The schema is documented in README.md ("The raw + JSON dataset descriptor").
#include <string>
#include <vector>

#include "core/status.hpp"
#include "formats/dataset.hpp"

namespace tvz::formats {

// Writes a raw + JSON dataset one step at a time: little-endian f32, one file per step holding
// every field in order (components interleaved per voxel). Files are named
// <stem>_<step:04d>.raw beside the descriptor.
class RawJsonWriter {
 public:
  // `info` gives grid, fields (name, components, units) and times; `info.times.size()` steps.
  // `step_files` names the step files (relative to the descriptor's folder) instead of the
  // default <stem>_<step:04d>.raw; it must then hold one name per step.
  static Result<RawJsonWriter> create(const std::string& json_path, const DatasetInfo& info,
                                      std::vector<std::string> step_files = {});
  // Step `step` (written in order 0, 1, ...): one FieldData per field of info.fields.
  Status write_step(size_t step, const std::vector<FieldData>& fields);
  // Writes the descriptor; call after the last step.
  Status finish();

 private:
  std::string json_path_;
  DatasetInfo info_;
  size_t next_step_ = 0;
};

}  // namespace tvz::formats
