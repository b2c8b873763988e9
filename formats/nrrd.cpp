// NRRD reader and writer (teem's "nearly raw raster data", http://teem.sourceforge.net/nrrd/format.html).
//
// Reader outline: read the header text (attached: up to the first empty line; detached .nhdr: the
// whole file), parse the fields we need, decide the role of each axis (an optional 3-component
// vector axis first, three space axes, an optional time axis last), then locate the data pieces
// (one file, a `data file: LIST`, or a printf-style range) and check each against its file size,
// so that read() never allocates more than the files can hold. Unknown fields and key/value pairs
// are ignored, as teem ignores key/values; anything tvz cannot represent is rejected by name.
#include <unistd.h>
#include <zlib.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>

#include "formats/dataset.hpp"
#include "formats/io.hpp"
#include "formats/writers.hpp"

namespace tvz::formats {

namespace {

constexpr uint64_t kFirstHeaderChunk = 64ull << 10;
constexpr uint64_t kMaxHeaderBytes = 16ull << 20;  // detached headers with long LISTs included
constexpr int kMaxNrrdDimension = 16;              // NRRD_DIM_MAX in teem
constexpr uint64_t kMaxDataFiles = 1u << 20;
constexpr uint64_t kMaxSteps = 100'000;  // every step costs a name and a time in DatasetInfo
// deflate cannot expand by more than ~1032:1, so a compressed piece claiming more is lying; this
// bound is what keeps a tiny hostile file from making inflate allocate gigabytes.
constexpr uint64_t kMaxInflateRatio = 1032;

enum class Encoding { raw, gzip, ascii, hex };

struct Piece {
  std::string file;
  uint64_t file_size = 0;
  uint64_t offset = 0;  // raw: first data byte; others: first byte of the encoded stream
};

class NrrdDataset final : public Dataset {
 public:
  DType dtype = DType::f32;
  bool swap = false;
  Encoding encoding = Encoding::raw;
  uint64_t byte_skip = 0;  // gzip only: bytes to drop from the decompressed stream
  uint64_t piece_elems = 0;
  uint64_t step_elems = 0;
  std::vector<Piece> pieces;

  Result<FieldData> read(size_t step, size_t field) override {
    if (step >= step_count() || field >= info_.fields.size())
      return Error{ErrorCode::bad_argument, info_.path + ": step " + std::to_string(step) + " field " +
                                                std::to_string(field) + " out of range (" +
                                                std::to_string(step_count()) + " steps, 1 field)"};
    FieldData out;
    out.components = info_.fields[0].components;
    out.values.resize(static_cast<size_t>(step_elems));
    const uint64_t begin = static_cast<uint64_t>(step) * step_elems, end = begin + step_elems;
    for (uint64_t p = begin / piece_elems; p < pieces.size() && p * piece_elems < end; ++p) {
      const uint64_t p0 = p * piece_elems;
      const uint64_t e0 = std::max(begin, p0) - p0, e1 = std::min(end, p0 + piece_elems) - p0;
      TVZ_TRY(decode_piece(p, e0, e1, out.values.data() + (p0 + e0 - begin)));
    }
    return out;
  }

 private:
  // Elements [e0, e1) of piece `index`, converted to float into dst. Encoded pieces are decoded
  // whole and kept, so reading the steps of one compressed file in turn inflates it once, not
  // once per step.
  Status decode_piece(uint64_t index, uint64_t e0, uint64_t e1, float* dst) {
    const Piece& p = pieces[index];
    const uint64_t es = dtype_size(dtype);
    if (encoding == Encoding::raw) {
      auto bytes = read_range(p.file, p.offset + e0 * es, (e1 - e0) * es);
      if (!bytes) return bytes.error();
      convert_to_float(bytes->data(), dtype, swap, static_cast<size_t>(e1 - e0), dst);
      return {};
    }
    if (cached_piece_ != index) {
      cached_piece_ = UINT64_MAX;
      cache_.assign(static_cast<size_t>(piece_elems), 0.f);
      TVZ_TRY(decode_whole(p, cache_.data()));
      cached_piece_ = index;
    }
    std::copy(cache_.begin() + static_cast<std::ptrdiff_t>(e0), cache_.begin() + static_cast<std::ptrdiff_t>(e1), dst);
    return {};
  }

  Status decode_whole(const Piece& p, float* dst) {
    const uint64_t es = dtype_size(dtype);
    auto stream = read_range(p.file, p.offset, p.file_size - p.offset);
    if (!stream) return stream.error();
    if (encoding == Encoding::gzip) {
      // teem writes a gzip wrapper; some other writers put a bare zlib stream under "gzip".
      const bool gz = stream->size() >= 2 && (*stream)[0] == 0x1f && (*stream)[1] == 0x8b;
      auto data = inflate_exact(stream->data(), stream->size(), static_cast<size_t>(byte_skip + piece_elems * es),
                                gz, where(p) + " (gzip data at offset " + std::to_string(p.offset) + ")");
      if (!data) return data.error();
      convert_to_float(data->data() + byte_skip, dtype, swap, static_cast<size_t>(piece_elems), dst);
      return {};
    }
    if (encoding == Encoding::hex) return decode_hex(p, *stream, 0, piece_elems, dst);
    return decode_ascii(p, *stream, 0, piece_elems, dst);
  }

  std::vector<float> cache_;
  uint64_t cached_piece_ = UINT64_MAX;

  // A piece's file for a message: for a detached header the header first, since the sizes the
  // data falls short of are written there.
  std::string where(const Piece& p) const { return p.file == info_.path ? p.file : info_.path + ": data file " + p.file; }

