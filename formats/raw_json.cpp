// Reader and writer of the raw + JSON descriptor format (see README.md for the schema).
#include "formats/raw_json.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "formats/io.hpp"

namespace tvz::formats {

namespace {

using json = nlohmann::json;
constexpr uint64_t kMaxDescriptorBytes = 64ull << 20;
constexpr uint64_t kMaxCoordFileBytes = 256ull << 20;

struct FieldLayout {
  std::vector<std::string> files;  // per step; empty: shared step file
  uint64_t offset_in_step = 0;     // byte offset in the shared step file
  bool interleaved = true;         // vectors: u0 v0 w0 u1 ... (true) or uuu.. vvv.. www.. (false)
};

class RawJsonDataset final : public Dataset {
 public:
  DType dtype = DType::f32;
  bool swap = false;
  uint64_t header_bytes = 0;
  std::vector<FieldLayout> layout;

  Result<FieldData> read(size_t step, size_t field) override {
    if (step >= step_count() || field >= info_.fields.size())
      return Error{ErrorCode::bad_argument, info_.path + ": step " + std::to_string(step) + " field " +
                                                std::to_string(field) + " out of range"};
    const auto& f = info_.fields[field];
    const auto& lay = layout[field];
    const uint64_t n = static_cast<uint64_t>(info_.grid.voxel_count()) * static_cast<uint64_t>(f.components);
    const uint64_t bytes = n * dtype_size(dtype);
    const std::string& file = lay.files.empty() ? info_.step_files[step] : lay.files[step];
    const uint64_t offset = header_bytes + (lay.files.empty() ? lay.offset_in_step : 0);
    auto raw = read_range(file, offset, bytes);
    if (!raw) return raw.error();
    FieldData out;
    out.components = f.components;
    out.values.resize(n);
    if (f.components == 1 || lay.interleaved) {
      convert_to_float(raw->data(), dtype, swap, n, out.values.data());
    } else {
      const uint64_t vox = static_cast<uint64_t>(info_.grid.voxel_count());
      std::vector<float> plane(vox);
      for (int c = 0; c < f.components; ++c) {
        convert_to_float(raw->data() + c * vox * dtype_size(dtype), dtype, swap, vox, plane.data());
        for (uint64_t i = 0; i < vox; ++i) out.values[i * f.components + c] = plane[i];
      }
    }
    return out;
  }
};

Error syntax(const std::string& path, const std::string& what) {
  return Error{ErrorCode::syntax, path + ": " + what};
}

// Expands a printf-style pattern with one integer conversion (e.g. "step_%04d.raw").
Result<std::string> expand_pattern(const std::string& path, const std::string& pattern, long long i) {
  size_t pct = 0, count = 0;
  for (size_t k = 0; k < pattern.size(); ++k) {
    if (pattern[k] != '%') continue;
    if (k + 1 < pattern.size() && pattern[k + 1] == '%') { ++k; continue; }
    pct = k;
    ++count;
  }
  if (count != 1) return syntax(path, "step pattern \"" + pattern + "\" must contain exactly one %d-style conversion");
  size_t k = pct + 1;
  while (k < pattern.size() && (std::isdigit(static_cast<unsigned char>(pattern[k])) || pattern[k] == '0')) ++k;
  if (k >= pattern.size() || (pattern[k] != 'd' && pattern[k] != 'i' && pattern[k] != 'u'))
    return syntax(path, "step pattern \"" + pattern + "\": only %d, %i or %u with a width are allowed");
  if (k - pct > 4) return syntax(path, "step pattern \"" + pattern + "\": field width too large");
  std::string fmt = pattern.substr(0, k) + "lld" + pattern.substr(k + 1);
  char buf[4096];
  const int w = std::snprintf(buf, sizeof buf, fmt.c_str(), i);
  if (w < 0 || static_cast<size_t>(w) >= sizeof buf) return syntax(path, "step pattern expands to a name too long");
  return std::string(buf);
}

// Step file names from a list or a pattern (+ "step_count"/"first_step").
Result<std::vector<std::string>> step_names(const std::string& path, const json& j, const json& root,
                                            size_t expected) {
  std::vector<std::string> names;
  if (j.is_array()) {
    for (const auto& e : j) {
      if (!e.is_string()) return syntax(path, "\"steps\" entries must be file names");
      names.push_back(resolve_relative(path, e.get<std::string>()));
    }
  } else if (j.is_string()) {
    const long long first = root.value("first_step", 0LL);
    if (first < 0 || first > (1LL << 40))
      return syntax(path, "\"first_step\" must be between 0 and 2^40");
    for (size_t i = 0; i < expected; ++i) {
      auto n = expand_pattern(path, j.get<std::string>(), first + static_cast<long long>(i));
      if (!n) return n.error();
      names.push_back(resolve_relative(path, *n));
    }
  } else {
    return syntax(path, "\"steps\" must be a list of file names or a printf pattern such as \"u_%04d.raw\"");
  }
  if (names.size() != expected)
    return Error{ErrorCode::bad_dims, path + ": " + std::to_string(names.size()) + " step files but " +
                                          std::to_string(expected) + " time values"};
  return names;
}

// Reads one coordinate array: inline list, text file (whitespace separated) or a binary file
// {file, dtype, endian} whose dtype and endianness default to the descriptor's own, so a
// big-endian f64 dataset can name its coordinate files without repeating both.
Result<std::vector<double>> read_coords(const std::string& path, const json& c, const char* axis,
                                        DType data_dtype, bool data_big_endian) {
  std::vector<double> v;
  const std::string where = path + ": coordinates." + axis;
  if (c.is_array()) {
    for (const auto& e : c) {
      if (!e.is_number()) return Error{ErrorCode::syntax, where + ": coordinates must be numbers"};
      v.push_back(e.get<double>());
    }
    return v;
  }
  std::string file;
  std::optional<DType> dt;
  bool big = false;
  if (c.is_string()) {
    file = c.get<std::string>();
  } else if (c.is_object() && c.contains("file") && c["file"].is_string()) {
    file = c["file"].get<std::string>();
    dt = data_dtype;
    if (c.contains("dtype")) {
      if (!c["dtype"].is_string() || !(dt = parse_dtype(c["dtype"].get<std::string>())))
        return Error{ErrorCode::bad_dtype, where + ": unknown dtype, expected u8, u16, i16, f32 or f64"};
    }
    big = data_big_endian;
    if (c.contains("endian")) {
      const json& e = c["endian"];
      if (!e.is_string() || (e.get<std::string>() != "little" && e.get<std::string>() != "big"))
        return Error{ErrorCode::syntax, where + ": \"endian\" must be \"little\" or \"big\""};
      big = e.get<std::string>() == "big";
    }
  } else {
    return syntax(path, std::string("coordinates.") + axis + " must be a list, a text file name or {\"file\", \"dtype\", \"endian\"}");
  }
  file = resolve_relative(path, file);
  auto data = read_file(file, kMaxCoordFileBytes);
  if (!data) return data.error();
  if (!dt) {
    std::istringstream in(*data);
    std::string tok;
    while (in >> tok) {
      char* end = nullptr;
      const double d = std::strtod(tok.c_str(), &end);
      if (end == tok.c_str() || *end != '\0') return syntax(file, "not a number: \"" + tok.substr(0, 40) + "\"");
      v.push_back(d);
    }
    return v;
  }
  const size_t es = dtype_size(*dt);
  if (data->size() % es != 0) return Error{ErrorCode::truncated, file + ": size is not a multiple of the element size"};
  v.resize(data->size() / es);
  convert_to_double(reinterpret_cast<const uint8_t*>(data->data()), *dt, big == host_is_little_endian(), v.size(), v.data());
  return v;
}

Result<DatasetPtr> parse(const std::string& path, const json& j) {
  if (!j.is_object()) return syntax(path, "descriptor must be a JSON object");
  auto ds = std::make_unique<RawJsonDataset>();
  DatasetInfo& info = const_cast<DatasetInfo&>(ds->info());
  info.format = "raw+json";
  info.path = path;
  if (j.contains("version") && (!j["version"].is_number_integer() || j["version"].get<int>() != 1))
    return Error{ErrorCode::bad_version, path + ": descriptor version must be 1"};

  if (!j.contains("dims") || !j["dims"].is_array() || j["dims"].size() != 3)
    return syntax(path, "\"dims\" must be a list of 3 integers [nx, ny, nz]");
  for (int a = 0; a < 3; ++a) {
    if (!j["dims"][a].is_number_integer()) return syntax(path, "\"dims\" must hold integers");
    info.grid.dims[a] = j["dims"][a].get<int64_t>();
  }
  const std::string dts = j.value("dtype", std::string("f32"));
  auto dt = parse_dtype(dts);
  if (!dt) return Error{ErrorCode::bad_dtype, path + ": dtype \"" + dts + "\" unknown, expected u8, u16, i16, f32 or f64"};
  ds->dtype = *dt;
  const std::string endian = j.value("endian", std::string("little"));
  if (endian != "little" && endian != "big")
    return syntax(path, "\"endian\" must be \"little\" or \"big\"");
  ds->swap = (endian == "little") != host_is_little_endian();
  if (j.contains("header_bytes")) {
    if (!j["header_bytes"].is_number_unsigned()) return syntax(path, "\"header_bytes\" must be a non-negative integer");
    ds->header_bytes = j["header_bytes"].get<uint64_t>();
  }

  static const char* axes[3] = {"x", "y", "z"};
  if (j.contains("coordinates")) {
    const auto& c = j["coordinates"];
    if (!c.is_object()) return syntax(path, "\"coordinates\" must be an object with x, y, z");
    info.grid.rectilinear = true;
    for (int a = 0; a < 3; ++a) {
      if (!c.contains(axes[a])) return syntax(path, std::string("coordinates.") + axes[a] + " missing");
      auto v = read_coords(path, c[axes[a]], axes[a], ds->dtype, endian == "big");
      if (!v) return v.error();
      info.grid.coords[a] = std::move(*v);
      info.grid.origin[a] = info.grid.coords[a].empty() ? 0.0 : info.grid.coords[a][0];
    }
  } else {
    for (const char* key : {"origin", "spacing"}) {
      if (!j.contains(key)) continue;
      if (!j[key].is_array() || j[key].size() != 3) return syntax(path, std::string("\"") + key + "\" must be 3 numbers");
      for (int a = 0; a < 3; ++a) {
        if (!j[key][a].is_number()) return syntax(path, std::string("\"") + key + "\" must be 3 numbers");
        (std::string(key) == "origin" ? info.grid.origin : info.grid.spacing)[a] = j[key][a].get<double>();
      }
    }
  }

  if (!j.contains("fields") || !j["fields"].is_array() || j["fields"].empty())
    return syntax(path, "\"fields\" must be a non-empty list of {\"name\", \"components\", \"units\"}");
  int total_components = 0;
  for (const auto& f : j["fields"]) {
    if (!f.is_object() || !f.contains("name") || !f["name"].is_string())
      return syntax(path, "each field needs a \"name\"");
    FieldInfo fi;
    fi.name = f["name"].get<std::string>();
    fi.components = 1;
    if (f.contains("components")) {
      if (!f["components"].is_number_integer()) return syntax(path, "field " + fi.name + ": components must be 1 or 3");
      fi.components = f["components"].get<int>();
    }
    if (fi.components != 1 && fi.components != 3)
      return Error{ErrorCode::unsupported, path + ": field " + fi.name + " has " + std::to_string(fi.components) +
                                               " components, expected 1 or 3"};
    fi.units = f.value("units", std::string());
    fi.stored = ds->dtype;
    total_components += fi.components;
    FieldLayout lay;
    const std::string il = f.value("interleave", j.value("interleave", std::string("voxel")));
    if (il != "voxel" && il != "component")
      return syntax(path, "field " + fi.name + ": interleave must be \"voxel\" (u v w u v w ...) or \"component\" (u... v... w...)");
    lay.interleaved = il == "voxel";
    info.fields.push_back(fi);
    ds->layout.push_back(lay);
  }
  TVZ_TRY(validate_grid(info.grid, path, total_components));

  // Time values: a list, or {start, step}; their count fixes the step count.
  size_t nsteps = 0;
  if (j.contains("time")) {
    const auto& t = j["time"];
    if (t.is_array()) {
      for (const auto& e : t) {
        if (!e.is_number()) return syntax(path, "\"time\" must hold numbers");
        info.times.push_back(e.get<double>());
      }
      nsteps = info.times.size();
    } else if (t.is_object() && t.contains("start") && t.contains("step") && t["start"].is_number() && t["step"].is_number()) {
      if (!j.contains("step_count") || !j["step_count"].is_number_unsigned())
        return syntax(path, "\"time\": {start, step} needs \"step_count\"");
      nsteps = j["step_count"].get<size_t>();
      if (nsteps > 10'000'000) return Error{ErrorCode::too_large, path + ": step_count too large"};
      for (size_t i = 0; i < nsteps; ++i)
        info.times.push_back(t["start"].get<double>() + static_cast<double>(i) * t["step"].get<double>());
    } else {
      return syntax(path, "\"time\" must be a list of numbers or {\"start\", \"step\"}");
    }
  } else if (j.contains("steps") && j["steps"].is_array()) {
    nsteps = j["steps"].size();
    for (size_t i = 0; i < nsteps; ++i) info.times.push_back(static_cast<double>(i));
  } else if (j.contains("step_count") && j["step_count"].is_number_unsigned()) {
    nsteps = j["step_count"].get<size_t>();
    if (nsteps > 10'000'000) return Error{ErrorCode::too_large, path + ": step_count too large"};
    for (size_t i = 0; i < nsteps; ++i) info.times.push_back(static_cast<double>(i));
  }
  if (nsteps == 0) return syntax(path, "no time steps: give \"steps\" (list or pattern with \"step_count\") and optionally \"time\"");
  for (size_t i = 0; i < info.times.size(); ++i) {
    if (!std::isfinite(info.times[i])) return Error{ErrorCode::not_finite, path + ": time value " + std::to_string(i) + " not finite"};
    if (i > 0 && !(info.times[i] > info.times[i - 1]))
      return Error{ErrorCode::non_monotone, path + ": time values not strictly increasing at step " + std::to_string(i)};
  }

  // Where each field's bytes are: per-field step files, or one shared file per step.
  const uint64_t vox = static_cast<uint64_t>(info.grid.voxel_count());
  uint64_t offset = 0;
  bool any_shared = false;
  for (size_t k = 0; k < info.fields.size(); ++k) {
    const auto& f = j["fields"][k];
    if (f.contains("steps")) {
      auto names = step_names(path, f["steps"], j, nsteps);
      if (!names) return names.error();
      ds->layout[k].files = std::move(*names);
    } else {
      ds->layout[k].offset_in_step = offset;
      offset += vox * static_cast<uint64_t>(info.fields[k].components) * dtype_size(ds->dtype);
      any_shared = true;
    }
  }
  if (any_shared) {
    if (!j.contains("steps")) return syntax(path, "\"steps\" missing: list of step files or a pattern like \"step_%04d.raw\"");
    auto names = step_names(path, j["steps"], j, nsteps);
    if (!names) return names.error();
    info.step_files = std::move(*names);
  } else {
    info.step_files = ds->layout[0].files;
  }
  // Every file must hold at least what the descriptor promises: check now, not when reading.
  for (size_t s = 0; s < nsteps; ++s) {
    for (size_t k = 0; k < info.fields.size(); ++k) {
      const bool shared = ds->layout[k].files.empty();
      if (shared && k > 0 && ds->layout[k - 1].files.empty()) continue;  // same file checked
      const std::string& file = shared ? info.step_files[s] : ds->layout[k].files[s];
      const uint64_t body = shared ? offset : vox * static_cast<uint64_t>(info.fields[k].components) * dtype_size(ds->dtype);
      uint64_t need = 0;
      if (__builtin_add_overflow(ds->header_bytes, body, &need))
        return Error{ErrorCode::out_of_range, path + ": header_bytes " + std::to_string(ds->header_bytes) + " is impossibly large"};
      auto size = file_size(file);
      if (!size) return Error{ErrorCode::io, path + ": step " + std::to_string(s) + ": " + size.error().message};
      if (*size < need)
        return Error{ErrorCode::truncated, path + ": step " + std::to_string(s) + ": " + file + ": " + std::to_string(*size) + " bytes, the descriptor needs " +
                                               std::to_string(need) + " (header_bytes + dims x components x " +
                                               dtype_name(ds->dtype) + ")"};
    }
  }
  return DatasetPtr(std::move(ds));
}

}  // namespace

Result<DatasetPtr> open_raw_json(const std::string& path) {
  auto text = read_file(path, kMaxDescriptorBytes);
  if (!text) return text.error();
  json j;
  try {
    j = json::parse(*text);
  } catch (const json::parse_error& e) {
    return Error{ErrorCode::syntax, path + ": invalid JSON at byte " + std::to_string(e.byte) + ": " + e.what()};
  } catch (const json::exception& e) {
    // Not only parse_error: a number too large for a double (1e999999) throws out_of_range.
    return Error{ErrorCode::syntax, path + ": invalid JSON: " + e.what()};
  }
  try {
    return parse(path, j);
  } catch (const json::exception& e) {
    return Error{ErrorCode::syntax, path + ": " + e.what()};
  }
}

Result<RawJsonWriter> RawJsonWriter::create(const std::string& json_path, const DatasetInfo& info,
                                            std::vector<std::string> step_files) {
  TVZ_TRY(validate_grid(info.grid, json_path));
  if (info.fields.empty() || info.times.empty())
    return Error{ErrorCode::bad_argument, json_path + ": need at least one field and one step"};
  std::error_code ec;
  const auto dir = std::filesystem::path(json_path).parent_path();
  if (!dir.empty()) std::filesystem::create_directories(dir, ec);
  if (ec) return Error{ErrorCode::io, dir.string() + ": cannot create folder: " + ec.message()};
  RawJsonWriter w;
  w.json_path_ = json_path;
  w.info_ = info;
  const std::string stem = std::filesystem::path(json_path).stem().string();
  if (!step_files.empty()) {
    if (step_files.size() != info.times.size())
      return Error{ErrorCode::bad_argument, json_path + ": need one step file name per step"};
    w.info_.step_files = std::move(step_files);
    return w;
  }
  w.info_.step_files.clear();
  for (size_t s = 0; s < info.times.size(); ++s) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "_%04zu.raw", s);
    w.info_.step_files.push_back(stem + buf);
  }
  return w;
}

