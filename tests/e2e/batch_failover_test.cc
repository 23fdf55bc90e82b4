// vo_client batch over three real vo_server processes, one of which is
// killed mid-sequence: every sequence still ends exactly once, on a live
// server, with the poses of its in-process run byte for byte.

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <signal.h>

#include <filesystem>
#include <map>
#include <memory>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "absl/time/clock.h"
#include "process_util.h"
#include "test_support.h"

namespace vo::e2e {
namespace {

constexpr int kSequences = 6;
constexpr int kFrames = 16;

// The object of sequence `name` in the batch's --json line.
std::string SequenceJson(const std::string& json, const std::string& name) {
  const std::string needle = absl::StrCat("{\"name\": \"", name, "\"");
  const size_t start = json.find(needle);
  if (start == std::string::npos) return "";
  return json.substr(start, json.find('}', start) - start + 1);
}

// The batch-wide fields of the --json line (after the sequences list).
std::string TotalsJson(const std::string& json) {
  const size_t end = json.rfind("], ");
  return end == std::string::npos ? "" : json.substr(end);
}

// Frames processed by the busiest session of a server (0 if none or down).
int FramesProcessedOn(const std::string& address, const std::string& dir) {
  const CommandResult sessions = RunCommand(
      {VO_CLIENT_BINARY, "sessions", "--server=" + address, "--json", "--rpc_timeout_s=2"}, dir,
      "poll_sessions", absl::Seconds(10));
  if (sessions.exit_code != 0) return 0;
  int most = 0;
  for (absl::string_view line : absl::StrSplit(sessions.out, '\n', absl::SkipEmpty())) {
    std::optional<double> frames = JsonNumberField(std::string(line), "frames_processed");
    if (frames.has_value()) most = std::max(most, static_cast<int>(*frames));
  }
  return most;
}

TEST(BatchFailover, AllSequencesCompleteIdenticallyWhenAServerDiesMidRun) {
  const std::string dir = vo::testing::MakeTempDir("e2e_batch");
  const std::string root = dir + "/sequences";
  const std::string out = dir + "/poses";
  std::filesystem::create_directories(dir + "/reference");

  // Six different sequences, windows of one synthetic drive (rendering is
  // the slow part), and their in-process poses.
  const std::string drive = dir + "/drive";
  const CommandResult synth =
      RunCommand({VO_CLIENT_BINARY, "synth", "--output=" + drive,
                  absl::StrCat("--frames=", kFrames + 3 * (kSequences - 1)), "--seed=11"},
                 dir, "synth");
  ASSERT_EQ(synth.exit_code, 0) << synth.err;
  std::vector<std::string> names;
  std::map<std::string, std::string> reference;
  for (int i = 0; i < kSequences; ++i) {
    const std::string name = absl::StrCat("window_", i);
    const std::string sequence = absl::StrCat(root, "/", name);
    MakeSubsequence(drive, 3 * i, kFrames, sequence);
    const std::string output = absl::StrCat(dir, "/reference/", name, ".txt");
    const CommandResult run = RunCommand(
        {VO_CLIENT_BINARY, "run", "--sequence=" + sequence, "--output=" + output, "--json"}, dir,
        "run_" + name);
    ASSERT_EQ(run.exit_code, 0) << run.err;
    ASSERT_EQ(JsonNumberField(LastLine(run.out), "frames"), kFrames);
    names.push_back(name);
    reference[name] = ReadWholeFile(output);
  }

  std::vector<std::unique_ptr<ServerProcess>> servers;
  std::vector<std::string> addresses;
  for (int s = 0; s < 3; ++s) {
    servers.push_back(std::make_unique<ServerProcess>(
        dir, std::vector<std::string>{"--workers=1", "--engine_threads=1"},
        absl::StrCat("server", s)));
    ASSERT_GT(servers.back()->port(), 0);
    addresses.push_back(servers.back()->address());
  }

  // Paced at 6 Hz so a sequence lasts ~2.7 s and the kill lands mid-sequence.
  ChildProcess batch({VO_CLIENT_BINARY, "batch", "--servers=" + absl::StrJoin(addresses, ","),
                      "--root=" + root, "--output_dir=" + out, "--write_stats", "--parallel=3",
                      "--rate_hz=6", "--max_reconnects=1", "--json"},
                     dir + "/batch.stdout", dir + "/batch.stderr");

  // Kill server 1 once it has processed a few frames of its sequence.
  const std::string victim = addresses[1];
  const bool busy = PollUntil(
      [&] {
        if (batch.WaitFor(absl::ZeroDuration()).has_value()) return true;  // ended early
        return FramesProcessedOn(victim, dir) >= 2;
      },
      absl::Seconds(120));
  ASSERT_TRUE(busy);
  ASSERT_FALSE(batch.WaitFor(absl::ZeroDuration()).has_value()) << "batch ended before the kill:\n"
                                                                << batch.Stderr();
  servers[1]->process().Signal(SIGKILL);
  ASSERT_TRUE(servers[1]->process().WaitFor(absl::Seconds(10)).has_value());

  const std::optional<int> code = batch.WaitFor(absl::Seconds(300));
  ASSERT_TRUE(code.has_value()) << "batch did not finish";
  ASSERT_EQ(*code, 0) << batch.Stderr();
  const std::string json = LastLine(batch.Stdout());
  const std::string totals = TotalsJson(json);
  EXPECT_EQ(JsonNumberField(totals, "num_sequences"), kSequences) << json;
  EXPECT_EQ(JsonNumberField(totals, "failed"), 0) << json;
  EXPECT_EQ(JsonNumberField(totals, "frames"), kSequences * kFrames) << json;
  EXPECT_GE(JsonNumberField(totals, "retries").value_or(0), 1) << json;

  int retried = 0;
  std::set<std::string> servers_used;
  for (const std::string& name : names) {
    SCOPED_TRACE(name);
    const std::string item = SequenceJson(json, name);
    ASSERT_FALSE(item.empty()) << json;
    EXPECT_EQ(JsonStringField(item, "status"), "ok");
    EXPECT_EQ(JsonNumberField(item, "frames"), kFrames);
    EXPECT_GT(JsonNumberField(item, "fps").value_or(0), 0.0);
    // Scored against the synthetic ground truth, like run.
    EXPECT_TRUE(JsonNumberField(item, "ate_rmse_m").has_value()) << item;
    const std::string server = JsonStringField(item, "server");
    EXPECT_NE(server, victim) << "finished on the killed server";
    servers_used.insert(server);
    if (JsonNumberField(item, "retries").value_or(0) > 0) ++retried;
    // Complete and not duplicated: the in-process poses, byte for byte.
    const std::string poses = ReadWholeFile(absl::StrCat(out, "/", name, ".txt"));
    EXPECT_EQ(std::count(poses.begin(), poses.end(), '\n'), kFrames);
    EXPECT_EQ(poses, reference[name]) << "batch and run poses differ";
    // The stats of the attempt that finished: a header and each frame once,
    // in order, also for the sequence that was moved.
    const std::vector<std::string> rows = absl::StrSplit(
        ReadWholeFile(absl::StrCat(out, "/", name, ".csv")), '\n', absl::SkipEmpty());
    ASSERT_EQ(rows.size(), kFrames + 1u);
    EXPECT_EQ(rows[0].substr(0, 19), "frame,timestamp_ns,");
    for (int f = 0; f < kFrames; ++f) {
      EXPECT_EQ(rows[f + 1].substr(0, rows[f + 1].find(',')), std::to_string(f));
    }
  }
  EXPECT_GE(retried, 1) << "the killed server's sequence was not resubmitted";
  EXPECT_EQ(servers_used.size(), 2u);
  // No partial files left behind.
  for (const auto& entry : std::filesystem::directory_iterator(out)) {
    EXPECT_TRUE(entry.path().extension() == ".txt" || entry.path().extension() == ".csv")
        << entry.path();
    EXPECT_NE(entry.path().filename().string()[0], '.') << entry.path();
  }
  // The survivors closed every session they were given.
  for (int s : {0, 2}) {
    const CommandResult sessions =
        RunCommand({VO_CLIENT_BINARY, "sessions", "--server=" + addresses[s], "--json"}, dir,
                   absl::StrCat("sessions", s));
    ASSERT_EQ(sessions.exit_code, 0) << sessions.err;
    EXPECT_EQ(JsonNumberField(LastLine(sessions.out), "sessions"), 0);
  }
}

TEST(BatchFailover, ReportsAFailedSequenceAndExitsNonZeroWhenNoServerIsUp) {
  const std::string dir = vo::testing::MakeTempDir("e2e_batch");
  const std::string sequence = dir + "/sequences/synth";
  const CommandResult synth =
      RunCommand({VO_CLIENT_BINARY, "synth", "--output=" + sequence, "--frames=3"}, dir, "synth");
  ASSERT_EQ(synth.exit_code, 0) << synth.err;
  // Port 1 on loopback: nothing listens there.
  const CommandResult batch =
      RunCommand({VO_CLIENT_BINARY, "batch", "--servers=127.0.0.1:1", "--sequences=" + sequence,
                  "--output_dir=" + dir + "/poses", "--server_wait_s=1", "--json"},
                 dir, "batch", absl::Seconds(120));
  EXPECT_EQ(batch.exit_code, 1) << batch.err;
  const std::string json = LastLine(batch.out);
  EXPECT_EQ(JsonNumberField(TotalsJson(json), "failed"), 1) << json;
  EXPECT_EQ(JsonStringField(SequenceJson(json, "synth"), "status"), "failed");
  EXPECT_FALSE(std::filesystem::exists(dir + "/poses/synth.txt"));
}

// --gt=DIR scores each sequence against DIR/<name>.txt, as run scores it
// against the same file given as --gt: the sequence folder here has no
// poses.txt of its own.
TEST(BatchFailover, GtFolderScoresEachSequenceAgainstItsOwnFile) {
  const std::string dir = vo::testing::MakeTempDir("e2e_batch");
  const std::string drive = dir + "/drive";
  const CommandResult synth = RunCommand(
      {VO_CLIENT_BINARY, "synth", "--output=" + drive, "--frames=6", "--seed=5"}, dir, "synth");
  ASSERT_EQ(synth.exit_code, 0) << synth.err;
  const std::string sequence = dir + "/sequences/clip";
  MakeSubsequence(drive, 0, 6, sequence);
  std::filesystem::create_directories(dir + "/gt");
  std::filesystem::rename(sequence + "/poses.txt", dir + "/gt/clip.txt");

  const CommandResult run = RunCommand({VO_CLIENT_BINARY, "run", "--sequence=" + sequence,
                                        "--gt=" + dir + "/gt/clip.txt", "--lengths=1,2", "--json"},
                                       dir, "run");
  ASSERT_EQ(run.exit_code, 0) << run.err;
  ServerProcess server(dir, {"--workers=1", "--engine_threads=1"});
  ASSERT_GT(server.port(), 0);
  const CommandResult batch = RunCommand(
      {VO_CLIENT_BINARY, "batch", "--servers=" + server.address(), "--sequences=" + sequence,
       "--output_dir=" + dir + "/poses", "--gt=" + dir + "/gt", "--lengths=1,2", "--json"},
      dir, "batch", absl::Seconds(120));
  ASSERT_EQ(batch.exit_code, 0) << batch.err;
  const std::string item = SequenceJson(LastLine(batch.out), "clip");
  const std::optional<double> ate = JsonNumberField(item, "ate_rmse_m");
  ASSERT_TRUE(ate.has_value()) << item;
  EXPECT_EQ(*ate, JsonNumberField(LastLine(run.out), "ate_rmse_m")) << item;
}

}  // namespace
}  // namespace vo::e2e
