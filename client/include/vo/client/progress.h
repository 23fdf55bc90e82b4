#ifndef VO_CLIENT_PROGRESS_H_
#define VO_CLIENT_PROGRESS_H_

#include <chrono>
#include <cstdio>
#include <string>

#include "absl/strings/string_view.h"

namespace vo::client {

// True when stderr is a terminal (where a redrawn progress bar makes sense).
bool StderrIsTerminal();

// Progress of a loop over frames, on stderr. On a terminal a one-line bar is
// redrawn in place at most 10 times a second:
//   [##########..........]  15/30 frames   9.8 fps  ETA 0:02  <extra>
// Elsewhere (a log file, CI) it prints a plain line at every 10 % instead,
// so logs stay readable. Not thread-safe: call from one thread.
class ProgressBar {
 public:
  // `out` is not owned (stderr by default). `elapsed_s`: time already spent
  // on the work when the bar is created (for the fps and ETA).
  ProgressBar(int total, bool interactive, std::FILE* out = stderr, double elapsed_s = 0.0);
  ~ProgressBar();  // calls Finish().
  ProgressBar(const ProgressBar&) = delete;
  ProgressBar& operator=(const ProgressBar&) = delete;

  // `done` frames are finished; `extra` is appended (e.g. "latency 3.1 ms").
  void Update(int done, absl::string_view extra = "");
  // Draws the final state and ends the line; later calls do nothing.
  void Finish();

  // The bar text for `done` of `total` at `fps` (exposed for tests).
  static std::string Format(int done, int total, double fps, absl::string_view extra);

 private:
  using Clock = std::chrono::steady_clock;
  void Draw(int done, absl::string_view extra);

  const int total_;
  const bool interactive_;
  std::FILE* const out_;
  const Clock::time_point start_;
  Clock::time_point last_draw_;
  int last_done_ = 0;
  std::string last_extra_;
  int next_log_decile_ = 1;
  bool drawn_ = false;
  bool finished_ = false;
};

}  // namespace vo::client

#endif  // VO_CLIENT_PROGRESS_H_
