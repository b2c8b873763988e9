// Fuzz target: hostile bytes as a raw + JSON descriptor. The descriptor is written into a
// private folder that also holds small data files it may name (s.raw: 8 floats, s0.raw: 24
// floats), then opened and every step and field read. Must never crash, hang or allocate
// without bound.
#include <unistd.h>

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "formats/dataset.hpp"

namespace {
std::filesystem::path folder() {
  static const std::filesystem::path dir = [] {
    auto d = std::filesystem::temp_directory_path() / ("tvz_fuzz_raw_json_" + std::to_string(::getpid()));
    std::filesystem::create_directories(d);
    std::vector<float> v(24);
    for (size_t i = 0; i < v.size(); ++i) v[i] = static_cast<float>(i);
    std::ofstream(d / "s.raw", std::ios::binary).write(reinterpret_cast<const char*>(v.data()), 8 * sizeof(float));
    std::ofstream(d / "s0.raw", std::ios::binary).write(reinterpret_cast<const char*>(v.data()), 24 * sizeof(float));
    std::ofstream(d / "x.txt") << "0 1\n";
    return d;
  }();
  return dir;
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const auto path = folder() / "dataset.json";
  std::ofstream(path, std::ios::binary | std::ios::trunc).write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
  auto ds = tvz::formats::open_dataset(path.string());
  if (!ds.ok()) return 0;
  const size_t steps = std::min<size_t>((*ds)->step_count(), 64);
  for (size_t s = 0; s < steps; ++s)
    for (size_t f = 0; f < (*ds)->info().fields.size(); ++f) {
      auto v = (*ds)->read(s, f);
      if (v.ok() && v->values.size() != static_cast<size_t>((*ds)->info().grid.voxel_count()) * static_cast<size_t>(v->components))
        __builtin_trap();
    }
  return 0;
}
