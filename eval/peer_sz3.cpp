// SZ3 behind three plain functions, so its templates compile in this one file (without tvz's
// warning flags and sanitizers: third-party code, measured, not checked) and nothing else sees
// its headers.
#include <array>
#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#include "SZ3/api/sz.hpp"
#include "core/status.hpp"

namespace tvz::eval {

namespace {
SZ3::Config config(const std::array<int64_t, 3>& d, double bound) {
  SZ3::Config conf(static_cast<size_t>(d[2]), static_cast<size_t>(d[1]), static_cast<size_t>(d[0]));  // slowest first
  conf.errorBoundMode = SZ3::EB_ABS;
  conf.absErrorBound = bound;
  return conf;
}
}  // namespace

Result<uint64_t> sz3_compress(const float* values, const std::array<int64_t, 3>& dims, double bound, std::vector<char>& out) {
  try {
    size_t n = 0;
    char* p = SZ_compress(config(dims, bound), values, n);
    out.assign(p, p + n);
    delete[] p;
    return static_cast<uint64_t>(n);
  } catch (const std::exception& e) {
    return Error{ErrorCode::internal, std::string("sz3: compression failed: ") + e.what()};
  }
}

Status sz3_decompress(const std::vector<char>& in, const std::array<int64_t, 3>& dims, double bound, float* out) {
  try {
    SZ3::Config conf = config(dims, bound);
    float* p = out;
    SZ_decompress(conf, in.data(), in.size(), p);
    return {};
  } catch (const std::exception& e) {
    return Error{ErrorCode::internal, std::string("sz3: decompression failed: ") + e.what()};
  }
}

std::string sz3_version() { return SZ3_VER; }

}  // namespace tvz::eval
