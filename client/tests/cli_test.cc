// Runs the built vo_client binary: exit codes, stdout/stderr split, JSON.

#include <fcntl.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "test_support.h"
#include "vo/sim/synthetic_sequence.h"

extern char** environ;

namespace vo::client {
namespace {

using ::testing::HasSubstr;
using ::testing::StartsWith;
namespace fs = std::filesystem;

struct CliResult {
  int exit_code = -1;
  std::string out;
  std::string err;
};

std::string ReadAll(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

// Runs vo_client with `args`, stdout and stderr captured in files under `dir`.
CliResult RunCli(const std::vector<std::string>& args, const std::string& dir) {
  const std::string out_path = dir + "/stdout.txt";
  const std::string err_path = dir + "/stderr.txt";
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addopen(&actions, STDIN_FILENO, "/dev/null", O_RDONLY, 0);
  posix_spawn_file_actions_addopen(&actions, STDOUT_FILENO, out_path.c_str(),
                                   O_WRONLY | O_CREAT | O_TRUNC, 0644);
  posix_spawn_file_actions_addopen(&actions, STDERR_FILENO, err_path.c_str(),
                                   O_WRONLY | O_CREAT | O_TRUNC, 0644);
  std::vector<std::string> argv_strings = {VO_CLIENT_BINARY};
  argv_strings.insert(argv_strings.end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (std::string& arg : argv_strings) argv.push_back(arg.data());
  argv.push_back(nullptr);

  CliResult result;
  pid_t pid = 0;
  const int spawn_error =
      posix_spawn(&pid, VO_CLIENT_BINARY, &actions, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&actions);
  if (spawn_error != 0) {
    ADD_FAILURE() << "could not start " << VO_CLIENT_BINARY << ": " << spawn_error;
    return result;
  }
  int status = 0;
  if (waitpid(pid, &status, 0) != pid) {
    ADD_FAILURE() << "waitpid failed";
    return result;
  }
  result.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  result.out = ReadAll(out_path);
  result.err = ReadAll(err_path);
  return result;
}

std::string LastLine(const std::string& text) {
  std::string trimmed = text;
  while (!trimmed.empty() && trimmed.back() == '\n') trimmed.pop_back();
  const size_t pos = trimmed.rfind('\n');
  return pos == std::string::npos ? trimmed : trimmed.substr(pos + 1);
}

// The raw JSON value text of `key` in a flat object written by JsonObject.
std::optional<std::string> JsonValue(const std::string& json, const std::string& key) {
  const std::string needle = absl::StrCat("\"", key, "\": ");
  const size_t start = json.find(needle);
  if (start == std::string::npos) return std::nullopt;
  const size_t begin = start + needle.size();
  const size_t end = json.find_first_of(",}", begin);
  return json.substr(begin, end - begin);
}

double JsonDouble(const std::string& json, const std::string& key) {
  const std::optional<std::string> value = JsonValue(json, key);
  double number = std::nan("");
  if (!value.has_value() || !absl::SimpleAtod(*value, &number)) {
    ADD_FAILURE() << "no number for '" << key << "' in " << json;
  }
  return number;
}

void WriteKittiLine(std::ofstream& out, double z) { out << "1 0 0 0 0 1 0 0 0 0 1 " << z << "\n"; }

class CliTest : public ::testing::Test {
 protected:
  void SetUp() override { dir_ = vo::testing::MakeTempDir("cli"); }

  CliResult Run(const std::vector<std::string>& args) { return RunCli(args, dir_); }

  // Renders a 5-frame synthetic sequence into this test's folder.
  std::string Synth() {
    const std::string seq = dir_ + "/synth";
    const CliResult r = Run({"synth", "--frames=5", "--output=" + seq, "--seed=3"});
    EXPECT_EQ(r.exit_code, 0) << r.err;
    return seq;
  }

  std::string dir_;
};

TEST_F(CliTest, VersionExitsZero) {
  const CliResult r = Run({"--version"});
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_THAT(r.out, StartsWith("vo_client "));
}

TEST_F(CliTest, HelpListsCommandsAndFlags) {
  const CliResult r = Run({"--help"});
  EXPECT_EQ(r.exit_code, 0) << r.err;
  for (const char* word :
       {"run", "eval", "plot", "synth", "stream", "--sequence", "--lengths", "--json"}) {
    EXPECT_THAT(r.out, HasSubstr(word));
  }
}

TEST_F(CliTest, SynthHelpListsTrajectories) {
  const CliResult r = Run({"synth", "--help"});
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr(SyntheticTrajectoryNames()));
  EXPECT_THAT(r.out, HasSubstr("--frames"));
  EXPECT_THAT(r.out, ::testing::Not(HasSubstr("--sequence")));
}

TEST_F(CliTest, NoCommandIsUsageError) {
  const CliResult r = Run({});
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.err, HasSubstr("Commands:"));
  EXPECT_EQ(r.out, "");
}

TEST_F(CliTest, UnknownCommandIsUsageError) {
  const CliResult r = Run({"fly", "--sequence=x"});
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.err, HasSubstr("unknown command 'fly'"));
}

TEST_F(CliTest, UnknownFlagIsUsageError) {
  const CliResult r = Run({"run", "--sequence=x", "--bogus=1"});
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.err, HasSubstr("unknown flag --bogus"));
}

