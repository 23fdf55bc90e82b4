#ifndef VO_TESTS_E2E_PROCESS_UTIL_H_
#define VO_TESTS_E2E_PROCESS_UTIL_H_

// End-to-end test helpers: real vo_server / vo_client processes on
// 127.0.0.1 with ephemeral ports (--listen=127.0.0.1:0 --port_file=...).
// Waiting is bounded polling of observable state (a file appearing, a
// process exiting), never a fixed sleep.

#include <fcntl.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <memory>
#include <optional>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "absl/strings/strip.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"

extern char** environ;

namespace vo::e2e {

inline std::string ReadWholeFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

inline void WriteWholeFile(const std::string& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out << text;
}

template <typename Condition>
bool PollUntil(Condition condition, absl::Duration timeout) {
  const absl::Time deadline = absl::Now() + timeout;
  while (absl::Now() < deadline) {
    if (condition()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return condition();
}

// A child process with stdout and stderr redirected to files. Killed (and
// reaped) on destruction if still running, and by the kernel when the test
// process dies without running destructors (a ctest timeout, a sanitizer
// abort): no vo_server is left behind listening. PR_SET_PDEATHSIG follows
// the creating thread, which is the test's main thread here.
class ChildProcess {
 public:
  ChildProcess(const std::vector<std::string>& argv, const std::string& stdout_path,
               const std::string& stderr_path)
      : stdout_path_(stdout_path), stderr_path_(stderr_path) {
    // Everything the child needs is prepared before fork: between fork and
    // exec a multi-threaded parent's child may only make system calls.
    std::vector<char*> args;
    for (const std::string& a : argv) args.push_back(const_cast<char*>(a.c_str()));
    args.push_back(nullptr);
    const pid_t parent = getpid();
    pid_ = fork();
    if (pid_ == 0) {
      if (prctl(PR_SET_PDEATHSIG, SIGKILL) != 0 || getppid() != parent) _exit(127);
      const int out = open(stdout_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      const int err = open(stderr_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      if (out < 0 || err < 0 || dup2(out, 1) < 0 || dup2(err, 2) < 0) _exit(127);
      execve(args[0], args.data(), environ);
      _exit(127);
    }
    if (pid_ < 0) {
      ADD_FAILURE() << "cannot start " << argv[0] << ": fork failed";
      pid_ = -1;
    }
  }

  ~ChildProcess() {
    if (pid_ > 0 && !exit_code_.has_value()) {
      kill(pid_, SIGKILL);
      int status = 0;
      waitpid(pid_, &status, 0);
    }
  }

  ChildProcess(const ChildProcess&) = delete;
  ChildProcess& operator=(const ChildProcess&) = delete;

  pid_t pid() const { return pid_; }
  void Signal(int signal) {
    if (pid_ > 0 && !exit_code_.has_value()) kill(pid_, signal);
  }

  // The exit code (128 + signal when killed by one), or nullopt when still
  // running after `timeout`.
  std::optional<int> WaitFor(absl::Duration timeout) {
    if (exit_code_.has_value() || pid_ <= 0) return exit_code_;
    PollUntil(
        [this] {
          int status = 0;
          const pid_t r = waitpid(pid_, &status, WNOHANG);
          if (r == pid_) {
            exit_code_ = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
            return true;
          }
          return false;
        },
        timeout);
    return exit_code_;
  }

  std::string Stdout() const { return ReadWholeFile(stdout_path_); }
  std::string Stderr() const { return ReadWholeFile(stderr_path_); }

 private:
  pid_t pid_ = -1;
  std::optional<int> exit_code_;
  std::string stdout_path_;
  std::string stderr_path_;
};

struct CommandResult {
  int exit_code = -1;
  std::string out;
  std::string err;
};

// Runs a command to completion (bounded).
inline CommandResult RunCommand(const std::vector<std::string>& argv, const std::string& dir,
                                const std::string& tag,
                                absl::Duration timeout = absl::Seconds(300)) {
  const std::string out = absl::StrCat(dir, "/", tag, ".stdout");
  const std::string err = absl::StrCat(dir, "/", tag, ".stderr");
  ChildProcess child(argv, out, err);
  CommandResult result;
  std::optional<int> code = child.WaitFor(timeout);
  EXPECT_TRUE(code.has_value()) << tag << " did not finish in " << timeout;
  result.exit_code = code.value_or(-1);
  result.out = child.Stdout();
  result.err = child.Stderr();
  return result;
}

// The last non-empty line of `text` (the --json summary).
inline std::string LastLine(const std::string& text) {
  std::vector<std::string> lines = absl::StrSplit(text, '\n', absl::SkipEmpty());
  return lines.empty() ? std::string() : lines.back();
}

// The number after "key": in a flat JSON line (enough for our summaries).
inline std::optional<double> JsonNumberField(const std::string& json, const std::string& key) {
  const std::string needle = absl::StrCat("\"", key, "\": ");
  const size_t at = json.find(needle);
  if (at == std::string::npos) return std::nullopt;
  const size_t start = at + needle.size();
  const size_t end = json.find_first_of(",}", start);
  double value = 0.0;
  if (!absl::SimpleAtod(json.substr(start, end - start), &value)) return std::nullopt;
  return value;
}

inline std::string JsonStringField(const std::string& json, const std::string& key) {
  const std::string needle = absl::StrCat("\"", key, "\": \"");
  const size_t at = json.find(needle);
  if (at == std::string::npos) return "";
  const size_t start = at + needle.size();
  return json.substr(start, json.find('"', start) - start);
}

// Resident memory of a running process in KiB (VmRSS of /proc/<pid>/status),
// or -1 when it cannot be read.
inline int64_t ResidentKib(pid_t pid) {
  const std::string status = ReadWholeFile(absl::StrCat("/proc/", pid, "/status"));
  for (absl::string_view line : absl::StrSplit(status, '\n')) {
    if (!absl::ConsumePrefix(&line, "VmRSS:")) continue;
    absl::ConsumeSuffix(&line, "kB");
    int64_t kib = 0;
    if (absl::SimpleAtoi(absl::StripAsciiWhitespace(line), &kib)) return kib;
  }
  return -1;
}

// A vo_server on 127.0.0.1 with an ephemeral port.
class ServerProcess {
 public:
  ServerProcess(const std::string& dir, const std::vector<std::string>& flags,
                const std::string& tag = "server")
      : port_file_(absl::StrCat(dir, "/", tag, ".port")),
        metrics_port_file_(absl::StrCat(dir, "/", tag, ".metrics_port")),
        log_path_(absl::StrCat(dir, "/", tag, ".log")) {
    std::filesystem::remove(port_file_);
    std::filesystem::remove(metrics_port_file_);
    std::vector<std::string> argv = {VO_SERVER_BINARY, "--listen=127.0.0.1:0",
                                     "--port_file=" + port_file_,
                                     "--metrics_port_file=" + metrics_port_file_};
    argv.insert(argv.end(), flags.begin(), flags.end());
    process_ =
        std::make_unique<ChildProcess>(argv, absl::StrCat(dir, "/", tag, ".stdout"), log_path_);
    const bool up = PollUntil(
        [this] {
          if (process_->WaitFor(absl::ZeroDuration()).has_value()) return true;  // died
          std::string text(absl::StripAsciiWhitespace(ReadWholeFile(port_file_)));
          return absl::SimpleAtoi(text, &port_) && port_ > 0;
        },
        absl::Seconds(30));
    EXPECT_TRUE(up && port_ > 0) << "vo_server did not come up; log:\n" << Log();
    std::string metrics(absl::StripAsciiWhitespace(ReadWholeFile(metrics_port_file_)));
    if (!absl::SimpleAtoi(metrics, &metrics_port_)) metrics_port_ = 0;
  }

  int port() const { return port_; }
  int metrics_port() const { return metrics_port_; }
  std::string address() const { return absl::StrCat("127.0.0.1:", port_); }
  std::string Log() const { return ReadWholeFile(log_path_); }
  ChildProcess& process() { return *process_; }

 private:
  std::string port_file_;
  std::string metrics_port_file_;
  std::string log_path_;
  std::unique_ptr<ChildProcess> process_;
  int port_ = 0;
  int metrics_port_ = 0;
};

// Copies frames [first, first + count) of a KITTI-layout sequence into
// `dir` (image files as symlinks, renumbered from 0; times and poses cut to
// match), so tests get short, different sequences cheaply.
inline void MakeSubsequence(const std::string& source, int first, int count,
                            const std::string& dir) {
  namespace fs = std::filesystem;
  fs::remove_all(dir);
  for (const char* camera : {"image_0", "image_1"}) {
    fs::create_directories(fs::path(dir) / camera);
    for (int i = 0; i < count; ++i) {
      char name[32];
      std::snprintf(name, sizeof(name), "%06d.png", first + i);
      char target[32];
      std::snprintf(target, sizeof(target), "%06d.png", i);
      fs::create_symlink(fs::path(source) / camera / name, fs::path(dir) / camera / target);
    }
  }
  fs::copy_file(fs::path(source) / "calib.txt", fs::path(dir) / "calib.txt");
  for (const char* file : {"times.txt", "poses.txt"}) {
    if (!fs::exists(fs::path(source) / file)) continue;
    std::vector<std::string> lines =
        absl::StrSplit(ReadWholeFile((fs::path(source) / file).string()), '\n', absl::SkipEmpty());
    std::string out;
    for (int i = first; i < first + count && i < static_cast<int>(lines.size()); ++i) {
      absl::StrAppend(&out, lines[i], "\n");
    }
    WriteWholeFile((fs::path(dir) / file).string(), out);
  }
}

}  // namespace vo::e2e

#endif  // VO_TESTS_E2E_PROCESS_UTIL_H_
