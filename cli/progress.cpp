#include "cli/progress.hpp"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>

namespace tvz::cli {

Progress::Progress(std::string label, double total, std::string unit, bool quiet)
    : label_(std::move(label)), unit_(std::move(unit)), total_(total), quiet_(quiet),
      tty_(isatty(STDERR_FILENO) == 1), start_(std::chrono::steady_clock::now()), last_draw_(start_) {}

Progress::~Progress() {
  if (!finished_ && tty_ && !quiet_) std::fputc('\n', stderr);
}

void Progress::update(double done) {
  done_ = done;
  if (quiet_) return;
  const auto now = std::chrono::steady_clock::now();
  const double since = std::chrono::duration<double>(now - last_draw_).count();
  // The last update is left to finish(), which prints the summary line.
  if (since < (tty_ ? 0.1 : 5.0) || done_ >= total_) return;
  last_draw_ = now;
  draw(false);
}

void Progress::finish() {
  if (finished_) return;
  finished_ = true;
  if (!quiet_) draw(true);
}

static std::string hms(double s) {
  if (!std::isfinite(s) || s < 0) return "--:--";
  const long t = std::lround(s);
  char buf[32];
  if (t >= 3600) std::snprintf(buf, sizeof buf, "%ld:%02ld:%02ld", t / 3600, t / 60 % 60, t % 60);
  else std::snprintf(buf, sizeof buf, "%02ld:%02ld", t / 60, t % 60);
  return buf;
}

void Progress::draw(bool final) {
  const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  const double rate = elapsed > 0 ? done_ / elapsed : 0;
  const double frac = total_ > 0 ? std::clamp(done_ / total_, 0.0, 1.0) : 1.0;
  const double eta = rate > 0 ? (total_ - done_) / rate : NAN;
  char tail[160];
  if (unit_.empty()) {
    // A fraction of work without a unit to count: the percentage says it all.
    if (final) std::snprintf(tail, sizeof tail, "in %s", hms(elapsed).c_str());
    else std::snprintf(tail, sizeof tail, "ETA %s", hms(total_ > 0 && done_ > 0 ? elapsed * (total_ - done_) / done_ : NAN).c_str());
  } else if (final)
    std::snprintf(tail, sizeof tail, "%g/%g %s in %s (%.3g %s/s)", done_, total_, unit_.c_str(), hms(elapsed).c_str(),
                  rate, unit_.c_str());
  else
    std::snprintf(tail, sizeof tail, "%g/%g %s  %.3g %s/s  ETA %s", done_, total_, unit_.c_str(), rate, unit_.c_str(),
                  hms(eta).c_str());
  if (tty_) {
    constexpr int width = 30;
    const int filled = static_cast<int>(frac * width);
    std::string bar(static_cast<size_t>(filled), '#');
    bar.append(static_cast<size_t>(width - filled), '.');
    std::fprintf(stderr, "\r%s [%s] %3d%%  %s\x1b[K", label_.c_str(), bar.c_str(), static_cast<int>(frac * 100), tail);
    if (final) std::fputc('\n', stderr);
  } else {
    std::fprintf(stderr, "%s: %3d%%  %s\n", label_.c_str(), static_cast<int>(frac * 100), tail);
  }
  std::fflush(stderr);
}

}  // namespace tvz::cli
