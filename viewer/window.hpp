#pragma once
// The viewer's window (GLFW 3.3): one window with an OpenGL 4.5 core context made current on the
// creating thread, and its input turned into a queue of plain events, so the code that reacts to
// them (cli/cmd_view.cpp) needs no GLFW header and stays testable. The window owns GLFW: create
// initialises the library, the destructor terminates it, so at most one Window exists at a time.
#include <array>
#include <memory>
#include <string>
#include <vector>

#include "core/status.hpp"

namespace tvz::viewer {

struct WindowOptions {
  int width = 640, height = 360;  // wanted framebuffer size in pixels (see Window::create)
  std::string title = "tvz view";
  bool visible = true;  // false: a hidden window (scripted captures under xvfb-run)
  bool vsync = true;    // swap interval 1 (else 0)
};

// Keys the viewer reacts to; everything else is `other` and ignored.
enum class Key {
  other,
  space, left, right, home, end,
  plus, minus,                     // '+' / '=' and keypad +; '-' and keypad -
  bracket_left, bracket_right,     // '[' and ']'
  b, g, h, i, l, q, r, s, w, escape, tab,
};

enum class MouseButton { left, right, middle };

struct Event {
  enum class Type { key, button_down, button_up, cursor, scroll, refresh } type = Type::key;
  Key key = Key::other;       // key (presses and repeats)
  MouseButton button = MouseButton::left;
  bool shift = false;         // key and button events: a shift key was held
  double x = 0, y = 0;        // cursor: position in framebuffer pixels (origin top left); scroll: offsets
};

class Window {
 public:
  // Initialises GLFW, opens a window whose framebuffer is options.width × options.height pixels
  // (on a HiDPI screen the window is resized once so the framebuffer, not the window, gets that
  // size) with an OpenGL 4.5 core, forward-compatible context (a debug context only when the
  // environment has TVZ_GL_DEBUG=1), and makes the context current. Errors: unsupported when
  // there is no display (DISPLAY unset: the message says to use tvz render or xvfb-run), when
  // GLFW cannot initialise or when no 4.5 core context can be made (GLFW's own message is kept);
  // bad_argument for sizes outside 1..16384 or a second live Window.
  static Result<std::unique_ptr<Window>> create(const WindowOptions& options);
  ~Window();
  Window(const Window&) = delete;
  Window& operator=(const Window&) = delete;

  // Framebuffer size in pixels (what rendering and glViewport use), and window size in screen
  // coordinates (differs on HiDPI screens).
  std::array<int, 2> framebuffer_size() const;
  std::array<int, 2> window_size() const;

  // Processes pending window-system events without waiting / waiting at most `seconds`
  // (≤ 0: returns at once; sleeping in the window system, so an idle viewer uses no CPU).
  void poll();
  void wait(double seconds);
  // Events queued since the last call, oldest first (bounded: beyond kMaxQueuedEvents the oldest
  // cursor moves are dropped first, so a flood of motion cannot grow memory).
  std::vector<Event> take_events();
  static constexpr size_t kMaxQueuedEvents = 4096;

  bool should_close() const;
  void request_close();
  void set_title(const std::string& title);
  void swap_buffers();

  // The GLFWwindow* (as void*, so this header needs no GLFW): for Dear ImGui's GLFW backend.
  void* native_handle() const;

  // Internal: called by the GLFW callbacks (public only for them).
  void push_event(const Event& e);
  bool shift_down() const;

 private:
  Window() = default;
  struct Native;
  std::unique_ptr<Native> native_;
  std::vector<Event> events_;
};

}  // namespace tvz::viewer
