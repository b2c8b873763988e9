#include "gpu/driver_sanitizer.hpp"

#include <dlfcn.h>
#include <link.h>

#include <array>
#include <mutex>
#include <set>
#include <string>
#include <string_view>
#include <vector>

#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_LEAK__)
#define TVZ_HAS_LSAN 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer) || __has_feature(leak_sanitizer)
#define TVZ_HAS_LSAN 1
#endif
#endif

namespace tvz::gpu::detail {

namespace {

// Substrings of the file names of the modules that make up a GL driver stack: libglvnd's
// dispatch libraries, the vendor libraries it loads (Mesa, NVIDIA), Mesa's DRI/gallium drivers
// and the LLVM that llvmpipe JIT-compiles with. Generic libraries the driver also uses (libz,
// libzstd, libstdc++, libX11, ...) are deliberately absent: tvz calls them itself, and a leak
// through them must stay visible. The suppression list below is built from the same table.
constexpr std::string_view kDriverModules[] = {
    "_dri.so",      "libgallium",  "libEGL",     "libGLX",   "libGL.so", "libGLdispatch",
    "libOpenGL.so", "libglapi.so", "libLLVM",    "libgbm.so", "libnvidia-",
};

[[maybe_unused]] bool is_driver_module(std::string_view path) {
  const size_t slash = path.rfind('/');
  const std::string_view base = slash == std::string_view::npos ? path : path.substr(slash + 1);
  for (std::string_view m : kDriverModules)
    if (base.find(m) != std::string_view::npos) return true;
  return false;
}

// "leak:<module>\n" per entry of kDriverModules, built at compile time: the sanitizer runtime
// asks for it while it initialises, before any constructor has run and before malloc is safe.
constexpr auto make_suppressions() {
  std::array<char, 512> out{};
  size_t n = 0;
  for (std::string_view m : kDriverModules) {
    for (char c : std::string_view("leak:")) out[n++] = c;
    for (char c : m) out[n++] = c;
    out[n++] = '\n';
  }
  return out;
}

}  // namespace

constexpr auto kDriverSuppressions = make_suppressions();
static_assert(kDriverSuppressions.back() == '\0', "kDriverSuppressions needs a larger array");

#ifdef TVZ_HAS_LSAN

bool leak_sanitizer_active() { return true; }

void pin_driver_modules() {
  static std::mutex mutex;
  static std::set<std::string> pinned;
  std::vector<std::string> found;
  // Names are collected first and dlopen'ed after: dlopen inside dl_iterate_phdr's callback
  // would run with the loader's lock held.
  dl_iterate_phdr(
      [](dl_phdr_info* info, size_t, void* out) {
        if (info->dlpi_name && *info->dlpi_name && is_driver_module(info->dlpi_name))
          static_cast<std::vector<std::string>*>(out)->emplace_back(info->dlpi_name);
        return 0;
      },
      &found);
  std::lock_guard<std::mutex> lock(mutex);
  for (const std::string& name : found) {
    if (pinned.count(name)) continue;
    // RTLD_NOLOAD: only modules already loaded; RTLD_NODELETE sticks to the module, so the
    // reference taken here can be dropped at once.
    if (void* h = dlopen(name.c_str(), RTLD_LAZY | RTLD_NOLOAD | RTLD_NODELETE)) {
      dlclose(h);
      pinned.insert(name);
    }
  }
}

#else

bool leak_sanitizer_active() { return false; }
void pin_driver_modules() {}

#endif

}  // namespace tvz::gpu::detail

#ifdef TVZ_HAS_LSAN
// Called by the sanitizer runtime at start-up (a weak hook it declares); these suppressions add
// to any the user gives in LSAN_OPTIONS=suppressions=FILE. A pattern without '*' matches a
// substring of the module's path, the function name or the source file of any frame.
extern "C" const char* __lsan_default_suppressions() { return tvz::gpu::detail::kDriverSuppressions.data(); }
#endif
