#include "cli/common.hpp"

#include <cmath>
#include <cstdio>

namespace tvz::cli {

void throw_error(const Error& e) {
  if (e.code == ErrorCode::internal) throw InternalError(e.message + " [internal]");
  throw InputError(e.message + " [" + error_code_name(e.code) + "]");
}

formats::DatasetPtr open_input(const std::string& path) {
  auto ds = unwrap(formats::open_dataset(path));
  for (const auto& n : ds->info().notices) std::fprintf(stderr, "tvz: note: %s\n", n.c_str());
  return ds;
}

std::string format_bytes(double b) {
  const char* units[] = {"B", "KB", "MB", "GB", "TB"};
  int u = 0;
  while (std::abs(b) >= 1000 && u < 4) {
    b /= 1000;
    ++u;
  }
  char buf[32];
  std::snprintf(buf, sizeof buf, u == 0 ? "%.0f %s" : "%.3g %s", b, units[u]);
  return buf;
}

std::string format_double(double v, int significant) {
  char buf[48];
  std::snprintf(buf, sizeof buf, "%.*g", significant, v);
  return buf;
}

}  // namespace tvz::cli
