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

std::vector<size_t> parse_step_list(const std::string& text, size_t count, const std::string& source, const std::string& option) {
  if (count == 0) throw InputError(source + ": has no steps");
  auto index = [&](const std::string& s) {
    if (s.empty() || s.size() > 9 || s.find_first_not_of("0123456789") != std::string::npos)
      throw InputError(option + " \"" + text + "\": expected a step index (0.." + std::to_string(count - 1) + "), A:B or all");
    const size_t v = std::stoul(s);
    if (v >= count)
      throw InputError(option + " " + text + ": step " + s + " is out of range, " + source + " has " + std::to_string(count) + " steps (0.." +
                       std::to_string(count - 1) + ")");
    return v;
  };
  std::vector<size_t> steps;
  if (text == "all") {
    for (size_t s = 0; s < count; ++s) steps.push_back(s);
  } else if (const size_t colon = text.find(':'); colon != std::string::npos) {
    const size_t a = index(text.substr(0, colon)), b = index(text.substr(colon + 1));
    if (b < a) throw InputError(option + " " + text + ": the range's end comes before its start");
    for (size_t s = a; s <= b; ++s) steps.push_back(s);
  } else {
    steps.push_back(index(text));
  }
  return steps;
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
