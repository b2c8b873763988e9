// Reader of OpenDX native (.dx) files: the format of the seed thesis's data (a boundary-layer DNS
// stored as a series of velocity fields on a rectilinear grid). It follows the "Data Explorer
// Native Files" appendix (B.2) of the OpenDX User's Guide.
//
// Outline:
//   1. Tokenize the header (words, quoted strings, commas; '#' starts a comment) and collect
//      every object definition of the file. Text data ("data follows") is counted while the
//      header is parsed, binary data is only located; nothing but small coordinate arrays is
//      read at open time. Files named by `file f,N` references are parsed the same way, once.
//   2. From the default object (the `default` clause, else the last object of the file) build
//      the steps: a `class field` is one step at time 0, a `class series` has one step per
//      member, in member order, at the member's position. Every step must have the same grid and
//      the same data layout.
//   3. Each field's "positions" must be a gridpositions object, a regulararray, or a product of
//      terms that each run along one axis (gridpositions, regulararray, or an irregular array of
//      n-vectors in which only one component varies). Skewed or fully irregular positions are
//      rejected as unsupported, as are connections-dependent data, groups and multigrids.
//
// Axis convention. DX lists grid counts slowest first: the LAST count varies fastest in the file
// ("counts nx ny nz" with z fastest, as APBS and the thesis data write them). tvz stores x
// fastest. Each DX count axis is mapped to the tvz axis its delta (or the varying component of
// its product term) points along, so with the usual diagonal deltas DX count 0 -> tvz x, count 1
// -> y, count 2 -> z, and the reader transposes the data into x-fastest order. Deltas listed in
// another order (the DX sample series.dx has `counts 2 3 4` with deltas along z, y, x) are
// honoured: physical directions decide, so tvz x is always the physical x coordinate.
//
// Byte order: `msb`/`lsb` as written; binary data with neither defaults to msb, as the DX guide
// specifies for every platform but the DEC Alpha. A `data file f,offset` names a raw data file:
// the offset counts from its first byte. In-file offsets count from the byte after the first
// newline that follows the `end` clause.
#include <algorithm>
#include <array>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "formats/dataset.hpp"
#include "formats/io.hpp"

namespace tvz::formats {

namespace {

constexpr size_t kMaxWordBytes = 4096;       // longest bare word or quoted string in a header
constexpr size_t kMaxObjects = 1 << 20;      // objects in one file
constexpr size_t kMaxListNumbers = 16;       // entries of counts/origin/delta/shape lists
constexpr size_t kMaxFiles = 64;             // files reachable through `file` references
constexpr int kMaxDepth = 32;                // nesting of references (cycles end here)
constexpr int64_t kMaxCoordItems = int64_t{1} << 24;  // items of one irregular product term
constexpr size_t kMaxMembers = 1 << 20;      // members of one series

std::string at(const std::string& path, uint64_t offset) {
  return path + " (byte " + std::to_string(offset) + ")";
}

bool parse_double(const std::string& s, double* out) {
  if (s.empty()) return false;
  char* end = nullptr;
  errno = 0;
  const double d = std::strtod(s.c_str(), &end);
  if (end != s.c_str() + s.size()) return false;
  *out = d;
  return true;
}

bool parse_int(const std::string& s, int64_t* out) {
  if (s.empty()) return false;
  char* end = nullptr;
  errno = 0;
  const long long v = std::strtoll(s.c_str(), &end, 10);
  if (end != s.c_str() + s.size() || errno == ERANGE) return false;
  *out = v;
  return true;
}

bool looks_numeric(const std::string& s) {
  return !s.empty() && (std::isdigit(static_cast<unsigned char>(s[0])) || s[0] == '-' || s[0] == '+' || s[0] == '.');
}

// Buffered forward reader of a file that knows the absolute offset of every byte.
class Scanner {
 public:
  Status open(const std::string& path, uint64_t offset) {
    path_ = path;
    in_.open(path, std::ios::binary);
    if (!in_) return {ErrorCode::io, path + ": cannot open"};
    return seek(offset);
  }
  Status seek(uint64_t offset) {
    in_.clear();
    in_.seekg(static_cast<std::streamoff>(offset));
    if (!in_) return {ErrorCode::io, path_ + ": cannot seek to byte " + std::to_string(offset)};
    buf_off_ = offset;
    pos_ = len_ = 0;
    eof_ = false;
    return {};
  }
  int peek() {
    if (pos_ == len_ && !fill()) return -1;
    return static_cast<unsigned char>(buf_[pos_]);
  }
  int get() {
    const int c = peek();
    if (c >= 0) ++pos_;
    return c;
  }
  uint64_t offset() const { return buf_off_ + pos_; }
  const std::string& path() const { return path_; }

 private:
  bool fill() {
    if (eof_) return false;
    buf_off_ += len_;
    pos_ = 0;
    in_.read(buf_.data(), static_cast<std::streamsize>(buf_.size()));
    len_ = static_cast<size_t>(in_.gcount());
    if (len_ == 0) eof_ = true;
    return len_ > 0;
  }
  std::string path_;
  std::ifstream in_;
  std::vector<char> buf_ = std::vector<char>(1 << 16);
  uint64_t buf_off_ = 0;
  size_t pos_ = 0, len_ = 0;
  bool eof_ = false;
};

enum class Tok { word, string, comma, eof };
struct Token {
  Tok kind = Tok::eof;
  std::string text;
  uint64_t offset = 0;
};

// Header tokenizer with one token of look-ahead.
class Lexer {
 public:
  Status open(const std::string& path, uint64_t offset) { return sc_.open(path, offset); }
  Scanner& scanner() { return sc_; }
  const std::string& path() const { return sc_.path(); }

  Status next(Token& t) {
    if (pushed_) {
      t = std::move(back_);
      pushed_ = false;
      return {};
    }
    return lex(t);
  }
  void push_back(Token t) {
    back_ = std::move(t);
    pushed_ = true;
  }
  Status peek(Token& t) {
    TVZ_TRY(next(t));
    push_back(t);
    return {};
  }
  // Skips the rest of the current line (after `follows` and `end`). Needs no pending token.
  void skip_line() {
    for (int c = sc_.get(); c >= 0 && c != '\n'; c = sc_.get()) {
    }
  }

 private:
  Status lex(Token& t) {
    t.text.clear();
    for (;;) {
      int c = sc_.peek();
      if (c < 0) {
        t.kind = Tok::eof;
        t.offset = sc_.offset();
        return {};
      }
      if (c == '#') {
        skip_line();
        continue;
      }
      if (std::isspace(c)) {
        sc_.get();
        continue;
      }
      break;
    }
    t.offset = sc_.offset();
    int c = sc_.get();
    if (c == ',') {
      t.kind = Tok::comma;
      return {};
    }
    if (c == '"') {
      t.kind = Tok::string;
      for (c = sc_.get(); c != '"'; c = sc_.get()) {
        if (c < 0 || c == '\n')
          return {ErrorCode::syntax, at(sc_.path(), t.offset) + ": unterminated quoted string"};
        if (t.text.size() >= kMaxWordBytes)
          return {ErrorCode::syntax, at(sc_.path(), t.offset) + ": quoted string longer than 4096 bytes"};
        t.text.push_back(static_cast<char>(c));
      }
      return {};
    }
    t.kind = Tok::word;
    t.text.push_back(static_cast<char>(c));
    for (c = sc_.peek(); c >= 0 && !std::isspace(c) && c != ',' && c != '"' && c != '#'; c = sc_.peek()) {
      if (t.text.size() >= kMaxWordBytes)
        return {ErrorCode::syntax, at(sc_.path(), t.offset) + ": word longer than 4096 bytes"};
      t.text.push_back(static_cast<char>(sc_.get()));
    }
    return {};
  }

