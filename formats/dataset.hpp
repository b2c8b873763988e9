#pragma once
// The in-memory model of an input dataset: a time series of steps, each holding one or more
// fields (scalars or 3-component vectors) on one uniform or rectilinear grid. Readers open a
// dataset by reading headers only; field data is read one (step, field) at a time so a series
// never has to fit in memory.
#include <array>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "core/status.hpp"

namespace tvz::formats {

enum class DType : uint8_t { u8, i8, u16, i16, u32, i32, u64, i64, f32, f64 };

size_t dtype_size(DType t);
const char* dtype_name(DType t);  // "u8", "i16", "f32", ...
// Accepts tvz names (u8, i16, f32, ...) and common aliases (uint8, int16, float, double, ...).
std::optional<DType> parse_dtype(std::string_view name);

// Sample positions. Memory order is x fastest, then y, then z.
struct Grid {
  std::array<int64_t, 3> dims{0, 0, 0};
  bool rectilinear = false;                  // false: uniform, positions = origin + i * spacing
  std::array<double, 3> origin{0, 0, 0};     // uniform: first sample; rectilinear: coords[a][0]
  std::array<double, 3> spacing{1, 1, 1};    // uniform only
  std::array<std::vector<double>, 3> coords; // rectilinear only: dims[a] strictly increasing

  // Product of dims; call only on a validated grid (validate_grid checks it does not overflow).
  int64_t voxel_count() const { return dims[0] * dims[1] * dims[2]; }
  double position(int axis, int64_t i) const;  // physical coordinate of sample i along axis
  double lower(int axis) const { return position(axis, 0); }
  double upper(int axis) const { return position(axis, dims[axis] - 1); }
};

// Largest sample count tvz accepts for one grid (2^40): bounds every allocation a header can ask
// for. A product above it, or any non-positive dimension, is ErrorCode::bad_dims.
inline constexpr int64_t kMaxVoxels = int64_t{1} << 40;

// Checks dims positive and their product (times `components`) within kMaxVoxels, spacing finite and
// non-zero, coordinates finite, of length dims[a] and strictly increasing. `where` names the
// file for the message.
Status validate_grid(const Grid& g, std::string_view where, int components = 3);

struct FieldInfo {
  std::string name;
  int components = 1;        // 1 (scalar) or 3 (vector); readers may report other counts
  std::string units;         // may be empty
  DType stored = DType::f32; // element type in the file
};

struct DatasetInfo {
  std::string format;  // "raw+json", "nrrd", "opendx", "vti", "vtr", "pvd", "vtk-legacy"
  std::string path;    // what was opened
  Grid grid;
  std::vector<FieldInfo> fields;
  std::vector<double> times;              // one per step, increasing
  std::vector<std::string> step_files;    // the file holding each step (informational)
  // What the reader assumed where the file left a choice open (e.g. a NRRD without kinds read
  // as a vector field), one sentence each, naming the file. Not errors: the data was read, but
  // the user should see the assumption; the command line prints each on stderr.
  std::vector<std::string> notices;
};

// One field of one step, converted to float32: voxel_count * components values, components
// interleaved (u0 v0 w0 u1 ...), x fastest.
struct FieldData {
  int components = 1;
  std::vector<float> values;
};

class Dataset {
 public:
  virtual ~Dataset() = default;
  const DatasetInfo& info() const { return info_; }
  size_t step_count() const { return info_.times.size(); }
  // Index of the field called `name`, if any.
  std::optional<size_t> find_field(std::string_view name) const;

  // Reads field `field` of step `step`. Validates every size and offset against the file before
  // allocating; a step/field index out of range is ErrorCode::bad_argument.
  virtual Result<FieldData> read(size_t step, size_t field) = 0;

 protected:
  DatasetInfo info_;
};

using DatasetPtr = std::unique_ptr<Dataset>;

// Opens any input format tvz reads, chosen by extension (.json, .nrrd/.nhdr, .dx, .vti, .vtr,
// .pvd, .vtk) and, where the extension is unknown, by the file's first bytes.
Result<DatasetPtr> open_dataset(const std::string& path);

// Per-format openers (all headers are read and checked here; data stays on disk).
Result<DatasetPtr> open_raw_json(const std::string& path);   // formats/raw_json.cpp
Result<DatasetPtr> open_nrrd(const std::string& path);       // formats/nrrd.cpp
Result<DatasetPtr> open_opendx(const std::string& path);     // formats/opendx.cpp
Result<DatasetPtr> open_vtk_xml(const std::string& path);    // formats/vtk_xml.cpp (.vti, .vtr)
Result<DatasetPtr> open_pvd(const std::string& path);        // formats/vtk_xml.cpp (.pvd)
Result<DatasetPtr> open_vtk_legacy(const std::string& path); // formats/vtk_legacy.cpp

}  // namespace tvz::formats
