// Reader of legacy VTK files (.vtk): DATASET STRUCTURED_POINTS and RECTILINEAR_GRID, ASCII or
// BINARY (always big-endian), following VTK's "VTK File Formats" (simple legacy formats) and
// what vtkDataReader accepts.
//
// Open walks the whole file once: header lines are parsed, binary arrays are skipped by their
// declared size (checked against the file size), ascii arrays are tokenized and checked, so a
// file that opens can be read. POINT_DATA arrays (SCALARS, VECTORS, NORMALS, TENSORS,
// TEXTURE_COORDINATES, COLOR_SCALARS and FIELD arrays) are the fields; CELL_DATA, dataset FIELD
// data, lookup tables, id arrays and the METADATA blocks after arrays (component names,
// information keys) are skipped.
#include <algorithm>
#include <charconv>
#include <cctype>
#include <cmath>
#include <cstring>
#include <fstream>

#include "formats/dataset.hpp"
#include "formats/io.hpp"

namespace tvz::formats {

namespace {

constexpr size_t kMaxLine = 4096;  // header lines; VTK itself limits them to 256 characters

// Buffered sequential reader with absolute positions (binary arrays are located by offset).
class Cursor {
 public:
  Status open(const std::string& path) {
    path_ = path;
    auto size = file_size(path);
    if (!size) return size.error();
    size_ = *size;
    in_.open(path, std::ios::binary);
    if (!in_) return {ErrorCode::io, path + ": cannot open"};
    return {};
  }
  uint64_t size() const { return size_; }
  uint64_t tell() const { return buf_at_ + i_; }
  bool eof() { return peek() < 0; }
  int peek() {
    if (i_ == buf_.size() && !fill()) return -1;
    return static_cast<unsigned char>(buf_[i_]);
  }
  int get() {
    const int c = peek();
    if (c >= 0) ++i_;
    return c;
  }
  void seek(uint64_t pos) {
    buf_at_ = std::min(pos, size_);
    buf_.clear();
    i_ = 0;
    in_.clear();
    in_.seekg(static_cast<std::streamoff>(buf_at_));
  }
  // Rest of the current line without its '\n' (and '\r'); false at end of file or when longer
  // than kMaxLine.
  bool line(std::string* out) {
    out->clear();
    if (eof()) return false;
    while (true) {
      const int c = get();
      if (c < 0 || c == '\n') break;
      if (out->size() >= kMaxLine) return false;
      *out += static_cast<char>(c);
    }
    if (!out->empty() && out->back() == '\r') out->pop_back();
    return true;
  }
  // Next whitespace-separated token (empty at end of file); `max` bounds its length.
  std::string token(size_t max = 256) {
    std::string t;
    while (true) {
      const int c = peek();
      if (c < 0) return t;
      if (!std::isspace(c)) break;
      ++i_;
    }
    while (true) {
      const int c = peek();
      if (c < 0 || std::isspace(c)) break;
      if (t.size() >= max) return t;
      t += static_cast<char>(c);
      ++i_;
    }
    return t;
  }