  Scanner sc_;
  Token back_;
  bool pushed_ = false;
};

// A reference to an object: by number or quoted name, in this file or in another (`file f,N`);
// `file f` alone means that file's default object.
struct Ref {
  std::string file;
  bool has_id = false;
  bool by_name = false;
  int64_t number = 0;
  std::string name;
};

std::string key_of(bool by_name, int64_t number, const std::string& name) {
  return by_name ? "\"" + name + "\"" : std::to_string(number);
}
std::string ref_text(const Ref& r) {
  std::string s = r.has_id ? key_of(r.by_name, r.number, r.name) : "(default object)";
  if (!r.file.empty()) s += " in file \"" + r.file + "\"";
  return s;
}

enum class Cls { field, series, group, multigrid, compositefield, array, constantarray, gridpositions,
                 regulararray, productarray, gridconnections, patharray, mesharray, other };

const char* cls_name(Cls c) {
  switch (c) {
    case Cls::field: return "field";
    case Cls::series: return "series";
    case Cls::group: return "group";
    case Cls::multigrid: return "multigrid";
    case Cls::compositefield: return "compositefield";
    case Cls::array: return "array";
    case Cls::constantarray: return "constantarray";
    case Cls::gridpositions: return "gridpositions";
    case Cls::regulararray: return "regulararray";
    case Cls::productarray: return "productarray";
    case Cls::gridconnections: return "gridconnections";
    case Cls::patharray: return "patharray";
    case Cls::mesharray: return "mesharray";
    case Cls::other: return "unsupported class";
  }
  return "?";
}

struct Encoding {
  bool binary = false;  // text (ascii) unless binary/ieee
  bool msb = true;      // DX's documented default byte order
};

// Where an array's values are.
struct DataLoc {
  enum class Kind { none, follows, offset, file } kind = Kind::none;
  std::string file;      // Kind::file: as written (relative to the header's folder)
  uint64_t offset = 0;   // Kind::offset: in the data section; Kind::file: in that file
  uint64_t abs = 0;      // Kind::follows: absolute offset of the first value in this file
};

struct Member {
  int64_t index = 0;
  bool has_position = false;
  double position = 0;
  Ref value;
  bool has_value = false;
};

struct ObjectDef {
  std::string id;        // as written, for messages
  uint64_t offset = 0;   // where `object` was, for messages
  Cls cls = Cls::other;
  std::string cls_word;  // as written, for messages about unsupported classes
  std::map<std::string, std::string> attributes;  // string-valued attributes only
  // arrays
  std::optional<DType> dtype = DType::f32;
  std::string type_word = "float";
  bool complex = false;
  int64_t rank = 0;
  std::vector<int64_t> shape;
  int64_t items = -1;
  bool has_order = false, has_format = false;
  Encoding enc;
  DataLoc loc;
  // gridpositions / regulararray / gridconnections
  std::vector<int64_t> counts;
  std::vector<double> origin;
  std::vector<std::vector<double>> deltas;
  // productarray
  std::vector<Ref> terms;
  // field
  std::vector<std::pair<std::string, Ref>> components;
  // series / group
  std::vector<Member> members;

  // Values per item (product of shape); call after validation in parse.
  int64_t item_size() const {
    int64_t n = 1;
    for (int64_t s : shape) n *= s;
    return rank == 0 ? 1 : n;
  }
};

struct ParsedFile {
  std::string path;
  uint64_t size = 0;
  std::map<std::string, ObjectDef> objects;
  std::string last_key;
  std::optional<Ref> default_ref;
  bool has_end = false;
  uint64_t data_start = 0;  // first byte of the data section (after `end` and its newline)
};

// Counts (and optionally converts) `n` whitespace-separated numbers starting at the lexer's
// position. Fewer numbers before a non-number word or the end of the file is `truncated`.
template <class T>
Status scan_numbers(Lexer& lx, uint64_t n, const std::string& what, std::vector<T>* out) {
  Token t;
  for (uint64_t k = 0; k < n; ++k) {
    TVZ_TRY(lx.next(t));
    double d = 0;
    if (t.kind != Tok::word || !parse_double(t.text, &d)) {
      const std::string found = t.kind == Tok::eof ? "the end of the file"
                                                   : "\"" + t.text.substr(0, 40) + "\"";
      return {ErrorCode::truncated, at(lx.path(), t.offset) + ": " + what + ": expected " + std::to_string(n) +
                                        " numbers, found " + found + " after " + std::to_string(k)};
    }
    if (out) out->push_back(static_cast<T>(d));
  }
  return {};
}

std::optional<Cls> class_of(const std::string& w) {
  static const std::pair<const char*, Cls> names[] = {
      {"field", Cls::field}, {"series", Cls::series}, {"group", Cls::group}, {"multigrid", Cls::multigrid},
      {"compositefield", Cls::compositefield}, {"array", Cls::array}, {"constantarray", Cls::constantarray},
      {"gridpositions", Cls::gridpositions}, {"regulararray", Cls::regulararray},
      {"productarray", Cls::productarray}, {"gridconnections", Cls::gridconnections},
      {"patharray", Cls::patharray}, {"mesharray", Cls::mesharray}};
  for (const auto& [n, c] : names)
    if (w == n) return c;
  return std::nullopt;
}

bool is_encoding_word(const std::string& w) {
  return w == "msb" || w == "lsb" || w == "text" || w == "ascii" || w == "ieee" || w == "binary";
}

class HeaderParser {
 public:
  HeaderParser(ParsedFile& pf, Lexer& lx) : pf_(pf), lx_(lx) {}

  Status run() {
    Token t;
    for (;;) {
      TVZ_TRY(lx_.next(t));
      if (t.kind == Tok::eof) return {};
      if (t.kind != Tok::word) {
        if (skipping_) continue;
        return syntax(t, "expected a clause keyword, found " + describe(t));
      }
      const std::string kw = to_lower(t.text);
      if (kw == "end") {
        lx_.skip_line();
        pf_.has_end = true;
        pf_.data_start = lx_.scanner().offset();
        return {};
      }
      if (kw == "object") {
        TVZ_TRY(parse_object(t));
        continue;
      }
      if (kw == "default") {
        Ref r;
        TVZ_TRY(parse_ref(r));
        pf_.default_ref = r;
        continue;
      }
      if (skipping_) continue;
      if (kw == "data") {
        TVZ_TRY(parse_data(t));
        continue;
      }
      if (!cur_) return syntax(t, "clause \"" + t.text + "\" outside an object definition");
      TVZ_TRY(parse_clause(t, kw));
    }
  }

 private:
  Status syntax(const Token& t, const std::string& what) {
    return {ErrorCode::syntax, at(pf_.path, t.offset) + ": " + what};
  }
  static std::string describe(const Token& t) {
    switch (t.kind) {
      case Tok::eof: return "the end of the file";
      case Tok::comma: return "\",\"";
      case Tok::string: return "\"" + t.text.substr(0, 40) + "\" (quoted)";
      case Tok::word: return "\"" + t.text.substr(0, 40) + "\"";
    }
    return "?";
  }

  Status expect_int(int64_t* v, const char* what, bool is_count) {
    Token t;
    TVZ_TRY(lx_.next(t));
    if (t.kind != Tok::word || !parse_int(t.text, v)) {
      if (is_count && t.kind == Tok::word && looks_numeric(t.text))
        return {ErrorCode::bad_dims, at(pf_.path, t.offset) + ": " + what + " \"" + t.text.substr(0, 40) +
                                         "\" is not a valid count"};
      return syntax(t, std::string("expected an integer (") + what + "), found " + describe(t));
    }
    return {};
  }

