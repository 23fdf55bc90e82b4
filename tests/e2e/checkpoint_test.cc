// vo_server killed with SIGKILL in the middle of a stream: without
// checkpoints the client says so and keeps the frames it has; with
// --checkpoint_dir a restarted server continues the session and the client's
// trajectory is byte for byte the one of an unbroken in-process run.
#include <gtest/gtest.h>
#include <signal.h>

#include <algorithm>
#include <string>

#include "process_util.h"
#include "test_support.h"

namespace vo::e2e {
namespace {

constexpr int kFrames = 30;

// Frames the server's only session has processed (0 when it has none).
int FramesProcessed(const std::string& address, const std::string& dir) {
  const CommandResult r =
      RunCommand({VO_CLIENT_BINARY, "sessions", "--server=" + address, "--json"}, dir, "sessions",
                 absl::Seconds(10));
  return static_cast<int>(JsonNumberField(r.out, "frames_processed").value_or(0));
}

class CheckpointTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = vo::testing::MakeTempDir("e2e");
    sequence_ = dir_ + "/seq";
    MakeSubsequence(vo::testing::RepoDataDir("kitti00_sample"), 0, kFrames, sequence_);
  }
  // A 10 Hz stream, so the kill lands mid-stream whatever the machine's speed.
  std::unique_ptr<ChildProcess> StartStream(const std::string& address, const std::string& output) {
    return std::make_unique<ChildProcess>(
        std::vector<std::string>{VO_CLIENT_BINARY, "stream", "--server=" + address,
                                 "--sequence=" + sequence_, "--rate_hz=10", "--output=" + output,
                                 "--json"},
        dir_ + "/stream.stdout", dir_ + "/stream.stderr");
  }
  std::string dir_, sequence_;
};

TEST_F(CheckpointTest, RestartedServerContinuesTheSessionWithIdenticalPoses) {
  const CommandResult run = RunCommand(
      {VO_CLIENT_BINARY, "run", "--sequence=" + sequence_, "--output=" + dir_ + "/run.txt"}, dir_,
      "run");
  ASSERT_EQ(run.exit_code, 0) << run.err;

  const std::string checkpoints = dir_ + "/checkpoints";
  // One --replica_id for the server and its restart: the restart owns the
  // session's lease and continues it at once, without waiting it out.
  auto server = std::make_unique<ServerProcess>(
      dir_, std::vector<std::string>{"--checkpoint_dir=" + checkpoints, "--replica_id=server"},
      "server1");
  ASSERT_GT(server->port(), 0);
  const int port = server->port();
  const std::string address = server->address();

  auto stream = StartStream(address, dir_ + "/stream.txt");
  ASSERT_TRUE(PollUntil([&] { return FramesProcessed(address, dir_) >= 8; }, absl::Seconds(60)))
      << "the stream never got going";
  server->process().Signal(SIGKILL);
  ASSERT_EQ(server->process().WaitFor(absl::Seconds(10)), 128 + SIGKILL);

  // Same port, same folder: the client's reconnects find the session again.
  auto restarted = std::make_unique<ServerProcess>(
      dir_,
      std::vector<std::string>{"--checkpoint_dir=" + checkpoints, "--replica_id=server",
                               "--listen=127.0.0.1:" + std::to_string(port)},
      "server2");
  ASSERT_EQ(restarted->port(), port) << restarted->Log();
  EXPECT_NE(restarted->Log().find("1 session(s) continued"), std::string::npos) << restarted->Log();

  const std::optional<int> code = stream->WaitFor(absl::Seconds(120));
  ASSERT_TRUE(code.has_value()) << "stream did not finish";
  ASSERT_EQ(*code, 0) << stream->Stderr();
  const std::string json = LastLine(stream->Stdout());
  EXPECT_EQ(JsonNumberField(json, "frames"), kFrames) << json;
  EXPECT_GE(JsonNumberField(json, "reconnects").value_or(0), 1) << json;
  const std::string expected = ReadWholeFile(dir_ + "/run.txt");
  EXPECT_EQ(std::count(expected.begin(), expected.end(), '\n'), kFrames);
  EXPECT_EQ(ReadWholeFile(dir_ + "/stream.txt"), expected);

  // The stream closed its session: nothing is left to continue.
  EXPECT_EQ(FramesProcessed(restarted->address(), dir_), 0);
  restarted.reset();
  auto third = std::make_unique<ServerProcess>(
      dir_, std::vector<std::string>{"--checkpoint_dir=" + checkpoints}, "server3");
  EXPECT_NE(third->Log().find("0 session(s) continued"), std::string::npos) << third->Log();
}

TEST_F(CheckpointTest, WithoutCheckpointsTheClientReportsTheLossAndKeepsItsFrames) {
  auto server = std::make_unique<ServerProcess>(dir_, std::vector<std::string>{});
  ASSERT_GT(server->port(), 0);
  const std::string address = server->address();
  const std::string output = dir_ + "/partial.txt";
  auto stream = StartStream(address, output);
  ASSERT_TRUE(PollUntil([&] { return FramesProcessed(address, dir_) >= 8; }, absl::Seconds(60)));
  server->process().Signal(SIGKILL);
  ASSERT_EQ(server->process().WaitFor(absl::Seconds(10)), 128 + SIGKILL);

  const std::optional<int> code = stream->WaitFor(absl::Seconds(120));
  ASSERT_TRUE(code.has_value()) << "stream did not give up";
  EXPECT_NE(*code, 0);
  EXPECT_NE(stream->Stderr().find("UNAVAILABLE"), std::string::npos) << stream->Stderr();
  const std::string poses = ReadWholeFile(output);
  const auto lines = std::count(poses.begin(), poses.end(), '\n');
  EXPECT_GE(lines, 8) << "the frames answered before the kill are lost";
  EXPECT_LT(lines, kFrames);
}

}  // namespace
}  // namespace vo::e2e
