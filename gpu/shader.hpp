#pragma once
// Compiled shader programs, one per (shader file, variant key), built on first use from
// assemble_shader() (gpu/shader_source.hpp) and kept until the cache goes. Needs the GL context
// it was used with to be current whenever it is called; destroyed without any current context,
// it leaves the programs to die with their context.
#include <epoxy/gl.h>

#include <map>
#include <string>
#include <string_view>
#include <utility>

#include "core/status.hpp"
#include "gpu/shader_source.hpp"

namespace tvz::gpu {

class ShaderCache {
 public:
  // Compiles from the shaders embedded from gpu/shaders/.
  ShaderCache() : ShaderCache(ShaderSources::embedded()) {}
  // Compiles from `sources` (copied), e.g. the embedded ones plus a test's own.
  explicit ShaderCache(ShaderSources sources) : sources_(std::move(sources)) {}
  ~ShaderCache();
  ShaderCache(const ShaderCache&) = delete;
  ShaderCache& operator=(const ShaderCache&) = delete;

  // The linked compute program of `shader_name` (a .comp file) under `key`; the same GLuint for
  // the same (name, key) as long as the cache lives. The cache owns the program.
  // Errors: those of assemble_shader (bad_argument, syntax); syntax when the GLSL does not
  // compile or link: the message names the shader, the variant key and each failing line as
  // file:line of the original files, with that line's text. Failures are not cached.
  Result<GLuint> program(std::string_view shader_name, const VariantKey& key = {});

  // Programs compiled so far (successful ones).
  size_t size() const { return programs_.size(); }
  // Number of compile attempts, successful or not (a cache hit does not count).
  size_t compile_count() const { return compiles_; }
  const ShaderSources& sources() const { return sources_; }

 private:
  ShaderSources sources_;
  std::map<std::pair<std::string, std::string>, GLuint, std::less<>> programs_;  // (name, key.str())
  size_t compiles_ = 0;
};

}  // namespace tvz::gpu