  // Reads numbers up to the next non-number token ("origin 0 0 0", "counts 4 2 3").
  template <class T>
  Status number_list(std::vector<T>& out, const Token& head, bool integers) {
    out.clear();
    Token t;
    for (;;) {
      TVZ_TRY(lx_.next(t));
      double d = 0;
      int64_t i = 0;
      const bool ok = t.kind == Tok::word && (integers ? parse_int(t.text, &i) : parse_double(t.text, &d));
      if (!ok) {
        if (integers && t.kind == Tok::word && looks_numeric(t.text) && parse_double(t.text, &d))
          return {ErrorCode::bad_dims, at(pf_.path, t.offset) + ": \"" + head.text + "\" entry \"" +
                                           t.text.substr(0, 40) + "\" is not a valid integer count"};
        lx_.push_back(t);
        break;
      }
      if (out.size() >= kMaxListNumbers) return syntax(head, "\"" + head.text + "\" list longer than 16 numbers");
      out.push_back(integers ? static_cast<T>(i) : static_cast<T>(d));
    }
    if (out.empty()) return syntax(head, "\"" + head.text + "\" needs at least one number");
    return {};
  }

  Status parse_ref(Ref& r) {
    Token t;
    TVZ_TRY(lx_.next(t));
    r = Ref{};
    if (t.kind == Tok::word && to_lower(t.text) == "file") {
      Token f;
      TVZ_TRY(lx_.next(f));
      if (f.kind != Tok::word && f.kind != Tok::string) return syntax(f, "expected a file name after \"file\"");
      r.file = f.text;
      Token c;
      TVZ_TRY(lx_.next(c));
      if (c.kind != Tok::comma) {
        lx_.push_back(c);
        return {};
      }
      TVZ_TRY(lx_.next(t));
    }
    if (t.kind == Tok::string) {
      r.has_id = r.by_name = true;
      r.name = t.text;
      return {};
    }
    if (t.kind == Tok::word && parse_int(t.text, &r.number)) {
      r.has_id = true;
      return {};
    }
    return syntax(t, "expected an object reference (number, \"name\" or file ...), found " + describe(t));
  }

  Status parse_object(const Token& head) {
    Token t;
    TVZ_TRY(lx_.next(t));
    ObjectDef def;
    def.offset = head.offset;
    bool by_name = false;
    int64_t number = 0;
    if (t.kind == Tok::string) {
      by_name = true;
      def.id = "\"" + t.text + "\"";
    } else if (t.kind == Tok::word && parse_int(t.text, &number)) {
      def.id = t.text;
    } else {
      return syntax(t, "expected an object number or \"name\" after \"object\", found " + describe(t));
    }
    const std::string key = key_of(by_name, number, t.text);
    TVZ_TRY(lx_.next(t));
    if (t.kind == Tok::word && to_lower(t.text) == "class") TVZ_TRY(lx_.next(t));
    if (t.kind != Tok::word) return syntax(t, "expected the class of object " + def.id);
    std::string cw = to_lower(t.text);
    def.cls_word = cw;
    // The guide writes both "productarray" and "product array".
    if (cw == "product" || cw == "regular" || cw == "constant" || cw == "path" || cw == "mesh") {
      Token a;
      TVZ_TRY(lx_.next(a));
      if (a.kind == Tok::word && to_lower(a.text) == "array") cw += "array";
      else lx_.push_back(a);
    }
    auto cls = class_of(cw);
    if (pf_.objects.count(key)) return syntax(head, "object " + def.id + " defined twice");
    if (pf_.objects.size() >= kMaxObjects) return {ErrorCode::too_large, at(pf_.path, head.offset) + ": too many objects"};
    def.cls = cls ? *cls : Cls::other;
    // Objects tvz never reads (lights, cameras, strings, xforms ...) are skipped to the next
    // object; referring to one later is an `unsupported` error.
    skipping_ = !cls;
    if (def.cls == Cls::gridpositions || def.cls == Cls::gridconnections) {
      Token c;
      TVZ_TRY(lx_.peek(c));
      if (c.kind == Tok::word && to_lower(c.text) == "counts") TVZ_TRY(lx_.next(c));
      TVZ_TRY(lx_.peek(c));
      if (c.kind == Tok::word && looks_numeric(c.text)) {
        Token head_counts = c;
        head_counts.text = "counts";
        TVZ_TRY(number_list(def.counts, head_counts, true));
        for (int64_t n : def.counts)
          if (n <= 0)
            return {ErrorCode::bad_dims, at(pf_.path, c.offset) + ": object " + def.id + ": count " +
                                             std::to_string(n) + ", expected a positive number"};
      }
    } else if (def.cls == Cls::regulararray || def.cls == Cls::patharray) {
      Token c;
      TVZ_TRY(lx_.peek(c));
      if (c.kind == Tok::word && (to_lower(c.text) == "count" || to_lower(c.text) == "items")) TVZ_TRY(lx_.next(c));
      TVZ_TRY(lx_.peek(c));
      if (c.kind == Tok::word && looks_numeric(c.text)) {
        TVZ_TRY(expect_int(&def.items, "count", true));
        if (def.items <= 0)
          return {ErrorCode::bad_dims, at(pf_.path, c.offset) + ": object " + def.id + ": count " +
                                           std::to_string(def.items) + ", expected a positive number"};
      }
    }
    auto [it, inserted] = pf_.objects.emplace(key, std::move(def));
    (void)inserted;
    cur_ = &it->second;
    pf_.last_key = key;
    return {};
  }

  static bool is_array(Cls c) { return c == Cls::array || c == Cls::constantarray; }

  Status parse_type(const Token& head) {
    Token t;
    TVZ_TRY(lx_.next(t));
    if (t.kind != Tok::word) return syntax(t, "expected a type after \"type\"");
    std::string w = to_lower(t.text);
    std::string sign;
    if (w == "signed" || w == "unsigned") {
      sign = w;
      TVZ_TRY(lx_.next(t));
      if (t.kind != Tok::word) return syntax(t, "expected a type after \"" + sign + "\"");
      w = to_lower(t.text);
    }
    cur_->type_word = sign.empty() ? w : sign + " " + w;
    static const std::pair<const char*, DType> plain[] = {
        {"byte", DType::u8}, {"char", DType::u8}, {"ubyte", DType::u8}, {"short", DType::i16},
        {"ushort", DType::u16}, {"int", DType::i32}, {"uint", DType::u32}, {"hyper", DType::i64},
        {"float", DType::f32}, {"double", DType::f64}};
    cur_->dtype.reset();
    for (const auto& [n, d] : plain)
      if (w == n) cur_->dtype = d;
    if (cur_->dtype && !sign.empty()) {
      const bool u = sign == "unsigned";
      if (w == "byte" || w == "char") cur_->dtype = u ? DType::u8 : DType::i8;
      else if (w == "short") cur_->dtype = u ? DType::u16 : DType::i16;
      else if (w == "int") cur_->dtype = u ? DType::u32 : DType::i32;
      else if (w == "hyper") cur_->dtype = u ? DType::u64 : DType::i64;
      else cur_->dtype.reset();  // "unsigned float" and the like
    }
    (void)head;
    return {};
  }

