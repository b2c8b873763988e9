#pragma once
// Progress of long work on stderr: on a terminal a bar redrawn in place with rate and ETA; when
// stderr is not a terminal, a plain line at most every few seconds (and at the end), so logs
// stay readable; nothing with --quiet. stdout stays clean for results (e.g. --json).
#include <chrono>
#include <cstdint>
#include <string>

namespace tvz::cli {

class Progress {
 public:
  // `total` units of work, `unit` names them ("steps", "MB"); an empty unit shows only the
  // percentage and the time (for work measured as a fraction of 1).
  Progress(std::string label, double total, std::string unit, bool quiet);
  ~Progress();
  void update(double done);
  void finish();  // prints the final line (elapsed time and mean rate)

 private:
  void draw(bool final);
  std::string label_, unit_;
  double total_, done_ = 0;
  bool quiet_, tty_, finished_ = false;
  std::chrono::steady_clock::time_point start_, last_draw_;
};

}  // namespace tvz::cli
