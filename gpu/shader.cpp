#include "gpu/shader.hpp"

#include <vector>

#include "gpu/context.hpp"

namespace tvz::gpu {

namespace {

std::string info_log(GLuint object, bool is_program) {
  GLint length = 0;
  if (is_program) glGetProgramiv(object, GL_INFO_LOG_LENGTH, &length);
  else glGetShaderiv(object, GL_INFO_LOG_LENGTH, &length);
  if (length <= 0) return {};
  std::vector<char> text(static_cast<size_t>(length) + 1, '\0');
  if (is_program) glGetProgramInfoLog(object, length, nullptr, text.data());
  else glGetShaderInfoLog(object, length, nullptr, text.data());
  return std::string(text.data());
}

}  // namespace

ShaderCache::~ShaderCache() {
  // Without a current context the programs went with their context; a GL call would abort.
  if (!context_is_current()) return;
  for (const auto& [key, program] : programs_) glDeleteProgram(program);
}

Result<GLuint> ShaderCache::program(std::string_view shader_name, const VariantKey& key) {
  const std::string key_text = key.str();
  auto it = programs_.find(std::make_pair(std::string(shader_name), key_text));
  if (it != programs_.end()) return it->second;

  auto assembled = assemble_shader(sources_, shader_name, key);
  if (!assembled) return assembled.error();
  ++compiles_;
  const std::string what = "shader '" + std::string(shader_name) + "' variant " + key.describe();

  const GLuint shader = glCreateShader(GL_COMPUTE_SHADER);
  if (shader == 0) return Error{ErrorCode::unsupported, what + ": glCreateShader(GL_COMPUTE_SHADER) failed"};
  const GLchar* text = assembled->text.c_str();
  const GLint length = static_cast<GLint>(assembled->text.size());
  glShaderSource(shader, 1, &text, &length);
  glCompileShader(shader);
  GLint ok = GL_FALSE;
  glGetShaderiv(shader, GL_COMPILE_STATUS, &ok);
  if (ok != GL_TRUE) {
    const std::string log = map_compile_log(*assembled, info_log(shader, false));
    glDeleteShader(shader);
    return Error{ErrorCode::syntax, what + ": compile failed:\n" + log};
  }
  const GLuint prog = glCreateProgram();
  glAttachShader(prog, shader);
  glLinkProgram(prog);
  glDetachShader(prog, shader);
  glDeleteShader(shader);
  glGetProgramiv(prog, GL_LINK_STATUS, &ok);
  if (ok != GL_TRUE) {
    const std::string log = map_compile_log(*assembled, info_log(prog, true));
    glDeleteProgram(prog);
    return Error{ErrorCode::syntax, what + ": link failed:\n" + log};
  }
  programs_.emplace(std::make_pair(std::string(shader_name), key_text), prog);
  return prog;
}

}  // namespace tvz::gpu