 private:
  bool fill() {
    buf_at_ += buf_.size();
    buf_.resize(1 << 16);
    i_ = 0;
    in_.read(buf_.data(), static_cast<std::streamsize>(buf_.size()));
    buf_.resize(static_cast<size_t>(std::max<std::streamsize>(in_.gcount(), 0)));
    return !buf_.empty();
  }
  std::string path_;
  std::ifstream in_;
  uint64_t size_ = 0;
  std::vector<char> buf_;
  uint64_t buf_at_ = 0;  // file offset of buf_[0]
  size_t i_ = 0;
};

std::vector<std::string> words(std::string_view s) {
  std::vector<std::string> out;
  size_t i = 0;
  while (i < s.size()) {
    while (i < s.size() && std::isspace(static_cast<unsigned char>(s[i]))) ++i;
    const size_t b = i;
    while (i < s.size() && !std::isspace(static_cast<unsigned char>(s[i]))) ++i;
    if (i > b) out.emplace_back(s.substr(b, i - b));
  }
  return out;
}

bool parse_number(std::string_view tok, double* out) {
  if (!tok.empty() && tok[0] == '+') tok.remove_prefix(1);
  auto [ptr, ec] = std::from_chars(tok.data(), tok.data() + tok.size(), *out);
  return !tok.empty() && ec == std::errc() && ptr == tok.data() + tok.size();
}

bool parse_count(std::string_view tok, int64_t* out) {
  auto [ptr, ec] = std::from_chars(tok.data(), tok.data() + tok.size(), *out);
  return !tok.empty() && ec == std::errc() && ptr == tok.data() + tok.size();
}

std::optional<DType> legacy_type(const std::string& name) {
  static const std::pair<const char*, DType> names[] = {
      {"unsigned_char", DType::u8},  {"char", DType::i8},          {"signed_char", DType::i8},
      {"unsigned_short", DType::u16}, {"short", DType::i16},        {"unsigned_int", DType::u32},
      {"int", DType::i32},            {"unsigned_long", DType::u64}, {"long", DType::i64},
      {"vtktypeuint64", DType::u64},  {"vtktypeint64", DType::i64},  {"vtkidtype", DType::i64},
      {"float", DType::f32},          {"double", DType::f64},
  };
  const std::string n = to_lower(name);
  for (const auto& [k, t] : names)
    if (n == k) return t;
  return std::nullopt;
}

struct LegacyArray {
  std::string name;
  int components = 1;
  DType type = DType::f32;
  uint64_t offset = 0;  // first byte of the data (binary) or of the text before the first value
};

class LegacyDataset final : public Dataset {
 public:
  LegacyDataset(DatasetInfo info, bool binary, std::vector<LegacyArray> arrays) : binary_(binary), arrays_(std::move(arrays)) {
    info_ = std::move(info);
  }
  Result<FieldData> read(size_t step, size_t field) override;

 private:
  bool binary_ = false;
  std::vector<LegacyArray> arrays_;  // one per field
};

struct Parser {
  const std::string& path;
  Cursor in;
  bool binary = false;

  Error err(ErrorCode code, const std::string& what) {
    return Error{code, path + ": " + what + " (at byte " + std::to_string(in.tell()) + ")"};
  }

  // Reads (ascii) or skips (binary) `count` values of type `t` at the cursor, optionally keeping
  // them as doubles. Binary sizes are checked against the file before anything is read.
  Status values(uint64_t count, DType t, const std::string& what, std::vector<double>* keep) {
    if (binary) {
      uint64_t bytes = 0;
      const uint64_t at = in.tell();
      if (mul_overflows(count, dtype_size(t), &bytes) || at > in.size() || bytes > in.size() - at)
        return err(ErrorCode::truncated, what + ": needs " + std::to_string(count) + " values of " + dtype_name(t) +
                                             ", beyond the end of the file");
      if (keep) {
        auto raw = read_range(path, at, bytes);
        if (!raw) return raw.error();
        keep->resize(static_cast<size_t>(count));
        for (uint64_t i = 0; i < count; ++i) {
          const uint8_t* p = raw->data() + i * dtype_size(t);
          uint8_t b[8];
          std::copy(p, p + dtype_size(t), b);
          if (host_is_little_endian()) std::reverse(b, b + dtype_size(t));
          double v = 0;
          switch (t) {
            case DType::f64: { double d; std::memcpy(&d, b, 8); v = d; break; }
            case DType::f32: { float f; std::memcpy(&f, b, 4); v = f; break; }
            default: { float f; convert_to_float(p, t, host_is_little_endian(), 1, &f); v = f; break; }
          }
          (*keep)[static_cast<size_t>(i)] = v;
        }
      }
      in.seek(at + bytes);
      return {};
    }
    if (keep) keep->reserve(static_cast<size_t>(std::min<uint64_t>(count, in.size() / 2 + 1)));
    for (uint64_t i = 0; i < count; ++i) {
      const std::string tok = in.token();
      if (tok.empty())
        return err(ErrorCode::truncated, what + ": file ends after " + std::to_string(i) + " of " + std::to_string(count) + " values");
      double v = 0;
      if (!parse_number(tok, &v)) return err(ErrorCode::syntax, what + ": value " + std::to_string(i) + " '" + tok + "' is not a number");
      if (keep) keep->push_back(v);
    }
    return {};
  }

