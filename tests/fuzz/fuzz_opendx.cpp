// libFuzzer target for the OpenDX reader: the input is written to a file of its own (the reader is
// path based) and opened as .dx, then every step of every field is read. Files that the input
// names (`data file f,N`, `file f,N` references) are resolved next to that file, in /tmp.
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <string>

#include "formats/dataset.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const std::string path = "/tmp/tvz_fuzz_opendx_" + std::to_string(::getpid()) + ".dx";
  FILE* f = std::fopen(path.c_str(), "wb");
  if (!f) return 0;
  if (size > 0) std::fwrite(data, 1, size, f);
  std::fclose(f);
  auto ds = tvz::formats::open_opendx(path);
  if (ds.ok()) {
    for (size_t s = 0; s < (*ds)->step_count(); ++s)
      for (size_t k = 0; k < (*ds)->info().fields.size(); ++k) (void)(*ds)->read(s, k);
  }
  std::remove(path.c_str());
  return 0;
}
