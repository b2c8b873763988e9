#include "formats/dataset.hpp"

#include <cmath>
#include <filesystem>
#include <fstream>

#include "formats/io.hpp"

namespace tvz::formats {

size_t dtype_size(DType t) {
  switch (t) {
    case DType::u8: case DType::i8: return 1;
    case DType::u16: case DType::i16: return 2;
    case DType::u32: case DType::i32: case DType::f32: return 4;
    case DType::u64: case DType::i64: case DType::f64: return 8;
  }
  return 0;
}

const char* dtype_name(DType t) {
  switch (t) {
    case DType::u8: return "u8";
    case DType::i8: return "i8";
    case DType::u16: return "u16";
    case DType::i16: return "i16";
    case DType::u32: return "u32";
    case DType::i32: return "i32";
    case DType::u64: return "u64";
    case DType::i64: return "i64";
    case DType::f32: return "f32";
    case DType::f64: return "f64";
  }
  return "?";
}

std::optional<DType> parse_dtype(std::string_view name) {
  const std::string n = to_lower(trim(name));
  struct Alias { const char* name; DType t; };
  static const Alias aliases[] = {
      {"u8", DType::u8}, {"uint8", DType::u8}, {"uchar", DType::u8}, {"unsigned char", DType::u8},
      {"i8", DType::i8}, {"int8", DType::i8}, {"char", DType::i8}, {"signed char", DType::i8},
      {"u16", DType::u16}, {"uint16", DType::u16}, {"ushort", DType::u16}, {"unsigned short", DType::u16},
      {"i16", DType::i16}, {"int16", DType::i16}, {"short", DType::i16},
      {"u32", DType::u32}, {"uint32", DType::u32}, {"uint", DType::u32}, {"unsigned int", DType::u32},
      {"i32", DType::i32}, {"int32", DType::i32}, {"int", DType::i32},
      {"u64", DType::u64}, {"uint64", DType::u64}, {"i64", DType::i64}, {"int64", DType::i64},
      {"f32", DType::f32}, {"float32", DType::f32}, {"float", DType::f32},
      {"f64", DType::f64}, {"float64", DType::f64}, {"double", DType::f64},
  };
  for (const auto& a : aliases)
    if (n == a.name) return a.t;
  return std::nullopt;
}

double Grid::position(int axis, int64_t i) const {
  if (rectilinear) return coords[axis][static_cast<size_t>(i)];
  return origin[axis] + static_cast<double>(i) * spacing[axis];
}

Status validate_grid(const Grid& g, std::string_view where, int components) {
  const std::string w(where);
  uint64_t total = static_cast<uint64_t>(std::max(components, 1));
  static const char* axis_name[3] = {"x", "y", "z"};
  for (int a = 0; a < 3; ++a) {
    if (g.dims[a] <= 0)
      return {ErrorCode::bad_dims, w + ": dimension " + axis_name[a] + " is " + std::to_string(g.dims[a]) +
                                       ", expected a positive count"};
    if (mul_overflows(total, static_cast<uint64_t>(g.dims[a]), &total) || total > static_cast<uint64_t>(kMaxVoxels))
      return {ErrorCode::bad_dims, w + ": dimensions " + std::to_string(g.dims[0]) + "x" + std::to_string(g.dims[1]) +
                                       "x" + std::to_string(g.dims[2]) + " exceed the 2^40 samples tvz accepts"};
  }
  for (int a = 0; a < 3; ++a) {
    if (!g.rectilinear) {
      if (!std::isfinite(g.origin[a]) || !std::isfinite(g.spacing[a]))
        return {ErrorCode::not_finite, w + ": origin/spacing along " + axis_name[a] + " is not finite"};
      if (g.spacing[a] <= 0 && g.dims[a] > 1)
        return {ErrorCode::non_monotone, w + ": spacing along " + axis_name[a] + " is " +
                                             std::to_string(g.spacing[a]) + ", expected > 0"};
      continue;
    }
    const auto& c = g.coords[a];
    if (c.size() != static_cast<size_t>(g.dims[a]))
      return {ErrorCode::bad_dims, w + ": " + std::to_string(c.size()) + " coordinates along " + axis_name[a] +
                                       ", expected " + std::to_string(g.dims[a])};
    for (size_t i = 0; i < c.size(); ++i) {
      if (!std::isfinite(c[i]))
        return {ErrorCode::not_finite, w + ": coordinate " + std::to_string(i) + " along " + axis_name[a] +
                                           " is not finite"};
      if (i > 0 && !(c[i] > c[i - 1]))
        return {ErrorCode::non_monotone, w + ": coordinates along " + axis_name[a] + " not strictly increasing at index " +
                                             std::to_string(i) + " (" + std::to_string(c[i - 1]) + " then " +
                                             std::to_string(c[i]) + ")"};
    }
  }
  return {};
}

std::optional<size_t> Dataset::find_field(std::string_view name) const {
  for (size_t i = 0; i < info_.fields.size(); ++i)
    if (info_.fields[i].name == name) return i;
  return std::nullopt;
}

Result<DatasetPtr> open_dataset(const std::string& path) {
  const std::string ext = to_lower(std::filesystem::path(path).extension().string());
  if (ext == ".json") return open_raw_json(path);
  if (ext == ".nrrd" || ext == ".nhdr") return open_nrrd(path);
  if (ext == ".dx") return open_opendx(path);
  if (ext == ".vti" || ext == ".vtr") return open_vtk_xml(path);
  if (ext == ".pvd") return open_pvd(path);
  if (ext == ".vtk") return open_vtk_legacy(path);
  // Unknown extension: sniff the first bytes.
  auto head = read_range(path, 0, 0);
  if (!head) return head.error();
  std::ifstream in(path, std::ios::binary);
  char buf[64] = {};
  in.read(buf, sizeof buf);
  const std::string_view s(buf, static_cast<size_t>(in.gcount()));
  if (s.starts_with("NRRD")) return open_nrrd(path);
  if (s.starts_with("# vtk DataFile")) return open_vtk_legacy(path);
  if (s.find("<VTKFile") != std::string_view::npos || s.starts_with("<?xml")) return open_vtk_xml(path);
  if (s.starts_with("{")) return open_raw_json(path);
  return Error{ErrorCode::bad_magic, path + ": unknown format (expected .json, .nrrd, .nhdr, .dx, .vti, .vtr, .pvd or .vtk)"};
}

}  // namespace tvz::formats
