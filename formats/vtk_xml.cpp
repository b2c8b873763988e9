// VTK XML readers (.vti ImageData, .vtr RectilinearGrid, .pvd collections) and the .vti/.vtr
// writer.
//
// Layout follows VTK's "VTK File Formats" (XML part) and what vtkXMLWriter/vtkXMLDataParser do:
//   - a DataArray is ascii text, inline base64 ("binary") or an offset into <AppendedData>
//     (raw bytes after a leading '_', or base64 text);
//   - binary data start with a header of header_type words (UInt32 or UInt64, in byte_order):
//     uncompressed: [byte count][bytes];
//     vtkZLibDataCompressor: [nblocks][block size][last block size (0: full)][nblocks compressed
//     sizes][zlib streams]. In base64 the compression header is encoded on its own (with its own
//     padding), the blocks together; an uncompressed header is encoded together with its data.
// Choices: PointData arrays are the fields (one FieldInfo each, NumberOfComponents as stored);
// CellData and FieldData are skipped (tvz fields are point samples). One Piece per file whose
// Extent equals WholeExtent; several pieces, a Direction other than identity, other compressors
// are ErrorCode::unsupported. Data are read one array at a time; every size is checked against
// the declared extent and the bytes in the file before anything is allocated.
#include <zlib.h>

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>

#include "formats/dataset.hpp"
#include "formats/io.hpp"
#include "formats/writers.hpp"

namespace tvz::formats {

namespace {

// ---------------------------------------------------------------------------------------------
// A small XML scanner: elements, attributes and content ranges, enough for VTK files. Iterative
// (an explicit stack with a depth limit), entities limited to the five predefined ones and
// numeric references. The scan stops right after <AppendedData ...>'s '_' because raw appended
// bytes are not XML.

constexpr size_t kMaxXmlDepth = 64;
constexpr size_t kMaxXmlElements = 1'000'000;
constexpr uint64_t kMaxXmlTextBytes = 1ull << 30;  // text scanned at open (inline data included)

struct XmlElement {
  std::string name;
  std::vector<std::pair<std::string, std::string>> attrs;
  int parent = -1;
  std::vector<int> children;
  size_t content_begin = 0;  // bytes between the start tag's '>' and the end tag's '<'
  size_t content_end = 0;
  size_t text_end = 0;  // first '<' after the start tag: inline data end there (VTK puts
                        // <InformationKey> children after the numbers)

