#pragma once
// The viewer's Dear ImGui panel beside the volume: fields (any one or two of the archive's, their
// weight), a transfer-function editor per visible field drawn over the field's histogram (from
// the archive's block statistics, render::FieldStatistics::histogram; linear or log scale), time
// (slider with step and physical time, play/pause, loop, steps per second), the frame's
// settings (budgets, τt, τs, step size, interpolation, light), slice planes (x, y, z on/off, their
// positions, one opacity; render/slices.hpp), a HUD with the playback engine's counters of the
// last frame and the error bound of the levels shown, and the key help as an overlay.
//
// The panel edits a playback::FrameSettings in place and says what changed; cmd_view hands the
// settings to the playback engine, which re-plans the frame: the GPU brick cache keeps every
// brick whose block keeps its level, so a TF edit uploads only the blocks whose significance
// changed their level (render::changed_blocks), and the frame is drawn again at once.
//
// TF editor: the canvas shows the histogram in grey behind the opacity curve, a colour strip
// under it, and each control point as a dot in its colour. Left click on empty canvas adds a
// point (the colour there, the clicked opacity); left drag moves a point (value between its
// neighbours, opacity in [0, 1]); right click deletes one (at least two stay). The selected
// point's colour and opacity have their own widgets. Presets are placed with the field's
// statistics as --tf does; invert mirrors the colours and opacities over the value range; reset
// restores the TF the viewer started with; import reads a tvz TF or a ParaView colour map
// (stretched over the field's range, as --tf does), export writes a ParaView colour map.
#include <cstdint>
#include <string>
#include <vector>

#include "playback/frame.hpp"
#include "render/field_stats.hpp"
#include "render/transfer_function.hpp"
#include "viewer/ui.hpp"

namespace tvz::viewer {

struct PanelField {
  std::string name;
  render::FieldKind kind = render::FieldKind::other;
  render::FieldStatistics stats;  // over the steps (playback::archive_field_statistics)
};

// What the panel shows besides the settings, and what it asks for.
struct PanelContext {
  std::vector<PanelField> fields;  // every field of the archive, in its order
  std::vector<double> times;       // physical time of each step
  size_t step = 0;                 // the playhead
  bool playing = false, loop = true;
  double fps = 10;
  bool have_report = false;
  playback::FrameReport report;  // the last frame's
  double frame_ms = 0;
  int64_t stalls = 0;      // over the run
  std::string error_bound;  // the HUD's error line for the levels shown (viewer::error_bound_text)
  bool show_help = false;  // the key help overlay (h)
  const char* help_text = "";
};

struct PanelActions {
  bool settings_changed = false;  // FrameSettings edited: hand them to the engine, redraw
  bool seek = false;              // go to seek_step
  size_t seek_step = 0;
  bool toggle_play = false, loop_changed = false, fps_changed = false;
  bool save_state = false, screenshot = false;
  std::string message;  // a line to show the user (import errors, files written)
};

class Panel {
 public:
  // `initial` are the settings the viewer started with (reset goes back to their TFs).
  Panel(const playback::FrameSettings& initial, std::vector<PanelField> fields);

  // Draws the panel (inside a Ui frame) and applies the user's edits to `s`; `ctx` is what it
  // shows and takes the loop/fps edits. Returns what the viewer must do.
  PanelActions draw(Ui& ui, playback::FrameSettings& s, PanelContext& ctx);

  bool visible = true;  // Tab hides it

 private:
  bool draw_tf_editor(Ui& ui, playback::FieldChoice& f, size_t slot, PanelActions& act);
  std::vector<PanelField> fields_;
  std::vector<render::TransferFunction> initial_tf_;  // per archive field: the TF at start or first shown
  std::vector<bool> have_initial_;
  std::vector<render::TransferFunction> kept_tf_;  // per archive field: the last TF it had when hidden
  std::vector<bool> have_kept_;
  bool log_scale_ = true;
  int selected_[2] = {-1, -1};  // selected control point per visible slot
  int dragging_[2] = {-1, -1};
  char path_[2][512] = {{0}, {0}};
  std::string message_;
};

}  // namespace tvz::viewer