  // "name type [n]" style line after a keyword.
  Result<std::vector<std::string>> params(const std::string& keyword, size_t min_words) {
    std::string l;
    if (!in.line(&l)) return err(ErrorCode::truncated, keyword + " line cut short or too long");
    auto w = words(l);
    if (w.size() < min_words) return err(ErrorCode::syntax, keyword + " needs " + std::to_string(min_words) + " parameters, got \"" + l + "\"");
    return w;
  }

  Result<DType> type_of(const std::string& name, const std::string& what) {
    if (to_lower(name) == "bit") return err(ErrorCode::unsupported, what + ": bit arrays are not read");
    auto t = legacy_type(name);
    if (!t) return err(ErrorCode::bad_dtype, what + ": unknown data type \"" + name + "\"");
    return *t;
  }

  Result<int64_t> count_of(const std::string& tok, const std::string& what) {
    int64_t n = 0;
    if (!parse_count(tok, &n)) return err(ErrorCode::syntax, what + ": '" + tok + "' is not an integer");
    if (n < 0 || n > kMaxVoxels) return err(ErrorCode::bad_dims, what + ": count " + tok + " outside 0.." + std::to_string(kMaxVoxels));
    return n;
  }

  // The METADATA block VTK 5.1 writers put after an array (SCALARS, VECTORS, FIELD arrays,
  // coordinates alike), if one follows the array's data at the cursor: "METADATA", an optional
  // "COMPONENT_NAMES" with one line per component (an unnamed component is an empty line), an
  // optional "INFORMATION n" with n keys, then the empty line that closes the block. tvz keeps
  // no array metadata, so the block is checked for shape and skipped; a block cut short or with
  // a line of another shape is an error naming the array.
  Status metadata_after(const std::string& what, int64_t components) {
    const uint64_t at = in.tell();
    if (to_lower(in.token(16)) != "metadata") {
      in.seek(at);
      return {};
    }
    std::string l;
    if (!in.line(&l) || !trim(l).empty()) return err(ErrorCode::syntax, what + ": METADATA line has more on it");
    bool names = false, info = false;
    while (true) {
      if (!in.line(&l)) return err(ErrorCode::truncated, what + ": METADATA block ends without the empty line that closes it");
      const auto w = words(l);
      if (w.empty()) return {};
      const std::string k = to_lower(w[0]);
      if (k == "component_names" && w.size() == 1 && !names && !info) {
        names = true;
        for (int64_t c = 0; c < components; ++c)
          if (!in.line(&l))
            return err(ErrorCode::truncated, what + ": METADATA COMPONENT_NAMES ends after " + std::to_string(c) + " of " +
                                                 std::to_string(components) + " names");
        continue;
      }
      if (k == "information" && !info) {
        info = true;
        int64_t n = 0;
        if (w.size() != 2 || !parse_count(w[1], &n) || n < 0)
          return err(ErrorCode::syntax, what + ": METADATA line \"" + l + "\", expected INFORMATION <number of keys>");
        for (int64_t i = 0; i < n; ++i) TVZ_TRY(information_key(what, i, n));
        continue;
      }
      return err(ErrorCode::syntax, what + ": METADATA line \"" + l +
                                        "\", expected COMPONENT_NAMES, INFORMATION n or the empty line that ends the block");
    }
  }