Status RawJsonWriter::write_step(size_t step, const std::vector<FieldData>& fields) {
  if (step != next_step_ || step >= info_.times.size())
    return {ErrorCode::bad_argument, json_path_ + ": steps must be written in order"};
  if (fields.size() != info_.fields.size()) return {ErrorCode::bad_argument, json_path_ + ": wrong field count"};
  const auto file = std::filesystem::path(json_path_).parent_path() / info_.step_files[step];
  std::ofstream out(file, std::ios::binary | std::ios::trunc);
  if (!out) return {ErrorCode::io, file.string() + ": cannot open for writing"};
  for (size_t k = 0; k < fields.size(); ++k) {
    const size_t n = static_cast<size_t>(info_.grid.voxel_count()) * static_cast<size_t>(info_.fields[k].components);
    if (fields[k].values.size() != n) return {ErrorCode::bad_argument, json_path_ + ": field " + info_.fields[k].name + " has the wrong size"};
    static_assert(sizeof(float) == 4);
    if (!host_is_little_endian()) return {ErrorCode::unsupported, "big-endian hosts are not supported by the writer"};
    out.write(reinterpret_cast<const char*>(fields[k].values.data()), static_cast<std::streamsize>(n * 4));
  }
  if (!out) return {ErrorCode::io, file.string() + ": write failed"};
  ++next_step_;
  return {};
}