  Status decode_hex(const Piece& p, const std::vector<uint8_t>& text, uint64_t e0, uint64_t e1, float* dst) {
    const uint64_t es = dtype_size(dtype);
    const uint64_t need = e1 * es;
    std::vector<uint8_t> bytes;
    bytes.reserve(static_cast<size_t>(need));
    int nibbles = 0;
    unsigned acc = 0;
    for (size_t i = 0; i < text.size() && bytes.size() < need; ++i) {
      const int c = text[i];
      if (std::isspace(c)) continue;
      int v = -1;
      if (c >= '0' && c <= '9') v = c - '0';
      else if (c >= 'a' && c <= 'f') v = c - 'a' + 10;
      else if (c >= 'A' && c <= 'F') v = c - 'A' + 10;
      if (v < 0)
        return {ErrorCode::syntax, where(p) + ": hex data: unexpected character at offset " +
                                       std::to_string(p.offset + i) + ", expected 0-9 or a-f"};
      acc = (acc << 4) | static_cast<unsigned>(v);
      if (++nibbles == 2) {
        bytes.push_back(static_cast<uint8_t>(acc));
        nibbles = 0;
        acc = 0;
      }
    }
    if (bytes.size() < need)
      return {ErrorCode::truncated, where(p) + ": hex data holds " + std::to_string(bytes.size()) + " bytes, the header needs " +
                                        std::to_string(piece_elems * es)};
    convert_to_float(bytes.data() + e0 * es, dtype, swap, static_cast<size_t>(e1 - e0), dst);
    return {};
  }