  // Key `i` of `n` of a METADATA INFORMATION list: "NAME key LOCATION class", then "DATA ...".
  Status information_key(const std::string& what, int64_t i, int64_t n) {
    const std::string which = what + ": METADATA INFORMATION key " + std::to_string(i + 1) + " of " + std::to_string(n);
    std::string l;
    if (!in.line(&l)) return err(ErrorCode::truncated, which + ": file ends before its NAME line");
    auto w = words(l);
    if (!is_name_line(w)) return err(ErrorCode::syntax, which + ": \"" + l + "\", expected NAME <key> LOCATION <class>");
    const std::string key = w[1];
    if (!in.line(&l)) return err(ErrorCode::truncated, which + " (" + key + "): file ends before its DATA line");
    w = words(l);
    if (w.empty() || w[0] != "DATA") return err(ErrorCode::syntax, which + " (" + key + "): \"" + l + "\", expected DATA <value>");
    // "DATA <count>" is an integer key or the length of a string-vector key whose strings follow,
    // one per line; the file does not say which. VTK encodes strings without blanks, so the
    // strings are taken when `count` blank-free lines follow and the block goes on after them as
    // it must (the next key's NAME line, or after the last key the closing empty line).
    int64_t count = 0;
    if (w.size() != 2 || !parse_count(w[1], &count) || count <= 0) return {};
    const bool last = i + 1 == n;
    auto continues = [&] {
      std::string next;
      return in.line(&next) && (last ? words(next).empty() : is_name_line(words(next)));
    };
    const uint64_t at = in.tell();
    bool strings = true;
    for (int64_t c = 0; c < count && strings; ++c) strings = in.line(&l) && words(l).size() <= 1;
    if (strings) {
      const uint64_t after = in.tell();
      if (continues()) {
        in.seek(after);
        return {};
      }
    }
    const bool ended = in.eof();
    in.seek(at);
    if (continues()) {  // an integer key
      in.seek(at);
      return {};
    }
    if (ended)
      return err(ErrorCode::truncated, which + " (" + key + "): file ends inside the DATA of " + w[1] + " strings");
    return err(ErrorCode::syntax, which + " (" + key + "): DATA " + w[1] + " is followed neither by " + w[1] +
                                      " strings nor by " + (last ? "the empty line that ends the block" : "the next key's NAME line"));
  }