Status RawJsonWriter::finish() {
  if (next_step_ != info_.times.size()) return {ErrorCode::bad_argument, json_path_ + ": not all steps written"};
  json j;
  j["version"] = 1;
  j["dims"] = {info_.grid.dims[0], info_.grid.dims[1], info_.grid.dims[2]};
  j["dtype"] = "f32";
  j["endian"] = "little";
  if (info_.grid.rectilinear) {
    j["coordinates"] = {{"x", info_.grid.coords[0]}, {"y", info_.grid.coords[1]}, {"z", info_.grid.coords[2]}};
  } else {
    j["origin"] = {info_.grid.origin[0], info_.grid.origin[1], info_.grid.origin[2]};
    j["spacing"] = {info_.grid.spacing[0], info_.grid.spacing[1], info_.grid.spacing[2]};
  }
  j["fields"] = json::array();
  for (const auto& f : info_.fields) j["fields"].push_back({{"name", f.name}, {"components", f.components}, {"units", f.units}});
  j["time"] = info_.times;
  j["steps"] = info_.step_files;
  const std::string tmp = json_path_ + ".tmp";
  {
    std::ofstream out(tmp, std::ios::trunc);
    out << j.dump(1) << "\n";
    if (!out) return {ErrorCode::io, json_path_ + ": write failed (is its folder there and writable?)"};
  }
  std::error_code ec;
  std::filesystem::rename(tmp, json_path_, ec);
  if (ec) return {ErrorCode::io, json_path_ + ": rename failed: " + ec.message()};
  return {};
}

}  // namespace tvz::formats
