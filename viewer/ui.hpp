#pragma once
// Dear ImGui (1.86, Debian's libimgui-dev: its GLFW and OpenGL 3 backends) on the viewer's
// window: one context per Window, frames begun and drawn around the viewer's own drawing, and a
// scripted pointer for tests (tvz view --ui-script), which replaces the window system's mouse
// so a panel can be driven under xvfb-run without a focused window.
//
// ImGui's GLFW backend is installed after Window's own callbacks and chains to them, so the
// viewer still gets every event; wants_mouse() / wants_keyboard() say which ones ImGui used
// (the viewer then leaves them alone). No imgui.ini is read or written: the layout of a run
// does not depend on an earlier one.
#include <array>
#include <map>
#include <memory>
#include <string>

#include "core/status.hpp"
#include "viewer/window.hpp"

namespace tvz::viewer {

class Ui {
 public:
  // Creates the ImGui context for `window` (whose GL context is current) and its backends.
  // Errors: unsupported when ImGui's OpenGL backend cannot initialise on the context.
  static Result<std::unique_ptr<Ui>> create(Window& window);
  ~Ui();
  Ui(const Ui&) = delete;
  Ui& operator=(const Ui&) = delete;

  // Starts a frame (backends, then ImGui::NewFrame). With a scripted pointer set, it replaces
  // the window system's mouse position and left button for this frame.
  void begin_frame();
  // Draws the frame's ImGui draw data into the current framebuffer (after the volume).
  void render();

  // True when ImGui uses the mouse (the pointer is over a panel or drags one of its widgets) /
  // the keyboard (a text field has focus), as of the last frame.
  bool wants_mouse() const;
  bool wants_keyboard() const;

  // Scripted pointer (framebuffer pixels, origin top left; `down` / `right_down`: left / right
  // button held). Cleared by clear_scripted_pointer; while set, the real mouse is ignored.
  void set_scripted_pointer(double x, double y, bool down, bool right_down = false);
  void clear_scripted_pointer();

  // Widgets the panel names for scripts: after an ImGui item, mark("name") keeps its screen
  // rectangle {x0, y0, x1, y1} (framebuffer pixels) of this frame; rect() finds it (false when
  // no widget of that name was drawn in the last frame).
  void mark(const std::string& name);
  bool rect(const std::string& name, std::array<float, 4>* out) const;

 private:
  Ui() = default;
  bool scripted_ = false, scripted_down_ = false, scripted_right_ = false;
  double scripted_x_ = 0, scripted_y_ = 0;
  std::map<std::string, std::array<float, 4>> rects_, rects_next_;
};

}  // namespace tvz::viewer