  // `[msb|lsb] [text|ieee|binary|ascii] data [mode] follows|offset|file f,offset`, or the
  // stand-alone `data mode msb binary` that sets the default for later data clauses.
  Status parse_data(const Token& head) {
    Token t;
    TVZ_TRY(lx_.next(t));
    bool mode = false;
    if (t.kind == Tok::word && to_lower(t.text) == "mode") {
      mode = true;
      TVZ_TRY(lx_.next(t));
      if (t.kind == Tok::word && is_encoding_word(to_lower(t.text))) {
        Encoding e = default_enc_;
        bool order = false;
        while (t.kind == Tok::word && is_encoding_word(to_lower(t.text))) {
          apply_encoding(to_lower(t.text), e, order);
          TVZ_TRY(lx_.next(t));
        }
        if (order && !e.binary) e.binary = true;
        lx_.push_back(t);
        default_enc_ = e;
        return {};
      }
    }
    if (!cur_ || !is_array(cur_->cls))
      return syntax(head, "\"data\" clause outside an array object");
    ObjectDef& d = *cur_;
    if (!d.has_format && !d.has_order) d.enc = default_enc_;
    else if (!d.has_format) d.enc.binary = true;  // a byte order implies binary data
    else if (!d.has_order) d.enc.msb = default_enc_.msb;
    if (mode) default_enc_ = d.enc;
    if (t.kind == Tok::word && to_lower(t.text) == "follows") return parse_follows(t);
    if (t.kind == Tok::word && to_lower(t.text) == "file") {
      Token f;
      TVZ_TRY(lx_.next(f));
      if (f.kind != Tok::word && f.kind != Tok::string) return syntax(f, "expected a file name after \"data file\"");
      d.loc.kind = DataLoc::Kind::file;
      d.loc.file = f.text;
      Token c;
      TVZ_TRY(lx_.next(c));
      if (c.kind != Tok::comma) {
        lx_.push_back(c);
        return {};
      }
      int64_t off = 0;
      TVZ_TRY(expect_int(&off, "data file offset", false));
      if (off < 0) return {ErrorCode::out_of_range, at(pf_.path, head.offset) + ": negative data offset"};
      d.loc.offset = static_cast<uint64_t>(off);
      return {};
    }
    int64_t off = 0;
    if (t.kind != Tok::word || !parse_int(t.text, &off))
      return syntax(t, "expected \"follows\", an offset or \"file name,offset\" after \"data\", found " + describe(t));
    if (off < 0) return {ErrorCode::out_of_range, at(pf_.path, t.offset) + ": negative data offset " + t.text};
    d.loc.kind = DataLoc::Kind::offset;
    d.loc.offset = static_cast<uint64_t>(off);
    return {};
  }

  static void apply_encoding(const std::string& w, Encoding& e, bool& order) {
    if (w == "msb" || w == "lsb") {
      e.msb = w == "msb";
      order = true;
    } else {
      e.binary = w == "ieee" || w == "binary";
    }
  }

  // Values embedded right after the newline that follows `follows`: counted (text) or skipped
  // (binary) now, read again when the step is read.
  Status parse_follows(const Token& t) {
    ObjectDef& d = *cur_;
    if (d.items < 0) return syntax(t, "object " + d.id + ": \"items\" must come before \"data follows\"");
    uint64_t n = 0;
    if (mul_overflows(static_cast<uint64_t>(d.items), static_cast<uint64_t>(d.item_size()), &n))
      return {ErrorCode::bad_dims, at(pf_.path, t.offset) + ": object " + d.id + ": items x shape overflows"};
    if (d.cls == Cls::constantarray) n = static_cast<uint64_t>(d.item_size());
    lx_.skip_line();
    d.loc.kind = DataLoc::Kind::follows;
    d.loc.abs = lx_.scanner().offset();
    if (!d.enc.binary) {
      TVZ_TRY(scan_numbers<float>(lx_, n, "object " + d.id + " (data follows)", nullptr));
      Token next;
      TVZ_TRY(lx_.peek(next));
      double v = 0;
      if (next.kind == Tok::word && parse_double(next.text, &v))
        return {ErrorCode::trailing, at(pf_.path, next.offset) + ": object " + d.id + ": more than the " +
                                         std::to_string(n) + " numbers that items x shape declares"};
      return {};
    }
    if (!d.dtype)
      return {ErrorCode::bad_dtype, at(pf_.path, t.offset) + ": object " + d.id + ": type \"" + d.type_word +
                                        "\" is not a numeric type tvz reads"};
    uint64_t bytes = 0;
    if (mul_overflows(n, dtype_size(*d.dtype), &bytes) || d.loc.abs > pf_.size || bytes > pf_.size - d.loc.abs)
      return {ErrorCode::truncated, at(pf_.path, d.loc.abs) + ": object " + d.id + ": binary data follows but the file ends before its " +
                                        std::to_string(n) + " values"};
    return lx_.scanner().seek(d.loc.abs + bytes);
  }

  Status parse_clause(const Token& t, const std::string& kw) {
    ObjectDef& d = *cur_;
    const bool arr = is_array(d.cls);
    if (kw == "attribute") {
      Token name;
      TVZ_TRY(lx_.next(name));
      if (name.kind != Tok::string && name.kind != Tok::word) return syntax(name, "expected an attribute name");
      Token v;
      TVZ_TRY(lx_.next(v));
      if (v.kind == Tok::word && to_lower(v.text) == "value") TVZ_TRY(lx_.next(v));
      if (v.kind == Tok::word && to_lower(v.text) == "string") {
        std::string all;
        Token s;
        for (;;) {
          TVZ_TRY(lx_.next(s));
          if (s.kind != Tok::string) {
            lx_.push_back(s);
            break;
          }
          if (!all.empty()) all += " ";
          if (all.size() + s.text.size() > kMaxWordBytes) return syntax(s, "attribute string too long");
          all += s.text;
        }
        d.attributes[name.text] = all;
        return {};
      }
      if (v.kind == Tok::word && to_lower(v.text) == "number") {
        Token n;
        TVZ_TRY(lx_.next(n));
        double x = 0;
        if (n.kind != Tok::word || !parse_double(n.text, &x)) return syntax(n, "expected a number after \"number\"");
        return {};
      }
      lx_.push_back(v);
      Ref r;
      return parse_ref(r);  // object-valued attributes carry nothing tvz uses
    }
    if (arr && kw == "type") return parse_type(t);
    if (arr && kw == "category") {
      Token c;
      TVZ_TRY(lx_.next(c));
      if (c.kind != Tok::word) return syntax(c, "expected real or complex after \"category\"");
      d.complex = to_lower(c.text) != "real";
      return {};
    }
    if (arr && kw == "rank") {
      TVZ_TRY(expect_int(&d.rank, "rank", true));
      if (d.rank < 0 || d.rank > static_cast<int64_t>(kMaxListNumbers))
        return {ErrorCode::bad_dims, at(pf_.path, t.offset) + ": object " + d.id + ": rank " + std::to_string(d.rank)};
      return {};
    }
    if (arr && kw == "shape") {
      TVZ_TRY(number_list(d.shape, t, true));
      uint64_t total = 1;
      for (int64_t s : d.shape)
        if (s <= 0 || mul_overflows(total, static_cast<uint64_t>(s), &total) || total > (1u << 20))
          return {ErrorCode::bad_dims, at(pf_.path, t.offset) + ": object " + d.id + ": shape entry " +
                                           std::to_string(s) + " is not a usable size"};
      return {};
    }
    if (arr && kw == "items") {
      TVZ_TRY(expect_int(&d.items, "items", true));
      if (d.items < 0 || d.items > kMaxVoxels)
        return {ErrorCode::bad_dims, at(pf_.path, t.offset) + ": object " + d.id + ": items " +
                                         std::to_string(d.items) + ", expected 0 .. 2^40"};
      return {};
    }
    if (arr && is_encoding_word(kw)) {
      bool order = false;
      apply_encoding(kw, d.enc, order);
      if (order) d.has_order = true;
      else d.has_format = true;
      return {};
    }
    if ((d.cls == Cls::gridpositions || d.cls == Cls::regulararray) && kw == "origin")
      return number_list(d.origin, t, false);
    if ((d.cls == Cls::gridpositions || d.cls == Cls::regulararray) && kw == "delta") {
      if (d.deltas.size() >= kMaxListNumbers) return syntax(t, "too many delta clauses");
      d.deltas.emplace_back();
      return number_list(d.deltas.back(), t, false);
    }
    if ((d.cls == Cls::gridpositions || d.cls == Cls::regulararray) && kw == "type") return parse_type(t);
    if (d.cls == Cls::gridconnections && kw == "meshoffsets") {
      std::vector<int64_t> ignored;
      return number_list(ignored, t, true);
    }
    if ((d.cls == Cls::productarray || d.cls == Cls::mesharray) && kw == "term") {
      Ref r;
      TVZ_TRY(parse_ref(r));
      if (d.terms.size() >= kMaxListNumbers) return syntax(t, "more than 16 product terms");
      d.terms.push_back(r);
      return {};
    }
    if (d.cls == Cls::field && kw == "component") {
      Token name;
      TVZ_TRY(lx_.next(name));
      if (name.kind != Tok::string && name.kind != Tok::word) return syntax(name, "expected a component name");
      Token v;
      TVZ_TRY(lx_.next(v));
      if (!(v.kind == Tok::word && to_lower(v.text) == "value")) lx_.push_back(v);
      Ref r;
      TVZ_TRY(parse_ref(r));
      d.components.emplace_back(name.text, r);
      return {};
    }
    if ((d.cls == Cls::series || d.cls == Cls::group || d.cls == Cls::multigrid || d.cls == Cls::compositefield) &&
        kw == "member")
      return parse_member(t);
    return syntax(t, "unexpected \"" + t.text.substr(0, 40) + "\" in " + cls_name(d.cls) + " object " + d.id);
  }

