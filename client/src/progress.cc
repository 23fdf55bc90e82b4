#include "vo/client/progress.h"

#include <unistd.h>

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"

namespace vo::client {
namespace {

constexpr int kBarWidth = 20;
constexpr auto kRedrawInterval = std::chrono::milliseconds(100);

std::string FormatDuration(double seconds) {
  if (!std::isfinite(seconds) || seconds < 0) return "--:--";
  const long total = std::lround(seconds);
  if (total >= 3600) {
    return absl::StrFormat("%d:%02d:%02d", total / 3600, (total / 60) % 60, total % 60);
  }
  return absl::StrFormat("%d:%02d", total / 60, total % 60);
}

}  // namespace

bool StderrIsTerminal() { return ::isatty(STDERR_FILENO) == 1; }

ProgressBar::ProgressBar(int total, bool interactive, std::FILE* out, double elapsed_s)
    : total_(std::max(total, 0)),
      interactive_(interactive),
      out_(out),
      start_(Clock::now() - std::chrono::duration_cast<Clock::duration>(
                                std::chrono::duration<double>(std::max(elapsed_s, 0.0)))),
      last_draw_(Clock::now() - kRedrawInterval) {}

ProgressBar::~ProgressBar() { Finish(); }

std::string ProgressBar::Format(int done, int total, double fps, absl::string_view extra) {
  const double fraction = total > 0 ? std::clamp(double(done) / total, 0.0, 1.0) : 1.0;
  const int filled = static_cast<int>(std::floor(fraction * kBarWidth));
  const double eta_s = fps > 0 ? (total - done) / fps : -1.0;
  std::string text = absl::StrFormat("[%s%s] %*d/%d frames %6.1f fps  ETA %s",
                                     std::string(filled, '#'), std::string(kBarWidth - filled, '.'),
                                     static_cast<int>(absl::StrCat(total).size()), done, total, fps,
                                     FormatDuration(eta_s));
  if (!extra.empty()) absl::StrAppend(&text, "  ", extra);
  return text;
}

void ProgressBar::Draw(int done, absl::string_view extra) {
  const double elapsed_s = std::chrono::duration<double>(Clock::now() - start_).count();
  const double fps = elapsed_s > 0 ? done / elapsed_s : 0.0;
  // "\r" returns to the line start and "\033[K" clears what a longer previous
  // line left behind.
  std::fprintf(out_, "\r%s\033[K", Format(done, total_, fps, extra).c_str());
  std::fflush(out_);
  drawn_ = true;
}

void ProgressBar::Update(int done, absl::string_view extra) {
  if (finished_) return;
  last_done_ = done;
  last_extra_ = std::string(extra);
  if (interactive_) {
    const Clock::time_point now = Clock::now();
    if (now - last_draw_ < kRedrawInterval && done < total_) return;
    last_draw_ = now;
    Draw(done, extra);
    return;
  }
  if (total_ <= 0) return;
  bool crossed = false;
  while (next_log_decile_ <= 10 && done * 10 >= next_log_decile_ * total_) {
    ++next_log_decile_;
    crossed = true;
  }
  if (crossed) {
    const double elapsed_s = std::chrono::duration<double>(Clock::now() - start_).count();
    const double fps = elapsed_s > 0 ? done / elapsed_s : 0.0;
    std::string line = absl::StrFormat("%d/%d frames, %.1f fps", done, total_, fps);
    if (!extra.empty()) absl::StrAppend(&line, ", ", extra);
    std::fprintf(out_, "%s\n", line.c_str());
    std::fflush(out_);
  }
}

void ProgressBar::Finish() {
  if (finished_) return;
  finished_ = true;
  if (interactive_ && drawn_) {
    Draw(last_done_, last_extra_);
    std::fprintf(out_, "\n");
    std::fflush(out_);
  }
}

}  // namespace vo::client
