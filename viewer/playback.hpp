#pragma once
// Playback of a series: which step is shown, whether it plays, when the next step is due. Pure
// logic with the clock passed in (seconds, any origin, non-decreasing), so tests drive it with
// made-up times and the viewer with glfwGetTime or steady_clock.
//
// Pacing: while playing, a step is shown for at least 1/fps seconds and tick() advances at most
// one step per call, so a slow renderer plays every step more slowly rather than skipping
// steps (the viewer renders each step it shows; frames are never dropped silently).
#include <cstddef>

namespace tvz::viewer {

struct PlaybackOptions {
  double fps = 10;   // steps per second while playing; clamped to [kMinFps, kMaxFps]
  bool loop = true;  // playing past the last step and → past the last wrap to the first (← alike);
                     // without it playback stops (pauses) at the last step and arrows clamp
};

inline constexpr double kMinFps = 0.01, kMaxFps = 1000;

class Playback {
 public:
  // `steps` ≥ 1 (0 is treated as 1). Starts paused at step 0.
  Playback(size_t steps, const PlaybackOptions& options = {});

  size_t step() const { return step_; }
  size_t steps() const { return steps_; }
  bool playing() const { return playing_; }
  double fps() const { return fps_; }
  bool loop() const { return loop_; }

  // Starts playing at `now`: the next step is due 1/fps later. Without loop, at the last step,
  // playback starts again from step 0. With one step there is nothing to play: stays paused.
  void play(double now);
  void pause();
  void toggle(double now);  // space
  // Arrow keys, Home, End: move the shown step (wrapping with loop, clamped without) and restart
  // the step's display time when playing. Return whether the step changed.
  bool next(double now);
  bool previous(double now);
  bool first(double now);
  // Shows step `s` (clamped to the last step); as the arrows otherwise.
  bool seek(size_t s, double now);
  bool last(double now);
  // Sets the rate (clamped as above); keeps the current step's start time.
  void set_fps(double fps);
  // Wrap at the ends (the panel's loop box; --no-loop starts without).
  void set_loop(bool loop) { loop_ = loop; }

  // Advances one step if playing and 1/fps has passed since the current step began. Returns
  // whether the step changed. Reaching the last step without loop pauses there.
  bool tick(double now);
  // Seconds from `now` until tick() would advance (≥ 0); a negative value when paused (nothing
  // is due: wait for input only).
  double seconds_until_due(double now) const;

 private:
  bool set_step(size_t s, double now);
  size_t steps_ = 1, step_ = 0;
  bool playing_ = false, loop_ = true;
  double fps_ = 10, shown_since_ = 0;
};

}  // namespace tvz::viewer
