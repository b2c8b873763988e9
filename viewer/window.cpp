#include "viewer/window.hpp"

#define GLFW_INCLUDE_NONE
#include <GLFW/glfw3.h>

#include <algorithm>
#include <cstdlib>
#include <cstring>

namespace tvz::viewer {

namespace {

// GLFW reports errors through one process-wide callback; the last message explains a failed
// call to the user.
std::string& last_glfw_error() {
  static std::string message;
  return message;
}
void on_glfw_error(int code, const char* description) {
  last_glfw_error() = std::string(description ? description : "unknown error") + " (GLFW error 0x" + [code] {
    char buf[16];
    std::snprintf(buf, sizeof buf, "%05X", static_cast<unsigned>(code));
    return std::string(buf);
  }() + ")";
}

bool g_window_alive = false;

Key map_key(int key) {
  switch (key) {
    case GLFW_KEY_SPACE: return Key::space;
    case GLFW_KEY_LEFT: return Key::left;
    case GLFW_KEY_RIGHT: return Key::right;
    case GLFW_KEY_HOME: return Key::home;
    case GLFW_KEY_END: return Key::end;
    case GLFW_KEY_EQUAL:
    case GLFW_KEY_KP_ADD: return Key::plus;
    case GLFW_KEY_MINUS:
    case GLFW_KEY_KP_SUBTRACT: return Key::minus;
    case GLFW_KEY_LEFT_BRACKET: return Key::bracket_left;
    case GLFW_KEY_RIGHT_BRACKET: return Key::bracket_right;
    case GLFW_KEY_B: return Key::b;
    case GLFW_KEY_G: return Key::g;
    case GLFW_KEY_H: return Key::h;
    case GLFW_KEY_I: return Key::i;
    case GLFW_KEY_L: return Key::l;
    case GLFW_KEY_Q: return Key::q;
    case GLFW_KEY_R: return Key::r;
    case GLFW_KEY_S: return Key::s;
    case GLFW_KEY_W: return Key::w;
    case GLFW_KEY_TAB: return Key::tab;
    case GLFW_KEY_ESCAPE: return Key::escape;
    default: return Key::other;
  }
}

Window* owner(GLFWwindow* w) { return static_cast<Window*>(glfwGetWindowUserPointer(w)); }

// Cursor positions come in screen coordinates; the viewer works in framebuffer pixels.
std::array<double, 2> to_pixels(GLFWwindow* w, double x, double y) {
  int ww = 0, wh = 0, fw = 0, fh = 0;
  glfwGetWindowSize(w, &ww, &wh);
  glfwGetFramebufferSize(w, &fw, &fh);
  const double sx = ww > 0 ? static_cast<double>(fw) / ww : 1.0, sy = wh > 0 ? static_cast<double>(fh) / wh : 1.0;
  return {x * sx, y * sy};
}

}  // namespace

struct Window::Native {
  GLFWwindow* window = nullptr;
};

Result<std::unique_ptr<Window>> Window::create(const WindowOptions& options) {
  constexpr int kMaxSide = 16384;
  if (options.width < 1 || options.height < 1 || options.width > kMaxSide || options.height > kMaxSide)
    return Error{ErrorCode::bad_argument, "window size " + std::to_string(options.width) + "x" + std::to_string(options.height) +
                                              ": width and height must lie in 1.." + std::to_string(kMaxSide)};
  if (g_window_alive) return Error{ErrorCode::bad_argument, "a tvz viewer window is already open in this process"};
  // GLFW 3.3 (Debian's build) speaks X11 only; without DISPLAY glfwInit fails with a message
  // that does not say what to do instead.
  const char* display = std::getenv("DISPLAY");
  if (!display || !*display)
    return Error{ErrorCode::unsupported,
                 "tvz view needs a display (DISPLAY is not set); use tvz render for headless images, or run under xvfb-run"};
  glfwSetErrorCallback(on_glfw_error);
  last_glfw_error().clear();
  if (!glfwInit())
    return Error{ErrorCode::unsupported, std::string("tvz view cannot open the display \"") + display + "\": " + last_glfw_error() +
                                             "; use tvz render for headless images, or run under xvfb-run"};
  auto win = std::unique_ptr<Window>(new Window());
  win->native_ = std::make_unique<Native>();
  g_window_alive = true;  // from here the destructor terminates GLFW

  const char* debug = std::getenv("TVZ_GL_DEBUG");
  glfwDefaultWindowHints();
  glfwWindowHint(GLFW_CLIENT_API, GLFW_OPENGL_API);
  glfwWindowHint(GLFW_CONTEXT_VERSION_MAJOR, 4);
  glfwWindowHint(GLFW_CONTEXT_VERSION_MINOR, 5);
  glfwWindowHint(GLFW_OPENGL_PROFILE, GLFW_OPENGL_CORE_PROFILE);
  glfwWindowHint(GLFW_OPENGL_FORWARD_COMPAT, GLFW_TRUE);
  glfwWindowHint(GLFW_OPENGL_DEBUG_CONTEXT, debug && std::strcmp(debug, "1") == 0 ? GLFW_TRUE : GLFW_FALSE);
  glfwWindowHint(GLFW_VISIBLE, options.visible ? GLFW_TRUE : GLFW_FALSE);
  glfwWindowHint(GLFW_SCALE_TO_MONITOR, GLFW_FALSE);
  // 8-bit colour, no multisampling: the presenter writes sRGB-encoded bytes itself.
  glfwWindowHint(GLFW_RED_BITS, 8);
  glfwWindowHint(GLFW_GREEN_BITS, 8);
  glfwWindowHint(GLFW_BLUE_BITS, 8);
  glfwWindowHint(GLFW_SAMPLES, 0);
  glfwWindowHint(GLFW_SRGB_CAPABLE, GLFW_FALSE);
  last_glfw_error().clear();
  GLFWwindow* w = glfwCreateWindow(options.width, options.height, options.title.c_str(), nullptr, nullptr);
  if (!w) return Error{ErrorCode::unsupported, "tvz view: no window with an OpenGL 4.5 core context: " + last_glfw_error()};
  win->native_->window = w;
  glfwSetWindowUserPointer(w, win.get());
  glfwMakeContextCurrent(w);
  glfwSwapInterval(options.vsync ? 1 : 0);

  // HiDPI: the window was sized in screen coordinates; scale it once so the framebuffer gets
  // the requested pixels.
  auto fb = win->framebuffer_size();
  if (fb[0] != options.width || fb[1] != options.height) {
    const auto ws = win->window_size();
    if (fb[0] > 0 && fb[1] > 0) {
      glfwSetWindowSize(w, std::max(1, static_cast<int>(static_cast<int64_t>(ws[0]) * options.width / fb[0])),
                        std::max(1, static_cast<int>(static_cast<int64_t>(ws[1]) * options.height / fb[1])));
      glfwPollEvents();
    }
  }

  glfwSetKeyCallback(w, [](GLFWwindow* gw, int key, int, int action, int mods) {
    if (action == GLFW_RELEASE) return;
    Event e;
    e.type = Event::Type::key;
    e.key = map_key(key);
    e.shift = (mods & GLFW_MOD_SHIFT) != 0;
    if (e.key != Key::other) owner(gw)->push_event(e);
  });
  glfwSetMouseButtonCallback(w, [](GLFWwindow* gw, int button, int action, int mods) {
    Event e;
    e.type = action == GLFW_PRESS ? Event::Type::button_down : Event::Type::button_up;
    e.button = button == GLFW_MOUSE_BUTTON_RIGHT ? MouseButton::right : button == GLFW_MOUSE_BUTTON_MIDDLE ? MouseButton::middle : MouseButton::left;
    e.shift = (mods & GLFW_MOD_SHIFT) != 0;
    double x = 0, y = 0;
    glfwGetCursorPos(gw, &x, &y);
    const auto p = to_pixels(gw, x, y);
    e.x = p[0];
    e.y = p[1];
    owner(gw)->push_event(e);
  });
  glfwSetCursorPosCallback(w, [](GLFWwindow* gw, double x, double y) {
    Event e;
    e.type = Event::Type::cursor;
    const auto p = to_pixels(gw, x, y);
    e.x = p[0];
    e.y = p[1];
    owner(gw)->push_event(e);
  });
  glfwSetScrollCallback(w, [](GLFWwindow* gw, double dx, double dy) {
    Event e;
    e.type = Event::Type::scroll;
    e.x = dx;
    e.y = dy;
    owner(gw)->push_event(e);
  });
  glfwSetWindowRefreshCallback(w, [](GLFWwindow* gw) {
    Event e;
    e.type = Event::Type::refresh;
    owner(gw)->push_event(e);
  });
  return win;
}

Window::~Window() {
  if (native_ && native_->window) glfwDestroyWindow(native_->window);
  glfwTerminate();
  g_window_alive = false;
}

std::array<int, 2> Window::framebuffer_size() const {
  int w = 0, h = 0;
  glfwGetFramebufferSize(native_->window, &w, &h);
  return {w, h};
}

std::array<int, 2> Window::window_size() const {
  int w = 0, h = 0;
  glfwGetWindowSize(native_->window, &w, &h);
  return {w, h};
}

void Window::poll() { glfwPollEvents(); }

void Window::wait(double seconds) {
  if (seconds > 0)
    glfwWaitEventsTimeout(seconds);
  else
    glfwPollEvents();
}

void Window::push_event(const Event& e) {
  if (events_.size() >= kMaxQueuedEvents) {
    auto it = std::find_if(events_.begin(), events_.end(), [](const Event& q) { return q.type == Event::Type::cursor; });
    if (it == events_.end()) return;  // a queue full of non-motion events: drop the newest
    events_.erase(it);
  }
  events_.push_back(e);
}

std::vector<Event> Window::take_events() {
  std::vector<Event> out;
  out.swap(events_);
  return out;
}

bool Window::should_close() const { return glfwWindowShouldClose(native_->window) != 0; }
void Window::request_close() { glfwSetWindowShouldClose(native_->window, GLFW_TRUE); }
void Window::set_title(const std::string& title) { glfwSetWindowTitle(native_->window, title.c_str()); }
void Window::swap_buffers() { glfwSwapBuffers(native_->window); }

bool Window::shift_down() const {
  return glfwGetKey(native_->window, GLFW_KEY_LEFT_SHIFT) == GLFW_PRESS || glfwGetKey(native_->window, GLFW_KEY_RIGHT_SHIFT) == GLFW_PRESS;
}

void* Window::native_handle() const { return native_->window; }

}  // namespace tvz::viewer
