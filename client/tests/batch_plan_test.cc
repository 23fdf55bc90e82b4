#include "vo/client/batch_plan.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "test_support.h"

namespace vo::client {
namespace {

namespace fs = std::filesystem;

void MakeSequenceDir(const fs::path& dir) {
  fs::create_directories(dir);
  std::ofstream(dir / "times.txt") << "0.0\n0.1\n";
}

TEST(FindBatchSequences, RootListsSubfoldersWithTimesByName) {
  const fs::path root = vo::testing::MakeTempDir("batch_plan");
  MakeSequenceDir(root / "seq_b");
  MakeSequenceDir(root / "seq_a");
  fs::create_directories(root / "not_a_sequence");
  std::ofstream(root / "stray.txt") << "x";
  absl::StatusOr<std::vector<BatchSequence>> sequences = FindBatchSequences({}, root.string());
  ASSERT_TRUE(sequences.ok()) << sequences.status();
  ASSERT_EQ(sequences->size(), 2u);
  EXPECT_EQ((*sequences)[0].name, "seq_a");
  EXPECT_EQ((*sequences)[1].name, "seq_b");
  EXPECT_EQ((*sequences)[1].dir, (root / "seq_b").string());
}

TEST(FindBatchSequences, ListKeepsOrderAndNamesByFolder) {
  const fs::path root = vo::testing::MakeTempDir("batch_plan");
  MakeSequenceDir(root / "x" / "05");
  MakeSequenceDir(root / "y" / "00");
  absl::StatusOr<std::vector<BatchSequence>> sequences =
      FindBatchSequences({(root / "x" / "05").string() + "/", (root / "y" / "00").string()}, "");
  ASSERT_TRUE(sequences.ok()) << sequences.status();
  ASSERT_EQ(sequences->size(), 2u);
  EXPECT_EQ((*sequences)[0].name, "05");
  EXPECT_EQ((*sequences)[1].name, "00");
}

TEST(FindBatchSequences, CollidingNamesAreInvalid) {
  const fs::path root = vo::testing::MakeTempDir("batch_plan");
  MakeSequenceDir(root / "a" / "00");
  MakeSequenceDir(root / "b" / "00");
  absl::StatusOr<std::vector<BatchSequence>> sequences =
      FindBatchSequences({(root / "a" / "00").string(), (root / "b" / "00").string()}, "");
  EXPECT_EQ(sequences.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(sequences.status().message()), ::testing::HasSubstr("collide"));
}

TEST(FindBatchSequences, MissingInputsAreNotFound) {
  const fs::path root = vo::testing::MakeTempDir("batch_plan");
  EXPECT_EQ(FindBatchSequences({(root / "nope").string()}, "").status().code(),
            absl::StatusCode::kNotFound);
  EXPECT_EQ(FindBatchSequences({}, (root / "nope").string()).status().code(),
            absl::StatusCode::kNotFound);
  EXPECT_EQ(FindBatchSequences({}, root.string()).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(FindBatchSequences({}, "").status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(FindBatchSequences({root.string()}, root.string()).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(BatchOutputPath, IsTheFolderNameWithTxt) {
  EXPECT_EQ(BatchOutputPath("/out", "00"), "/out/00.txt");
}

std::vector<BatchSequenceReport> TwoReports() {
  BatchSequenceReport ok;
  ok.name = "00";
  ok.output = "/out/00.txt";
  ok.frames = 30;
  ok.fps = 12.5;
  ok.server = "127.0.0.1:5001";
  ok.retries = 1;
  EvaluationResult score;
  score.num_segments = 0;
  score.ate_rmse_m = 0.25;
  ok.evaluation = score;
  BatchSequenceReport failed;
  failed.name = "01";
  failed.status = absl::UnavailableError("gave up");
  failed.server = "127.0.0.1:5002";
  failed.retries = 2;
  return {ok, failed};
}

TEST(SumBatch, CountsFinishedFramesOnly) {
  const BatchTotals totals = SumBatch(TwoReports(), 2.0);
  EXPECT_EQ(totals.sequences, 2);
  EXPECT_EQ(totals.failed, 1);
  EXPECT_EQ(totals.frames, 30);
  EXPECT_EQ(totals.retries, 3);
  EXPECT_DOUBLE_EQ(totals.fps, 15.0);
}

TEST(BatchJson, ListsEverySequenceWithTheDocumentedKeys) {
  const std::vector<BatchSequenceReport> reports = TwoReports();
  const std::string json = BatchJson(reports, SumBatch(reports, 2.0));
  EXPECT_EQ(json,
            "{\"sequences\": [{\"name\": \"00\", \"frames\": 30, \"fps\": "
            "12.5, \"server\": "
            "\"127.0.0.1:5001\", \"retries\": 1, \"lost_frames\": 0, "
            "\"wall_time_s\": 0, "
            "\"status\": \"ok\", \"output\": \"/out/00.txt\", \"segments\": 0, "
            "\"t_err_pct\": "
            "null, \"r_err_deg_per_m\": null, \"ate_rmse_m\": 0.25, "
            "\"ate_aligned_rmse_m\": 0, "
            "\"final_err_m\": 0}, {\"name\": \"01\", \"frames\": 0, \"fps\": "
            "0, \"server\": "
            "\"127.0.0.1:5002\", \"retries\": 2, \"lost_frames\": 0, "
            "\"wall_time_s\": 0, "
            "\"status\": \"failed\", \"error\": \"UNAVAILABLE: gave up\"}], "
            "\"num_sequences\": 2, "
            "\"failed\": 1, \"frames\": 30, \"retries\": 3, \"fps\": 15, "
            "\"wall_time_s\": 2}");
}

TEST(FormatBatchTable, HasARowPerSequenceAndATotal) {
  const std::vector<BatchSequenceReport> reports = TwoReports();
  const std::string table = FormatBatchTable(reports, SumBatch(reports, 2.0));
  EXPECT_THAT(table, ::testing::HasSubstr("sequence"));
  EXPECT_THAT(table, ::testing::HasSubstr("127.0.0.1:5001"));
  EXPECT_THAT(table, ::testing::HasSubstr("FAILED: UNAVAILABLE: gave up"));
  EXPECT_THAT(table, ::testing::HasSubstr("2 sequences, 1 failed, 30 frames, 3 retries"));
  EXPECT_EQ(std::count(table.begin(), table.end(), '\n'), 4);
}

}  // namespace
}  // namespace vo::client