  const std::string* attr(std::string_view key) const {
    for (const auto& [k, v] : attrs)
      if (k == key) return &v;
    return nullptr;
  }
};

struct XmlDoc {
  std::vector<XmlElement> elements;  // [0] is the root
  bool need_more = false;            // the text ended inside the document: scan a longer prefix
  int appended = -1;                 // element index of <AppendedData>, if the scan stopped there
  size_t appended_data = 0;          // offset of the byte after its '_'
};

bool is_space(char c) { return c == ' ' || c == '\t' || c == '\n' || c == '\r'; }
bool is_name_end(char c) { return is_space(c) || c == '=' || c == '>' || c == '/' || c == '<'; }

void append_utf8(std::string& out, uint32_t cp) {
  if (cp < 0x80) {
    out += static_cast<char>(cp);
  } else if (cp < 0x800) {
    out += static_cast<char>(0xC0 | (cp >> 6));
    out += static_cast<char>(0x80 | (cp & 0x3F));
  } else if (cp < 0x10000) {
    out += static_cast<char>(0xE0 | (cp >> 12));
    out += static_cast<char>(0x80 | ((cp >> 6) & 0x3F));
    out += static_cast<char>(0x80 | (cp & 0x3F));
  } else {
    out += static_cast<char>(0xF0 | (cp >> 18));
    out += static_cast<char>(0x80 | ((cp >> 12) & 0x3F));
    out += static_cast<char>(0x80 | ((cp >> 6) & 0x3F));
    out += static_cast<char>(0x80 | (cp & 0x3F));
  }
}

// Expands the predefined entities and numeric character references of an attribute value.
Result<std::string> unescape(std::string_view v, const std::string& where, size_t at) {
  std::string out;
  out.reserve(v.size());
  for (size_t i = 0; i < v.size(); ++i) {
    if (v[i] != '&') {
      out += v[i];
      continue;
    }
    const size_t semi = v.find(';', i);
    if (semi == std::string_view::npos || semi - i > 12)
      return Error{ErrorCode::syntax, where + ": unterminated '&' entity in an attribute at byte " + std::to_string(at)};
    const std::string_view ent = v.substr(i + 1, semi - i - 1);
    if (ent == "lt") out += '<';
    else if (ent == "gt") out += '>';
    else if (ent == "amp") out += '&';
    else if (ent == "quot") out += '"';
    else if (ent == "apos") out += '\'';
    else if (ent.size() >= 2 && ent[0] == '#') {
      const bool hex = ent[1] == 'x' || ent[1] == 'X';
      const std::string_view digits = ent.substr(hex ? 2 : 1);
      uint32_t cp = 0;
      auto [ptr, ec] = std::from_chars(digits.data(), digits.data() + digits.size(), cp, hex ? 16 : 10);
      if (ec != std::errc() || ptr != digits.data() + digits.size() || digits.empty() || cp == 0 || cp > 0x10FFFF)
        return Error{ErrorCode::syntax, where + ": bad character reference &" + std::string(ent) + "; at byte " + std::to_string(at)};
      append_utf8(out, cp);
    } else {
      return Error{ErrorCode::syntax, where + ": unknown entity &" + std::string(ent) + "; at byte " + std::to_string(at) +
                                          " (only &lt; &gt; &amp; &quot; &apos; and &#...; are expanded)"};
    }
    i = semi;
  }
  return out;
}

// Scans `text`, the first bytes of a file (`whole`: all of it). Ends at the end of the root
// element or right after <AppendedData ...>'s '_'. If the text ends first and is not the whole
// file, need_more is set and nothing else is meaningful.
Result<XmlDoc> scan_xml(std::string_view text, bool whole, const std::string& where) {
  XmlDoc doc;
  std::vector<int> stack;
  bool root_done = false;
  auto more = [&](const char* what) -> Result<XmlDoc> {
    if (!whole) {
      XmlDoc d;
      d.need_more = true;
      return d;
    }
    return Error{ErrorCode::truncated, where + ": file ends inside " + what};
  };
  size_t p = text.starts_with("\xEF\xBB\xBF") ? 3 : 0;  // UTF-8 byte order mark
  while (true) {
    const size_t lt = text.find('<', p);
    const size_t stop = lt == std::string_view::npos ? text.size() : lt;
    if (stack.empty()) {
      for (size_t i = p; i < stop; ++i)
        if (!is_space(text[i]))
          return Error{doc.elements.empty() ? ErrorCode::bad_magic : ErrorCode::syntax,
                       where + ": text outside the root element at byte " + std::to_string(i)};
    }
    if (lt == std::string_view::npos) {
      if (!stack.empty()) {
        if (!whole) return more("");
        return Error{ErrorCode::truncated, where + ": file ends before </" + doc.elements[stack.back()].name + ">"};
      }
      if (doc.elements.empty()) return Error{ErrorCode::bad_magic, where + ": no XML element (not a VTK XML file)"};
      return doc;
    }
    const std::string_view rest = text.substr(lt);
    auto skip_to = [&](std::string_view end_mark) -> std::optional<size_t> {
      const size_t e = text.find(end_mark, lt);
      if (e == std::string_view::npos) return std::nullopt;
      return e + end_mark.size();
    };
    if (rest.starts_with("<!--")) {
      auto e = skip_to("-->");
      if (!e) return more("a comment");
      p = *e;
      continue;
    }
    if (rest.starts_with("<?")) {
      auto e = skip_to("?>");
      if (!e) return more("a processing instruction");
      p = *e;
      continue;
    }
    if (rest.starts_with("<![CDATA[")) {
      if (stack.empty()) return Error{ErrorCode::syntax, where + ": CDATA outside the root element"};
      auto e = skip_to("]]>");
      if (!e) return more("a CDATA section");
      p = *e;
      continue;
    }
    if (rest.starts_with("<!")) {  // DOCTYPE and the like: no internal subsets in VTK files
      auto e = skip_to(">");
      if (!e) return more("a declaration");
      p = *e;
      continue;
    }
    if (rest.size() < 2) return more("a tag");
    size_t i = lt + 1;
    const bool closing = text[i] == '/';
    if (closing) ++i;
    const size_t name_begin = i;
    while (i < text.size() && !is_name_end(text[i])) ++i;
    if (i >= text.size()) return more("a tag name");
    if (i == name_begin)
      return Error{ErrorCode::syntax, where + ": '<' without a tag name at byte " + std::to_string(lt)};
    std::string name(text.substr(name_begin, i - name_begin));
    if (closing) {
      while (i < text.size() && is_space(text[i])) ++i;
      if (i >= text.size()) return more("an end tag");
      if (text[i] != '>') return Error{ErrorCode::syntax, where + ": malformed end tag </" + name + " at byte " + std::to_string(lt)};
      if (stack.empty() || doc.elements[stack.back()].name != name)
        return Error{ErrorCode::syntax, where + ": end tag </" + name + "> at byte " + std::to_string(lt) +
                                            (stack.empty() ? std::string(" closes nothing")
                                                           : ", expected </" + doc.elements[stack.back()].name + ">")};
      doc.elements[stack.back()].content_end = lt;
      stack.pop_back();
      p = i + 1;
      if (stack.empty()) root_done = true;
      continue;
    }
    if (root_done || (stack.empty() && !doc.elements.empty()))
      return Error{ErrorCode::syntax, where + ": second root element <" + name + "> at byte " + std::to_string(lt)};
    if (stack.size() >= kMaxXmlDepth)
      return Error{ErrorCode::syntax, where + ": elements nested deeper than " + std::to_string(kMaxXmlDepth)};
    if (doc.elements.size() >= kMaxXmlElements)
      return Error{ErrorCode::too_large, where + ": more than " + std::to_string(kMaxXmlElements) + " XML elements"};
    XmlElement el;
    el.name = std::move(name);
    bool self_closing = false;
    while (true) {
      while (i < text.size() && is_space(text[i])) ++i;
      if (i >= text.size()) return more("a start tag");
      if (text[i] == '>') break;
      if (text[i] == '/') {
        if (i + 1 >= text.size()) return more("a start tag");
        if (text[i + 1] != '>') return Error{ErrorCode::syntax, where + ": stray '/' in <" + el.name + "> at byte " + std::to_string(i)};
        self_closing = true;
        ++i;
        break;
      }
      const size_t an = i;
      while (i < text.size() && !is_name_end(text[i])) ++i;
      if (i >= text.size()) return more("an attribute");
      if (i == an) return Error{ErrorCode::syntax, where + ": unexpected '" + std::string(1, text[i]) + "' in <" + el.name +
                                                      "> at byte " + std::to_string(i)};
      std::string key(text.substr(an, i - an));
      while (i < text.size() && is_space(text[i])) ++i;
      if (i >= text.size()) return more("an attribute");
      if (text[i] != '=') return Error{ErrorCode::syntax, where + ": attribute " + key + " of <" + el.name + "> has no value (byte " +
                                                              std::to_string(i) + ")"};
      ++i;
      while (i < text.size() && is_space(text[i])) ++i;
      if (i >= text.size()) return more("an attribute");
      const char q = text[i];
      if (q != '"' && q != '\'')
        return Error{ErrorCode::syntax, where + ": value of attribute " + key + " of <" + el.name + "> not quoted (byte " +
                                            std::to_string(i) + ")"};
      const size_t vend = text.find(q, i + 1);
      if (vend == std::string_view::npos) return more("an attribute value");
      const std::string_view raw = text.substr(i + 1, vend - i - 1);
      if (raw.find('<') != std::string_view::npos)
        return Error{ErrorCode::syntax, where + ": '<' in the value of attribute " + key + " (byte " + std::to_string(i) + ")"};
      auto value = unescape(raw, where, i);
      if (!value) return value.error();
      if (el.attr(key)) return Error{ErrorCode::syntax, where + ": attribute " + key + " repeated in <" + el.name + ">"};
      el.attrs.emplace_back(std::move(key), std::move(*value));
      i = vend + 1;
    }
    el.parent = stack.empty() ? -1 : stack.back();
    el.content_begin = el.content_end = i + 1;
    el.text_end = self_closing ? i + 1 : std::min(text.find('<', i + 1), text.size());
    const int index = static_cast<int>(doc.elements.size());
    if (el.parent >= 0) doc.elements[el.parent].children.push_back(index);
    const bool appended = el.name == "AppendedData" && !self_closing;
    doc.elements.push_back(std::move(el));
    p = i + 1;
    if (self_closing) {
      if (stack.empty()) root_done = true;
      continue;
    }
    stack.push_back(index);
    if (appended) {
      size_t k = p;
      while (k < text.size() && is_space(text[k])) ++k;
      if (k >= text.size()) return more("<AppendedData>");
      if (text[k] != '_')
        return Error{ErrorCode::syntax, where + ": <AppendedData> at byte " + std::to_string(lt) +
                                            " must start with '_', found '" + std::string(1, text[k]) + "'"};
      doc.appended = index;
      doc.appended_data = k + 1;
      return doc;
    }
  }
}

// Reads and scans as much of the file as the XML part needs: a growing prefix, so a file of
// gigabytes of raw appended data costs a few kilobytes at open.
Result<XmlDoc> load_xml(const std::string& path) {
  auto size = file_size(path);
  if (!size) return size.error();
  uint64_t want = std::min<uint64_t>(*size, 1u << 16);
  while (true) {
    auto bytes = read_range(path, 0, want);
    if (!bytes) return bytes.error();
    const std::string_view text(reinterpret_cast<const char*>(bytes->data()), bytes->size());
    auto doc = scan_xml(text, want == *size, path);
    if (!doc || !doc->need_more) return doc;
    if (want >= kMaxXmlTextBytes)
      return Error{ErrorCode::too_large, path + ": XML part longer than " + std::to_string(kMaxXmlTextBytes) +
                                             " bytes (use appended data for large arrays)"};
    want = std::min<uint64_t>({*size, want * 8, kMaxXmlTextBytes});
  }
}

std::vector<int> children_named(const XmlDoc& doc, int parent, std::string_view name) {
  std::vector<int> out;
  for (int c : doc.elements[parent].children)
    if (doc.elements[c].name == name) out.push_back(c);
  return out;
}

// ---------------------------------------------------------------------------------------------
// Number lists in attributes and ascii data.

bool parse_double(std::string_view tok, double* out) {
  if (!tok.empty() && tok[0] == '+') tok.remove_prefix(1);
  auto [ptr, ec] = std::from_chars(tok.data(), tok.data() + tok.size(), *out);
  return ec == std::errc() && ptr == tok.data() + tok.size() && !tok.empty();
}

std::vector<std::string_view> split_ws(std::string_view s) {
  std::vector<std::string_view> out;
  size_t i = 0;
  while (i < s.size()) {
    while (i < s.size() && is_space(s[i])) ++i;
    const size_t b = i;
    while (i < s.size() && !is_space(s[i])) ++i;
    if (i > b) out.push_back(s.substr(b, i - b));
  }
  return out;
}

Result<std::vector<double>> parse_doubles(const XmlElement& el, const char* key, size_t n, const std::string& where) {
  const std::string* v = el.attr(key);
  if (!v) return Error{ErrorCode::syntax, where + ": <" + el.name + "> has no " + key + " attribute"};
  auto toks = split_ws(*v);
  std::vector<double> out(n);
  if (toks.size() != n)
    return Error{ErrorCode::syntax, where + ": " + key + "=\"" + *v + "\" of <" + el.name + ">, expected " + std::to_string(n) + " numbers"};
  for (size_t i = 0; i < n; ++i)
    if (!parse_double(toks[i], &out[i]))
      return Error{ErrorCode::syntax, where + ": " + key + "=\"" + *v + "\" of <" + el.name + ">: '" + std::string(toks[i]) +
                                          "' is not a number"};
  return out;
}

// Six integers lo hi lo hi lo hi. A number beyond what a grid can have is bad_dims, not syntax.
Result<std::array<int64_t, 6>> parse_extent(const XmlElement& el, const char* key, const std::string& where) {
  const std::string* v = el.attr(key);
  if (!v) return Error{ErrorCode::syntax, where + ": <" + el.name + "> has no " + key + " attribute"};
  auto toks = split_ws(*v);
  if (toks.size() != 6)
    return Error{ErrorCode::syntax, where + ": " + key + "=\"" + *v + "\" of <" + el.name + ">, expected 6 integers"};
  std::array<int64_t, 6> e{};
  for (size_t i = 0; i < 6; ++i) {
    std::string_view t = toks[i];
    if (!t.empty() && t[0] == '+') t.remove_prefix(1);
    auto [ptr, ec] = std::from_chars(t.data(), t.data() + t.size(), e[i]);
    if (ec == std::errc::result_out_of_range || (ec == std::errc() && (e[i] > kMaxVoxels || e[i] < -kMaxVoxels)))
      return Error{ErrorCode::bad_dims, where + ": " + key + " value '" + std::string(toks[i]) + "' is outside the grids tvz accepts"};
    if (ec != std::errc() || ptr != t.data() + t.size())
      return Error{ErrorCode::syntax, where + ": " + key + "=\"" + *v + "\": '" + std::string(toks[i]) + "' is not an integer"};
  }
  for (int a = 0; a < 3; ++a)
    if (e[2 * a + 1] < e[2 * a])
      return Error{ErrorCode::bad_dims, where + ": " + key + "=\"" + *v + "\": upper bound below lower bound along " +
                                            std::string(1, "xyz"[a])};
  return e;
}

std::optional<DType> vtk_type(std::string_view t) {
  static const std::pair<const char*, DType> names[] = {
      {"Int8", DType::i8},     {"UInt8", DType::u8},     {"Int16", DType::i16},   {"UInt16", DType::u16},
      {"Int32", DType::i32},   {"UInt32", DType::u32},   {"Int64", DType::i64},   {"UInt64", DType::u64},
      {"Float32", DType::f32}, {"Float64", DType::f64},
      // Names VTK files of version 0.1 used before the sized ones.
      {"Char", DType::i8},     {"UnsignedChar", DType::u8}, {"Short", DType::i16}, {"UnsignedShort", DType::u16},
      {"Int", DType::i32},     {"UnsignedInt", DType::u32}, {"Float", DType::f32}, {"Double", DType::f64},
  };
  for (const auto& [n, d] : names)
    if (t == n) return d;
  return std::nullopt;
}

const char* vtk_type_name(DType t) {
  switch (t) {
    case DType::i8: return "Int8";
    case DType::u8: return "UInt8";
    case DType::i16: return "Int16";
    case DType::u16: return "UInt16";
    case DType::i32: return "Int32";
    case DType::u32: return "UInt32";
    case DType::i64: return "Int64";
    case DType::u64: return "UInt64";
    case DType::f32: return "Float32";
    case DType::f64: return "Float64";
  }
  return "?";
}

// ---------------------------------------------------------------------------------------------
// One .vti/.vtr file: its grid and where each array's bytes are.

enum class ArrayFormat { ascii, binary, appended };

struct ArraySource {
  std::string name;
  DType type = DType::f32;
  int components = 1;
  ArrayFormat format = ArrayFormat::ascii;
  uint64_t begin = 0, end = 0;  // inline: the element's content in the file
  uint64_t offset = 0;          // appended: offset from the byte after '_'
};

struct XmlFile {
  std::string path;
  std::string kind;  // "vti" or "vtr"
  Grid grid;
  std::vector<ArraySource> arrays;  // PointData: one per field
  bool swap = false;                // file byte order differs from the host's
  int word = 4;                     // header_type size: 4 (UInt32) or 8 (UInt64)
  bool zlib = false;
  bool appended_base64 = false;
  uint64_t appended_data = 0;  // file offset of the byte after '_'
};

uint64_t load_word(const uint8_t* p, int word, bool swap) {
  uint8_t b[8] = {};
  std::memcpy(b, p, static_cast<size_t>(word));
  if (swap) std::reverse(b, b + word);
  if (word == 4) {
    uint32_t v;
    std::memcpy(&v, b, 4);
    return v;
  }
  uint64_t v;
  std::memcpy(&v, b, 8);
  return v;
}

uint64_t base64_chars(uint64_t bytes) { return (bytes + 2) / 3 * 4; }

std::string array_where(const XmlFile& f, const ArraySource& a) { return f.path + ": DataArray \"" + a.name + "\""; }

// The vtkZLibDataCompressor header: block geometry checked against the size the extent needs.
struct ZHeader {
  uint64_t blocks = 0, block_size = 0, last_size = 0;
  std::vector<uint64_t> sizes;
  uint64_t total_compressed = 0;
};

// Reads the first three header words at `p` (block count, block size, last block size) and checks
// them against `want`, the byte count the extent needs, before the per-block sizes are read.
Status read_zgeometry(const uint8_t* p, int word, bool swap, uint64_t want, const std::string& where, ZHeader& h) {
  h.blocks = load_word(p, word, swap);
  h.block_size = load_word(p + word, word, swap);
  h.last_size = load_word(p + 2 * word, word, swap);
  if (h.blocks == 0) {
    if (want == 0) return {};
    return {ErrorCode::truncated, where + ": compression header lists 0 blocks, the extent needs " + std::to_string(want) + " bytes"};
  }
  if (h.block_size == 0) return {ErrorCode::corrupt, where + ": compression header block size is 0"};
  if (h.last_size > h.block_size)
    return {ErrorCode::corrupt, where + ": last block size " + std::to_string(h.last_size) + " exceeds the block size " +
                                    std::to_string(h.block_size)};
  uint64_t total = 0;
  if (mul_overflows(h.blocks - 1, h.block_size, &total) || total > UINT64_MAX - h.block_size)
    return {ErrorCode::corrupt, where + ": compression header sizes overflow"};
  total += h.last_size ? h.last_size : h.block_size;
  if (total < want)
    return {ErrorCode::truncated, where + ": compressed blocks hold " + std::to_string(total) + " bytes, the extent needs " +
                                      std::to_string(want)};
  if (total > want)
    return {ErrorCode::corrupt, where + ": compressed blocks hold " + std::to_string(total) + " bytes, more than the " +
                                    std::to_string(want) + " the extent needs"};
  return {};
}

// Block sizes from `p` (blocks words); checks their sum against what the file can still hold and
// against what deflate can expand to (at most 1032:1), so a lying header cannot make us allocate.
Status read_zsizes(ZHeader& h, const uint8_t* p, int word, bool swap, uint64_t available, const std::string& where) {
  h.sizes.resize(static_cast<size_t>(h.blocks));
  h.total_compressed = 0;
  for (uint64_t b = 0; b < h.blocks; ++b) {
    h.sizes[b] = load_word(p + b * static_cast<uint64_t>(word), word, swap);
    if (h.sizes[b] > available || h.total_compressed > available - h.sizes[b])
      return {ErrorCode::truncated, where + ": compressed blocks need more bytes than the file holds (block " + std::to_string(b) +
                                        " of " + std::to_string(h.blocks) + ")"};
    h.total_compressed += h.sizes[b];
    const uint64_t raw = b + 1 == h.blocks && h.last_size ? h.last_size : h.block_size;
    if (raw / 1032 > h.sizes[b] + 1)
      return {ErrorCode::corrupt, where + ": block " + std::to_string(b) + " declares " + std::to_string(raw) + " bytes from " +
                                      std::to_string(h.sizes[b]) + " compressed bytes, more than zlib can produce"};
  }
  return {};
}

Result<std::vector<uint8_t>> inflate_blocks(const ZHeader& h, const uint8_t* data, uint64_t want, const std::string& where) {
  std::vector<uint8_t> out(static_cast<size_t>(want));
  uint64_t in = 0, at = 0;
  for (uint64_t b = 0; b < h.blocks; ++b) {
    const uint64_t raw = b + 1 == h.blocks && h.last_size ? h.last_size : h.block_size;
    auto block = inflate_exact(data + in, static_cast<size_t>(h.sizes[b]), static_cast<size_t>(raw), false,
                               where + " block " + std::to_string(b));
    if (!block) return block.error();
    std::memcpy(out.data() + at, block->data(), static_cast<size_t>(raw));
    in += h.sizes[b];
    at += raw;
  }
  return out;
}

Status check_count(uint64_t n, uint64_t want, uint64_t available, const std::string& where) {
  if (n < want)
    return {ErrorCode::truncated, where + ": holds " + std::to_string(n) + " bytes, the extent needs " + std::to_string(want)};
  if (n > want)
    return {ErrorCode::corrupt, where + ": holds " + std::to_string(n) + " bytes, more than the " + std::to_string(want) +
                                    " the extent needs"};
  if (available < n)
    return {ErrorCode::truncated, where + ": header promises " + std::to_string(n) + " bytes, only " + std::to_string(available) +
                                      " are in the file"};
  return {};
}

// Binary content of a base64 text (inline data, whitespace removed already).
Result<std::vector<uint8_t>> decode_b64_array(const XmlFile& f, std::string_view text, uint64_t want, const std::string& where) {
  const uint64_t w = static_cast<uint64_t>(f.word);
  if (!f.zlib) {
    if (text.size() < base64_chars(w)) return Error{ErrorCode::truncated, where + ": base64 data shorter than its header"};
    auto head = decode_base64(text.substr(0, static_cast<size_t>(base64_chars(w))), where);
    if (!head) return head.error();
    const uint64_t n = load_word(head->data(), f.word, f.swap);
    const uint64_t have = text.size() / 4 * 3;  // upper bound of decoded bytes
    TVZ_TRY(check_count(n, want, have >= w ? have - w : 0, where));
    const uint64_t chars = base64_chars(w + n);
    if (chars > text.size()) return Error{ErrorCode::truncated, where + ": base64 data shorter than the " + std::to_string(n) + " bytes declared"};
    auto all = decode_base64(text.substr(0, static_cast<size_t>(chars)), where);
    if (!all) return all.error();
    if (all->size() < w + n) return Error{ErrorCode::truncated, where + ": base64 data decode to fewer bytes than declared"};
    return std::vector<uint8_t>(all->begin() + static_cast<ptrdiff_t>(w), all->begin() + static_cast<ptrdiff_t>(w + n));
  }
  if (text.size() < base64_chars(3 * w)) return Error{ErrorCode::truncated, where + ": base64 data shorter than the compression header"};
  auto head = decode_base64(text.substr(0, static_cast<size_t>(base64_chars(3 * w))), where);
  if (!head) return head.error();
  ZHeader h;
  TVZ_TRY(read_zgeometry(head->data(), f.word, f.swap, want, where, h));
  uint64_t hbytes = 0;
  if (mul_overflows(h.blocks + 3, w, &hbytes) || base64_chars(hbytes) > text.size())
    return Error{ErrorCode::truncated, where + ": base64 data shorter than the compression header of " + std::to_string(h.blocks) + " blocks"};
  const uint64_t hchars = base64_chars(hbytes);
  auto full = decode_base64(text.substr(0, static_cast<size_t>(hchars)), where);
  if (!full) return full.error();
  if (full->size() < hbytes) return Error{ErrorCode::truncated, where + ": compression header cut short"};
  const uint64_t rest_chars = text.size() - hchars;
  TVZ_TRY(read_zsizes(h, full->data() + 3 * w, f.word, f.swap, rest_chars / 4 * 3, where));
  const uint64_t dchars = base64_chars(h.total_compressed);
  if (dchars > rest_chars) return Error{ErrorCode::truncated, where + ": base64 data shorter than the compressed blocks"};
  auto blocks = decode_base64(text.substr(static_cast<size_t>(hchars), static_cast<size_t>(dchars)), where);
  if (!blocks) return blocks.error();
  if (blocks->size() < h.total_compressed) return Error{ErrorCode::truncated, where + ": compressed blocks cut short"};
  return inflate_blocks(h, blocks->data(), want, where);
}

// Raw bytes (file byte order) of a binary or appended array holding exactly `want` bytes.
Result<std::vector<uint8_t>> array_bytes(const XmlFile& f, const ArraySource& a, uint64_t want) {
  const std::string where = array_where(f, a);
  const uint64_t w = static_cast<uint64_t>(f.word);
  if (a.format == ArrayFormat::binary) {
    auto content = read_range(f.path, a.begin, a.end - a.begin);
    if (!content) return content.error();
    std::string text;
    text.reserve(content->size());
    for (uint8_t c : *content)
      if (!is_space(static_cast<char>(c))) text += static_cast<char>(c);
    return decode_b64_array(f, text, want, where);
  }
  auto fsize = file_size(f.path);
  if (!fsize) return fsize.error();
  if (f.appended_data > *fsize || a.offset > *fsize - f.appended_data)
    return Error{ErrorCode::truncated, where + ": appended offset " + std::to_string(a.offset) + " lies beyond the end of the file"};
  const uint64_t base = f.appended_data + a.offset;
  const uint64_t available = *fsize - base;
  if (f.appended_base64) {
    // Offsets count base64 characters; read just what the headers say this array spans.
    if (!f.zlib) {
      auto head = read_range(f.path, base, std::min<uint64_t>(available, base64_chars(w)));
      if (!head) return head.error();
      const std::string_view ht(reinterpret_cast<const char*>(head->data()), head->size());
      if (ht.size() < base64_chars(w)) return Error{ErrorCode::truncated, where + ": appended base64 data shorter than its header"};
      auto hb = decode_base64(ht, where);
      if (!hb) return hb.error();
      const uint64_t n = load_word(hb->data(), f.word, f.swap);
      const uint64_t have = available / 4 * 3;
      TVZ_TRY(check_count(n, want, have >= w ? have - w : 0, where));
      auto text = read_range(f.path, base, base64_chars(w + n));
      if (!text) return text.error();
      return decode_b64_array(f, std::string_view(reinterpret_cast<const char*>(text->data()), text->size()), want, where);
    }
    auto head = read_range(f.path, base, std::min<uint64_t>(available, base64_chars(3 * w)));
    if (!head) return head.error();
    if (head->size() < base64_chars(3 * w)) return Error{ErrorCode::truncated, where + ": appended base64 data shorter than the compression header"};
    auto hb = decode_base64(std::string_view(reinterpret_cast<const char*>(head->data()), head->size()), where);
    if (!hb) return hb.error();
    ZHeader h;
    TVZ_TRY(read_zgeometry(hb->data(), f.word, f.swap, want, where, h));
    uint64_t hbytes = 0;
    if (mul_overflows(h.blocks + 3, w, &hbytes) || base64_chars(hbytes) > available)
      return Error{ErrorCode::truncated, where + ": appended base64 data shorter than the compression header"};
    auto full = read_range(f.path, base, base64_chars(hbytes));
    if (!full) return full.error();
    auto fb = decode_base64(std::string_view(reinterpret_cast<const char*>(full->data()), full->size()), where);
    if (!fb) return fb.error();
    if (fb->size() < hbytes) return Error{ErrorCode::truncated, where + ": compression header cut short"};
    const uint64_t hchars = base64_chars(hbytes);
    TVZ_TRY(read_zsizes(h, fb->data() + 3 * w, f.word, f.swap, (available - hchars) / 4 * 3, where));
    auto text = read_range(f.path, base, hchars + base64_chars(h.total_compressed));
    if (!text) return text.error();
    return decode_b64_array(f, std::string_view(reinterpret_cast<const char*>(text->data()), text->size()), want, where);
  }
  if (!f.zlib) {
    auto head = read_range(f.path, base, w);
    if (!head) return head.error();
    const uint64_t n = load_word(head->data(), f.word, f.swap);
    TVZ_TRY(check_count(n, want, available - w, where));
    return read_range(f.path, base + w, n);
  }
  auto head = read_range(f.path, base, 3 * w);
  if (!head) return head.error();
  ZHeader h;
  TVZ_TRY(read_zgeometry(head->data(), f.word, f.swap, want, where, h));
  uint64_t sizes_bytes = 0;
  if (mul_overflows(h.blocks, w, &sizes_bytes) || sizes_bytes > available - 3 * w)
    return Error{ErrorCode::truncated, where + ": compression header of " + std::to_string(h.blocks) + " blocks runs past the end of the file"};
  auto sizes = read_range(f.path, base + 3 * w, sizes_bytes);
  if (!sizes) return sizes.error();
  const uint64_t data_at = base + 3 * w + sizes_bytes;
  TVZ_TRY(read_zsizes(h, sizes->data(), f.word, f.swap, *fsize - data_at, where));
  auto blocks = read_range(f.path, data_at, h.total_compressed);
  if (!blocks) return blocks.error();
  return inflate_blocks(h, blocks->data(), want, where);
}

void bytes_to(const uint8_t* src, DType t, bool swap, size_t count, float* dst) { convert_to_float(src, t, swap, count, dst); }
void bytes_to(const uint8_t* src, DType t, bool swap, size_t count, double* dst) { convert_to_double(src, t, swap, count, dst); }

// All values of array `a`, which must hold `count` values (tuples x components), as T.
template <class T>
Result<std::vector<T>> decode_values(const XmlFile& f, const ArraySource& a, uint64_t count) {
  const std::string where = array_where(f, a);
  if (a.format == ArrayFormat::ascii) {
    auto content = read_range(f.path, a.begin, a.end - a.begin);
    if (!content) return content.error();
    const std::string_view text(reinterpret_cast<const char*>(content->data()), content->size());
    // Every value takes at least one character and one separator: bounds the allocation.
    if (count > text.size() / 2 + 1)
      return Error{ErrorCode::truncated, where + ": " + std::to_string(text.size()) + " characters of ascii data cannot hold the " +
                                             std::to_string(count) + " values the extent needs"};
    std::vector<T> out(static_cast<size_t>(count));
    size_t i = 0;
    uint64_t k = 0;
    while (true) {
      while (i < text.size() && is_space(text[i])) ++i;
      if (i >= text.size()) break;
      const size_t b = i;
      while (i < text.size() && !is_space(text[i])) ++i;
      if (k == count)
        return Error{ErrorCode::corrupt, where + ": more ascii values than the " + std::to_string(count) + " the extent needs"};
      double v = 0;
      if (!parse_double(text.substr(b, i - b), &v))
        return Error{ErrorCode::syntax, where + ": ascii value " + std::to_string(k) + " '" + std::string(text.substr(b, std::min<size_t>(i - b, 40))) +
                                            "' is not a number"};
      out[static_cast<size_t>(k++)] = static_cast<T>(v);
    }
    if (k < count)
      return Error{ErrorCode::truncated, where + ": " + std::to_string(k) + " ascii values, the extent needs " + std::to_string(count)};
    return out;
  }
  const uint64_t want = count * dtype_size(a.type);  // count <= 2^40 * 16 (validated): no overflow
  auto bytes = array_bytes(f, a, want);
  if (!bytes) return bytes.error();
  if (bytes->size() != want) return Error{ErrorCode::truncated, where + ": fewer bytes than declared"};
  std::vector<T> out(static_cast<size_t>(count));
  bytes_to(bytes->data(), a.type, f.swap, static_cast<size_t>(count), out.data());
  return out;
}

Result<ArraySource> parse_data_array(const XmlDoc& doc, int index, const std::string& path, uint64_t tuples) {
  const XmlElement& el = doc.elements[index];
  ArraySource a;
  const std::string* name = el.attr("Name");
  a.name = name ? *name : "";
  const std::string where = path + ": DataArray \"" + a.name + "\"";
  const std::string* type = el.attr("type");
  if (!type) return Error{ErrorCode::syntax, where + " has no type attribute"};
  auto t = vtk_type(*type);
  if (!t) return Error{ErrorCode::bad_dtype, where + ": type \"" + *type + "\", expected Int8..UInt64, Float32 or Float64"};
  a.type = *t;
  if (const std::string* nc = el.attr("NumberOfComponents")) {
    int c = 0;
    auto [ptr, ec] = std::from_chars(nc->data(), nc->data() + nc->size(), c);
    if (ec != std::errc() || ptr != nc->data() + nc->size())
      return Error{ErrorCode::syntax, where + ": NumberOfComponents=\"" + *nc + "\" is not an integer"};
    if (c < 1 || c > 16)
      return Error{ErrorCode::unsupported, where + ": " + *nc + " components, expected 1 to 16"};
    a.components = c;
  }
  if (const std::string* nt = el.attr("NumberOfTuples")) {
    uint64_t n = 0;
    auto [ptr, ec] = std::from_chars(nt->data(), nt->data() + nt->size(), n);
    if (ec != std::errc() || ptr != nt->data() + nt->size())
      return Error{ErrorCode::syntax, where + ": NumberOfTuples=\"" + *nt + "\" is not an integer"};
    if (n != tuples)
      return Error{ErrorCode::corrupt, where + ": NumberOfTuples=" + *nt + ", the extent has " + std::to_string(tuples) + " points"};
  }
  const std::string* format = el.attr("format");
  if (!format) return Error{ErrorCode::syntax, where + " has no format attribute (ascii, binary or appended)"};
  if (*format == "ascii") a.format = ArrayFormat::ascii;
  else if (*format == "binary") a.format = ArrayFormat::binary;
  else if (*format == "appended") a.format = ArrayFormat::appended;
  else return Error{ErrorCode::syntax, where + ": format=\"" + *format + "\", expected ascii, binary or appended"};
  if (a.format == ArrayFormat::appended) {
    const std::string* off = el.attr("offset");
    if (!off) return Error{ErrorCode::syntax, where + ": appended array without an offset attribute"};
    auto [ptr, ec] = std::from_chars(off->data(), off->data() + off->size(), a.offset);
    if (ec != std::errc() || ptr != off->data() + off->size())
      return Error{ErrorCode::syntax, where + ": offset=\"" + *off + "\" is not a non-negative integer"};
    if (doc.appended < 0) return Error{ErrorCode::syntax, where + ": appended array but the file has no <AppendedData>"};
  } else {
    a.begin = el.content_begin;
    a.end = std::max(el.content_begin, el.text_end);
  }
  return a;
}

Result<XmlFile> parse_xml_file(const std::string& path) {
  auto loaded = load_xml(path);
  if (!loaded) return loaded.error();
  const XmlDoc& doc = *loaded;
  const XmlElement& root = doc.elements[0];
  if (root.name != "VTKFile")
    return Error{ErrorCode::bad_magic, path + ": root element <" + root.name + ">, expected <VTKFile> (not a VTK XML file)"};
  XmlFile f;
  f.path = path;
  const std::string* type = root.attr("type");
  if (!type) return Error{ErrorCode::syntax, path + ": <VTKFile> has no type attribute"};
  if (*type == "ImageData") f.kind = "vti";
  else if (*type == "RectilinearGrid") f.kind = "vtr";
  else return Error{ErrorCode::unsupported, path + ": VTK XML type \"" + *type + "\"; tvz reads ImageData (.vti) and RectilinearGrid (.vtr)"};
  if (const std::string* v = root.attr("version")) {
    double ver = 0;
    if (!parse_double(*v, &ver)) return Error{ErrorCode::syntax, path + ": version=\"" + *v + "\" is not a number"};
    if (ver >= 3.0) return Error{ErrorCode::bad_version, path + ": VTK XML version " + *v + ", tvz reads versions 0.1 to 2.x"};
  }
  bool big = false;
  if (const std::string* bo = root.attr("byte_order")) {
    if (*bo == "BigEndian") big = true;
    else if (*bo != "LittleEndian") return Error{ErrorCode::syntax, path + ": byte_order=\"" + *bo + "\", expected LittleEndian or BigEndian"};
  }
  f.swap = big == host_is_little_endian();
  if (const std::string* ht = root.attr("header_type")) {
    if (*ht == "UInt32") f.word = 4;
    else if (*ht == "UInt64") f.word = 8;
    else return Error{ErrorCode::unsupported, path + ": header_type=\"" + *ht + "\", expected UInt32 or UInt64"};
  }
  if (const std::string* comp = root.attr("compressor")) {
    if (*comp == "vtkZLibDataCompressor") f.zlib = true;
    else if (!comp->empty())
      return Error{ErrorCode::unsupported, path + ": compressor \"" + *comp + "\"; tvz reads uncompressed and vtkZLibDataCompressor data"};
  }
  if (doc.appended >= 0) {
    const std::string* enc = doc.elements[doc.appended].attr("encoding");
    if (enc && *enc != "raw" && *enc != "base64")
      return Error{ErrorCode::syntax, path + ": <AppendedData encoding=\"" + *enc + "\">, expected raw or base64"};
    f.appended_base64 = !enc || *enc == "base64";
    f.appended_data = doc.appended_data;
  }
  auto grids = children_named(doc, 0, *type);
  if (grids.size() != 1) return Error{ErrorCode::syntax, path + ": expected one <" + *type + "> in <VTKFile>, found " + std::to_string(grids.size())};
  const XmlElement& ge = doc.elements[grids[0]];
  auto whole = parse_extent(ge, "WholeExtent", path);
  if (!whole) return whole.error();
  auto pieces = children_named(doc, grids[0], "Piece");
  if (pieces.empty()) return Error{ErrorCode::syntax, path + ": <" + *type + "> has no <Piece>"};
  if (pieces.size() > 1)
    return Error{ErrorCode::unsupported, path + ": " + std::to_string(pieces.size()) + " pieces; tvz reads files of one piece"};
  const int piece = pieces[0];
  auto ext = parse_extent(doc.elements[piece], "Extent", path);
  if (!ext) return ext.error();
  if (*ext != *whole) return Error{ErrorCode::unsupported, path + ": the piece's Extent differs from WholeExtent (a partial piece)"};
  Grid& g = f.grid;
  for (int a = 0; a < 3; ++a) g.dims[a] = (*ext)[2 * a + 1] - (*ext)[2 * a] + 1;
  TVZ_TRY(validate_grid(g, path, 1));
  const uint64_t tuples = static_cast<uint64_t>(g.voxel_count());

  if (f.kind == "vti") {
    std::vector<double> origin{0, 0, 0}, spacing{1, 1, 1};
    if (ge.attr("Origin")) {
      auto o = parse_doubles(ge, "Origin", 3, path);
      if (!o) return o.error();
      origin = *o;
    }
    if (ge.attr("Spacing")) {
      auto s = parse_doubles(ge, "Spacing", 3, path);
      if (!s) return s.error();
      spacing = *s;
    }
    if (ge.attr("Direction")) {
      auto d = parse_doubles(ge, "Direction", 9, path);
      if (!d) return d.error();
      for (int i = 0; i < 9; ++i)
        if ((*d)[i] != (i % 4 == 0 ? 1.0 : 0.0))
          return Error{ErrorCode::unsupported, path + ": Direction=\"" + *ge.attr("Direction") +
                                                   "\": tvz grids are axis-aligned (identity direction only)"};
    }
    for (int a = 0; a < 3; ++a) {
      g.spacing[a] = spacing[a];
      g.origin[a] = origin[a] + static_cast<double>((*ext)[2 * a]) * spacing[a];
    }
  } else {
    auto coords = children_named(doc, piece, "Coordinates");
    if (coords.size() != 1) return Error{ErrorCode::syntax, path + ": expected one <Coordinates> in the <Piece>"};
    auto arrays = children_named(doc, coords[0], "DataArray");
    if (arrays.size() != 3)
      return Error{ErrorCode::syntax, path + ": <Coordinates> holds " + std::to_string(arrays.size()) + " DataArrays, expected 3 (x, y, z)"};
    g.rectilinear = true;
    for (int a = 0; a < 3; ++a) {
      auto src = parse_data_array(doc, arrays[a], path, static_cast<uint64_t>(g.dims[a]));
      if (!src) return src.error();
      if (src->components != 1)
        return Error{ErrorCode::syntax, path + ": coordinate array " + std::string(1, "xyz"[a]) + " has " +
                                            std::to_string(src->components) + " components, expected 1"};
      auto v = decode_values<double>(f, *src, static_cast<uint64_t>(g.dims[a]));
      if (!v) return v.error();
      g.coords[a] = std::move(*v);
      g.origin[a] = g.coords[a][0];
    }
  }

  auto point_data = children_named(doc, piece, "PointData");
  if (point_data.size() > 1) return Error{ErrorCode::syntax, path + ": more than one <PointData> in the <Piece>"};
  int total_components = 0;
  if (!point_data.empty()) {
    for (int c : children_named(doc, point_data[0], "DataArray")) {
      auto src = parse_data_array(doc, c, path, tuples);
      if (!src) return src.error();
      if (src->name.empty()) src->name = "array" + std::to_string(f.arrays.size());
      total_components += src->components;
      f.arrays.push_back(std::move(*src));
    }
  }
  if (f.arrays.empty())
    return Error{ErrorCode::unsupported, path + ": no PointData arrays (tvz reads point data; CellData is not read)"};
  TVZ_TRY(validate_grid(g, path, total_components));
  return f;
}

bool same_value(double a, double b) { return std::fabs(a - b) <= 1e-9 * std::max({1.0, std::fabs(a), std::fabs(b)}); }

// Empty when the grids agree, else what differs.
std::string grid_difference(const Grid& a, const Grid& b) {
  if (a.dims != b.dims)
    return "dims " + std::to_string(b.dims[0]) + "x" + std::to_string(b.dims[1]) + "x" + std::to_string(b.dims[2]) + " instead of " +
           std::to_string(a.dims[0]) + "x" + std::to_string(a.dims[1]) + "x" + std::to_string(a.dims[2]);
  if (a.rectilinear != b.rectilinear) return "a rectilinear and a uniform grid";
  for (int ax = 0; ax < 3; ++ax) {
    if (a.rectilinear) {
      for (size_t i = 0; i < a.coords[ax].size(); ++i)
        if (!same_value(a.coords[ax][i], b.coords[ax][i]))
          return std::string("coordinate ") + std::to_string(i) + " along " + "xyz"[ax] + " differs";
    } else if (!same_value(a.origin[ax], b.origin[ax]) || !same_value(a.spacing[ax], b.spacing[ax])) {
      return std::string("origin/spacing along ") + "xyz"[ax] + " differs";
    }
  }
  return {};
}

// A series of .vti/.vtr files of one grid (a single file is a series of one).
class XmlSeries final : public Dataset {
 public:
  std::vector<XmlFile> files;              // per step
  std::vector<std::vector<size_t>> index;  // per step: field -> array of that file