  // `member N [position] X [value] ref` (series; the clauses come in either order) or
  // `member "name"|N [value] ref` (groups).
  Status parse_member(const Token& head) {
    ObjectDef& d = *cur_;
    if (d.members.size() >= kMaxMembers) return {ErrorCode::too_large, at(pf_.path, head.offset) + ": too many members"};
    Member m;
    Token t;
    TVZ_TRY(lx_.next(t));
    if (t.kind == Tok::string) {
      if (d.cls == Cls::series) return syntax(t, "series members are numbered, found a name");
      m.index = static_cast<int64_t>(d.members.size());
    } else if (t.kind != Tok::word || !parse_int(t.text, &m.index)) {
      return syntax(t, "expected a member number, found " + describe(t));
    }
    for (;;) {
      TVZ_TRY(lx_.next(t));
      const std::string w = t.kind == Tok::word ? to_lower(t.text) : std::string();
      double x = 0;
      if (w == "position") {
        Token p;
        TVZ_TRY(lx_.next(p));
        if (p.kind != Tok::word || !parse_double(p.text, &x)) return syntax(p, "expected a number after \"position\"");
        m.has_position = true;
        m.position = x;
      } else if (w == "value" && !m.has_value) {
        TVZ_TRY(parse_ref(m.value));
        m.has_value = true;
      } else if (d.cls == Cls::series && !m.has_position && !m.has_value && t.kind == Tok::word &&
                 parse_double(t.text, &x)) {
        m.has_position = true;  // bare `member 0 15 6`: position first, then the value
        m.position = x;
      } else if (!m.has_value && (t.kind == Tok::string || w == "file" || (t.kind == Tok::word && looks_numeric(t.text)))) {
        lx_.push_back(t);
        TVZ_TRY(parse_ref(m.value));
        m.has_value = true;
      } else {
        lx_.push_back(t);
        break;
      }
    }
    if (!m.has_value) return syntax(head, "member " + std::to_string(m.index) + " of object " + d.id + " has no value");
    d.members.push_back(m);
    return {};
  }

  ParsedFile& pf_;
  Lexer& lx_;
  ObjectDef* cur_ = nullptr;
  bool skipping_ = false;
  Encoding default_enc_;
};

// Where the values of one data array live, validated against the file at open time.
struct DataRef {
  std::string file;
  bool text = false;
  bool swap = false;
  DType dtype = DType::f32;
  uint64_t offset = 0;  // absolute
  uint64_t count = 0;   // items x components
};

// One DX count axis (slowest first) and the tvz axis it runs along.
struct DxAxis {
  int64_t count = 1;
  int axis = 0;
};

struct GridLayout {
  Grid grid;
  std::vector<DxAxis> axes;  // count > 1 only, slowest first
};

bool same_grid(const GridLayout& a, const GridLayout& b) {
  const Grid &g = a.grid, &h = b.grid;
  if (g.dims != h.dims || g.rectilinear != h.rectilinear || a.axes.size() != b.axes.size()) return false;
  for (size_t k = 0; k < a.axes.size(); ++k)
    if (a.axes[k].count != b.axes[k].count || a.axes[k].axis != b.axes[k].axis) return false;
  if (g.rectilinear) return g.coords == h.coords;
  return g.origin == h.origin && g.spacing == h.spacing;
}

// Byte conversion is formats/io's; these pick the float or double version.
void convert_values(const uint8_t* src, DType t, bool swap, size_t n, float* dst) { convert_to_float(src, t, swap, n, dst); }
void convert_values(const uint8_t* src, DType t, bool swap, size_t n, double* dst) { convert_to_double(src, t, swap, n, dst); }

template <class T>
Status read_values(const DataRef& r, const std::string& what, std::vector<T>& out) {
  out.clear();
  if (r.text) {
    Lexer lx;
    TVZ_TRY(lx.open(r.file, r.offset));
    out.reserve(static_cast<size_t>(r.count));
    return scan_numbers<T>(lx, r.count, what, &out);
  }
  auto bytes = read_range(r.file, r.offset, r.count * dtype_size(r.dtype));
  if (!bytes) return bytes.error();
  out.resize(static_cast<size_t>(r.count));
  convert_values(bytes->data(), r.dtype, r.swap, out.size(), out.data());
  return {};
}

struct StepDesc {
  GridLayout layout;
  DataRef data;
  int components = 1;
  std::string name;
};

class Resolver {
 public:
  explicit Resolver(std::string top) : top_(std::move(top)) {}

  Result<ParsedFile*> file(const std::string& path) {
    const std::string key = std::filesystem::path(path).lexically_normal().string();
    auto it = files_.find(key);
    if (it != files_.end()) return it->second.get();
    if (files_.size() >= kMaxFiles) return Error{ErrorCode::too_large, path + ": more than 64 files referenced"};
    auto size = file_size(path);  // also refuses FIFOs and devices, which could block
    if (!size) return size.error();
    auto pf = std::make_unique<ParsedFile>();
    pf->path = path;
    pf->size = *size;
    Lexer lx;
    TVZ_TRY(lx.open(path, 0));
    HeaderParser hp(*pf, lx);
    TVZ_TRY(hp.run());
    ParsedFile* p = pf.get();
    files_.emplace(key, std::move(pf));
    return p;
  }

  struct Found {
    ParsedFile* pf;
    const ObjectDef* def;
  };

