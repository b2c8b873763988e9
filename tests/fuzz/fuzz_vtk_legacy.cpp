// Fuzz target for the legacy VTK reader: the input is written to a per-process temp file, opened
// with open_vtk_legacy and every field is read.
#include <unistd.h>

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>

#include "formats/dataset.hpp"

namespace {

// Removes the scratch path at exit (replay runs in every build). Constructed after the path it
// names, so destroyed before it.
struct Cleanup {
  std::string path;
  ~Cleanup() {
    std::error_code ec;
    std::filesystem::remove(path, ec);
  }
};

// Memory-backed when available: each run writes the file.
const std::string& scratch_file() {
  static const std::string path = [] {
    std::error_code ec;
    const std::string base = std::filesystem::is_directory("/dev/shm", ec) ? "/dev/shm" : "/tmp";
    return base + "/tvz_fuzz_vtk_legacy_" + std::to_string(::getpid()) + ".vtk";
  }();
  static const Cleanup cleanup{path};
  return path;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string& path = scratch_file();
  {
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
  }
  auto ds = tvz::formats::open_vtk_legacy(path);
  if (!ds) return 0;
  for (size_t s = 0; s < (*ds)->step_count(); ++s)
    for (size_t f = 0; f < (*ds)->info().fields.size(); ++f) (void)(*ds)->read(s, f);
  return 0;
}