  Result<FieldData> read(size_t step, size_t field) override {
    if (step >= files.size() || field >= info_.fields.size())
      return Error{ErrorCode::bad_argument, info_.path + ": step " + std::to_string(step) + " field " + std::to_string(field) +
                                                " out of range (" + std::to_string(files.size()) + " steps, " +
                                                std::to_string(info_.fields.size()) + " fields)"};
    const XmlFile& f = files[step];
    const ArraySource& a = f.arrays[index[step][field]];
    const uint64_t count = static_cast<uint64_t>(f.grid.voxel_count()) * static_cast<uint64_t>(a.components);
    auto values = decode_values<float>(f, a, count);
    if (!values) return values.error();
    FieldData out;
    out.components = a.components;
    out.values = std::move(*values);
    return out;
  }

  void describe(const std::string& path, const std::string& format, std::vector<double> times) {
    info_.format = format;
    info_.path = path;
    info_.grid = files[0].grid;
    for (const auto& a : files[0].arrays) info_.fields.push_back(FieldInfo{a.name, a.components, "", a.type});
    info_.times = std::move(times);
    for (const auto& f : files) info_.step_files.push_back(f.path);
  }
};

constexpr uint64_t kMaxPvdBytes = 64ull << 20;

}  // namespace

Result<DatasetPtr> open_vtk_xml(const std::string& path) {
  auto f = parse_xml_file(path);
  if (!f) return f.error();
  auto ds = std::make_unique<XmlSeries>();
  std::vector<size_t> idx(f->arrays.size());
  for (size_t k = 0; k < idx.size(); ++k) idx[k] = k;
  const std::string kind = f->kind;
  ds->files.push_back(std::move(*f));
  ds->index.push_back(std::move(idx));
  ds->describe(path, kind, {0.0});
  return DatasetPtr(std::move(ds));
}

Result<DatasetPtr> open_pvd(const std::string& path) {
  auto text = read_file(path, kMaxPvdBytes);
  if (!text) return text.error();
  auto doc = scan_xml(*text, true, path);
  if (!doc) return doc.error();
  const XmlElement& root = doc->elements[0];
  if (root.name != "VTKFile") return Error{ErrorCode::bad_magic, path + ": root element <" + root.name + ">, expected <VTKFile>"};
  const std::string* type = root.attr("type");
  if (!type || *type != "Collection")
    return Error{ErrorCode::unsupported, path + ": a .pvd must be a VTKFile of type \"Collection\""};
  auto coll = children_named(*doc, 0, "Collection");
  if (coll.size() != 1) return Error{ErrorCode::syntax, path + ": expected one <Collection>"};
  struct Entry {
    double time;
    std::string file;
  };
  std::vector<Entry> entries;
  for (int c : children_named(*doc, coll[0], "DataSet")) {
    const XmlElement& el = doc->elements[c];
    const std::string where = path + ": <DataSet> " + std::to_string(entries.size());
    if (const std::string* part = el.attr("part"); part && trim(*part) != "0")
      return Error{ErrorCode::unsupported, where + ": part=\"" + *part + "\"; tvz reads collections of whole (part 0) datasets"};
    const std::string* ts = el.attr("timestep");
    const std::string* file = el.attr("file");
    if (!ts || !file) return Error{ErrorCode::syntax, where + " needs timestep and file attributes"};
    double t = 0;
    if (!parse_double(trim(*ts), &t)) return Error{ErrorCode::syntax, where + ": timestep=\"" + *ts + "\" is not a number"};
    if (!std::isfinite(t)) return Error{ErrorCode::not_finite, where + ": timestep " + *ts + " is not finite"};
    const std::string ext = to_lower(std::filesystem::path(*file).extension().string());
    if (ext != ".vti" && ext != ".vtr")
      return Error{ErrorCode::unsupported, where + ": file \"" + *file + "\"; the steps of a .pvd must be .vti or .vtr files"};
    entries.push_back({t, resolve_relative(path, *file)});
  }
  if (entries.empty()) return Error{ErrorCode::syntax, path + ": the <Collection> lists no <DataSet>"};
  std::stable_sort(entries.begin(), entries.end(), [](const Entry& a, const Entry& b) { return a.time < b.time; });
  for (size_t i = 1; i < entries.size(); ++i)
    if (!(entries[i].time > entries[i - 1].time))
      return Error{ErrorCode::non_monotone, path + ": timestep " + std::to_string(entries[i].time) + " appears twice (" +
                                                entries[i - 1].file + ", " + entries[i].file + ")"};
  auto ds = std::make_unique<XmlSeries>();
  std::vector<double> times;
  for (size_t s = 0; s < entries.size(); ++s) {
    auto f = parse_xml_file(entries[s].file);
    if (!f) return Error{f.code(), path + ": step " + std::to_string(s) + ": " + f.error().message};
    std::vector<size_t> idx;
    if (s == 0) {
      for (size_t k = 0; k < f->arrays.size(); ++k) idx.push_back(k);
    } else {
      const XmlFile& first = ds->files[0];
      const std::string diff = grid_difference(first.grid, f->grid);
      if (!diff.empty())
        return Error{ErrorCode::corrupt, path + ": step " + std::to_string(s) + " (" + f->path + ") has another grid than step 0: " + diff};
      if (f->arrays.size() != first.arrays.size())
        return Error{ErrorCode::corrupt, path + ": step " + std::to_string(s) + " (" + f->path + ") has " + std::to_string(f->arrays.size()) +
                                             " point arrays, step 0 has " + std::to_string(first.arrays.size())};
      for (const auto& a : first.arrays) {
        size_t k = 0;
        while (k < f->arrays.size() && f->arrays[k].name != a.name) ++k;
        if (k == f->arrays.size() || f->arrays[k].components != a.components)
          return Error{ErrorCode::corrupt, path + ": step " + std::to_string(s) + " (" + f->path + ") lacks the " +
                                               std::to_string(a.components) + "-component array \"" + a.name + "\" of step 0"};
        idx.push_back(k);
      }
    }
    ds->files.push_back(std::move(*f));
    ds->index.push_back(std::move(idx));
    times.push_back(entries[s].time);
  }
  ds->describe(path, "pvd", std::move(times));
  return DatasetPtr(std::move(ds));
}

// ---------------------------------------------------------------------------------------------
// Writer.

namespace {

std::string fmt(double v) {
  char buf[32];
  auto [ptr, ec] = std::to_chars(buf, buf + sizeof buf, v);
  (void)ec;
  return std::string(buf, ptr);
}

std::string xml_escape(std::string_view s) {
  std::string out;
  for (char c : s) {
    switch (c) {
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '&': out += "&amp;"; break;
      case '"': out += "&quot;"; break;
      case '\'': out += "&apos;"; break;
      default: out += c;
    }
  }
  return out;
}

constexpr uint64_t kWriteBlock = 32768;

void put_u64(std::string& out, uint64_t v) {
  uint8_t b[8];
  std::memcpy(b, &v, 8);
  out.append(reinterpret_cast<const char*>(b), 8);
}

// vtkZLibDataCompressor layout with UInt64 header words in host byte order.
Result<std::string> compress_array(const uint8_t* data, uint64_t size, const std::string& where) {
  const uint64_t blocks = (size + kWriteBlock - 1) / kWriteBlock;
  std::string header, body;
  put_u64(header, blocks);
  put_u64(header, kWriteBlock);
  put_u64(header, size % kWriteBlock);
  std::vector<uint8_t> buf(compressBound(static_cast<uLong>(kWriteBlock)));
  for (uint64_t b = 0; b < blocks; ++b) {
    const uint64_t n = std::min(kWriteBlock, size - b * kWriteBlock);
    uLongf out_len = static_cast<uLongf>(buf.size());
    if (compress2(buf.data(), &out_len, data + b * kWriteBlock, static_cast<uLong>(n), Z_DEFAULT_COMPRESSION) != Z_OK)
      return Error{ErrorCode::io, where + ": zlib compression failed"};
    put_u64(header, out_len);
    body.append(reinterpret_cast<const char*>(buf.data()), out_len);
  }
  return header + body;
}

}  // namespace

Status write_vtk_xml(const std::string& path, const Grid& grid, const std::vector<NamedField>& fields) {
  const std::string ext = to_lower(std::filesystem::path(path).extension().string());
  if (ext != ".vti" && ext != ".vtr")
    return {ErrorCode::bad_argument, path + ": a VTK XML file needs the extension .vti (uniform grid) or .vtr (rectilinear grid)"};
  if ((ext == ".vtr") != grid.rectilinear)
    return {ErrorCode::bad_argument, path + ": " + (grid.rectilinear ? "a rectilinear grid goes to a .vtr file" : "a uniform grid goes to a .vti file")};
  if (fields.empty()) return {ErrorCode::bad_argument, path + ": no fields to write"};
  int total = 0;
  for (const auto& f : fields) {
    if (!f.data || f.data->components < 1) return {ErrorCode::bad_argument, path + ": field \"" + f.name + "\" has no data"};
    total += f.data->components;
  }
  TVZ_TRY(validate_grid(grid, path, total));
  const uint64_t vox = static_cast<uint64_t>(grid.voxel_count());
  for (const auto& f : fields) {
    if (f.name.empty()) return {ErrorCode::bad_argument, path + ": a field without a name"};
    if (f.data->values.size() != vox * static_cast<uint64_t>(f.data->components))
      return {ErrorCode::bad_argument, path + ": field \"" + f.name + "\" holds " + std::to_string(f.data->values.size()) +
                                           " values, the grid needs " + std::to_string(vox * static_cast<uint64_t>(f.data->components))};
  }

  const bool rect = grid.rectilinear;
  const char* type = rect ? "RectilinearGrid" : "ImageData";
  std::string extent;
  for (int a = 0; a < 3; ++a) extent += (a ? " 0 " : "0 ") + std::to_string(grid.dims[a] - 1);
  std::vector<std::string> blobs;
  std::string xml = "<?xml version=\"1.0\"?>\n<VTKFile type=\"" + std::string(type) + "\" version=\"1.0\" byte_order=\"" +
                    (host_is_little_endian() ? "LittleEndian" : "BigEndian") +
                    "\" header_type=\"UInt64\" compressor=\"vtkZLibDataCompressor\">\n";
  xml += "  <" + std::string(type) + " WholeExtent=\"" + extent + "\"";
  if (!rect) {
    xml += " Origin=\"" + fmt(grid.origin[0]) + " " + fmt(grid.origin[1]) + " " + fmt(grid.origin[2]) + "\"";
    xml += " Spacing=\"" + fmt(grid.spacing[0]) + " " + fmt(grid.spacing[1]) + " " + fmt(grid.spacing[2]) + "\"";
    xml += " Direction=\"1 0 0 0 1 0 0 0 1\"";
  }
  xml += ">\n    <Piece Extent=\"" + extent + "\">\n      <PointData>\n";
  uint64_t offset = 0;
  auto add_array = [&](const std::string& name, DType t, int comps, const uint8_t* data, uint64_t bytes, const char* indent) -> Status {
    auto blob = compress_array(data, bytes, path + ": array \"" + name + "\"");
    if (!blob) return blob.error();
    xml += std::string(indent) + "<DataArray type=\"" + vtk_type_name(t) + "\" Name=\"" + xml_escape(name) + "\"";
    if (comps != 1) xml += " NumberOfComponents=\"" + std::to_string(comps) + "\"";
    xml += " format=\"appended\" offset=\"" + std::to_string(offset) + "\"/>\n";
    offset += blob->size();
    blobs.push_back(std::move(*blob));
    return {};
  };
  for (const auto& f : fields)
    TVZ_TRY(add_array(f.name, DType::f32, f.data->components, reinterpret_cast<const uint8_t*>(f.data->values.data()),
                      f.data->values.size() * sizeof(float), "        "));
  xml += "      </PointData>\n      <CellData>\n      </CellData>\n";
  if (rect) {
    xml += "      <Coordinates>\n";
    for (int a = 0; a < 3; ++a)
      TVZ_TRY(add_array(std::string(1, "xyz"[a]), DType::f64, 1, reinterpret_cast<const uint8_t*>(grid.coords[a].data()),
                        grid.coords[a].size() * sizeof(double), "        "));
    xml += "      </Coordinates>\n";
  }
  xml += "    </Piece>\n  </" + std::string(type) + ">\n  <AppendedData encoding=\"raw\">\n   _";

  // Written next to the target and renamed into place: a crash leaves the old file or the new one.
  const std::string tmp = path + ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) return {ErrorCode::io, path + ": cannot open for writing (is its folder there and writable?)"};
    out.write(xml.data(), static_cast<std::streamsize>(xml.size()));
    for (const auto& b : blobs) out.write(b.data(), static_cast<std::streamsize>(b.size()));
    const std::string tail = "\n  </AppendedData>\n</VTKFile>\n";
    out.write(tail.data(), static_cast<std::streamsize>(tail.size()));
    out.flush();
    if (!out) {
      out.close();
      std::error_code ec;
      std::filesystem::remove(tmp, ec);
      return {ErrorCode::io, path + ": write failed (disk full?)"};
    }
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) return {ErrorCode::io, path + ": rename failed: " + ec.message()};
  return {};
}