  Result<Found> resolve(ParsedFile* from, const Ref& r, const std::string& by, int depth) {
    if (depth > kMaxDepth) return Error{ErrorCode::syntax, from->path + ": references nested too deeply (a cycle?) at " + by};
    ParsedFile* pf = from;
    if (!r.file.empty()) {
      auto f = file(resolve_relative(from->path, r.file));
      if (!f) return f.error();
      pf = *f;
    }
    if (!r.has_id) return default_object(pf, depth + 1);
    auto it = pf->objects.find(key_of(r.by_name, r.number, r.name));
    if (it == pf->objects.end())
      return Error{ErrorCode::out_of_range, pf->path + ": object " + ref_text(r) + ", referenced by " + by +
                                                ", is not defined"};
    return Found{pf, &it->second};
  }

  Result<Found> default_object(ParsedFile* pf, int depth) {
    if (pf->default_ref) return resolve(pf, *pf->default_ref, "the default clause", depth + 1);
    if (pf->objects.empty()) return Error{ErrorCode::syntax, pf->path + ": no object definitions found"};
    return Found{pf, &pf->objects.at(pf->last_key)};
  }

  Status build(std::vector<StepDesc>& steps, std::vector<double>& times) {
    auto top_file = file(top_);
    if (!top_file) return top_file.error();
    auto top = default_object(*top_file, 0);
    if (!top) return top.error();
    const ObjectDef& d = *top->def;
    const std::string where = top->pf->path + ": object " + d.id;
    if (d.cls == Cls::field) {
      steps.emplace_back();
      TVZ_TRY(field(*top, steps.back(), 0));
      times.push_back(0.0);
    } else if (d.cls == Cls::series) {
      std::vector<const Member*> ms;
      for (const auto& m : d.members) ms.push_back(&m);
      std::stable_sort(ms.begin(), ms.end(), [](const Member* a, const Member* b) { return a->index < b->index; });
      if (ms.empty()) return {ErrorCode::syntax, where + ": series without members"};
      for (size_t i = 0; i < ms.size(); ++i) {
        const Member& m = *ms[i];
        const std::string mw = where + " member " + std::to_string(m.index);
        if (m.index != static_cast<int64_t>(i))
          return {ErrorCode::syntax, mw + ": member numbers must run 0, 1, 2 ... without gaps or repeats"};
        if (!m.has_position) return {ErrorCode::syntax, mw + ": series member without a position (time)"};
        if (!std::isfinite(m.position)) return {ErrorCode::not_finite, mw + ": position is not finite"};
        if (i > 0 && !(m.position > times.back()))
          return {ErrorCode::non_monotone, mw + ": positions (times) must increase, " + std::to_string(times.back()) +
                                               " then " + std::to_string(m.position)};
        auto f = resolve(top->pf, m.value, "series member " + std::to_string(m.index), 1);
        if (!f) return f.error();
        if (f->def->cls != Cls::field)
          return {ErrorCode::unsupported, mw + ": is a " + std::string(cls_name(f->def->cls)) +
                                              ", only series of fields are read"};
        StepDesc s;
        TVZ_TRY(field(*f, s, 2));
        if (!steps.empty()) {
          const StepDesc& s0 = steps.front();
          if (!same_grid(s0.layout, s.layout))
            return {ErrorCode::corrupt, mw + ": its grid differs from member 0's (all members must share one grid)"};
          if (s.components != s0.components || s.data.dtype != s0.data.dtype)
            return {ErrorCode::corrupt, mw + ": its data layout (" + std::to_string(s.components) + " x " +
                                            dtype_name(s.data.dtype) + ") differs from member 0's (" +
                                            std::to_string(s0.components) + " x " + dtype_name(s0.data.dtype) + ")"};
        }
        steps.push_back(std::move(s));
        times.push_back(m.position);
      }
      steps.front().name = name_for(*top, steps.front().name);
    } else {
      return {ErrorCode::unsupported, where + " is a " + std::string(d.cls == Cls::other ? d.cls_word : cls_name(d.cls)) +
                                          ": tvz reads a field or a series of fields (groups, multigrids and "
                                          "composite fields are not supported)"};
    }
    if (d.cls == Cls::field) steps.front().name = name_for(*top, steps.front().name);
    return {};
  }

 private:
  // A "name" attribute on the member field wins, then the quoted name of the field or series.
  static std::string name_for(const Found& top, const std::string& from_field) {
    if (!from_field.empty()) return from_field;
    if (!top.def->id.empty() && top.def->id.front() == '"') return top.def->id.substr(1, top.def->id.size() - 2);
    return "data";
  }

  Status field(const Found& f, StepDesc& s, int depth) {
    const ObjectDef& d = *f.def;
    const std::string where = f.pf->path + ": field " + d.id;
    const Ref *pos = nullptr, *con = nullptr, *dat = nullptr;
    for (const auto& [name, ref] : d.components) {
      if (name == "positions") pos = &ref;
      else if (name == "connections") con = &ref;
      else if (name == "data") dat = &ref;
    }
    if (!pos) return {ErrorCode::syntax, where + ": no \"positions\" component"};
    if (!dat) return {ErrorCode::syntax, where + ": no \"data\" component"};
    auto it = d.attributes.find("name");
    if (it != d.attributes.end()) s.name = it->second;
    auto p = resolve(f.pf, *pos, "the positions of field " + d.id, depth + 1);
    if (!p) return p.error();
    TVZ_TRY(positions(*p, s.layout, depth + 1));
    if (con) {
      auto c = resolve(f.pf, *con, "the connections of field " + d.id, depth + 1);
      if (!c) return c.error();
      TVZ_TRY(connections(*c, s.layout));
    }
    auto a = resolve(f.pf, *dat, "the data of field " + d.id, depth + 1);
    if (!a) return a.error();
    return data(*a, s);
  }

  static Status connections(const Found& f, const GridLayout& g) {
    const ObjectDef& d = *f.def;
    const std::string where = f.pf->path + ": connections object " + d.id;
    if (d.cls != Cls::gridconnections)
      return {ErrorCode::unsupported, where + " is a " + std::string(cls_name(d.cls)) +
                                          ": only regular grid connections (gridconnections) are read"};
    std::vector<int64_t> want, have;
    for (const auto& a : g.axes) want.push_back(a.count);
    for (int64_t c : d.counts)
      if (c > 1) have.push_back(c);
    if (want != have)
      return {ErrorCode::bad_dims, where + ": counts do not match the positions' grid"};
    return {};
  }

  struct TermAxis {
    int64_t count = 1;
    int dir = -1;                 // component it runs along; -1: undetermined (count 1 only)
    bool regular = true;
    double delta = 0;             // regular
    std::vector<double> values;   // irregular: the varying component
  };
  struct Term {
    std::vector<double> offset;   // the constant part of every position
    std::vector<TermAxis> axes;
  };

