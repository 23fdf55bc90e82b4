// Eight concurrent streams with different sequences through one vo_server:
// each gives exactly the poses of its own solo in-process run.

#include <gtest/gtest.h>

#include <memory>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "process_util.h"
#include "test_support.h"

namespace vo::e2e {
namespace {

constexpr int kFrames = 12;

TEST(ConcurrentSessions, EightStreamsEachMatchTheirSoloRun) {
  const std::string dir = vo::testing::MakeTempDir("e2e");
  // Eight different sequences: windows of the real clips, plus synthetic
  // scenes when the shared clips are absent.
  std::vector<std::string> sequences;
  const std::string sample = vo::testing::RepoDataDir("kitti00_sample");
  const std::optional<std::string> seq00 = vo::testing::SharedDataDir("kitti_seq00_0000-0099");
  const std::optional<std::string> seq05 = vo::testing::SharedDataDir("kitti_seq05_0100-0159");
  auto add_window = [&](const std::string& source, int first) {
    const std::string out = absl::StrCat(dir, "/seq", sequences.size());
    MakeSubsequence(source, first, kFrames, out);
    sequences.push_back(out);
  };
  add_window(sample, 0);
  add_window(sample, 15);
  if (seq00.has_value() && seq05.has_value()) {
    add_window(*seq00, 40);
    add_window(*seq00, 80);
    add_window(*seq05, 0);
    add_window(*seq05, 30);
  } else {
    add_window(sample, 5);
    add_window(sample, 10);
  }
  for (int seed = 1; sequences.size() < 8; ++seed) {
    const std::string out = absl::StrCat(dir, "/synth", seed);
    const CommandResult synth =
        RunCommand({VO_CLIENT_BINARY, "synth", "--output=" + out,
                    absl::StrCat("--frames=", kFrames), absl::StrCat("--seed=", seed)},
                   dir, absl::StrCat("synth", seed));
    ASSERT_EQ(synth.exit_code, 0) << synth.err;
    sequences.push_back(out);
  }
  ASSERT_EQ(sequences.size(), 8u);

  std::vector<std::string> solo(sequences.size());
  for (size_t i = 0; i < sequences.size(); ++i) {
    const std::string output = absl::StrCat(dir, "/run", i, ".txt");
    const CommandResult run = RunCommand(
        {VO_CLIENT_BINARY, "run", "--sequence=" + sequences[i], "--output=" + output, "--json"},
        dir, absl::StrCat("run", i));
    ASSERT_EQ(run.exit_code, 0) << run.err;
    EXPECT_EQ(JsonNumberField(LastLine(run.out), "frames"), kFrames);
    solo[i] = ReadWholeFile(output);
  }

  ServerProcess server(dir, {"--workers=2", "--engine_threads=1", "--max_sessions=8"});
  ASSERT_GT(server.port(), 0);
  std::vector<std::unique_ptr<ChildProcess>> streams;
  for (size_t i = 0; i < sequences.size(); ++i) {
    streams.push_back(std::make_unique<ChildProcess>(
        std::vector<std::string>{VO_CLIENT_BINARY, "stream", "--server=" + server.address(),
                                 "--sequence=" + sequences[i],
                                 absl::StrCat("--output=", dir, "/stream", i, ".txt"),
                                 absl::StrCat("--label=concurrent-", i), "--json"},
        absl::StrCat(dir, "/stream", i, ".stdout"), absl::StrCat(dir, "/stream", i, ".stderr")));
  }
  for (size_t i = 0; i < streams.size(); ++i) {
    SCOPED_TRACE(sequences[i]);
    const std::optional<int> code = streams[i]->WaitFor(absl::Seconds(300));
    ASSERT_TRUE(code.has_value());
    EXPECT_EQ(*code, 0) << streams[i]->Stderr();
    const std::string json = LastLine(streams[i]->Stdout());
    EXPECT_EQ(JsonNumberField(json, "frames"), kFrames) << json;
    EXPECT_EQ(JsonNumberField(json, "reconnects"), 0) << json;
    const std::string poses = ReadWholeFile(absl::StrCat(dir, "/stream", i, ".txt"));
    EXPECT_EQ(std::count(poses.begin(), poses.end(), '\n'), kFrames);
    EXPECT_EQ(poses, solo[i]) << "stream " << i << " differs from its solo run";
  }
  // Different sequences gave different trajectories (the comparison above
  // is not trivially true).
  EXPECT_NE(solo[0], solo[1]);
  EXPECT_NE(solo[6], solo[7]);
}

}  // namespace
}  // namespace vo::e2e