TEST_F(CliTest, FlagOfAnotherCommandIsUsageError) {
  const CliResult r = Run({"eval", "--gt=a", "--estimate=b", "--sequence=x"});
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.err, HasSubstr("--sequence does not apply to 'eval'"));
}

// The gRPC commands take only their own flags too: a stray one (the second
// word here) is refused before any server is contacted, not silently
// ignored. These flags exist in every build, and come before the gRPC ones,
// so the check holds with and without the gRPC commands.
TEST_F(CliTest, FlagOfAnotherCommandIsUsageErrorForTheGrpcCommands) {
  for (const std::vector<std::string>& args : std::vector<std::vector<std::string>>{
           {"health", "--sequence=x"},
           {"sessions", "--output=x"},
           {"watch", "--sequence=x", "--session=s"},
           {"stream", "--print_config", "--sequence=x"},
           {"stream", "--estimate=y", "--sequence=x"},
           {"batch", "--sequence=x", "--output_dir=d", "--sequences=x"},
           {"batch", "--output=x", "--output_dir=d", "--sequences=x"},
           {"batch", "--plot=x.png", "--output_dir=d", "--sequences=x"}}) {
    const CliResult r = Run(args);
    EXPECT_EQ(r.exit_code, 2) << absl::StrJoin(args, " ") << "\n" << r.err;
    const std::string flag = args[1].substr(0, args[1].find('='));
    EXPECT_THAT(r.err, HasSubstr(absl::StrCat(flag, " does not apply to '", args[0], "'")));
  }
}

// gRPC flags a command has no use for (a stream's window for health, a
// session id for stream): also usage errors.
TEST_F(CliTest, GrpcFlagOfAnotherGrpcCommandIsUsageError) {
  if (std::string(Run({"--version"}).out).find("gRPC commands built") == std::string::npos) {
    GTEST_SKIP() << "this vo_client has no gRPC commands";
  }
  for (const std::vector<std::string>& args : std::vector<std::vector<std::string>>{
           {"health", "--window=2"},
           {"sessions", "--session=abc"},
           {"watch", "--session=s", "--encoding=raw"},
           {"stream", "--sequence=x", "--session=abc"},
           {"stream", "--sequence=x", "--output_dir=d"},
           {"batch", "--output_dir=d", "--sequences=x", "--keep_session"},
           {"batch", "--output_dir=d", "--sequences=x", "--preload"}}) {
    const CliResult r = Run(args);
    EXPECT_EQ(r.exit_code, 2) << absl::StrJoin(args, " ") << "\n" << r.err;
    EXPECT_THAT(r.err, HasSubstr("does not apply to"));
  }
}

