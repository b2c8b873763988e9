// tvz_shader_dump: prints a shader variant exactly as the runtime assembles it, for
//   tvz_shader_dump NAME [DEFINE[=VALUE]...] | glslangValidator --stdin -S comp
// `--list` prints the embedded file names; `--map-log LOG NAME [DEFINE...]` rewrites a compiler
// log of that variant (e.g. glslangValidator's) to name the original files and lines.
#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>

#include "gpu/shader_source.hpp"

int main(int argc, char** argv) {
  using namespace tvz::gpu;
  const ShaderSources& sources = ShaderSources::embedded();
  const std::string first = argc > 1 ? argv[1] : "";
  if (first == "--list") {
    for (const std::string& n : sources.names()) std::printf("%s\n", n.c_str());
    return 0;
  }
  const bool map_log = first == "--map-log";
  const int name_arg = map_log ? 3 : 1;
  if (argc <= name_arg) {
    std::fprintf(stderr, "usage: %s NAME [DEFINE[=VALUE]...] | --list | --map-log LOG NAME [DEFINE...]\n", argv[0]);
    return 2;
  }
  std::string defines;
  for (int i = name_arg + 1; i < argc; ++i) defines += std::string(argv[i]) + " ";
  auto key = VariantKey::parse(defines);
  if (!key) {
    std::fprintf(stderr, "%s\n", key.error().message.c_str());
    return 1;
  }
  auto src = assemble_shader(sources, argv[name_arg], *key);
  if (!src) {
    std::fprintf(stderr, "%s\n", src.error().message.c_str());
    return 1;
  }
  if (map_log) {
    std::ifstream in(argv[2], std::ios::binary);
    if (!in) {
      std::fprintf(stderr, "%s: cannot read\n", argv[2]);
      return 1;
    }
    std::stringstream log;
    log << in.rdbuf();
    const std::string mapped = map_compile_log(*src, log.str());
    std::fwrite(mapped.data(), 1, mapped.size(), stdout);
    return 0;
  }
  std::fwrite(src->text.data(), 1, src->text.size(), stdout);
  return 0;
}