Status write_pvd(const std::string& path, const std::vector<std::string>& files, const std::vector<double>& times) {
  if (to_lower(std::filesystem::path(path).extension().string()) != ".pvd")
    return {ErrorCode::bad_argument, path + ": a ParaView collection needs the extension .pvd"};
  if (files.empty() || files.size() != times.size())
    return {ErrorCode::bad_argument, path + ": " + std::to_string(files.size()) + " files for " + std::to_string(times.size()) +
                                         " time values; need one file per time, at least one"};
  for (size_t i = 0; i < times.size(); ++i) {
    if (!std::isfinite(times[i])) return {ErrorCode::not_finite, path + ": time " + std::to_string(i) + " is not finite"};
    if (i > 0 && !(times[i] > times[i - 1]))
      return {ErrorCode::non_monotone, path + ": times not strictly increasing at entry " + std::to_string(i)};
    const std::string ext = to_lower(std::filesystem::path(files[i]).extension().string());
    if (ext != ".vti" && ext != ".vtr")
      return {ErrorCode::bad_argument, path + ": entry " + std::to_string(i) + " (" + files[i] + ") is not a .vti or .vtr file"};
  }
  std::string xml = "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"1.0\">\n  <Collection>\n";
  for (size_t i = 0; i < files.size(); ++i)
    xml += "    <DataSet timestep=\"" + fmt(times[i]) + "\" part=\"0\" file=\"" + xml_escape(files[i]) + "\"/>\n";
  xml += "  </Collection>\n</VTKFile>\n";
  const std::string tmp = path + ".tmp";
  {
    std::ofstream out(tmp, std::ios::trunc);
    if (!out) return {ErrorCode::io, path + ": cannot open for writing (is its folder there and writable?)"};
    out << xml;
    out.flush();
    if (!out) {
      out.close();
      std::error_code ec;
      std::filesystem::remove(tmp, ec);
      return {ErrorCode::io, path + ": write failed (disk full?)"};
    }
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) return {ErrorCode::io, path + ": rename failed: " + ec.message()};
  return {};
}

}  // namespace tvz::formats
