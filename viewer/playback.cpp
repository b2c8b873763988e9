#include "viewer/playback.hpp"

#include <algorithm>
#include <cmath>

namespace tvz::viewer {

namespace {
double clamp_fps(double fps) { return std::isfinite(fps) ? std::clamp(fps, kMinFps, kMaxFps) : PlaybackOptions{}.fps; }
}  // namespace

Playback::Playback(size_t steps, const PlaybackOptions& options)
    : steps_(std::max<size_t>(steps, 1)), loop_(options.loop), fps_(clamp_fps(options.fps)) {}

void Playback::play(double now) {
  if (steps_ < 2) return;  // nothing to play
  if (!loop_ && step_ + 1 == steps_) step_ = 0;  // played to the end: play again from the start
  playing_ = true;
  shown_since_ = now;
}

void Playback::pause() { playing_ = false; }

void Playback::toggle(double now) {
  if (playing_)
    pause();
  else
    play(now);
}

bool Playback::set_step(size_t s, double now) {
  shown_since_ = now;
  if (s == step_) return false;
  step_ = s;
  return true;
}

bool Playback::next(double now) {
  if (step_ + 1 < steps_) return set_step(step_ + 1, now);
  return set_step(loop_ ? 0 : step_, now);
}

bool Playback::previous(double now) {
  if (step_ > 0) return set_step(step_ - 1, now);
  return set_step(loop_ ? steps_ - 1 : 0, now);
}

bool Playback::first(double now) { return set_step(0, now); }
bool Playback::seek(size_t s, double now) { return set_step(std::min(s, steps_ - 1), now); }
bool Playback::last(double now) { return set_step(steps_ - 1, now); }

void Playback::set_fps(double fps) { fps_ = clamp_fps(fps); }

bool Playback::tick(double now) {
  if (!playing_ || now - shown_since_ < 1.0 / fps_) return false;
  // The next step's time starts when this one's ended, unless the renderer fell more than a
  // step behind: then from now (no burst of catch-up steps).
  const double due = shown_since_ + 1.0 / fps_;
  const double start = now - due < 1.0 / fps_ ? due : now;
  if (step_ + 1 < steps_) {
    step_ += 1;
  } else if (loop_) {
    step_ = 0;
  } else {
    playing_ = false;
    return false;
  }
  shown_since_ = start;
  if (!loop_ && step_ + 1 == steps_) playing_ = false;  // the last step is shown; stop there
  return true;
}

double Playback::seconds_until_due(double now) const {
  if (!playing_) return -1;
  return std::max(0.0, shown_since_ + 1.0 / fps_ - now);
}

}  // namespace tvz::viewer
