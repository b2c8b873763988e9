#pragma once
// The OpenGL 4.5 context every GPU path runs on. Two ways in, one code path after:
//  - create_headless(): an EGL context with no window and no display server. Mesa's surfaceless
//    platform first (EGL_MESA_platform_surfaceless: llvmpipe on machines with no GPU), then the
//    EGL device platform (EGL_EXT_platform_device: NVIDIA's headless path), each with a
//    config-less (EGL_KHR_no_config_context) 4.5 core context made current without a surface.
//  - adopt_current(): the caller (the viewer, with GLFW) has made its window's context current;
//    gpu only checks it. gpu never links GLFW.
// GL functions come through libepoxy. A Context is used from the thread that created or adopted
// it. Timing note: GL_TIME_ELAPSED reads 0 for compute on llvmpipe; time with the CPU clock
// around glFinish().
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "core/status.hpp"

namespace tvz::gpu {

enum class HeadlessPlatform {
  automatic,    // surfaceless, then device
  surfaceless,  // only EGL_PLATFORM_SURFACELESS_MESA
  device,       // only EGL_PLATFORM_DEVICE_EXT (each enumerated device in turn)
};

enum class DebugOutput {
  automatic,  // on in builds without NDEBUG, or when the environment has TVZ_GL_DEBUG=1
  on,
  off,
};

struct ContextOptions {
  HeadlessPlatform platform = HeadlessPlatform::automatic;
  DebugOutput debug = DebugOutput::automatic;
};

// What later code sizes itself by (queried once, at creation).
struct ContextLimits {
  int max_compute_work_group_invocations = 0;
  int max_compute_work_group_size[3] = {0, 0, 0};
  int max_compute_work_group_count[3] = {0, 0, 0};
  int max_compute_shared_memory_bytes = 0;
  int max_3d_texture_size = 0;
  int64_t max_shader_storage_block_bytes = 0;
  int max_shader_storage_buffer_bindings = 0;
  int max_image_units = 0;
};

struct ContextInfo {
  int major = 0;
  int minor = 0;
  bool core_profile = false;
  bool debug_context = false;  // GL_CONTEXT_FLAG_DEBUG_BIT
  std::string version;         // GL_VERSION
  std::string renderer;        // GL_RENDERER, e.g. "llvmpipe (LLVM 15.0.6, 256 bits)"
  std::string vendor;          // GL_VENDOR
  std::string glsl_version;    // GL_SHADING_LANGUAGE_VERSION
  std::string platform;        // "egl-surfaceless", "egl-device", or "adopted"
  ContextLimits limits;
};

// One GL_KHR_debug message.
struct DebugMessage {
  uint32_t source = 0;    // GL_DEBUG_SOURCE_*
  uint32_t type = 0;      // GL_DEBUG_TYPE_*
  uint32_t id = 0;
  uint32_t severity = 0;  // GL_DEBUG_SEVERITY_*
  std::string text;
};

// Messages kept between take_debug_messages() calls; later ones are counted, not kept.
inline constexpr size_t kMaxDebugMessages = 1024;

class Context {
 public:
  // Creates a headless 4.5 core context and makes it current on this thread.
  // Errors: unsupported when EGL has none of the requested platforms (e.g. no EGL vendor library
  // is installed, or no driver), when no display initialises, or when no display gives a 4.5
  // core context with compute shaders; the message lists what each platform tried and why it
  // failed (EGL error names).
  static Result<std::unique_ptr<Context>> create_headless(const ContextOptions& options = {});

  // Wraps the context current on this thread (EGL or GLX, e.g. a GLFW window's), which the
  // caller keeps owning: destroying the Context leaves it alive and current.
  // Errors: unsupported when no context is current, or it is older than 4.5 or lacks compute.
  static Result<std::unique_ptr<Context>> adopt_current(const ContextOptions& options = {});

  ~Context();
  Context(const Context&) = delete;
  Context& operator=(const Context&) = delete;

  const ContextInfo& info() const { return info_; }
  // True when GL_KHR_debug messages are being collected.
  bool debug_output() const { return debug_output_; }

  // Makes this context current on the calling thread again (after other GL code switched).
  // For an adopted context: checks that it still is current (unsupported otherwise).
  Status make_current();

  // The GL_KHR_debug messages collected since the last call, oldest first.
  std::vector<DebugMessage> take_debug_messages();
  // Messages dropped since the last take_debug_messages() because kMaxDebugMessages were held.
  size_t dropped_debug_messages() const { return dropped_; }

  // Internal: receives GL_KHR_debug messages (public only for the C callback).
  void on_debug_message(DebugMessage message);

 private:
  Context();
  Status finish_setup(DebugOutput debug);
  struct Native;                    // EGL/GLX handles, defined in context.cpp
  std::unique_ptr<Native> native_;
  ContextInfo info_;
  bool debug_output_ = false;
  std::vector<DebugMessage> messages_;
  size_t dropped_ = 0;
};

// True when an EGL or GLX context is current on this thread (GL calls without one make libepoxy
// abort the process).
bool context_is_current();

// Name of an EGL error code, e.g. "EGL_BAD_MATCH" (for messages).
const char* egl_error_name(int error);

}  // namespace tvz::gpu
