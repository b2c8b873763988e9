#include "viewer/panel.hpp"

#include <imgui.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <sstream>

namespace tvz::viewer {

namespace {

constexpr float kPanelWidth = 340;
constexpr float kCanvasHeight = 110, kStripHeight = 14, kPickRadius = 7;

float srgb_encode(float v) {
  v = std::clamp(v, 0.0f, 1.0f);
  return v <= 0.0031308f ? 12.92f * v : 1.055f * std::pow(v, 1.0f / 2.4f) - 0.055f;
}
float srgb_decode(float v) {
  v = std::clamp(v, 0.0f, 1.0f);
  return v <= 0.04045f ? v / 12.92f : std::pow((v + 0.055f) / 1.055f, 2.4f);
}
ImU32 display_colour(const std::array<float, 4>& rgba, float alpha = 1.0f) {
  return ImGui::ColorConvertFloat4ToU32(
      ImVec4(srgb_encode(rgba[0]), srgb_encode(rgba[1]), srgb_encode(rgba[2]), alpha));
}

std::vector<std::string> preset_list() {
  std::vector<std::string> out;
  std::stringstream ss(render::preset_names());
  std::string name;
  while (std::getline(ss, name, ',')) {
    while (!name.empty() && name.front() == ' ') name.erase(name.begin());
    if (!name.empty()) out.push_back(name);
  }
  return out;
}

// A field's value range for the editor's axis: the statistics' [min, max], widened when empty.
std::array<double, 2> axis_range(const render::FieldStatistics& st) {
  double lo = st.min, hi = st.max;
  if (!(hi > lo)) {
    lo -= 0.5;
    hi += 0.5;
  }
  return {lo, hi};
}

}  // namespace

Panel::Panel(const playback::FrameSettings& initial, std::vector<PanelField> fields)
    : fields_(std::move(fields)),
      initial_tf_(fields_.size()),
      have_initial_(fields_.size(), false),
      kept_tf_(fields_.size()),
      have_kept_(fields_.size(), false) {
  for (const auto& f : initial.fields) {
    if (f.field < 0 || static_cast<size_t>(f.field) >= fields_.size()) continue;
    initial_tf_[static_cast<size_t>(f.field)] = f.tf;
    have_initial_[static_cast<size_t>(f.field)] = true;
  }
}

bool Panel::draw_tf_editor(Ui& ui, playback::FieldChoice& f, size_t slot, PanelActions& act) {
  const size_t fi = static_cast<size_t>(f.field);
  const PanelField& pf = fields_[fi];
  const auto [lo, hi] = axis_range(pf.stats);
  const std::string id = "tf" + std::to_string(slot);
  std::vector<render::TfPoint> pts = f.tf.points();
  bool changed = false;

  // Presets, placed with the field's statistics as --tf FIELD=PRESET does.
  static const std::vector<std::string> presets = preset_list();
  ImGui::SetNextItemWidth(120);
  if (ImGui::BeginCombo(("preset##" + id).c_str(), "preset...")) {
    for (const auto& name : presets) {
      if (ImGui::Selectable(name.c_str())) {
        auto placed = render::place_preset(name, pf.kind, pf.stats, pf.name);
        if (placed) {
          pts = placed->tf.points();
          changed = true;
          if (!placed->warning.empty()) act.message = placed->warning;
        } else {
          act.message = placed.error().message;
        }
      }
      ui.mark(id + ".preset." + name);
    }
    ImGui::EndCombo();
  }
  ui.mark(id + ".preset");
  ImGui::SameLine();
  if (ImGui::Button(("invert##" + id).c_str())) {
    // Mirrored over the axis: what was at the low end is now at the high end.
    std::vector<render::TfPoint> inv;
    for (auto it = pts.rbegin(); it != pts.rend(); ++it) inv.push_back({lo + hi - it->value, it->rgba});
    pts = std::move(inv);
    changed = true;
  }
  ui.mark(id + ".invert");
  ImGui::SameLine();
  if (ImGui::Button(("reset##" + id).c_str()) && have_initial_[fi]) {
    pts = initial_tf_[fi].points();
    changed = true;
  }
  ui.mark(id + ".reset");
  ImGui::SameLine();
  ImGui::Checkbox(("log##" + id).c_str(), &log_scale_);

  // The canvas: histogram, opacity curve, points.
  const float width = std::max(100.0f, ImGui::GetContentRegionAvail().x);
  const ImVec2 p0 = ImGui::GetCursorScreenPos();
  ImGui::InvisibleButton((id + ".canvas").c_str(), ImVec2(width, kCanvasHeight),
                         ImGuiButtonFlags_MouseButtonLeft | ImGuiButtonFlags_MouseButtonRight);
  ui.mark(id + ".canvas");
  const bool hovered = ImGui::IsItemHovered(), active = ImGui::IsItemActive();
  ImDrawList* dl = ImGui::GetWindowDrawList();
  const ImVec2 p1(p0.x + width, p0.y + kCanvasHeight);
  dl->AddRectFilled(p0, p1, IM_COL32(25, 25, 28, 255));
  auto to_x = [&, lo = lo, hi = hi](double v) {
    return p0.x + static_cast<float>((std::clamp(v, lo, hi) - lo) / (hi - lo)) * width;
  };
  auto to_v = [&, lo = lo, hi = hi](float x) { return lo + (hi - lo) * std::clamp((x - p0.x) / width, 0.0f, 1.0f); };
  auto to_y = [&](float a) { return p0.y + (1.0f - std::clamp(a, 0.0f, 1.0f)) * kCanvasHeight; };
  auto to_a = [&](float y) { return std::clamp(1.0f - (y - p0.y) / kCanvasHeight, 0.0f, 1.0f); };
  const auto& h = pf.stats.histogram;
  if (!h.empty()) {
    const double n = std::max<double>(1.0, static_cast<double>(pf.stats.voxels));
    const double top = *std::max_element(h.begin(), h.end());
    auto scaled = [&](double x) {
      if (!(top > 0)) return 0.0;
      return log_scale_ ? std::log1p(x * n) / std::log1p(top * n) : x / top;
    };
    const float bw = width / static_cast<float>(h.size());
    for (size_t i = 0; i < h.size(); ++i) {
      const float x = p0.x + bw * static_cast<float>(i);
      dl->AddRectFilled(ImVec2(x, p1.y - static_cast<float>(scaled(h[i])) * kCanvasHeight), ImVec2(x + bw, p1.y),
                        IM_COL32(90, 90, 96, 255));
    }
  }
  for (size_t i = 0; i + 1 < pts.size(); ++i)
    dl->AddLine(ImVec2(to_x(pts[i].value), to_y(pts[i].rgba[3])),
                ImVec2(to_x(pts[i + 1].value), to_y(pts[i + 1].rgba[3])), IM_COL32(230, 230, 230, 255), 1.5f);
  int near = -1;
  const ImVec2 mouse = ImGui::GetIO().MousePos;
  float best = kPickRadius * kPickRadius;
  for (size_t i = 0; i < pts.size(); ++i) {
    const float dx = to_x(pts[i].value) - mouse.x, dy = to_y(pts[i].rgba[3]) - mouse.y;
    if (dx * dx + dy * dy <= best) {
      best = dx * dx + dy * dy;
      near = static_cast<int>(i);
    }
  }
  int& sel = selected_[slot];
  int& drag = dragging_[slot];
  if (sel >= static_cast<int>(pts.size())) sel = -1;
  if (ImGui::IsItemActivated() && ImGui::IsMouseClicked(ImGuiMouseButton_Left)) {
    if (near >= 0) {
      drag = sel = near;
    } else {
      // A new point: the colour the TF has there, the opacity clicked.
      const double v = to_v(mouse.x);
      auto rgba = f.tf(v);
      rgba[3] = to_a(mouse.y);
      auto at =
          std::upper_bound(pts.begin(), pts.end(), v, [](double x, const render::TfPoint& p) { return x < p.value; });
      drag = sel = static_cast<int>(at - pts.begin());
      pts.insert(at, {v, rgba});
      changed = true;
    }
  }
  if (active && drag >= 0 && drag < static_cast<int>(pts.size()) && ImGui::IsMouseDown(ImGuiMouseButton_Left)) {
    const size_t d = static_cast<size_t>(drag);
    const double lo_n = d > 0 ? pts[d - 1].value : -INFINITY, hi_n = d + 1 < pts.size() ? pts[d + 1].value : INFINITY;
    const double v = std::clamp(to_v(mouse.x), lo_n, hi_n);
    const float a = to_a(mouse.y);
    if (v != pts[d].value || a != pts[d].rgba[3]) {
      pts[d].value = v;
      pts[d].rgba[3] = a;
      changed = true;
    }
  }
  if (!ImGui::IsMouseDown(ImGuiMouseButton_Left)) drag = -1;
  if (hovered && ImGui::IsMouseClicked(ImGuiMouseButton_Right) && near >= 0 && pts.size() > 2) {
    pts.erase(pts.begin() + near);
    sel = -1;
    changed = true;
  }
  for (size_t i = 0; i < pts.size(); ++i) {
    const ImVec2 c(to_x(pts[i].value), to_y(pts[i].rgba[3]));
    dl->AddCircleFilled(c, 5, display_colour(pts[i].rgba));
    dl->AddCircle(c, 5, static_cast<int>(i) == sel ? IM_COL32(255, 255, 0, 255) : IM_COL32(0, 0, 0, 255), 0, 1.5f);
  }
  // The colour strip: the TF's colour along the axis, its opacity over a dark checker.
  const ImVec2 s0(p0.x, p1.y + 2);
  for (int x = 0; x < static_cast<int>(width); x += 2) {
    auto c = f.tf(to_v(p0.x + static_cast<float>(x) + 1));
    dl->AddRectFilled(ImVec2(s0.x + static_cast<float>(x), s0.y),
                      ImVec2(s0.x + static_cast<float>(x + 2), s0.y + kStripHeight),
                      display_colour(c, 0.25f + 0.75f * c[3]));
  }
  ImGui::Dummy(ImVec2(width, kStripHeight + 4));
  ImGui::Text("%s  [%.4g, %.4g]  %zu points", pf.name.c_str(), lo, hi, pts.size());

  // The selected point's own widgets.
  if (sel >= 0 && sel < static_cast<int>(pts.size())) {
    auto& p = pts[static_cast<size_t>(sel)];
    float rgb[3] = {srgb_encode(p.rgba[0]), srgb_encode(p.rgba[1]), srgb_encode(p.rgba[2])};
    if (ImGui::ColorEdit3(("colour##" + id).c_str(), rgb, ImGuiColorEditFlags_NoInputs)) {
      for (size_t c = 0; c < 3; ++c) p.rgba[c] = srgb_decode(rgb[c]);
      changed = true;
    }
    ImGui::SameLine();
    ImGui::SetNextItemWidth(70);
    if (ImGui::SliderFloat(("##opacity" + id).c_str(), &p.rgba[3], 0.0f, 1.0f)) changed = true;
    ImGui::SameLine();
    double v = p.value;
    ImGui::SetNextItemWidth(70);
    if (ImGui::InputDouble(("value##" + id).c_str(), &v, 0, 0, "%.4g", ImGuiInputTextFlags_EnterReturnsTrue)) {
      const size_t d = static_cast<size_t>(sel);
      p.value = std::clamp(v, d > 0 ? pts[d - 1].value : -INFINITY, d + 1 < pts.size() ? pts[d + 1].value : INFINITY);
      changed = true;
    }
  }

  // ParaView (or tvz) JSON import, ParaView export.
  ImGui::SetNextItemWidth(width - 120);
  if (!path_[slot][0]) std::snprintf(path_[slot], sizeof path_[slot], "%s_tf.json", pf.name.c_str());
  ImGui::InputText(("##path" + id).c_str(), path_[slot], sizeof path_[slot]);
  ImGui::SameLine();
  if (ImGui::Button(("import##" + id).c_str())) {
    auto file = render::read_transfer_function_file(path_[slot]);
    if (!file) {
      act.message = file.error().message;
    } else if (file->format == render::TfFileFormat::paraview) {
      // As --tf FIELD=FILE applies a ParaView map: stretched over the field's range.
      auto r = render::rescale(file->tf, file->lo, file->hi, pf.stats.min, pf.stats.max);
      if (r) {
        pts = r->points();
        changed = true;
      } else {
        act.message = r.error().message;
      }
    } else {
      pts = file->tf.points();
      changed = true;
    }
  }
  ImGui::SameLine();
  if (ImGui::Button(("export##" + id).c_str())) {
    auto st = render::save_paraview_colormap(path_[slot], f.tf, pf.name);
    act.message = st.ok() ? std::string("wrote ") + path_[slot] : st.error().message;
  }

  if (!changed) return false;
  auto tf = render::TransferFunction::make(std::move(pts));
  if (!tf) {
    act.message = tf.error().message;
    return false;
  }
  f.tf = std::move(tf).value();
  f.tf_source = "panel";
  return true;
}

PanelActions Panel::draw(Ui& ui, playback::FrameSettings& s, PanelContext& ctx) {
  PanelActions act;
  const ImGuiIO& io = ImGui::GetIO();

  // The HUD: the playback engine's counters of the last frame.
  ImGui::SetNextWindowPos(ImVec2(6, 6), ImGuiCond_Always);
  ImGui::SetNextWindowBgAlpha(0.55f);
  if (ImGui::Begin("##hud", nullptr,
                   ImGuiWindowFlags_NoDecoration | ImGuiWindowFlags_AlwaysAutoResize | ImGuiWindowFlags_NoInputs |
                       ImGuiWindowFlags_NoFocusOnAppearing | ImGuiWindowFlags_NoNav)) {
    const auto& r = ctx.report;
    ImGui::Text("step %zu / %zu   t = %g%s", ctx.step, ctx.times.size(),
                ctx.times.empty() ? 0.0 : ctx.times[std::min(ctx.step, ctx.times.size() - 1)],
                ctx.playing ? "  (playing)" : "");
    if (ctx.have_report) {
      ImGui::Text("frame %.1f ms: lod %.1f  decode %.1f  render %.1f", ctx.frame_ms, r.lod_ms, r.decode_ms,
                  r.render_ms);
      ImGui::Text("read %.3f MB  uploaded %.3f MB  reduction %.2f:1", static_cast<double>(r.read_bytes) / 1e6,
                  static_cast<double>(r.upload_bytes) / 1e6, r.reduction());
      ImGui::Text("cache hits %lld  misses %lld  deferred %lld", static_cast<long long>(r.cache_hits),
                  static_cast<long long>(r.cache_misses), static_cast<long long>(r.bricks_deferred));
      ImGui::Text("stalls %lld  steps ready %lld  tau_t %g  tau_s %g", static_cast<long long>(ctx.stalls),
                  static_cast<long long>(r.steps_ready), r.tau_t, r.tau_s);
      // One line per field ("; " separates them in the text).
      for (size_t at = 0, k = 0; at < ctx.error_bound.size(); ++k) {
        const size_t end = std::min(ctx.error_bound.find("; ", at), ctx.error_bound.size());
        ImGui::Text("%s %s", k == 0 ? "error bound" : "           ", ctx.error_bound.substr(at, end - at).c_str());
        at = end + 2;
      }
    }
  }
  ImGui::End();

  if (ctx.show_help) {
    ImGui::SetNextWindowPos(ImVec2(io.DisplaySize.x * 0.5f, io.DisplaySize.y * 0.5f), ImGuiCond_Always,
                            ImVec2(0.5f, 0.5f));
    ImGui::SetNextWindowBgAlpha(0.85f);
    if (ImGui::Begin("keys (h closes)", &ctx.show_help,
                     ImGuiWindowFlags_AlwaysAutoResize | ImGuiWindowFlags_NoCollapse))
      ImGui::TextUnformatted(ctx.help_text);
    ui.mark("help");
    ImGui::End();
  }

  if (!visible) return act;
  ImGui::SetNextWindowPos(ImVec2(io.DisplaySize.x - kPanelWidth, 0), ImGuiCond_Always);
  ImGui::SetNextWindowSize(ImVec2(kPanelWidth, io.DisplaySize.y), ImGuiCond_Always);
  ImGui::SetNextWindowBgAlpha(0.9f);
  if (!ImGui::Begin("tvz view (Tab hides)", nullptr,
                    ImGuiWindowFlags_NoMove | ImGuiWindowFlags_NoResize | ImGuiWindowFlags_NoCollapse)) {
    ImGui::End();
    return act;
  }

  ImGui::PushItemWidth(kPanelWidth * 0.45f);  // room for the labels
  // Two tabs, so each fits a small window: what is shown, and how.
  ImGui::BeginTabBar("tabs");
  const bool tf_tab = ImGui::BeginTabItem("Fields & TFs");
  ui.mark("tab.tf");
  if (tf_tab) {
    // Fields: any one or two of the archive's.
    {
      for (size_t i = 0; i < fields_.size(); ++i) {
        auto it = std::find_if(s.fields.begin(), s.fields.end(),
                               [&](const playback::FieldChoice& c) { return c.field == static_cast<int>(i); });
        bool on = it != s.fields.end();
        const bool can_toggle =
            on ? s.fields.size() > 1 : s.fields.size() < static_cast<size_t>(render::kMaxRenderFields);
        if (!can_toggle) ImGui::BeginDisabled();
        if (ImGui::Checkbox(fields_[i].name.c_str(), &on)) {
          if (!on) {
            kept_tf_[i] = it->tf;
            have_kept_[i] = true;
            s.fields.erase(it);
          } else {
            playback::FieldChoice c;
            c.field = static_cast<int>(i);
            c.name = fields_[i].name;
            if (have_kept_[i]) {
              c.tf = kept_tf_[i];
              c.tf_source = "panel";
            } else {
              c.tf_source = render::default_preset(fields_[i].kind);
              auto placed = render::place_preset(c.tf_source, fields_[i].kind, fields_[i].stats, c.name);
              if (placed) c.tf = std::move(placed->tf);
              if (!have_initial_[i] && placed) {
                initial_tf_[i] = c.tf;
                have_initial_[i] = true;
              }
            }
            s.fields.push_back(std::move(c));
          }
          act.settings_changed = true;
        }
        ui.mark("field." + fields_[i].name);
        if (!can_toggle) ImGui::EndDisabled();
        if (i + 1 < fields_.size()) ImGui::SameLine();
      }
      if (s.fields.size() >= 2) {
        float w = static_cast<float>(s.weight);
        if (ImGui::SliderFloat(("weight of " + s.fields[0].name).c_str(), &w, 0.0f, 1.0f, "%.2f")) {
          s.weight = std::round(static_cast<double>(w) * 100) / 100;
          act.settings_changed = true;
        }
        ui.mark("weight");
      }
    }
    // A transfer-function editor per visible field.
    for (size_t slot = 0; slot < s.fields.size() && slot < 2; ++slot) {
      if (ImGui::CollapsingHeader(("Transfer function: " + s.fields[slot].name).c_str(),
                                  ImGuiTreeNodeFlags_DefaultOpen))
        act.settings_changed |= draw_tf_editor(ui, s.fields[slot], slot, act);
    }
    ImGui::EndTabItem();
  }
  const bool settings_tab = ImGui::BeginTabItem("Time & rendering");
  ui.mark("tab.settings");
  if (settings_tab) {
    // Time.
    if (!ctx.times.empty()) {
      int step = static_cast<int>(ctx.step);
      if (ImGui::SliderInt("step", &step, 0, static_cast<int>(ctx.times.size()) - 1)) {
        act.seek = true;
        act.seek_step = static_cast<size_t>(std::max(0, step));
      }
      ui.mark("time.step");
      ImGui::Text("t = %g", ctx.times[std::min(ctx.step, ctx.times.size() - 1)]);
      ImGui::SameLine();
      if (ImGui::Button(ctx.playing ? "pause" : "play")) act.toggle_play = true;
      ui.mark("time.play");
      ImGui::SameLine();
      if (ImGui::Checkbox("loop", &ctx.loop)) act.loop_changed = true;
      float fps = static_cast<float>(ctx.fps);
      if (ImGui::SliderFloat("steps/s", &fps, 0.5f, 60.0f, "%.1f", ImGuiSliderFlags_Logarithmic)) {
        ctx.fps = fps;
        act.fps_changed = true;
      }
    }
    // The frame's settings.
    ImGui::Separator();
    {
      double mb = s.budget_bytes == UINT64_MAX ? 0.0 : static_cast<double>(s.budget_bytes) / 1e6;
      if (ImGui::InputDouble("budget MB (0: none)", &mb, 0, 0, "%.4g", ImGuiInputTextFlags_EnterReturnsTrue)) {
        s.budget_bytes =
            mb > 0 && std::isfinite(mb) ? static_cast<uint64_t>(std::llround(std::min(mb, 1e9) * 1e6)) : UINT64_MAX;
        act.settings_changed = true;
      }
      double up = static_cast<double>(s.upload_budget_bytes) / 1e6;
      if (ImGui::InputDouble("upload MB/frame (0: none)", &up, 0, 0, "%.4g", ImGuiInputTextFlags_EnterReturnsTrue)) {
        s.upload_budget_bytes =
            up > 0 && std::isfinite(up) ? std::max<uint64_t>(1, static_cast<uint64_t>(std::min(up, 1e6) * 1e6)) : 0;
        act.settings_changed = true;
      }
      float tt = static_cast<float>(s.tau_t), ts = static_cast<float>(s.tau_s);
      if (ImGui::SliderFloat("tau_t", &tt, 0.0f, 1.0f, "%.4f", ImGuiSliderFlags_Logarithmic)) {
        s.tau_t = tt;
        act.settings_changed = true;
      }
      ui.mark("tau_t");
      if (ImGui::SliderFloat("tau_s", &ts, 0.0f, 1.0f, "%.4f", ImGuiSliderFlags_Logarithmic)) {
        s.tau_s = ts;
        act.settings_changed = true;
      }
      double step = s.step;
      if (ImGui::InputDouble("step (0: auto)", &step, 0, 0, "%.4g", ImGuiInputTextFlags_EnterReturnsTrue) &&
          std::isfinite(step) && step >= 0) {
        s.step = step;
        act.settings_changed = true;
      }
      int mode = s.mode == render::SampleMode::interblock ? 0 : 1;
      if (ImGui::Combo("interpolation", &mode, "interblock\0nearest\0")) {
        s.mode = mode == 0 ? render::SampleMode::interblock : render::SampleMode::nearest_block;
        act.settings_changed = true;
      }
      if (ImGui::Checkbox("light", &s.light)) act.settings_changed = true;
      ui.mark("light");
    }

    if (ImGui::Button("save state (w)")) act.save_state = true;
    ui.mark("save_state");
    ImGui::SameLine();
    if (ImGui::Button("screenshot (s)")) act.screenshot = true;
    ImGui::EndTabItem();
  }
  // Slice planes (render/slices.hpp): per axis on/off and a position across the box, one opacity
  // for all; the casters compile them in only while one is on.
  const bool slice_tab = ImGui::BeginTabItem("Slices");
  ui.mark("tab.slices");
  if (slice_tab) {
    static const char* axes[3] = {"x", "y", "z"};
    for (int a = 0; a < 3; ++a) {
      auto& p = s.slices.plane[static_cast<size_t>(a)];
      ImGui::PushID(a);
      if (ImGui::Checkbox(axes[a], &p.on)) act.settings_changed = true;
      ui.mark(std::string("slice.") + axes[a]);
      ImGui::SameLine();
      float pos = static_cast<float>(p.position);
      if (ImGui::SliderFloat("##pos", &pos, 0.0f, 1.0f, "%.3f")) {
        p.position = std::clamp(static_cast<double>(pos), 0.0, 1.0);
        act.settings_changed |= p.on;
      }
      ui.mark(std::string("slice.") + axes[a] + ".position");
      ImGui::PopID();
    }
    float op = static_cast<float>(s.slices.opacity);
    if (ImGui::SliderFloat("slice opacity", &op, 0.0f, 1.0f, "%.2f")) {
      s.slices.opacity = std::clamp(static_cast<double>(op), 0.0, 1.0);
      act.settings_changed |= s.slices.any();
    }
    ui.mark("slice.opacity");
    ImGui::EndTabItem();
  }
  ImGui::EndTabBar();
  if (!act.message.empty()) message_ = act.message;
  if (!message_.empty()) ImGui::TextWrapped("%s", message_.c_str());
  ImGui::PopItemWidth();
  ImGui::End();
  return act;
}

}  // namespace tvz::viewer