// batch lists --gt as a folder of <sequence name>.txt files and reads them
// all before contacting a server: a missing one fails (exit 1) naming it.
TEST_F(CliTest, BatchGtIsAFolderReadBeforeAnyServer) {
  if (std::string(Run({"--version"}).out).find("gRPC commands built") == std::string::npos) {
    GTEST_SKIP() << "this vo_client has no gRPC commands";
  }
  const CliResult help = Run({"batch", "--help"});
  EXPECT_EQ(help.exit_code, 0);
  EXPECT_THAT(help.out, HasSubstr("--gt=DIR"));
  const std::string synth = Synth();
  const std::string gt_dir = dir_ + "/gt";
  fs::create_directories(gt_dir);
  // Port 1 on loopback: nothing listens, so reaching it would fail otherwise.
  const CliResult r = Run({"batch", "--servers=127.0.0.1:1", "--sequences=" + synth,
                           "--output_dir=" + dir_ + "/out", "--gt=" + gt_dir});
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_THAT(r.err, HasSubstr(gt_dir + "/synth.txt"));
  EXPECT_FALSE(fs::exists(dir_ + "/out"));
}

TEST_F(CliTest, MissingRequiredFlagIsUsageError) {
  const CliResult eval = Run({"eval", "--estimate=b"});
  EXPECT_EQ(eval.exit_code, 2);
  EXPECT_THAT(eval.err, HasSubstr("--gt is required"));
  const CliResult run = Run({"run"});
  EXPECT_EQ(run.exit_code, 2);
  EXPECT_THAT(run.err, HasSubstr("--sequence is required"));
}

TEST_F(CliTest, BadFlagValuesAreUsageErrors) {
  for (const std::vector<std::string>& args :
       std::vector<std::vector<std::string>>{{"run", "--sequence=x", "--format=xml"},
                                             {"run", "--sequence=x", "--detector=harris"},
                                             {"run", "--sequence=x", "--camera=rgb"},
                                             {"run", "--sequence=x", "--lengths=10,abc"},
                                             {"run", "--sequence=x", "--num_threads=many"},
                                             {"synth", "--output=x", "--frames=abc"},
                                             {"synth", "--output=x", "--trajectory=loop"},
                                             {"synth", "--output=x", "--frame_rate_hz=0"},
                                             {"synth", "--output=x", "--frame_rate_hz=nan"},
                                             {"synth", "--output=x", "--vehicles=-1"},
                                             {"synth", "--output=x", "--vehicles=5000"},
                                             {"eval", "--gt=a", "--estimate"}}) {
    const CliResult r = Run(args);
    EXPECT_EQ(r.exit_code, 2) << args.back() << "\n" << r.err;
  }
}

TEST_F(CliTest, GrpcCommandsWithoutServiceFail) {
  if (std::string(Run({"--version"}).out).find("gRPC commands built") != std::string::npos) {
    GTEST_SKIP() << "this vo_client has the gRPC commands";
  }
  const CliResult r = Run({"health"});
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.err, HasSubstr("built without the gRPC service"));
}