  static Status regular_axes(const ObjectDef& d, const std::string& where, Term& t) {
    std::vector<int64_t> counts = d.counts;
    if (d.cls == Cls::regulararray) {
      if (d.items < 0) return {ErrorCode::syntax, where + ": regulararray without a count"};
      counts = {d.items};
    }
    if (counts.empty()) return {ErrorCode::syntax, where + ": gridpositions without counts"};
    size_t dim = !d.origin.empty() ? d.origin.size() : !d.deltas.empty() ? d.deltas[0].size() : counts.size();
    t.offset = d.origin.empty() ? std::vector<double>(dim, 0.0) : d.origin;
    std::vector<std::vector<double>> deltas = d.deltas;
    if (deltas.empty()) {
      if (dim != counts.size())
        return {ErrorCode::syntax, where + ": without delta clauses the origin must have one entry per count"};
      for (size_t k = 0; k < counts.size(); ++k) {
        deltas.emplace_back(dim, 0.0);
        deltas.back()[k] = 1.0;
      }
    }
    if (deltas.size() != counts.size())
      return {ErrorCode::syntax, where + ": " + std::to_string(deltas.size()) + " delta clauses for " +
                                     std::to_string(counts.size()) + " counts"};
    for (size_t k = 0; k < counts.size(); ++k) {
      if (deltas[k].size() != dim)
        return {ErrorCode::syntax, where + ": delta " + std::to_string(k) + " has " + std::to_string(deltas[k].size()) +
                                       " entries, the origin " + std::to_string(dim)};
      TermAxis a;
      a.count = counts[k];
      for (size_t c = 0; c < dim; ++c) {
        if (!std::isfinite(deltas[k][c]) || !std::isfinite(t.offset[c]))
          return {ErrorCode::not_finite, where + ": origin or delta not finite"};
        if (deltas[k][c] == 0) continue;
        if (a.dir >= 0)
          return {ErrorCode::unsupported, where + ": delta " + std::to_string(k) +
                                              " is not along one axis (skewed grids are not supported)"};
        a.dir = static_cast<int>(c);
        a.delta = deltas[k][c];
      }
      if (a.dir < 0 && a.count > 1)
        return {ErrorCode::non_monotone, where + ": delta " + std::to_string(k) + " is zero but the count is " +
                                             std::to_string(a.count)};
      t.axes.push_back(std::move(a));
    }
    return {};
  }

  Status irregular_axis(const Found& f, Term& t) {
    const ObjectDef& d = *f.def;
    const std::string where = f.pf->path + ": positions array " + d.id;
    if (d.cls != Cls::array) return {ErrorCode::unsupported, where + ": constant arrays as positions are not supported"};
    if (d.rank > 1) return {ErrorCode::unsupported, where + ": positions must have rank 0 or 1"};
    const int64_t dim = d.item_size();
    if (dim < 1 || dim > 3) return {ErrorCode::unsupported, where + ": positions must have 1 to 3 components"};
    if (d.items > kMaxCoordItems)
      return {ErrorCode::too_large, where + ": " + std::to_string(d.items) + " items, more than 2^24 coordinates"};
    auto r = locate(f, where);
    if (!r) return r.error();
    std::vector<double> v;
    TVZ_TRY(read_values<double>(*r, where, v));
    for (size_t i = 0; i < v.size(); ++i)
      if (!std::isfinite(v[i]))
        return {ErrorCode::not_finite, where + ": item " + std::to_string(i / static_cast<size_t>(dim)) +
                                           " is not finite"};
    const size_t n = static_cast<size_t>(d.items), m = static_cast<size_t>(dim);
    if (n == 0) return {ErrorCode::bad_dims, where + ": no items"};
    t.offset.assign(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(m));
    TermAxis a;
    a.count = d.items;
    a.regular = false;
    for (size_t c = 0; c < m; ++c) {
      bool varies = false;
      for (size_t i = 1; i < n && !varies; ++i) varies = v[i * m + c] != v[c];
      if (!varies) continue;
      if (a.dir >= 0)
        return {ErrorCode::unsupported, where + ": its items vary in more than one component: a product term must "
                                                "run along one axis (only rectilinear grids are read)"};
      a.dir = static_cast<int>(c);
    }
    if (a.dir < 0 && n > 1) return {ErrorCode::non_monotone, where + ": all " + std::to_string(n) + " items are equal"};
    if (a.dir >= 0) {
      t.offset[static_cast<size_t>(a.dir)] = 0;
      for (size_t i = 0; i < n; ++i) a.values.push_back(v[i * m + static_cast<size_t>(a.dir)]);
    }
    t.axes.push_back(std::move(a));
    return {};
  }

  Status term(const Found& f, Term& t, int depth) {
    const ObjectDef& d = *f.def;
    const std::string where = f.pf->path + ": positions object " + d.id;
    switch (d.cls) {
      case Cls::gridpositions:
      case Cls::regulararray: return regular_axes(d, where, t);
      case Cls::array:
      case Cls::constantarray: return irregular_axis(f, t);
      case Cls::productarray: {
        if (d.terms.empty()) return {ErrorCode::syntax, where + ": product without terms"};
        for (const Ref& r : d.terms) {
          auto g = resolve(f.pf, r, "a term of product " + d.id, depth + 1);
          if (!g) return g.error();
          if (g->def->cls == Cls::productarray)
            return {ErrorCode::unsupported, where + ": nested product arrays are not supported"};
          Term sub;
          TVZ_TRY(term(*g, sub, depth + 1));
          if (t.offset.empty()) t.offset.assign(sub.offset.size(), 0.0);
          if (sub.offset.size() != t.offset.size())
            return {ErrorCode::syntax, where + ": product terms of different dimension"};
          for (size_t c = 0; c < t.offset.size(); ++c) t.offset[c] += sub.offset[c];
          for (auto& a : sub.axes) t.axes.push_back(std::move(a));
        }
        return {};
      }
      default:
        return {ErrorCode::unsupported, where + " is a " + std::string(d.cls == Cls::other ? d.cls_word : cls_name(d.cls)) +
                                            ": positions must be gridpositions, a regulararray or a product array"};
    }
  }

  Status positions(const Found& f, GridLayout& g, int depth) {
    const ObjectDef& d = *f.def;
    const std::string where = f.pf->path + ": positions object " + d.id;
    if (d.cls == Cls::array && d.items != 1)
      return {ErrorCode::unsupported, where + ": irregular positions (an explicit list of points) are not supported; "
                                              "tvz reads gridpositions and products of 1-D arrays"};
    Term t;
    TVZ_TRY(term(f, t, depth));
    if (t.offset.size() > 3) return {ErrorCode::unsupported, where + ": positions of more than 3 dimensions"};
    t.offset.resize(3, 0.0);
    std::array<const TermAxis*, 3> by_axis{};
    g = GridLayout{};
    uint64_t total = 1;
    for (const auto& a : t.axes) {
      if (mul_overflows(total, static_cast<uint64_t>(a.count), &total) || total > static_cast<uint64_t>(kMaxVoxels))
        return {ErrorCode::bad_dims, where + ": the grid has more than 2^40 positions"};
      if (a.count <= 1) continue;
      if (by_axis[static_cast<size_t>(a.dir)])
        return {ErrorCode::unsupported, where + ": two grid axes run along the same direction"};
      by_axis[static_cast<size_t>(a.dir)] = &a;
      g.axes.push_back({a.count, a.dir});
    }
    Grid& grid = g.grid;
    for (int c = 0; c < 3; ++c) {
      const TermAxis* a = by_axis[static_cast<size_t>(c)];
      grid.dims[c] = a ? a->count : 1;
      if (a && !a->regular) grid.rectilinear = true;
    }
    for (int c = 0; c < 3; ++c) {
      const TermAxis* a = by_axis[static_cast<size_t>(c)];
      const double o = t.offset[static_cast<size_t>(c)];
      if (!grid.rectilinear) {
        grid.origin[c] = o;
        grid.spacing[c] = a ? a->delta : 1.0;
        continue;
      }
      auto& v = grid.coords[c];
      if (!a) v = {o};
      else if (a->regular)
        for (int64_t i = 0; i < a->count; ++i) v.push_back(o + static_cast<double>(i) * a->delta);
      else
        for (double x : a->values) v.push_back(o + x);
      grid.origin[c] = v.front();
    }
    return {};
  }

