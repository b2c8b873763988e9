#include "viewer/ui.hpp"

#define GLFW_INCLUDE_NONE
#include <GLFW/glfw3.h>
#include <backends/imgui_impl_glfw.h>
#include <backends/imgui_impl_opengl3.h>
#include <imgui.h>

namespace tvz::viewer {

Result<std::unique_ptr<Ui>> Ui::create(Window& window) {
  IMGUI_CHECKVERSION();
  ImGui::CreateContext();
  ImGuiIO& io = ImGui::GetIO();
  io.IniFilename = nullptr;  // no imgui.ini: a run's layout never depends on an earlier one
  io.LogFilename = nullptr;
  ImGui::StyleColorsDark();
  auto* w = static_cast<GLFWwindow*>(window.native_handle());
  if (!ImGui_ImplGlfw_InitForOpenGL(w, true) || !ImGui_ImplOpenGL3_Init("#version 450")) {
    ImGui::DestroyContext();
    return Error{ErrorCode::unsupported, "Dear ImGui could not initialise on the window's OpenGL context"};
  }
  return std::unique_ptr<Ui>(new Ui());
}

Ui::~Ui() {
  ImGui_ImplOpenGL3_Shutdown();
  ImGui_ImplGlfw_Shutdown();
  ImGui::DestroyContext();
}

void Ui::begin_frame() {
  ImGui_ImplOpenGL3_NewFrame();
  ImGui_ImplGlfw_NewFrame();
  ImGuiIO& io = ImGui::GetIO();
  if (scripted_) {
    // Framebuffer pixels to ImGui's coordinates (window units; they differ on HiDPI screens).
    const float sx = io.DisplayFramebufferScale.x > 0 ? io.DisplayFramebufferScale.x : 1.0f;
    const float sy = io.DisplayFramebufferScale.y > 0 ? io.DisplayFramebufferScale.y : 1.0f;
    io.MousePos = ImVec2(static_cast<float>(scripted_x_) / sx, static_cast<float>(scripted_y_) / sy);
    for (bool& b : io.MouseDown) b = false;
    io.MouseDown[0] = scripted_down_;
    io.MouseDown[1] = scripted_right_;
  }
  rects_next_.clear();
  ImGui::NewFrame();
}

void Ui::render() {
  ImGui::Render();
  ImGui_ImplOpenGL3_RenderDrawData(ImGui::GetDrawData());
  rects_.swap(rects_next_);
}

bool Ui::wants_mouse() const {
  return ImGui::GetIO().WantCaptureMouse;
}
bool Ui::wants_keyboard() const {
  return ImGui::GetIO().WantCaptureKeyboard;
}

void Ui::set_scripted_pointer(double x, double y, bool down, bool right_down) {
  scripted_ = true;
  scripted_right_ = right_down;
  scripted_x_ = x;
  scripted_y_ = y;
  scripted_down_ = down;
}
void Ui::clear_scripted_pointer() {
  scripted_ = false;
}

void Ui::mark(const std::string& name) {
  const ImGuiIO& io = ImGui::GetIO();
  const ImVec2 a = ImGui::GetItemRectMin(), b = ImGui::GetItemRectMax();
  const float sx = io.DisplayFramebufferScale.x > 0 ? io.DisplayFramebufferScale.x : 1.0f;
  const float sy = io.DisplayFramebufferScale.y > 0 ? io.DisplayFramebufferScale.y : 1.0f;
  rects_next_[name] = {a.x * sx, a.y * sy, b.x * sx, b.y * sy};
}

bool Ui::rect(const std::string& name, std::array<float, 4>* out) const {
  const auto it = rects_.find(name);
  if (it == rects_.end()) return false;
  *out = it->second;
  return true;
}

}  // namespace tvz::viewer
