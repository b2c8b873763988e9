#pragma once
// Helpers several test files share (header-only; tests include it as "tests/support/support.hpp").
#include <gtest/gtest.h>

#include <cstdlib>
#include <string>
#include <utility>
#include <vector>

#include "formats/dataset.hpp"

namespace tvz::test {

// Opens a dataset that must open; a failure is reported and nullptr returned.
inline formats::DatasetPtr open_ok(const std::string& path) {
  auto ds = formats::open_dataset(path);
  EXPECT_TRUE(ds.ok()) << (ds.ok() ? "" : ds.error().message);
  return ds.ok() ? std::move(ds).value() : nullptr;
}

// Reads field 0 of `step`, which must succeed.
inline formats::FieldData read_ok(formats::Dataset& ds, size_t step = 0) {
  auto f = ds.read(step, 0);
  EXPECT_TRUE(f.ok()) << (f.ok() ? "" : f.error().message);
  return f.ok() ? std::move(f).value() : formats::FieldData{};
}

// A rectilinear grid from its three coordinate arrays.
inline formats::Grid rect_grid(std::vector<double> x, std::vector<double> y, std::vector<double> z) {
  formats::Grid g;
  g.rectilinear = true;
  g.coords = {std::move(x), std::move(y), std::move(z)};
  for (int a = 0; a < 3; ++a) {
    g.dims[a] = static_cast<int64_t>(g.coords[a].size());
    g.origin[a] = g.coords[a][0];
  }
  return g;
}

// GL tests skip without a headless context, unless TVZ_REQUIRE_GL=1 (CI), which makes that a
// failure.
inline bool gl_required() {
  const char* env = std::getenv("TVZ_REQUIRE_GL");
  return env && std::string(env) == "1";
}

}  // namespace tvz::test

// In a test body or SetUp: `result` is a Result of Context::create_headless().
#define TVZ_SKIP_OR_FAIL_WITHOUT_GL(result)                                                          \
  do {                                                                                               \
    if (!(result).ok()) {                                                                            \
      if (::tvz::test::gl_required()) FAIL() << "TVZ_REQUIRE_GL=1 but: " << (result).error().message; \
      GTEST_SKIP() << "no headless OpenGL 4.5 context on this machine: " << (result).error().message; \
    }                                                                                                \
  } while (0)