  static bool is_name_line(const std::vector<std::string>& w) { return w.size() == 4 && w[0] == "NAME" && w[2] == "LOCATION"; }
};

}  // namespace

Result<DatasetPtr> open_vtk_legacy(const std::string& path) {
  Parser p{path, Cursor{}, false};
  TVZ_TRY(p.in.open(path));
  std::string l;
  if (!p.in.line(&l) || !l.starts_with("# vtk DataFile Version"))
    return Error{ErrorCode::bad_magic, path + ": first line is not \"# vtk DataFile Version x.y\" (not a legacy VTK file)"};
  {
    double version = 0;
    auto w = words(l.substr(22));
    if (w.empty() || !parse_number(w[0], &version))
      return Error{ErrorCode::syntax, path + ": unreadable version in \"" + l + "\""};
    if (version >= 6.0) return Error{ErrorCode::bad_version, path + ": legacy VTK version " + w[0] + ", tvz reads versions up to 5.x"};
  }
  if (!p.in.line(&l)) return p.err(ErrorCode::truncated, "title line missing or longer than 4096 characters");
  const std::string mode = to_lower(p.in.token());
  if (mode == "binary") p.binary = true;
  else if (mode != "ascii") return p.err(ErrorCode::syntax, "third line \"" + mode + "\", expected ASCII or BINARY");
  if (to_lower(p.in.token()) != "dataset") return p.err(ErrorCode::syntax, "expected DATASET");
  const std::string kind = to_lower(p.in.token());
  if (kind != "structured_points" && kind != "rectilinear_grid")
    return p.err(ErrorCode::unsupported, "DATASET " + kind + "; tvz reads STRUCTURED_POINTS and RECTILINEAR_GRID");
  const bool rect = kind == "rectilinear_grid";

  Grid g;
  g.rectilinear = rect;
  bool have_dims = false, have_coords[3] = {false, false, false};
  std::vector<LegacyArray> arrays;
  std::vector<FieldInfo> fields;
  int total_components = 0;
  enum class Section { geometry, points, cells } section = Section::geometry;
  int64_t section_count = 0;  // tuples of the current POINT_DATA / CELL_DATA section

  // One attribute array of `tuples` x `comps` values at the cursor: a field when in POINT_DATA
  // and `is_field`, otherwise skipped.
  auto take = [&](const std::string& name, int64_t comps, DType t, bool is_field, const std::string& what) -> Status {
    if (comps < 1 || comps > 16) return p.err(ErrorCode::unsupported, what + ": " + std::to_string(comps) + " components, expected 1 to 16");
    uint64_t count = 0;
    if (mul_overflows(static_cast<uint64_t>(section_count), static_cast<uint64_t>(comps), &count))
      return p.err(ErrorCode::bad_dims, what + ": size overflows");
    LegacyArray a{name, static_cast<int>(comps), t, p.in.tell()};
    TVZ_TRY(p.values(count, t, what, nullptr));
    TVZ_TRY(p.metadata_after(what, comps));
    if (is_field && section == Section::points) {
      arrays.push_back(a);
      fields.push_back(FieldInfo{name, static_cast<int>(comps), "", t});
      total_components += static_cast<int>(comps);
    }
    return {};
  };

  // FIELD name n, then n arrays "name components tuples type" (NULL_ARRAY: no data).
  auto field_block = [&](bool dataset_level) -> Status {
    auto w = p.params("FIELD", 2);
    if (!w) return w.error();
    auto n = p.count_of((*w)[1], "FIELD " + (*w)[0]);
    if (!n) return n.error();
    for (int64_t k = 0; k < *n; ++k) {
      const std::string name = p.in.token();
      if (name.empty()) return p.err(ErrorCode::truncated, "FIELD " + (*w)[0] + ": file ends before array " + std::to_string(k));
      if (name == "NULL_ARRAY") continue;
      auto aw = p.params("FIELD array " + name, 3);
      if (!aw) return aw.error();
      auto comps = p.count_of((*aw)[0], "FIELD array " + name);
      if (!comps) return comps.error();
      auto tuples = p.count_of((*aw)[1], "FIELD array " + name);
      if (!tuples) return tuples.error();
      auto t = p.type_of((*aw)[2], "FIELD array " + name);
      if (!t) return t.error();
      if (!dataset_level && *tuples != section_count)
        return p.err(ErrorCode::corrupt, "FIELD array " + name + " has " + (*aw)[1] + " tuples, the section has " + std::to_string(section_count));
      const int64_t saved = section_count;
      section_count = *tuples;
      Status st = take(name, *comps, *t, !dataset_level, "FIELD array " + name);
      section_count = saved;
      TVZ_TRY(st);
    }
    return {};
  };

  while (true) {
    const std::string key_raw = p.in.token();
    if (key_raw.empty()) break;
    const std::string key = to_lower(key_raw);
    if (key == "metadata")  // blocks that follow an array were taken with it
      return p.err(ErrorCode::syntax, "METADATA block that follows no array");
    if (key == "field") {
      TVZ_TRY(field_block(section == Section::geometry));
      continue;
    }
    if (key == "point_data" || key == "cell_data") {
      if (!have_dims) return p.err(ErrorCode::syntax, key_raw + " before DIMENSIONS");
      auto w = p.params(key_raw, 1);
      if (!w) return w.error();
      auto n = p.count_of((*w)[0], key_raw);
      if (!n) return n.error();
      if (key == "point_data" && *n != g.voxel_count())
        return p.err(ErrorCode::corrupt, "POINT_DATA " + (*w)[0] + ", DIMENSIONS give " + std::to_string(g.voxel_count()) + " points");
      section = key == "point_data" ? Section::points : Section::cells;
      section_count = *n;
      continue;
    }
    if (section == Section::geometry) {
      if (key == "dimensions") {
        auto w = p.params("DIMENSIONS", 3);
        if (!w) return w.error();
        for (int a = 0; a < 3; ++a) {
          int64_t d = 0;
          if (!parse_count((*w)[a], &d)) {
            if ((*w)[a].find_first_not_of("+-0123456789") == std::string::npos) return p.err(ErrorCode::bad_dims, "DIMENSIONS value '" + (*w)[a] + "' out of range");
            return p.err(ErrorCode::syntax, "DIMENSIONS value '" + (*w)[a] + "' is not an integer");
          }
          g.dims[a] = d;
        }
        Grid dims_only;
        dims_only.dims = g.dims;
        TVZ_TRY(validate_grid(dims_only, path, 1));
        have_dims = true;
        continue;
      }
      if (!rect && (key == "origin" || key == "spacing" || key == "aspect_ratio")) {
        auto w = p.params(key_raw, 3);
        if (!w) return w.error();
        for (int a = 0; a < 3; ++a) {
          double v = 0;
          if (!parse_number((*w)[a], &v)) return p.err(ErrorCode::syntax, key_raw + " value '" + (*w)[a] + "' is not a number");
          (key == "origin" ? g.origin : g.spacing)[a] = v;
        }
        continue;
      }
      if (rect && (key == "x_coordinates" || key == "y_coordinates" || key == "z_coordinates")) {
        const int a = key[0] - 'x';
        if (!have_dims) return p.err(ErrorCode::syntax, key_raw + " before DIMENSIONS");
        auto w = p.params(key_raw, 2);
        if (!w) return w.error();
        auto n = p.count_of((*w)[0], key_raw);
        if (!n) return n.error();
        if (*n != g.dims[a])
          return p.err(ErrorCode::corrupt, key_raw + " " + (*w)[0] + ", DIMENSIONS give " + std::to_string(g.dims[a]));
        auto t = p.type_of((*w)[1], key_raw);
        if (!t) return t.error();
        TVZ_TRY(p.values(static_cast<uint64_t>(*n), *t, key_raw, &g.coords[a]));
        TVZ_TRY(p.metadata_after(key_raw, 1));
        have_coords[a] = true;
        continue;
      }
      return p.err(ErrorCode::syntax, "unexpected keyword \"" + key_raw + "\" in the DATASET " + kind + " part");
    }
    // Attributes of a POINT_DATA or CELL_DATA section.
    if (key == "scalars") {
      auto w = p.params("SCALARS", 2);
      if (!w) return w.error();
      auto t = p.type_of((*w)[1], "SCALARS " + (*w)[0]);
      if (!t) return t.error();
      int64_t comps = 1;
      if (w->size() > 2) {
        auto c = p.count_of((*w)[2], "SCALARS " + (*w)[0]);
        if (!c) return c.error();
        comps = *c;
      }
      // LOOKUP_TABLE is optional in what vtkDataReader accepts; binary data start after its line.
      const uint64_t after = p.in.tell();
      if (to_lower(p.in.token(16)) == "lookup_table") {
        std::string rest;
        if (!p.in.line(&rest)) return p.err(ErrorCode::truncated, "LOOKUP_TABLE line cut short");
      } else {
        p.in.seek(after);
      }
      TVZ_TRY(take((*w)[0], comps, *t, true, "SCALARS " + (*w)[0]));
      continue;
    }
    if (key == "vectors" || key == "normals" || key == "tensors" || key == "tensors6") {
      auto w = p.params(key_raw, 2);
      if (!w) return w.error();
      auto t = p.type_of((*w)[1], key_raw + " " + (*w)[0]);
      if (!t) return t.error();
      const int comps = key == "tensors" ? 9 : key == "tensors6" ? 6 : 3;
      TVZ_TRY(take((*w)[0], comps, *t, true, key_raw + " " + (*w)[0]));
      continue;
    }
    if (key == "texture_coordinates") {
      auto w = p.params(key_raw, 3);
      if (!w) return w.error();
      auto c = p.count_of((*w)[1], key_raw + " " + (*w)[0]);
      if (!c) return c.error();
      auto t = p.type_of((*w)[2], key_raw + " " + (*w)[0]);
      if (!t) return t.error();
      TVZ_TRY(take((*w)[0], *c, *t, true, key_raw + " " + (*w)[0]));
      continue;
    }
    if (key == "color_scalars") {  // ascii floats in [0,1], binary unsigned chars
      auto w = p.params(key_raw, 2);
      if (!w) return w.error();
      auto c = p.count_of((*w)[1], key_raw + " " + (*w)[0]);
      if (!c) return c.error();
      TVZ_TRY(take((*w)[0], *c, p.binary ? DType::u8 : DType::f32, true, key_raw + " " + (*w)[0]));
      continue;
    }
    if (key == "lookup_table") {  // a colour table: size x RGBA, not a field
      auto w = p.params(key_raw, 2);
      if (!w) return w.error();
      auto n = p.count_of((*w)[1], "LOOKUP_TABLE " + (*w)[0]);
      if (!n) return n.error();
      const int64_t saved = section_count;
      section_count = *n;
      Status st = take((*w)[0], 4, p.binary ? DType::u8 : DType::f32, false, "LOOKUP_TABLE " + (*w)[0]);
      section_count = saved;
      TVZ_TRY(st);
      continue;
    }
    if (key == "global_ids" || key == "pedigree_ids") {
      auto w = p.params(key_raw, 2);
      if (!w) return w.error();
      auto t = p.type_of((*w)[1], key_raw + " " + (*w)[0]);
      if (!t) return t.error();
      TVZ_TRY(take((*w)[0], 1, *t, false, key_raw + " " + (*w)[0]));
      continue;
    }
    return p.err(ErrorCode::syntax, "unexpected keyword \"" + key_raw + "\" in a " +
                                        (section == Section::points ? "POINT_DATA" : "CELL_DATA") + " section");
  }

  if (!have_dims) return Error{ErrorCode::syntax, path + ": no DIMENSIONS line"};
  if (rect) {
    for (int a = 0; a < 3; ++a)
      if (!have_coords[a]) return Error{ErrorCode::syntax, path + ": no " + std::string(1, "XYZ"[a]) + "_COORDINATES"};
    for (int a = 0; a < 3; ++a) g.origin[a] = g.coords[a][0];
  }
  if (arrays.empty()) return Error{ErrorCode::unsupported, path + ": no POINT_DATA arrays (CELL_DATA is not read)"};
  TVZ_TRY(validate_grid(g, path, total_components));
  DatasetInfo info;
  info.format = "vtk-legacy";
  info.path = path;
  info.grid = std::move(g);
  info.fields = std::move(fields);
  info.times = {0.0};
  info.step_files = {path};
  return DatasetPtr(std::make_unique<LegacyDataset>(std::move(info), p.binary, std::move(arrays)));
}

Result<FieldData> LegacyDataset::read(size_t step, size_t field) {
  if (step >= step_count() || field >= arrays_.size())
    return Error{ErrorCode::bad_argument, info_.path + ": step " + std::to_string(step) + " field " + std::to_string(field) +
                                              " out of range (1 step, " + std::to_string(arrays_.size()) + " fields)"};
  const LegacyArray& a = arrays_[field];
  const uint64_t count = static_cast<uint64_t>(info_.grid.voxel_count()) * static_cast<uint64_t>(a.components);
  const std::string what = "array \"" + a.name + "\"";
  FieldData out;
  out.components = a.components;
  if (binary_) {
    auto raw = read_range(info_.path, a.offset, count * dtype_size(a.type));
    if (!raw) return raw.error();
    out.values.resize(static_cast<size_t>(count));
    convert_to_float(raw->data(), a.type, host_is_little_endian(), static_cast<size_t>(count), out.values.data());
    return out;
  }
  // Open tokenized these values already, so `count` is bounded by the file size; check again in
  // case the file changed since.
  auto size = file_size(info_.path);
  if (!size) return size.error();
  if (count > *size / 2 + 1) return Error{ErrorCode::truncated, info_.path + ": " + what + " no longer fits the file"};
  Parser p{info_.path, Cursor{}, false};
  TVZ_TRY(p.in.open(info_.path));
  p.in.seek(a.offset);
  out.values.resize(static_cast<size_t>(count));
  for (uint64_t i = 0; i < count; ++i) {
    const std::string tok = p.in.token();
    double v = 0;
    if (tok.empty()) return p.err(ErrorCode::truncated, what + ": file ends after " + std::to_string(i) + " values");
    if (!parse_number(tok, &v)) return p.err(ErrorCode::syntax, what + ": value " + std::to_string(i) + " '" + tok + "' is not a number");
    out.values[static_cast<size_t>(i)] = static_cast<float>(v);
  }
  return out;
}

}  // namespace tvz::formats
