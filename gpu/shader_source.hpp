#pragma once
// GLSL sources and their assembly into one compilable text per variant. GL-free on purpose: the
// runtime (gpu/shader.hpp), the CI validator (tvz_shader_dump | glslangValidator) and the tests
// all go through assemble_shader, so what CI checks is byte for byte what the driver compiles.
//
// Assembly of shader `name` under variant key {A, B=3}:
//   #version 450 core
//   #define A
//   #define B 3
//   <text of name, each line `#include "common_x.glsl"` replaced by the text of that file>
// An included file is pasted once per program (a later include of it becomes an empty line, like
// #pragma once). Includes are resolved textually before the GLSL preprocessor runs, so an
// #include inside #if 0 or a comment is still resolved. Compiler messages are mapped back to
// file:line through a table of the assembled lines rather than #line directives: Mesa drops the
// source-string number of #line from its semantic errors (measured on Mesa 22.3), so the line
// number alone has to say where a line came from. Shaders must therefore not use #line.
#include <cstddef>
#include <cstdint>
#include <map>
#include <string>
#include <string_view>
#include <vector>

#include "core/status.hpp"

namespace tvz::gpu {

// A shader variant: a sorted set of preprocessor defines, NAME or NAME=VALUE. Two keys with the
// same defines compare equal and print the same (str()), whatever order they were made in.
class VariantKey {
 public:
  VariantKey() = default;

  // Parses whitespace-separated defines, e.g. "LIGHTING FIELDS=2". Errors (bad_argument): a name
  // that is not a GLSL identifier or is reserved (GL_ prefix, or containing "__"), a name given
  // twice, an empty value after '=', a value with a character outside [A-Za-z0-9_.+-()].
  static Result<VariantKey> parse(std::string_view text);

  // Adds one define; same checks as parse(). The key is unchanged on error.
  Status define(std::string_view name, std::string_view value = {});
  Status define(std::string_view name, long long value);

  bool empty() const { return defines_.empty(); }
  const std::map<std::string, std::string>& defines() const { return defines_; }
  // Canonical text: "A B=3" (sorted by name); "" for the empty key.
  std::string str() const;
  // For messages: "{A, B=3}", or "{}" for the empty key.
  std::string describe() const;

  bool operator==(const VariantKey&) const = default;

 private:
  std::map<std::string, std::string> defines_;  // name -> value ("" for a bare NAME)
};

// Shader files by file name ("decode.comp", "common_layout.glsl").
class ShaderSources {
 public:
  ShaderSources() = default;
  // The files of gpu/shaders/, embedded at build time.
  static const ShaderSources& embedded();

  // Adds or replaces a file (tests, tools, or a caller with its own shaders).
  void add(std::string name, std::string text);
  // The text of `name`, or nullptr.
  const std::string* find(std::string_view name) const;
  std::vector<std::string> names() const;

 private:
  std::map<std::string, std::string, std::less<>> files_;
};

struct SourceLocation {
  uint32_t file = 0;  // index into AssembledSource::files
  uint32_t line = 0;  // 1-based line in that file
};

// One assembled variant, and what is needed to map compiler messages back to the files.
struct AssembledSource {
  std::string text;                             // what glShaderSource receives (one string)
  std::vector<std::string> files;               // [0] "<variant {..}>" (the prelude), [1] the shader, then includes
  std::vector<std::vector<std::string>> lines;  // per file, its lines (line n at [n - 1])
  std::vector<SourceLocation> line_map;         // assembled line n (1-based) comes from line_map[n - 1]
};

inline constexpr int kMaxIncludeDepth = 16;

// Assembles shader `name` from `sources` under `key` (see the top of this file).
// Errors: bad_argument when `name` is not in `sources`; syntax when an #include line is malformed
// or names a missing file, or includes nest deeper than kMaxIncludeDepth (a cycle); each message
// names the file and line.
Result<AssembledSource> assemble_shader(const ShaderSources& sources, std::string_view name, const VariantKey& key);

// Rewrites a compiler/linker info log so that each location "0:L(C)" (Mesa), "0(L)" (NVIDIA) or
// "0:L:" (glslang) of the assembled text becomes "file:line" of the original file and is followed
// by that line, indented. Lines it does not recognise are kept unchanged. Never fails; a
// location outside the assembled text is left as it is.
std::string map_compile_log(const AssembledSource& source, std::string_view log);

// Name and text of the GLSL file that holds the constants GLSL shares with C++: the block
// bitstream's (codec/block_layout.hpp, codec/stream_header.hpp, codec/block_codec.hpp), the
// ErrorCode values (core/status.hpp, as kErr<Name>, e.g. kErrOutOfRange) and the TSP residual
// offset (archive/archive.hpp). The text is generated from those C++ constants, never written
// by hand, and ShaderSources::embedded() holds it under this name, so a shader includes it like
// any other file (#include "bitstream_constants.glsl") and can never disagree with the codec.
inline constexpr std::string_view kBitstreamConstantsFile = "bitstream_constants.glsl";
std::string bitstream_constants_glsl();

namespace detail {
struct EmbeddedShader {
  const char* name;
  const unsigned char* data;
  size_t size;
};
// Defined in the generated shaders_embedded.cpp (gpu/embed_shaders.cmake).
extern const EmbeddedShader kEmbeddedShaders[];
extern const size_t kEmbeddedShaderCount;
}  // namespace detail

}  // namespace tvz::gpu