  Status decode_ascii(const Piece& p, const std::vector<uint8_t>& text, uint64_t e0, uint64_t e1, float* dst) {
    // Values are separated by whitespace or commas; strtod needs a terminated string.
    std::string s(text.begin(), text.end());
    const char* c = s.c_str();
    const char* const end = c + s.size();
    for (uint64_t i = 0; i < e1; ++i) {
      while (c < end && (std::isspace(static_cast<unsigned char>(*c)) || *c == ',')) ++c;
      if (c >= end)
        return {ErrorCode::truncated, where(p) + ": ascii data holds " + std::to_string(i) + " values, the header needs " +
                                          std::to_string(piece_elems)};
      char* stop = nullptr;
      const double v = std::strtod(c, &stop);
      if (stop == c || (stop < end && !std::isspace(static_cast<unsigned char>(*stop)) && *stop != ','))
        return {ErrorCode::syntax, where(p) + ": ascii data: value " + std::to_string(i) + " at offset " +
                                       std::to_string(p.offset + static_cast<uint64_t>(c - s.c_str())) +
                                       " is not a number"};
      if (i >= e0) dst[i - e0] = static_cast<float>(v);
      c = stop;
    }
    return {};
  }
};

Error syntax_error(const std::string& path, const std::string& what) { return Error{ErrorCode::syntax, path + ": " + what}; }

std::vector<std::string> split_words(std::string_view s) {
  std::vector<std::string> out;
  size_t i = 0;
  while (i < s.size()) {
    while (i < s.size() && std::isspace(static_cast<unsigned char>(s[i]))) ++i;
    size_t j = i;
    while (j < s.size() && !std::isspace(static_cast<unsigned char>(s[j]))) ++j;
    if (j > i) out.emplace_back(s.substr(i, j - i));
    i = j;
  }
  return out;
}

bool parse_int(std::string_view s, int64_t* out) {
  const std::string t(s);
  if (t.empty()) return false;
  errno = 0;
  char* end = nullptr;
  const long long v = std::strtoll(t.c_str(), &end, 10);
  if (errno == ERANGE || end == t.c_str() || *end != '\0') return false;
  *out = v;
  return true;
}

// Doubles as NRRD writes them: decimal, "nan", "inf" (teem also writes "NaN").
bool parse_double(std::string_view s, double* out) {
  const std::string t(s);
  if (t.empty()) return false;
  char* end = nullptr;
  const double v = std::strtod(t.c_str(), &end);
  if (end == t.c_str() || *end != '\0') return false;
  *out = v;
  return true;
}

// "(a,b,c)" → {a, b, c}; false on anything else.
bool parse_vector(std::string_view s, std::vector<double>* out) {
  s = trim(s);
  if (s.size() < 2 || s.front() != '(' || s.back() != ')') return false;
  s = s.substr(1, s.size() - 2);
  out->clear();
  while (true) {
    const size_t comma = s.find(',');
    double v;
    if (!parse_double(trim(s.substr(0, comma)), &v)) return false;
    out->push_back(v);
    if (comma == std::string_view::npos) break;
    s = s.substr(comma + 1);
  }
  return true;
}

// Splits a space-directions description into "none" or "(...)" groups (spaces may sit inside).
bool split_vectors(std::string_view s, std::vector<std::string>* out) {
  size_t i = 0;
  while (true) {
    while (i < s.size() && std::isspace(static_cast<unsigned char>(s[i]))) ++i;
    if (i >= s.size()) return true;
    if (s[i] == '(') {
      const size_t close = s.find(')', i);
      if (close == std::string_view::npos) return false;
      out->emplace_back(s.substr(i, close - i + 1));
      i = close + 1;
    } else {
      size_t j = i;
      while (j < s.size() && !std::isspace(static_cast<unsigned char>(s[j]))) ++j;
      out->emplace_back(s.substr(i, j - i));
      i = j;
    }
  }
}

// All NRRD spellings of the element types (teem's nrrdType airEnum equivalents).
std::optional<DType> nrrd_type(std::string_view desc) {
  std::string n;
  for (const auto& w : split_words(to_lower(desc))) n += (n.empty() ? "" : " ") + w;
  struct Alias { const char* name; DType t; };
  static const Alias aliases[] = {
      {"signed char", DType::i8}, {"int8", DType::i8}, {"int8_t", DType::i8}, {"char", DType::i8},
      {"uchar", DType::u8}, {"unsigned char", DType::u8}, {"uint8", DType::u8}, {"uint8_t", DType::u8},
      {"short", DType::i16}, {"short int", DType::i16}, {"signed short", DType::i16},
      {"signed short int", DType::i16}, {"int16", DType::i16}, {"int16_t", DType::i16},
      {"ushort", DType::u16}, {"unsigned short", DType::u16}, {"unsigned short int", DType::u16},
      {"uint16", DType::u16}, {"uint16_t", DType::u16},
      {"int", DType::i32}, {"signed int", DType::i32}, {"int32", DType::i32}, {"int32_t", DType::i32},
      {"uint", DType::u32}, {"unsigned int", DType::u32}, {"uint32", DType::u32}, {"uint32_t", DType::u32},
      {"longlong", DType::i64}, {"long long", DType::i64}, {"long long int", DType::i64},
      {"signed long long", DType::i64}, {"signed long long int", DType::i64}, {"int64", DType::i64},
      {"int64_t", DType::i64},
      {"ulonglong", DType::u64}, {"unsigned long long", DType::u64}, {"unsigned long long int", DType::u64},
      {"uint64", DType::u64}, {"uint64_t", DType::u64},
      {"float", DType::f32}, {"double", DType::f64},
  };
  for (const auto& a : aliases)
    if (n == a.name) return a.t;
  return std::nullopt;
}

// Header text and where the attached data begins.
struct HeaderText {
  std::vector<std::string> lines;  // without line terminators; lines[0] is the magic
  uint64_t data_offset = 0;        // byte after the empty line ending the header (file size if none)
};

Result<HeaderText> read_header(const std::string& path, uint64_t fsize) {
  uint64_t want = std::min(fsize, kFirstHeaderChunk);
  while (true) {
    auto bytes = read_range(path, 0, want);
    if (!bytes) return bytes.error();
    HeaderText h;
    size_t pos = 0;
    bool ended = false;
    while (pos < bytes->size()) {
      const auto* begin = bytes->data() + pos;
      const auto* nl = static_cast<const uint8_t*>(std::memchr(begin, '\n', bytes->size() - pos));
      if (!nl && want < fsize) break;  // line cut off by the chunk: read more
      const size_t len = nl ? static_cast<size_t>(nl - begin) : bytes->size() - pos;
      std::string line(reinterpret_cast<const char*>(begin), len);
      if (!line.empty() && line.back() == '\r') line.pop_back();
      pos += len + (nl ? 1 : 0);
      if (h.lines.empty() && !line.starts_with("NRRD"))
        return Error{ErrorCode::bad_magic, path + ": not a NRRD file (expected the magic \"NRRD000x\" on the first line)"};
      if (line.empty() && !h.lines.empty()) {
        ended = true;
        break;
      }
      h.lines.push_back(std::move(line));
    }
    if (h.lines.empty() && fsize == 0) return Error{ErrorCode::bad_magic, path + ": empty file, expected a NRRD header"};
    if (ended || want == fsize) {
      h.data_offset = ended ? pos : fsize;
      return h;
    }
    if (want >= kMaxHeaderBytes)
      return Error{ErrorCode::too_large, path + ": header longer than " + std::to_string(kMaxHeaderBytes) +
                                             " bytes (no empty line ends it)"};
    want = std::min(fsize, kMaxHeaderBytes);
  }
}

// A printf-style data file pattern with one integer conversion (%d, %03d, %i, %u ...).
Result<std::string> expand_pattern(const std::string& path, const std::string& pattern, long long i) {
  size_t pct = std::string::npos, count = 0;
  for (size_t k = 0; k < pattern.size(); ++k) {
    if (pattern[k] != '%') continue;
    if (k + 1 < pattern.size() && pattern[k + 1] == '%') {
      ++k;
      continue;
    }
    pct = k;
    ++count;
  }
  if (count != 1) return syntax_error(path, "data file pattern \"" + pattern + "\" must hold exactly one %d-style conversion");
  size_t k = pct + 1;
  while (k < pattern.size() && (std::isdigit(static_cast<unsigned char>(pattern[k])) || pattern[k] == '-')) ++k;
  if (k >= pattern.size() || (pattern[k] != 'd' && pattern[k] != 'i' && pattern[k] != 'u'))
    return syntax_error(path, "data file pattern \"" + pattern + "\": only %d, %i or %u with a width are allowed");
  if (k - pct > 4) return syntax_error(path, "data file pattern \"" + pattern + "\": field width too large");
  const std::string fmt = pattern.substr(0, k) + "lld" + pattern.substr(k + 1);
  char buf[4096];
  const int w = std::snprintf(buf, sizeof buf, fmt.c_str(), i);
  if (w < 0 || static_cast<size_t>(w) >= sizeof buf) return syntax_error(path, "data file pattern expands to a name too long");
  return std::string(buf);
}

bool is_vector_kind(const std::string& k) {
  return k == "vector" || k == "3-vector" || k == "covariant-vector" || k == "normal";
}
bool is_space_kind(const std::string& k) { return k == "domain" || k == "space" || k == "none" || k == "???"; }
bool is_time_kind(const std::string& k) { return k == "time" || k == "domain" || k == "none" || k == "???"; }

// Moves the file pointer past `lines` newlines starting at `offset`.
Result<uint64_t> skip_lines(const std::string& file, uint64_t fsize, uint64_t offset, int64_t lines) {
  if (lines == 0) return offset;
  std::ifstream in(file, std::ios::binary);
  if (!in) return Error{ErrorCode::io, file + ": cannot open"};
  in.seekg(static_cast<std::streamoff>(offset));
  char buf[8192];
  int64_t seen = 0;
  uint64_t pos = offset;
  while (pos < fsize) {
    in.read(buf, sizeof buf);
    const auto got = static_cast<size_t>(in.gcount());
    if (got == 0) break;
    for (size_t i = 0; i < got; ++i)
      if (buf[i] == '\n' && ++seen == lines) return pos + i + 1;
    pos += got;
  }
  return Error{ErrorCode::truncated, file + ": \"line skip: " + std::to_string(lines) + "\" but only " +
                                         std::to_string(seen) + " lines follow offset " + std::to_string(offset)};
}

Result<DatasetPtr> parse(const std::string& path, uint64_t fsize) {
  auto header = read_header(path, fsize);
  if (!header) return header.error();
  const auto& lines = header->lines;
  const std::string& magic = lines[0];
  if (magic.size() != 8 && magic != "NRRD00.01")
    return Error{ErrorCode::bad_magic, path + ": first line \"" + magic.substr(0, 40) + "\" is not a NRRD magic (NRRD000x)"};
  if (magic != "NRRD00.01" && !(magic.starts_with("NRRD000") && magic[7] >= '1' && magic[7] <= '5'))
    return Error{ErrorCode::bad_version, path + ": magic \"" + magic + "\": this reader knows NRRD0001 to NRRD0005"};

  std::map<std::string, std::string> f;  // normalized field name → description
  std::vector<std::string> list_files;
  bool list_form = false;
  for (size_t i = 1; i < lines.size(); ++i) {
    const std::string& line = lines[i];
    if (line.starts_with("#")) continue;
    const size_t colon = line.find(':');
    if (colon == std::string::npos)
      return syntax_error(path, "header line " + std::to_string(i + 1) + " \"" + line.substr(0, 60) +
                                    "\" is not \"<field>: <desc>\", \"<key>:=<value>\" or a # comment");
    if (colon + 1 < line.size() && line[colon + 1] == '=') continue;  // key/value pair
    std::string name;
    for (char c : to_lower(line.substr(0, colon)))
      if (c != ' ' && c != '\t') name += c;
    const std::string desc(trim(std::string_view(line).substr(colon + 1)));
    if (f.count(name)) return syntax_error(path, "field \"" + name + "\" given twice (line " + std::to_string(i + 1) + ")");
    f[name] = desc;
    if (name == "datafile" && desc.starts_with("LIST")) {
      // Everything after "data file: LIST" is the list of file names.
      list_form = true;
      for (size_t k = i + 1; k < lines.size(); ++k)
        if (!trim(lines[k]).empty()) list_files.emplace_back(trim(lines[k]));
      break;
    }
  }
  auto get = [&](const char* name) -> const std::string* {
    auto it = f.find(name);
    return it == f.end() ? nullptr : &it->second;
  };

  // Basic fields.
  const std::string* s_dim = get("dimension");
  const std::string* s_type = get("type");
  const std::string* s_sizes = get("sizes");
  const std::string* s_enc = get("encoding");
  if (!s_dim || !s_type || !s_sizes || !s_enc)
    return syntax_error(path, std::string("required field \"") +
                                  (!s_dim ? "dimension" : !s_type ? "type" : !s_sizes ? "sizes" : "encoding") + "\" missing");
  int64_t dim = 0;
  if (!parse_int(*s_dim, &dim)) return syntax_error(path, "dimension \"" + *s_dim + "\" is not an integer");
  if (dim < 1 || dim > kMaxNrrdDimension)
    return Error{ErrorCode::bad_dims, path + ": dimension " + std::to_string(dim) + ", expected 1 to 16"};
  const std::string type_l = to_lower(*s_type);
  if (type_l == "block") return Error{ErrorCode::unsupported, path + ": type \"block\" (opaque blocks) cannot be read as numbers"};
  const auto dtype = nrrd_type(*s_type);
  if (!dtype) return Error{ErrorCode::bad_dtype, path + ": type \"" + s_type->substr(0, 40) + "\" is not a NRRD type"};
  const std::string enc_l = to_lower(*s_enc);
  Encoding enc;
  if (enc_l == "raw") enc = Encoding::raw;
  else if (enc_l == "gzip" || enc_l == "gz") enc = Encoding::gzip;
  else if (enc_l == "ascii" || enc_l == "text" || enc_l == "txt") enc = Encoding::ascii;
  else if (enc_l == "hex") enc = Encoding::hex;
  else if (enc_l == "bzip2" || enc_l == "bz2") return Error{ErrorCode::unsupported, path + ": encoding bzip2 is not supported (re-save with \"unu save -e gzip\")"};
  else return syntax_error(path, "encoding \"" + s_enc->substr(0, 40) + "\" is not raw, gzip, ascii, hex or bzip2");
  const size_t es = dtype_size(*dtype);
  bool swap = false;
  if (const std::string* e = get("endian")) {
    const std::string el = to_lower(*e);
    if (el != "little" && el != "big") return syntax_error(path, "endian \"" + e->substr(0, 40) + "\", expected little or big");
    swap = (el == "big") == host_is_little_endian();
  } else if (es > 1 && enc != Encoding::ascii) {
    return syntax_error(path, "field \"endian\" missing: required for " + type_l + " data with " + enc_l + " encoding");
  }

  // Per-axis fields.
  const size_t n = static_cast<size_t>(dim);
  auto per_axis = [&](const char* name, std::vector<std::string>* out) -> Status {
    const std::string* s = get(name);
    if (!s) return {};
    *out = split_words(*s);
    if (out->size() != n)
      return syntax_error(path, std::string(name) + " has " + std::to_string(out->size()) + " entries, dimension is " + std::to_string(n));
    return {};
  };
  std::vector<std::string> w_sizes, w_spacings, w_kinds, w_mins, w_dirs;
  TVZ_TRY(per_axis("sizes", &w_sizes));
  TVZ_TRY(per_axis("spacings", &w_spacings));
  TVZ_TRY(per_axis("kinds", &w_kinds));
  TVZ_TRY(per_axis("axismins", &w_mins));
  std::vector<int64_t> sizes(n);
  for (size_t a = 0; a < n; ++a) {
    if (!parse_int(w_sizes[a], &sizes[a]))
      return syntax_error(path, "sizes entry " + std::to_string(a) + " \"" + w_sizes[a].substr(0, 40) + "\" is not an integer");
    if (sizes[a] <= 0)
      return Error{ErrorCode::bad_dims, path + ": size of axis " + std::to_string(a) + " is " + std::to_string(sizes[a]) +
                                            ", expected a positive count"};
  }
  uint64_t total = 1;  // elements; the byte count is checked once the axis roles are known
  for (size_t a = 0; a < n; ++a)
    if (mul_overflows(total, static_cast<uint64_t>(sizes[a]), &total))
      return Error{ErrorCode::bad_dims, path + ": sizes \"" + *s_sizes + "\" overflow a 64-bit count"};
  std::vector<double> spacings(n, std::nan("")), mins(n, std::nan(""));
  for (size_t a = 0; a < w_spacings.size(); ++a)
    if (!parse_double(w_spacings[a], &spacings[a]))
      return syntax_error(path, "spacings entry " + std::to_string(a) + " \"" + w_spacings[a].substr(0, 40) + "\" is not a number");
  for (size_t a = 0; a < w_mins.size(); ++a)
    if (!parse_double(w_mins[a], &mins[a]))
      return syntax_error(path, "axis mins entry " + std::to_string(a) + " \"" + w_mins[a].substr(0, 40) + "\" is not a number");
  for (auto& k : w_kinds) k = to_lower(k);

  // Space.
  int space_dim = 0;
  if (const std::string* s = get("space")) {
    static const char* k3[] = {"right-anterior-superior", "ras", "left-anterior-superior", "las",
                               "left-posterior-superior", "lps", "scanner-xyz", "3d-right-handed", "3d-left-handed"};
    static const char* k4[] = {"right-anterior-superior-time", "rast", "left-anterior-superior-time", "last",
                               "left-posterior-superior-time", "lpst", "scanner-xyz-time", "3d-right-handed-time",
                               "3d-left-handed-time"};
    const std::string sl = to_lower(*s);
    for (const char* k : k3) if (sl == k) space_dim = 3;
    for (const char* k : k4) if (sl == k) space_dim = 4;
    if (sl == "right-up" || sl == "right-down") space_dim = 2;
    if (space_dim == 0) return syntax_error(path, "space \"" + s->substr(0, 40) + "\" is not a NRRD space name");
  }
  if (const std::string* s = get("spacedimension")) {
    int64_t sd = 0;
    if (!parse_int(*s, &sd) || sd < 1) return syntax_error(path, "space dimension \"" + s->substr(0, 40) + "\" is not a positive integer");
    if (space_dim != 0 && sd != space_dim) return syntax_error(path, "\"space\" and \"space dimension\" disagree");
    space_dim = static_cast<int>(std::min<int64_t>(sd, 1000));
  }
  const bool has_space = space_dim != 0;
  if (!has_space && (get("spacedirections") || get("spaceorigin")))
    return syntax_error(path, "space directions/origin given without \"space\" or \"space dimension\"");
  if (has_space && space_dim != 3)
    return Error{ErrorCode::unsupported, path + ": space dimension " + std::to_string(space_dim) + ": tvz reads volumes in 3D space"};
  std::vector<std::optional<std::array<double, 3>>> dirs(n);
  if (const std::string* s = get("spacedirections")) {
    std::vector<std::string> groups;
    if (!split_vectors(*s, &groups) || groups.size() != n)
      return syntax_error(path, "space directions must hold " + std::to_string(n) + " entries, \"none\" or (x,y,z)");
    for (size_t a = 0; a < n; ++a) {
      if (to_lower(groups[a]) == "none") continue;
      std::vector<double> v;
      if (!parse_vector(groups[a], &v) || v.size() != 3)
        return syntax_error(path, "space direction " + std::to_string(a) + " \"" + groups[a].substr(0, 60) + "\", expected (x,y,z) or none");
      for (double d : v)
        if (!std::isfinite(d)) return Error{ErrorCode::not_finite, path + ": space direction of axis " + std::to_string(a) + " is not finite"};
      dirs[a] = std::array<double, 3>{v[0], v[1], v[2]};
    }
  }
  std::array<double, 3> origin{0, 0, 0};
  bool has_origin = false;
  if (const std::string* s = get("spaceorigin")) {
    std::vector<double> v;
    if (!parse_vector(*s, &v) || v.size() != 3) return syntax_error(path, "space origin \"" + s->substr(0, 60) + "\", expected (x,y,z)");
    for (int a = 0; a < 3; ++a) {
      if (!std::isfinite(v[a])) return Error{ErrorCode::not_finite, path + ": space origin is not finite"};
      origin[a] = v[a];
    }
    has_origin = true;
  }

  // Axis roles: [component] x y z [time]. Without kinds a 4D array could be either a vector
  // volume or a scalar series; guessing would silently misread one as the other. One layout is
  // taken: `unu make -s 3 X Y Z` writes a vector volume with no kinds, and an axis 0 of 3 samples
  // that has neither a space direction nor a spacing (teem gives non-spatial axes spacing nan)
  // is not measured in space, so it is the components; the reader says so in a notice.
  std::string vector_notice;
  if (n >= 4 && w_kinds.empty()) {
    const bool spatial0 = dirs[0].has_value() || std::isfinite(spacings[0]);
    if (n != 4 || sizes[0] != 3 || spatial0)
      return Error{ErrorCode::unsupported,
                   path + ": dimension " + std::to_string(n) +
                       " without \"kinds\": say which axis is the vector (first, kind vector) "
                       "or time (last, kind time), e.g. with unu axinfo -k" +
                       (n != 4 ? std::string()
                        : sizes[0] != 3
                            ? " (axis 0 has " + std::to_string(sizes[0]) + " samples; only a first axis of 3 is taken as a 3-vector)"
                            : " (axis 0 has 3 samples but a " + std::string(dirs[0] ? "space direction" : "spacing") +
                                  ", as an x axis would)")};
    vector_notice = path + ": no \"kinds\" field; axis 0 (3 samples, no spacing or space direction) is read as the "
                           "components of a 3-vector field on a " + w_sizes[1] + " x " + w_sizes[2] + " x " + w_sizes[3] +
                    " grid (say so with unu axinfo -a 0 -k vector; if axis 0 is x and axis 3 time, unu axinfo -a 3 -k time)";
  }
  const bool vector_axis = !vector_notice.empty() || (n >= 4 && !w_kinds.empty() && is_vector_kind(w_kinds[0]));
  const size_t first_space = vector_axis ? 1 : 0;
  if (!w_kinds.empty() && w_kinds[0].ends_with("vector") && !is_vector_kind(w_kinds[0]))
    return Error{ErrorCode::unsupported, path + ": axis 0 kind \"" + w_kinds[0] + "\": only 3-component vectors are read"};
  if (vector_axis && sizes[0] != 3)
    return Error{ErrorCode::unsupported, path + ": axis 0 is a " + w_kinds[0] + " axis of size " + std::to_string(sizes[0]) +
                                             ", tvz reads 3-component vectors only"};
  if (n != first_space + 3 && n != first_space + 4)
    return Error{ErrorCode::unsupported, path + ": dimension " + std::to_string(n) +
                                             ": tvz reads 3D volumes (dimension 3), 3-vector volumes (dimension 4, vector axis first), "
                                             "optionally with a time axis last"};
  const bool time_axis = n == first_space + 4;
  for (size_t a = first_space; a < first_space + 3; ++a) {
    if (!w_kinds.empty() && !is_space_kind(w_kinds[a]))
      return Error{ErrorCode::unsupported, path + ": axis " + std::to_string(a) + " has kind \"" + w_kinds[a] +
                                               "\", expected a space axis (a vector axis must come first, kind vector)"};
    if (has_space && get("spacedirections") && !dirs[a])
      return Error{ErrorCode::unsupported, path + ": space axis " + std::to_string(a) + " has no space direction"};
  }
  if (vector_axis && dirs[0]) return syntax_error(path, "the vector axis 0 has a space direction, expected none");
  if (time_axis) {
    const size_t t = first_space + 3;
    if (!w_kinds.empty() && !is_time_kind(w_kinds[t]))
      return Error{ErrorCode::unsupported, path + ": axis " + std::to_string(t) + " has kind \"" + w_kinds[t] +
                                               "\", expected time (the only axis allowed after x, y, z)"};
    if (dirs[t]) return Error{ErrorCode::unsupported, path + ": 4 space axes; the last axis must be time (space direction none)"};
  }

  // Grid.
  static const char* axis_name[3] = {"x", "y", "z"};
  Grid g;
  for (int k = 0; k < 3; ++k) {
    const size_t a = first_space + static_cast<size_t>(k);
    g.dims[k] = sizes[a];
    if (dirs[a]) {
      const auto& v = *dirs[a];
      const double len = std::abs(v[k]);
      for (int j = 0; j < 3; ++j)
        if (j != k && std::abs(v[j]) > 1e-9 * len)
          return Error{ErrorCode::unsupported, path + ": space direction of axis " + std::to_string(a) + " (" + w_sizes[a] +
                                                   " samples along " + axis_name[k] +
                                                   ") is not aligned with that axis: tvz reads axis-aligned grids only "
                                                   "(resample first, e.g. with unu resample or a ParaView filter)"};
      if (!std::isnan(spacings[a]))
        return syntax_error(path, "axis " + std::to_string(a) + " has both a spacing and a space direction");
      if (v[k] < 0)
        return Error{ErrorCode::unsupported, path + ": space direction of axis " + std::to_string(a) +
                                                 " points backwards; tvz needs increasing coordinates (flip the axis with unu flip)"};
      g.spacing[k] = v[k];
    } else if (!w_spacings.empty()) {
      if (!std::isfinite(spacings[a]))
        return Error{ErrorCode::not_finite, path + ": spacing of axis " + std::to_string(a) + " (" + axis_name[k] + ") is \"" +
                                                w_spacings[a] + "\", expected a finite number"};
      if (spacings[a] < 0)
        return Error{ErrorCode::unsupported, path + ": spacing of axis " + std::to_string(a) +
                                                 " is negative; tvz needs increasing coordinates (flip the axis with unu flip)"};
      g.spacing[k] = spacings[a];
    }
    if (has_origin) g.origin[k] = origin[k];
    else if (std::isfinite(mins[a])) g.origin[k] = mins[a];
  }
  const int comps = vector_axis ? 3 : 1;
  TVZ_TRY(validate_grid(g, path, comps));
  const uint64_t step_elems = static_cast<uint64_t>(g.voxel_count()) * static_cast<uint64_t>(comps);
  const uint64_t steps = time_axis ? static_cast<uint64_t>(sizes[first_space + 3]) : 1;
  if (steps > kMaxSteps)
    return Error{ErrorCode::too_large, path + ": " + std::to_string(steps) + " time steps, more than the " + std::to_string(kMaxSteps) + " allowed"};
  uint64_t total_bytes = 0;
  if (mul_overflows(step_elems, steps, &total) || mul_overflows(total, es, &total_bytes))
    return Error{ErrorCode::bad_dims, path + ": sizes \"" + *s_sizes + "\" overflow a 64-bit byte count"};

  // Skips.
  int64_t line_skip = 0, byte_skip = 0;
  if (const std::string* s = get("lineskip"))
    if (!parse_int(*s, &line_skip) || line_skip < 0) return syntax_error(path, "line skip \"" + s->substr(0, 40) + "\", expected an integer >= 0");
  if (const std::string* s = get("byteskip"))
    if (!parse_int(*s, &byte_skip) || byte_skip < -1) return syntax_error(path, "byte skip \"" + s->substr(0, 40) + "\", expected an integer >= -1");
  if (byte_skip == -1 && enc != Encoding::raw)
    return Error{ErrorCode::unsupported, path + ": \"byte skip: -1\" is only defined for raw encoding"};
  if (byte_skip > 0 && (enc == Encoding::ascii || enc == Encoding::hex))
    return Error{ErrorCode::unsupported, path + ": byte skip with " + enc_l + " encoding (use line skip)"};

  // Data files.
  std::vector<std::string> files;
  int64_t subdim = dim - 1;
  if (const std::string* s = get("datafile")) {
    const auto words = split_words(*s);
    bool pattern_form = false;
    int64_t lo = 0, hi = 0, step = 0;
    if (!list_form && (words.size() == 4 || words.size() == 5) && words[0].find('%') != std::string::npos &&
        parse_int(words[1], &lo) && parse_int(words[2], &hi) && parse_int(words[3], &step))
      pattern_form = true;
    if (list_form || pattern_form) {
      const size_t sub_at = list_form ? 1 : 4;
      if (words.size() > sub_at + 1) return syntax_error(path, "data file \"" + s->substr(0, 60) + "\": too many words");
      if (words.size() == sub_at + 1 && (!parse_int(words[sub_at], &subdim) || subdim < 1 || subdim > dim))
        return syntax_error(path, "data file: subdimension \"" + words[sub_at] + "\", expected 1 to " + std::to_string(dim));
      uint64_t expect = 1;
      for (size_t a = static_cast<size_t>(subdim); a < n; ++a)
        if (mul_overflows(expect, static_cast<uint64_t>(sizes[a]), &expect) || expect > kMaxDataFiles)
          return Error{ErrorCode::too_large, path + ": more than " + std::to_string(kMaxDataFiles) + " data files"};
      if (pattern_form) {
        if (step == 0 || (step > 0 && lo > hi) || (step < 0 && lo < hi))
          return syntax_error(path, "data file range " + words[1] + " " + words[2] + " " + words[3] + " is empty or endless");
        // hi − lo can overflow int64 for absurd ranges: compute in 128 bits.
        const __int128 span = static_cast<__int128>(hi) - static_cast<__int128>(lo);
        const __int128 count128 = span / step + 1;
        if (count128 > static_cast<__int128>(kMaxDataFiles))
          return Error{ErrorCode::too_large, path + ": more than " + std::to_string(kMaxDataFiles) + " data files"};
        const uint64_t count = static_cast<uint64_t>(count128);
        if (count != expect)
          return Error{ErrorCode::bad_dims, path + ": data file range names " + std::to_string(count) + " files, sizes need " +
                                                std::to_string(expect)};
        for (uint64_t i = 0; i < count; ++i) {
          auto name = expand_pattern(path, words[0], lo + static_cast<long long>(i) * step);
          if (!name) return name.error();
          files.push_back(*name);
        }
      } else {
        if (list_files.size() != expect)
          return Error{ErrorCode::bad_dims, path + ": data file LIST names " + std::to_string(list_files.size()) +
                                                " files, sizes need " + std::to_string(expect)};
        files = list_files;
      }
    } else {
      if (s->empty()) return syntax_error(path, "data file name is empty");
      files.push_back(*s);  // a single name may contain spaces
    }
    for (auto& name : files) {
      if (name == "-") return Error{ErrorCode::unsupported, path + ": data file \"-\" (stdin) cannot be read"};
      name = resolve_relative(path, name);
    }
  }

  auto ds = std::make_unique<NrrdDataset>();
  ds->dtype = *dtype;
  ds->swap = swap;
  ds->encoding = enc;
  ds->byte_skip = enc == Encoding::gzip ? static_cast<uint64_t>(byte_skip) : 0;
  ds->step_elems = step_elems;
  const uint64_t npieces = files.empty() ? 1 : files.size();
  ds->piece_elems = total / npieces;
  const uint64_t piece_bytes = ds->piece_elems * es;
  for (uint64_t p = 0; p < npieces; ++p) {
    Piece pc;
    pc.file = files.empty() ? path : files[p];
    if (files.empty()) {
      pc.file_size = fsize;
      pc.offset = header->data_offset;
    } else {
      auto sz = file_size(pc.file);
      if (!sz) return Error{ErrorCode::io, path + ": data file: " + sz.error().message};
      pc.file_size = *sz;
    }
    auto off = skip_lines(pc.file, pc.file_size, pc.offset, line_skip);
    if (!off) return off.error();
    pc.offset = *off;
    const uint64_t avail = pc.file_size - pc.offset;
    // Sizes come from the header the user opened: a message about them names it first.
    const std::string what = (files.empty() ? pc.file : path + ": data file " + pc.file) + ": " + enc_l +
                             " data at offset " + std::to_string(pc.offset);
    switch (enc) {
      case Encoding::raw:
        if (byte_skip == -1) {
          if (avail < piece_bytes)
            return Error{ErrorCode::truncated, what + ": " + std::to_string(avail) + " bytes, the header needs " + std::to_string(piece_bytes)};
          pc.offset = pc.file_size - piece_bytes;
        } else if (static_cast<uint64_t>(byte_skip) > avail || avail - static_cast<uint64_t>(byte_skip) < piece_bytes) {
          return Error{ErrorCode::truncated, what + ": " + std::to_string(avail) + " bytes, the header needs " +
                                                 (byte_skip > 0 ? std::to_string(byte_skip) + " (byte skip) + " : std::string()) +
                                                 std::to_string(piece_bytes) + " (sizes x " + std::to_string(es) + " bytes)"};
        } else {
          pc.offset += static_cast<uint64_t>(byte_skip);
        }
        break;
      case Encoding::gzip: {
        uint64_t bound = 0;
        if (mul_overflows(avail, kMaxInflateRatio, &bound) || avail == 0 ||
            bound + 1024 < piece_bytes + static_cast<uint64_t>(byte_skip))
          return Error{ErrorCode::truncated, what + ": " + std::to_string(avail) + " compressed bytes cannot hold the " +
                                                 std::to_string(piece_bytes) + " bytes the header declares"};
        break;
      }
      case Encoding::ascii:
        if (ds->piece_elems > 0 && avail < 2 * ds->piece_elems - 1)
          return Error{ErrorCode::truncated, what + ": " + std::to_string(avail) + " bytes of text cannot hold the " +
                                                 std::to_string(ds->piece_elems) + " values the header declares"};
        break;
      case Encoding::hex:
        if (avail / 2 < piece_bytes)
          return Error{ErrorCode::truncated, what + ": " + std::to_string(avail) + " hex digits cannot hold the " +
                                                 std::to_string(piece_bytes) + " bytes the header declares"};
        break;
    }
    ds->pieces.push_back(std::move(pc));
  }

  DatasetInfo& info = const_cast<DatasetInfo&>(ds->info());
  if (!vector_notice.empty()) info.notices.push_back(std::move(vector_notice));
  info.format = "nrrd";
  info.path = path;
  info.grid = g;
  FieldInfo fi;
  const std::string* content = get("content");
  fi.name = content && !content->empty() ? *content : "value";
  fi.components = comps;
  fi.stored = *dtype;
  if (const std::string* u = get("sampleunits")) {
    std::string_view uv = trim(*u);
    if (uv.size() >= 2 && uv.front() == '"' && uv.back() == '"') uv = uv.substr(1, uv.size() - 2);
    fi.units = std::string(uv);
  }
  info.fields.push_back(std::move(fi));
  double t0 = 0, dt = 1;
  if (time_axis) {
    const size_t t = first_space + 3;
    if (std::isfinite(mins[t])) t0 = mins[t];
    if (std::isfinite(spacings[t]) && spacings[t] > 0) dt = spacings[t];
  }
  for (uint64_t s = 0; s < steps; ++s) {
    info.times.push_back(t0 + static_cast<double>(s) * dt);
    info.step_files.push_back(ds->pieces[std::min<uint64_t>(s * step_elems / ds->piece_elems, npieces - 1)].file);
  }
  for (size_t s = 1; s < info.times.size(); ++s)
    if (!(info.times[s] > info.times[s - 1]))
      return Error{ErrorCode::non_monotone, path + ": time axis: step " + std::to_string(s) + " is not after step " + std::to_string(s - 1)};
  return DatasetPtr(std::move(ds));
}

std::string fmt_double(double v) {
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return buf;
}

}  // namespace

Result<DatasetPtr> open_nrrd(const std::string& path) {
  auto fsize = file_size(path);
  if (!fsize) return fsize.error();
  try {
    return parse(path, *fsize);
  } catch (const std::bad_alloc&) {
    return Error{ErrorCode::too_large, path + ": out of memory while reading the header"};
  } catch (const std::exception& e) {
    return Error{ErrorCode::io, path + ": " + e.what()};
  }
}

Status write_nrrd(const std::string& path, const Grid& grid, const NamedField& field, bool gzip) {
  if (!field.data) return {ErrorCode::bad_argument, path + ": no field data given"};
  const int comps = field.data->components;
  if (comps != 1 && comps != 3)
    return {ErrorCode::unsupported, path + ": field \"" + field.name + "\" has " + std::to_string(comps) +
                                        " components; the NRRD writer handles scalars and 3-vectors"};
  if (grid.rectilinear)
    return {ErrorCode::unsupported, path + ": NRRD cannot hold a rectilinear grid's coordinates (resample to uniform, or write .vtr)"};
  TVZ_TRY(validate_grid(grid, path, comps));
  const uint64_t n = static_cast<uint64_t>(grid.voxel_count()) * static_cast<uint64_t>(comps);
  if (field.data->values.size() != n)
    return {ErrorCode::bad_argument, path + ": field \"" + field.name + "\" has " + std::to_string(field.data->values.size()) +
                                         " values, the grid needs " + std::to_string(n)};

  std::string h = "NRRD0004\n# Complete NRRD file format specification at:\n# http://teem.sourceforge.net/nrrd/format.html\n";
  std::string content;
  for (char c : field.name) content += (c == '\n' || c == '\r') ? ' ' : c;
  if (!trim(content).empty()) h += "content: " + std::string(trim(content)) + "\n";
  h += "type: float\n";
  h += comps == 3 ? "dimension: 4\n" : "dimension: 3\n";
  h += "space dimension: 3\n";
  h += "sizes:" + std::string(comps == 3 ? " 3" : "");
  for (int a = 0; a < 3; ++a) h += " " + std::to_string(grid.dims[a]);
  h += "\nspace directions:" + std::string(comps == 3 ? " none" : "");
  for (int a = 0; a < 3; ++a) {
    std::array<std::string, 3> v{"0", "0", "0"};
    v[a] = fmt_double(grid.spacing[a]);
    h += " (" + v[0] + "," + v[1] + "," + v[2] + ")";
  }
  h += comps == 3 ? "\nkinds: vector domain domain domain\n" : "\nkinds: domain domain domain\n";
  h += std::string("endian: ") + (host_is_little_endian() ? "little" : "big") + "\n";
  h += std::string("encoding: ") + (gzip ? "gzip" : "raw") + "\n";
  h += "space origin: (" + fmt_double(grid.origin[0]) + "," + fmt_double(grid.origin[1]) + "," + fmt_double(grid.origin[2]) + ")\n\n";

  // Written beside the target and renamed over it, so a crash leaves the old file or the new one.
  const std::string tmp = path + ".tmp" + std::to_string(::getpid());
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) return {ErrorCode::io, tmp + ": cannot open for writing"};
    out.write(h.data(), static_cast<std::streamsize>(h.size()));
    const auto* src = reinterpret_cast<const uint8_t*>(field.data->values.data());
    const uint64_t bytes = n * sizeof(float);
    if (!gzip) {
      out.write(reinterpret_cast<const char*>(src), static_cast<std::streamsize>(bytes));
    } else {
      z_stream zs{};
      if (deflateInit2(&zs, 6, Z_DEFLATED, 15 + 16, 8, Z_DEFAULT_STRATEGY) != Z_OK) {
        std::remove(tmp.c_str());
        return {ErrorCode::io, path + ": zlib init failed"};
      }
      std::vector<uint8_t> buf(1 << 20);
      uint64_t done = 0;
      int rc = Z_OK;
      do {
        const uint64_t chunk = std::min<uint64_t>(bytes - done, 1u << 30);
        zs.next_in = const_cast<Bytef*>(src + done);
        zs.avail_in = static_cast<uInt>(chunk);
        done += chunk;
        const int flush = done == bytes ? Z_FINISH : Z_NO_FLUSH;
        do {
          zs.next_out = buf.data();
          zs.avail_out = static_cast<uInt>(buf.size());
          rc = deflate(&zs, flush);
          out.write(reinterpret_cast<const char*>(buf.data()), static_cast<std::streamsize>(buf.size() - zs.avail_out));
        } while (zs.avail_out == 0 && rc != Z_STREAM_END);
      } while (done < bytes);
      deflateEnd(&zs);
      if (rc != Z_STREAM_END) {
        out.close();
        std::remove(tmp.c_str());
        return {ErrorCode::io, path + ": gzip compression failed"};
      }
    }
    out.flush();
    if (!out) {
      out.close();
      std::remove(tmp.c_str());
      return {ErrorCode::io, tmp + ": write failed"};
    }
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) {
    std::remove(tmp.c_str());
    return {ErrorCode::io, path + ": rename failed: " + ec.message()};
  }
  return {};
}

}  // namespace tvz::formats