// GT: 11 poses 1 m apart along z. Estimate: the same path 1.5x too long.
// With segment lengths 2.5 and 4.5 m from frame 0 (the only start: segments
// start every 10 frames), the devkit takes the first frame *beyond* each
// length, frames 3 and 5, where the estimate is 1.5 m and 2.5 m too long;
// errors are divided by the nominal length:
//   t_err = 100 * (1.5 / 2.5 + 2.5 / 4.5) / 2 %, r_err = 0,
//   ATE = sqrt(mean((0.5 i)^2, i = 0..10)) = sqrt(8.75) m,
//   aligned: the best shift leaves 0.5 (i - 5): 0.5 sqrt(10) m,
//   final = 0.5 * 10 = 5 m.
TEST_F(CliTest, EvalHandmadePairGivesExactNumbers) {
  const std::string gt = dir_ + "/gt.txt";
  const std::string estimate = dir_ + "/estimate.txt";
  {
    std::ofstream gt_out(gt);
    std::ofstream est_out(estimate);
    for (int i = 0; i <= 10; ++i) {
      WriteKittiLine(gt_out, i);
      WriteKittiLine(est_out, 1.5 * i);
    }
  }
  const CliResult r =
      Run({"eval", "--gt=" + gt, "--estimate=" + estimate, "--lengths=2.5,4.5", "--json"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const std::string json = LastLine(r.out);
  ASSERT_THAT(json, StartsWith("{\"frames\": 11, \"segments\": 2, "));
  EXPECT_NEAR(JsonDouble(json, "t_err_pct"), 100.0 * (1.5 / 2.5 + 2.5 / 4.5) / 2.0, 1e-9);
  EXPECT_NEAR(JsonDouble(json, "r_err_deg_per_m"), 0.0, 1e-9);
  EXPECT_NEAR(JsonDouble(json, "ate_rmse_m"), std::sqrt(8.75), 1e-9);
  EXPECT_NEAR(JsonDouble(json, "ate_aligned_rmse_m"), 0.5 * std::sqrt(10.0), 1e-9);
  EXPECT_NEAR(JsonDouble(json, "final_err_m"), 5.0, 1e-9);
  // With --json the human summary goes to stderr, so stdout is one line.
  EXPECT_EQ(r.out, json + "\n");
  EXPECT_THAT(r.err, HasSubstr("t_err"));

  // The devkit's default lengths (100..800 m) do not fit in 10 m: null errors.
  const CliResult none = Run({"eval", "--gt=" + gt, "--estimate=" + estimate, "--json"});
  ASSERT_EQ(none.exit_code, 0) << none.err;
  const std::string none_json = LastLine(none.out);
  EXPECT_EQ(JsonValue(none_json, "segments"), "0");
  EXPECT_EQ(JsonValue(none_json, "t_err_pct"), "null");
  EXPECT_EQ(JsonValue(none_json, "r_err_deg_per_m"), "null");
  EXPECT_NEAR(JsonDouble(none_json, "final_err_m"), 5.0, 1e-9);
}

TEST_F(CliTest, EvalMissingFileIsFailureNamingIt) {
  const CliResult r =
      Run({"eval", "--gt=" + dir_ + "/none.txt", "--estimate=" + dir_ + "/none2.txt"});
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.err, HasSubstr("none.txt"));
}

TEST_F(CliTest, SynthThenRunGivesFiveFrames) {
  const std::string synth = Synth();
  ASSERT_TRUE(fs::is_regular_file(synth + "/poses.txt"));
  const std::string poses = dir_ + "/out/poses.txt";
  const std::string stats = dir_ + "/out/stats.csv";
  const std::string plot = dir_ + "/out/plot.png";
  const CliResult r = Run({"run", "--sequence=" + synth, "--output=" + poses, "--format=tum",
                           "--stats=" + stats, "--plot=" + plot, "--lengths=1", "--json"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const std::string json = LastLine(r.out);
  EXPECT_THAT(json, StartsWith("{\"frames\": 5, \"lost_frames\": "));
  EXPECT_TRUE(JsonValue(json, "segments").has_value()) << json;  // poses.txt was found.
  EXPECT_TRUE(JsonValue(json, "fps").has_value());
  const std::string trajectory = ReadAll(poses);
  EXPECT_EQ(std::count(trajectory.begin(), trajectory.end(), '\n'), 5);
  EXPECT_EQ(std::count(trajectory.begin(), trajectory.end(), ' '),
            5 * 7);  // TUM: 8 fields.
  const std::string csv = ReadAll(stats);
  EXPECT_EQ(std::count(csv.begin(), csv.end(), '\n'), 6);
  EXPECT_TRUE(fs::is_regular_file(plot));
}

TEST_F(CliTest, SynthFrameRateSetsTheTimestamps) {
  const std::string seq = dir_ + "/synth30";
  const CliResult r =
      Run({"synth", "--frames=4", "--output=" + seq, "--seed=3", "--frame_rate_hz=30"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(ReadAll(seq + "/times.txt"),
            "0.000000e+00\n3.333333e-02\n6.666667e-02\n1.000000e-01\n");
}

TEST_F(CliTest, RunWithoutJsonPrintsSummaryOnStdout) {
  const std::string synth = Synth();
  ASSERT_TRUE(fs::is_regular_file(synth + "/times.txt"));
  const CliResult r = Run({"run", "--sequence=" + synth, "--num_threads=1"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("frames             5 ("));
  EXPECT_THAT(r.out, ::testing::Not(HasSubstr("{")));
}

TEST_F(CliTest, RunMissingSequenceIsFailureNamingThePath) {
  const CliResult r = Run({"run", "--sequence=/nonexistent"});
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.err, HasSubstr("/nonexistent"));
}

// Decision: a frame that cannot be decoded stops the run (exit 1) with a
// message naming the frame and the file; no outputs are written.
TEST_F(CliTest, RunCorruptPngIsFailureNamingTheFile) {
  const std::string synth = Synth();
  ASSERT_TRUE(fs::is_regular_file(synth + "/times.txt"));
  const std::string seq = dir_ + "/seq";
  fs::copy(synth, seq, fs::copy_options::recursive);
  const std::string corrupt = seq + "/image_0/000002.png";
  std::ofstream(corrupt, std::ios::binary | std::ios::trunc) << "\x89PNG\r\n broken";
  const std::string poses = dir_ + "/poses.txt";
  const CliResult r = Run({"run", "--sequence=" + seq, "--output=" + poses, "--json"});
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.err, HasSubstr(corrupt));
  EXPECT_THAT(r.err, HasSubstr("frame 2"));
  EXPECT_EQ(r.out, "");
  EXPECT_FALSE(fs::exists(poses));
}

TEST_F(CliTest, RunConfigWithUnknownKeyIsFailureNamingIt) {
  const std::string config = dir_ + "/options.yaml";
  std::ofstream(config) << "features: {detector: fast, max_features: 5}\n";
  const CliResult r = Run({"run", "--sequence=" + dir_, "--config=" + config});
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.err, HasSubstr("features.max_features"));
}

TEST_F(CliTest, PrintConfigAppliesFlagsAndReadsBack) {
  const std::string config = dir_ + "/options.yaml";
  std::ofstream(config) << "depth: sgbm\nnum_threads: 1\n";
  const CliResult r =
      Run({"run", "--print_config", "--config=" + config, "--detector=orb", "--num_threads=2"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_THAT(r.out, StartsWith("%YAML:1.0\n"));
  EXPECT_THAT(r.out, HasSubstr("  detector: orb\n"));
  EXPECT_THAT(r.out, HasSubstr("\ndepth: sgbm\n"));
  EXPECT_THAT(r.out, HasSubstr("\nnum_threads: 2\n"));
}

TEST_F(CliTest, PlotWritesPng) {
  const std::string estimate = dir_ + "/estimate.txt";
  {
    std::ofstream out(estimate);
    for (int i = 0; i < 5; ++i) WriteKittiLine(out, i);
  }
  const std::string png = dir_ + "/plots/p.png";
  const CliResult r =
      Run({"plot", "--estimate=" + estimate, "--gt=" + estimate, "--output=" + png});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_GT(fs::file_size(png), 1000u);
  EXPECT_THAT(r.out, HasSubstr(png));
}

}  // namespace
}  // namespace vo::client
