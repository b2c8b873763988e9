// Fuzz target for the VTK XML readers: the input is written to a per-process scratch folder as
// input.vti (opened with open_vtk_xml, which goes by the file's type attribute, so .vtr content
// is read too) and as input.pvd (open_pvd: a collection naming input.vti reads that file), and
// every step and field is read.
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
    std::filesystem::remove_all(path, ec);
  }
};

const std::string& scratch() {
  static const std::string dir = [] {
    // Memory-backed when available: each run writes two files.
    std::error_code ec;
    const std::string base = std::filesystem::is_directory("/dev/shm", ec) ? "/dev/shm" : "/tmp";
    const std::string d = base + "/tvz_fuzz_vtk_xml_" + std::to_string(::getpid());
    std::filesystem::create_directories(d);
    return d;
  }();
  static const Cleanup cleanup{dir};
  return dir;
}

void write(const std::string& path, const uint8_t* data, size_t size) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
}

void read_all(tvz::Result<tvz::formats::DatasetPtr> ds) {
  if (!ds) return;
  for (size_t s = 0; s < (*ds)->step_count(); ++s)
    for (size_t f = 0; f < (*ds)->info().fields.size(); ++f) (void)(*ds)->read(s, f);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string vti = scratch() + "/input.vti";
  const std::string pvd = scratch() + "/input.pvd";
  write(vti, data, size);
  write(pvd, data, size);
  read_all(tvz::formats::open_vtk_xml(vti));
  read_all(tvz::formats::open_pvd(pvd));
  return 0;
}