  // Checks an array's data against its file and returns where its values are.
  Result<DataRef> locate(const Found& f, const std::string& where) {
    const ObjectDef& d = *f.def;
    if (d.complex) return Error{ErrorCode::unsupported, where + ": complex data is not supported"};
    if (!d.dtype)
      return Error{ErrorCode::bad_dtype, where + ": type \"" + d.type_word + "\" is not a numeric type tvz reads"};
    if (d.items < 0) return Error{ErrorCode::syntax, where + ": no \"items\" clause"};
    if (d.rank > 0 && static_cast<int64_t>(d.shape.size()) != d.rank)
      return Error{ErrorCode::syntax, where + ": rank " + std::to_string(d.rank) + " needs " + std::to_string(d.rank) +
                                          " shape entries"};
    DataRef r;
    r.dtype = *d.dtype;
    r.text = !d.enc.binary;
    r.swap = d.enc.msb == host_is_little_endian();
    r.count = static_cast<uint64_t>(d.items) * static_cast<uint64_t>(d.item_size());  // both bounded in parse
    uint64_t file_bytes = f.pf->size;
    switch (d.loc.kind) {
      case DataLoc::Kind::none: return Error{ErrorCode::syntax, where + ": no \"data\" clause"};
      case DataLoc::Kind::follows:
        r.file = f.pf->path;
        r.offset = d.loc.abs;
        return r;  // counted (text) or size-checked (binary) while parsing
      case DataLoc::Kind::offset:
        if (!f.pf->has_end)
          return Error{ErrorCode::syntax, where + ": data at offset " + std::to_string(d.loc.offset) +
                                              " of the data section, but the file has no \"end\" clause"};
        r.file = f.pf->path;
        r.offset = f.pf->data_start + d.loc.offset;
        break;
      case DataLoc::Kind::file: {
        r.file = resolve_relative(f.pf->path, d.loc.file);
        auto sz = file_size(r.file);
        if (!sz) return Error{ErrorCode::io, where + ": data file: " + sz.error().message};
        file_bytes = *sz;
        r.offset = d.loc.offset;
        break;
      }
    }
    if (r.text) {
      // Text at an offset: the numbers must all be there (checked now, so reads cannot fail late).
      if (r.offset > file_bytes)
        return Error{ErrorCode::truncated, where + ": data offset " + std::to_string(r.offset) + " beyond the end of " + r.file};
      Lexer lx;
      TVZ_TRY(lx.open(r.file, r.offset));
      TVZ_TRY(scan_numbers<float>(lx, r.count, where, nullptr));
      return r;
    }
    uint64_t bytes = 0;
    if (mul_overflows(r.count, dtype_size(r.dtype), &bytes) || r.offset > file_bytes || bytes > file_bytes - r.offset)
      return Error{ErrorCode::truncated, where + ": needs " + std::to_string(r.count) + " x " + dtype_name(r.dtype) +
                                             " at byte " + std::to_string(r.offset) + " of " + r.file + ", which has " +
                                             std::to_string(file_bytes) + " bytes"};
    return r;
  }

  Status data(const Found& f, StepDesc& s) {
    const ObjectDef& d = *f.def;
    const std::string where = f.pf->path + ": data object " + d.id;
    if (d.cls == Cls::constantarray) return {ErrorCode::unsupported, where + ": constant arrays as data are not supported"};
    if (d.cls != Cls::array)
      return {ErrorCode::unsupported, where + " is a " + std::string(d.cls == Cls::other ? d.cls_word : cls_name(d.cls)) +
                                          ", expected an array"};
    auto dep = d.attributes.find("dep");
    if (dep != d.attributes.end() && dep->second != "positions") {
      if (dep->second == "connections")
        return {ErrorCode::unsupported, where + ": data dependent on connections (cell-centred) is not supported; "
                                                "tvz reads positions-dependent data"};
      return {ErrorCode::unsupported, where + ": data dependent on \"" + dep->second + "\" is not supported"};
    }
    if (!d.dtype)
      return {ErrorCode::bad_dtype, where + ": type \"" + d.type_word + "\" is not a numeric type tvz reads"};
    if (d.rank > 1) return {ErrorCode::unsupported, where + ": rank " + std::to_string(d.rank) + " data (tensors) is not supported"};
    const int64_t comps = d.items >= 0 ? d.item_size() : 1;
    if (comps != 1 && comps != 3)
      return {ErrorCode::unsupported, where + ": " + std::to_string(comps) + " components per item, expected 1 or 3"};
    auto r = locate(f, where);
    if (!r) return r.error();
    const int64_t n = s.layout.grid.voxel_count();
    if (d.items != n)
      return {ErrorCode::bad_dims, where + ": " + std::to_string(d.items) + " items, the grid has " +
                                       std::to_string(n) + " positions"};
    TVZ_TRY(validate_grid(s.layout.grid, f.pf->path, static_cast<int>(comps)));
    s.data = *r;
    s.components = static_cast<int>(comps);
    return {};
  }

  std::string top_;
  std::map<std::string, std::unique_ptr<ParsedFile>> files_;
};

class OpenDxDataset final : public Dataset {
 public:
  std::vector<StepDesc> steps;

  void finish(const std::string& path, std::vector<double> times) {
    info_.format = "opendx";
    info_.path = path;
    info_.grid = steps.front().layout.grid;
    FieldInfo fi;
    fi.name = steps.front().name;
    fi.components = steps.front().components;
    fi.stored = steps.front().data.dtype;
    info_.fields.push_back(fi);
    info_.times = std::move(times);
    for (const auto& s : steps) info_.step_files.push_back(s.data.file);
  }

  Result<FieldData> read(size_t step, size_t field) override {
    if (step >= steps.size() || field >= info_.fields.size())
      return Error{ErrorCode::bad_argument, info_.path + ": step " + std::to_string(step) + " field " +
                                                std::to_string(field) + " out of range"};
    const StepDesc& s = steps[step];
    std::vector<float> raw;
    TVZ_TRY(read_values<float>(s.data, info_.path + ": step " + std::to_string(step), raw));
    // DX order (last count fastest) -> tvz order (x fastest).
    const auto& dims = s.layout.grid.dims;
    const std::array<uint64_t, 3> stride{1, static_cast<uint64_t>(dims[0]),
                                         static_cast<uint64_t>(dims[0]) * static_cast<uint64_t>(dims[1])};
    std::array<uint64_t, 3> c{1, 1, 1}, st{0, 0, 0};
    const size_t k0 = 3 - s.layout.axes.size();
    for (size_t k = 0; k < s.layout.axes.size(); ++k) {
      c[k0 + k] = static_cast<uint64_t>(s.layout.axes[k].count);
      st[k0 + k] = stride[static_cast<size_t>(s.layout.axes[k].axis)];
    }
    const size_t comps = static_cast<size_t>(s.components);
    FieldData out;
    out.components = s.components;
    out.values.resize(raw.size());
    const float* src = raw.data();
    for (uint64_t i0 = 0; i0 < c[0]; ++i0)
      for (uint64_t i1 = 0; i1 < c[1]; ++i1)
        for (uint64_t i2 = 0; i2 < c[2]; ++i2, src += comps) {
          float* dst = out.values.data() + (i0 * st[0] + i1 * st[1] + i2 * st[2]) * comps;
          for (size_t m = 0; m < comps; ++m) dst[m] = src[m];
        }
    return out;
  }
};

}  // namespace

Result<DatasetPtr> open_opendx(const std::string& path) {
  try {
    Resolver res(path);
    auto ds = std::make_unique<OpenDxDataset>();
    std::vector<double> times;
    TVZ_TRY(res.build(ds->steps, times));
    ds->finish(path, std::move(times));
    return DatasetPtr(std::move(ds));
  } catch (const std::bad_alloc&) {
    return Error{ErrorCode::too_large, path + ": out of memory while reading the header"};
  } catch (const std::exception& e) {
    return Error{ErrorCode::io, path + ": " + e.what()};
  }
}

}  // namespace tvz::formats
