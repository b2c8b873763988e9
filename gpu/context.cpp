#include "gpu/context.hpp"

#include "gpu/driver_sanitizer.hpp"

// epoxy's headers replace the system <EGL/egl.h> and <GL/gl.h>; including those as well
// redefines types.
#include <epoxy/egl.h>
#include <epoxy/gl.h>

#include <dlfcn.h>

#include <cstdlib>
#include <cstring>
#include <map>
#include <mutex>
#include <string_view>

namespace tvz::gpu {

namespace {

bool has_extension(const char* list, std::string_view name) {
  if (!list) return false;
  std::string_view all(list);
  size_t pos = 0;
  while ((pos = all.find(name, pos)) != std::string_view::npos) {
    const bool start_ok = pos == 0 || all[pos - 1] == ' ';
    const size_t end = pos + name.size();
    if (start_ok && (end == all.size() || all[end] == ' ')) return true;
    pos = end;
  }
  return false;
}

std::string egl_error_text() {
  const EGLint e = eglGetError();
  return std::string(egl_error_name(e));
}

// EGL displays are per (platform, native display) singletons, and eglTerminate ends every
// context on one; so a display is terminated only when the last Context using it goes.
std::mutex g_display_mutex;
std::map<EGLDisplay, int> g_display_users;

void release_display(EGLDisplay display) {
  std::lock_guard<std::mutex> lock(g_display_mutex);
  auto it = g_display_users.find(display);
  if (it != g_display_users.end() && --it->second > 0) return;
  if (it != g_display_users.end()) g_display_users.erase(it);
  eglTerminate(display);
}

void acquire_display(EGLDisplay display) {
  std::lock_guard<std::mutex> lock(g_display_mutex);
  ++g_display_users[display];
}

bool display_in_use(EGLDisplay display) {
  std::lock_guard<std::mutex> lock(g_display_mutex);
  return g_display_users.count(display) > 0;
}

void GLAPIENTRY debug_callback(GLenum source, GLenum type, GLuint id, GLenum severity, GLsizei length,
                               const GLchar* message, const void* user) {
  auto* ctx = static_cast<Context*>(const_cast<void*>(user));
  DebugMessage m;
  m.source = source;
  m.type = type;
  m.id = id;
  m.severity = severity;
  if (message) m.text = length >= 0 ? std::string(message, static_cast<size_t>(length)) : std::string(message);
  ctx->on_debug_message(std::move(m));
}

bool want_debug(DebugOutput d) {
  if (d == DebugOutput::on) return true;
  if (d == DebugOutput::off) return false;
#ifndef NDEBUG
  return true;
#else
  const char* env = std::getenv("TVZ_GL_DEBUG");
  return env && std::string_view(env) == "1";
#endif
}

// The GLX context current on this thread, when a GLX library is already loaded (GLFW loads one
// with dlopen, so its symbols are not global); nullptr otherwise. gpu does not link GLX.
void* current_glx_context() {
  for (const char* lib : {"libGLX.so.0", "libGL.so.1"}) {
    void* h = dlopen(lib, RTLD_LAZY | RTLD_NOLOAD);
    if (!h) continue;
    using GetCurrent = void* (*)();
    auto fn = reinterpret_cast<GetCurrent>(dlsym(h, "glXGetCurrentContext"));
    void* ctx = fn ? fn() : nullptr;
    dlclose(h);
    if (ctx) return ctx;
  }
  return nullptr;
}

}  // namespace

bool context_is_current() { return eglGetCurrentContext() != EGL_NO_CONTEXT || current_glx_context() != nullptr; }

struct Context::Native {
  EGLDisplay egl_display = EGL_NO_DISPLAY;
  EGLContext egl_context = EGL_NO_CONTEXT;
  void* glx_context = nullptr;
  bool owned = false;  // created here (destroyed with the Context) or adopted
};

const char* egl_error_name(int error) {
  switch (error) {
    case EGL_SUCCESS: return "EGL_SUCCESS";
    case EGL_NOT_INITIALIZED: return "EGL_NOT_INITIALIZED";
    case EGL_BAD_ACCESS: return "EGL_BAD_ACCESS";
    case EGL_BAD_ALLOC: return "EGL_BAD_ALLOC";
    case EGL_BAD_ATTRIBUTE: return "EGL_BAD_ATTRIBUTE";
    case EGL_BAD_CONFIG: return "EGL_BAD_CONFIG";
    case EGL_BAD_CONTEXT: return "EGL_BAD_CONTEXT";
    case EGL_BAD_CURRENT_SURFACE: return "EGL_BAD_CURRENT_SURFACE";
    case EGL_BAD_DISPLAY: return "EGL_BAD_DISPLAY";
    case EGL_BAD_MATCH: return "EGL_BAD_MATCH";
    case EGL_BAD_NATIVE_PIXMAP: return "EGL_BAD_NATIVE_PIXMAP";
    case EGL_BAD_NATIVE_WINDOW: return "EGL_BAD_NATIVE_WINDOW";
    case EGL_BAD_PARAMETER: return "EGL_BAD_PARAMETER";
    case EGL_BAD_SURFACE: return "EGL_BAD_SURFACE";
    case EGL_CONTEXT_LOST: return "EGL_CONTEXT_LOST";
  }
  return "unknown EGL error";
}

Context::Context() : native_(std::make_unique<Native>()) {}

Context::~Context() {
  if (debug_output_) {
    // The callback points at this object: unhook it if this context is still the current one.
    const bool current = native_->egl_context != EGL_NO_CONTEXT
                             ? eglGetCurrentContext() == native_->egl_context
                             : (native_->glx_context && current_glx_context() == native_->glx_context);
    if (current) glDebugMessageCallback(nullptr, nullptr);
  }
  // The driver may have loaded more modules since creation; they must outlive eglTerminate too.
  detail::pin_driver_modules();
  if (native_->owned) {
    if (eglGetCurrentContext() == native_->egl_context)
      eglMakeCurrent(native_->egl_display, EGL_NO_SURFACE, EGL_NO_SURFACE, EGL_NO_CONTEXT);
    eglDestroyContext(native_->egl_display, native_->egl_context);
    release_display(native_->egl_display);
  }
}

namespace {

// Initialises `display` and makes a config-less 4.5 core context current on it. On failure
// appends why to `why` and leaves nothing behind.
EGLContext try_display(EGLDisplay display, bool debug, std::string& why) {
  if (display == EGL_NO_DISPLAY) {
    why += "no display (" + egl_error_text() + ")";
    return EGL_NO_CONTEXT;
  }
  EGLint major = 0, minor = 0;
  if (!eglInitialize(display, &major, &minor)) {
    why += "eglInitialize failed (" + egl_error_text() + ")";
    return EGL_NO_CONTEXT;
  }
  const bool was_in_use = display_in_use(display);
  auto fail = [&](const std::string& what) {
    why += what;
    if (!was_in_use) eglTerminate(display);
    return EGL_NO_CONTEXT;
  };
  const char* ext = eglQueryString(display, EGL_EXTENSIONS);
  if (!has_extension(ext, "EGL_KHR_create_context")) return fail("EGL_KHR_create_context missing");
  if (!has_extension(ext, "EGL_KHR_surfaceless_context")) return fail("EGL_KHR_surfaceless_context missing");
  EGLConfig config = EGL_NO_CONFIG_KHR;
  if (!has_extension(ext, "EGL_KHR_no_config_context") && !has_extension(ext, "EGL_MESA_configless_context")) {
    const EGLint attribs[] = {EGL_RENDERABLE_TYPE, EGL_OPENGL_BIT, EGL_SURFACE_TYPE, EGL_PBUFFER_BIT, EGL_NONE};
    EGLint count = 0;
    if (!eglChooseConfig(display, attribs, &config, 1, &count) || count < 1)
      return fail("no config-less contexts and no OpenGL config (" + egl_error_text() + ")");
  }
  if (!eglBindAPI(EGL_OPENGL_API)) return fail("eglBindAPI(EGL_OPENGL_API) failed (" + egl_error_text() + ")");
  const EGLint attribs[] = {EGL_CONTEXT_MAJOR_VERSION_KHR,
                            4,
                            EGL_CONTEXT_MINOR_VERSION_KHR,
                            5,
                            EGL_CONTEXT_OPENGL_PROFILE_MASK_KHR,
                            EGL_CONTEXT_OPENGL_CORE_PROFILE_BIT_KHR,
                            EGL_CONTEXT_FLAGS_KHR,
                            debug ? EGL_CONTEXT_OPENGL_DEBUG_BIT_KHR : 0,
                            EGL_NONE};
  EGLContext ctx = eglCreateContext(display, config, EGL_NO_CONTEXT, attribs);
  if (ctx == EGL_NO_CONTEXT) return fail("no OpenGL 4.5 core context (" + egl_error_text() + ")");
  if (!eglMakeCurrent(display, EGL_NO_SURFACE, EGL_NO_SURFACE, ctx)) {
    const std::string e = egl_error_text();
    eglDestroyContext(display, ctx);
    return fail("eglMakeCurrent without a surface failed (" + e + ")");
  }
  acquire_display(display);
  return ctx;
}

}  // namespace

Result<std::unique_ptr<Context>> Context::create_headless(const ContextOptions& options) {
  // Client extensions are queried first: calling an EGL entry point whose extension is missing
  // makes libepoxy abort the process.
  const char* client = eglQueryString(EGL_NO_DISPLAY, EGL_EXTENSIONS);
  if (!client)
    return Error{ErrorCode::unsupported, "headless OpenGL: EGL reports no client extensions (no EGL driver installed?)"};
  if (!has_extension(client, "EGL_EXT_platform_base"))
    return Error{ErrorCode::unsupported, "headless OpenGL: EGL lacks EGL_EXT_platform_base (client extensions: " +
                                             std::string(client) + ")"};
  const bool debug = want_debug(options.debug);
  std::string why;
  auto adopt = [&](EGLDisplay display, EGLContext egl, const char* platform) -> Result<std::unique_ptr<Context>> {
    std::unique_ptr<Context> ctx(new Context());
    ctx->native_->egl_display = display;
    ctx->native_->egl_context = egl;
    ctx->native_->owned = true;
    ctx->info_.platform = platform;
    // From here on the Context owns the EGL objects: its destructor releases them on error too.
    TVZ_TRY(ctx->finish_setup(debug ? DebugOutput::on : DebugOutput::off));
    return ctx;
  };

  if (options.platform != HeadlessPlatform::device) {
    why += "surfaceless: ";
    if (!has_extension(client, "EGL_MESA_platform_surfaceless")) {
      why += "EGL_MESA_platform_surfaceless missing";
    } else {
      EGLDisplay display = eglGetPlatformDisplayEXT(EGL_PLATFORM_SURFACELESS_MESA, EGL_DEFAULT_DISPLAY, nullptr);
      if (EGLContext egl = try_display(display, debug, why); egl != EGL_NO_CONTEXT) {
        auto r = adopt(display, egl, "egl-surfaceless");
        if (r.ok() || options.platform == HeadlessPlatform::surfaceless) return r;
        why += r.error().message;
      }
    }
  }
  if (options.platform != HeadlessPlatform::surfaceless) {
    if (!why.empty()) why += "; ";
    why += "device: ";
    if (!has_extension(client, "EGL_EXT_platform_device") || !has_extension(client, "EGL_EXT_device_enumeration")) {
      why += "EGL_EXT_platform_device or EGL_EXT_device_enumeration missing";
    } else {
      EGLint count = 0;
      EGLDeviceEXT devices[16];
      if (!eglQueryDevicesEXT(16, devices, &count) || count <= 0) {
        why += "no EGL devices (" + egl_error_text() + ")";
      }
      for (EGLint i = 0; i < count; ++i) {
        why += (i ? ", #" : "#") + std::to_string(i) + " ";
        EGLDisplay display = eglGetPlatformDisplayEXT(EGL_PLATFORM_DEVICE_EXT, devices[i], nullptr);
        if (EGLContext egl = try_display(display, debug, why); egl != EGL_NO_CONTEXT) {
          auto r = adopt(display, egl, "egl-device");
          if (r.ok()) return r;
          why += r.error().message;
        }
      }
    }
  }
  return Error{ErrorCode::unsupported, "headless OpenGL 4.5: no EGL platform worked (" + why + ")"};
}

Result<std::unique_ptr<Context>> Context::adopt_current(const ContextOptions& options) {
  std::unique_ptr<Context> ctx(new Context());
  ctx->native_->egl_context = eglGetCurrentContext();
  if (ctx->native_->egl_context != EGL_NO_CONTEXT) {
    ctx->native_->egl_display = eglGetCurrentDisplay();
  } else {
    ctx->native_->glx_context = current_glx_context();
    if (!ctx->native_->glx_context)
      return Error{ErrorCode::unsupported, "adopt OpenGL context: no EGL or GLX context is current on this thread"};
  }
  ctx->info_.platform = "adopted";
  TVZ_TRY(ctx->finish_setup(want_debug(options.debug) ? DebugOutput::on : DebugOutput::off));
  return ctx;
}

Status Context::finish_setup(DebugOutput debug) {
  // The driver is loaded now: keep it mapped until exit in sanitizer builds (driver_sanitizer.hpp).
  detail::pin_driver_modules();
  GLint major = 0, minor = 0;
  // epoxy_gl_version() parses GL_VERSION and works on any version; GL_MAJOR_VERSION needs 3.0.
  const int v = epoxy_gl_version();
  if (v < 45) {
    const char* s = reinterpret_cast<const char*>(glGetString(GL_VERSION));
    return Error{ErrorCode::unsupported, "OpenGL 4.5 needed, the context has " + std::string(s ? s : "no version")};
  }
  glGetIntegerv(GL_MAJOR_VERSION, &major);
  glGetIntegerv(GL_MINOR_VERSION, &minor);
  info_.major = major;
  info_.minor = minor;
  GLint profile = 0, flags = 0;
  glGetIntegerv(GL_CONTEXT_PROFILE_MASK, &profile);
  glGetIntegerv(GL_CONTEXT_FLAGS, &flags);
  info_.core_profile = (profile & GL_CONTEXT_CORE_PROFILE_BIT) != 0;
  info_.debug_context = (flags & GL_CONTEXT_FLAG_DEBUG_BIT) != 0;
  auto str = [](GLenum name) {
    const char* s = reinterpret_cast<const char*>(glGetString(name));
    return std::string(s ? s : "");
  };
  info_.version = str(GL_VERSION);
  info_.renderer = str(GL_RENDERER);
  info_.vendor = str(GL_VENDOR);
  info_.glsl_version = str(GL_SHADING_LANGUAGE_VERSION);

  ContextLimits& l = info_.limits;
  glGetIntegerv(GL_MAX_COMPUTE_WORK_GROUP_INVOCATIONS, &l.max_compute_work_group_invocations);
  for (GLuint i = 0; i < 3; ++i) {
    glGetIntegeri_v(GL_MAX_COMPUTE_WORK_GROUP_SIZE, i, &l.max_compute_work_group_size[i]);
    glGetIntegeri_v(GL_MAX_COMPUTE_WORK_GROUP_COUNT, i, &l.max_compute_work_group_count[i]);
  }
  glGetIntegerv(GL_MAX_COMPUTE_SHARED_MEMORY_SIZE, &l.max_compute_shared_memory_bytes);
  glGetIntegerv(GL_MAX_3D_TEXTURE_SIZE, &l.max_3d_texture_size);
  GLint64 ssbo = 0;
  glGetInteger64v(GL_MAX_SHADER_STORAGE_BLOCK_SIZE, &ssbo);
  l.max_shader_storage_block_bytes = ssbo;
  glGetIntegerv(GL_MAX_SHADER_STORAGE_BUFFER_BINDINGS, &l.max_shader_storage_buffer_bindings);
  glGetIntegerv(GL_MAX_IMAGE_UNITS, &l.max_image_units);
  // GL 4.3+ requires compute; a driver reporting fewer than the spec minimum (1024) is broken.
  if (l.max_compute_work_group_invocations < 1024 || l.max_shader_storage_buffer_bindings < 8)
    return Error{ErrorCode::unsupported, "OpenGL context '" + info_.renderer + "' reports " +
                                             std::to_string(l.max_compute_work_group_invocations) +
                                             " compute invocations and " +
                                             std::to_string(l.max_shader_storage_buffer_bindings) +
                                             " SSBO bindings (needed: 1024 and 8)"};

  if (debug == DebugOutput::on) {
    glEnable(GL_DEBUG_OUTPUT);
    // Synchronous: a message arrives inside the call that caused it, on this thread.
    glEnable(GL_DEBUG_OUTPUT_SYNCHRONOUS);
    glDebugMessageCallback(debug_callback, this);
    glDebugMessageControl(GL_DONT_CARE, GL_DONT_CARE, GL_DONT_CARE, 0, nullptr, GL_TRUE);
    debug_output_ = true;
  }
  return {};
}

Status Context::make_current() {
  if (native_->owned) {
    if (!eglMakeCurrent(native_->egl_display, EGL_NO_SURFACE, EGL_NO_SURFACE, native_->egl_context))
      return Error{ErrorCode::unsupported, "eglMakeCurrent failed (" + egl_error_text() + ")"};
    return {};
  }
  const bool current = native_->egl_context != EGL_NO_CONTEXT ? eglGetCurrentContext() == native_->egl_context
                                                              : current_glx_context() == native_->glx_context;
  if (!current)
    return Error{ErrorCode::unsupported, "adopted OpenGL context is no longer current on this thread"};
  return {};
}

std::vector<DebugMessage> Context::take_debug_messages() {
  std::vector<DebugMessage> out;
  out.swap(messages_);
  dropped_ = 0;
  return out;
}

void Context::on_debug_message(DebugMessage message) {
  if (messages_.size() >= kMaxDebugMessages) {
    ++dropped_;
    return;
  }
  messages_.push_back(std::move(message));
}

}  // namespace tvz::gpu
