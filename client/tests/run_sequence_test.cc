#include "vo/client/run_sequence.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>

#include "test_support.h"

namespace vo::client {
namespace {

using ::testing::HasSubstr;
namespace fs = std::filesystem;

int CountLines(const std::string& path) {
  std::ifstream in(path);
  return static_cast<int>(
      std::count(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>(), '\n'));
}

RunSequenceOptions SampleOptions() {
  RunSequenceOptions options;
  options.input.dir = vo::testing::RepoDataDir("kitti00_sample");
  options.evaluation.segment_lengths_m = {5, 10, 15, 20};
  return options;
}

// The whole loop on the bundled KITTI excerpt: every frame tracked, the score
// computed against its poses.txt, one stats row per frame. The accuracy bounds
// are loose on purpose (the engine's own tests hold the tight ones): they fail
// when the loop feeds the engine wrong frames or scores the wrong poses. On
// short segments this clip's ground truth alone costs about 7 % t_err and
// 1.2 m of final error: its frames 1-14 move a constant 0.86 m per frame
// while the car is in fact accelerating (see issue 2).
TEST(RunSequence, TracksAndScoresTheBundledSample) {
  const std::string dir = vo::testing::MakeTempDir("run_sequence");
  RunSequenceOptions options = SampleOptions();
  options.stats_csv_path = dir + "/nested/stats.csv";
  int callbacks = 0;
  options.on_frame = [&callbacks](const FrameProgress& progress) {
    EXPECT_EQ(progress.index, callbacks);
    EXPECT_EQ(progress.num_frames, 30);
    ASSERT_NE(progress.result, nullptr);
    ++callbacks;
  };
  absl::StatusOr<RunReport> report = RunSequence(options);
  ASSERT_TRUE(report.ok()) << report.status();
  EXPECT_EQ(callbacks, 30);
  EXPECT_EQ(report->num_frames, 30);
  EXPECT_EQ(report->trajectory.size(), 30u);
  EXPECT_LE(report->num_lost_frames, 3);
  EXPECT_GT(report->median_track_ms, 0.0);
  EXPECT_GT(report->median_decode_ms, 0.0);
  EXPECT_GT(report->fps, 0.0);
  ASSERT_TRUE(report->ground_truth.has_value());
  ASSERT_TRUE(report->evaluation.has_value());
  EXPECT_EQ(report->evaluation->num_frames, 30);
  EXPECT_GT(report->evaluation->num_segments, 0);
  ASSERT_TRUE(report->evaluation->t_err_pct.has_value());
  EXPECT_LT(*report->evaluation->t_err_pct, 15.0);
  // About 25.6 m driven: a final error of several metres means broken scale.
  EXPECT_LT(report->evaluation->final_err_m, 3.0);
  EXPECT_NEAR(report->trajectory[1].timestamp_s, 0.1037359, 1e-9);
  EXPECT_EQ(CountLines(options.stats_csv_path), 31);  // header + 30 rows.
}

TEST(RunSequence, DefaultLengthsGiveNoSegmentsOnAShortClip) {
  RunSequenceOptions options = SampleOptions();
  options.evaluation = EvaluationOptions();
  absl::StatusOr<RunReport> report = RunSequence(options);
  ASSERT_TRUE(report.ok()) << report.status();
  ASSERT_TRUE(report->evaluation.has_value());
  EXPECT_EQ(report->evaluation->num_segments, 0);
  EXPECT_FALSE(report->evaluation->t_err_pct.has_value());
}

TEST(RunSequence, ShortGroundTruthFailsBeforeTheRun) {
  const std::string dir = vo::testing::MakeTempDir("run_sequence");
  const std::string gt = dir + "/gt.txt";
  std::ofstream(gt) << "1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 1 1\n";
  RunSequenceOptions options = SampleOptions();
  options.ground_truth_path = gt;
  int callbacks = 0;
  options.on_frame = [&callbacks](const FrameProgress&) { ++callbacks; };
  absl::StatusOr<RunReport> report = RunSequence(options);
  ASSERT_FALSE(report.ok());
  EXPECT_EQ(report.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(report.status().message(), HasSubstr("gt.txt' has 2 poses"));
  EXPECT_EQ(callbacks, 0);
}

TEST(RunSequence, CorruptImageStopsTheRunNamingFrameAndFile) {
  const std::string dir = vo::testing::MakeTempDir("run_sequence") + "/seq";
  fs::copy(vo::testing::RepoDataDir("kitti00_sample"), dir, fs::copy_options::recursive);
  const std::string corrupt = dir + "/image_1/000004.png";
  std::ofstream(corrupt, std::ios::binary | std::ios::trunc) << "\x89PNG garbage";
  RunSequenceOptions options = SampleOptions();
  options.input.dir = dir;
  int callbacks = 0;
  options.on_frame = [&callbacks](const FrameProgress&) { ++callbacks; };
  absl::StatusOr<RunReport> report = RunSequence(options);
  ASSERT_FALSE(report.ok());
  EXPECT_EQ(report.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(report.status().message(), HasSubstr("frame 4"));
  EXPECT_THAT(report.status().message(), HasSubstr(corrupt));
  EXPECT_EQ(callbacks, 4);
}

// A clip cut from a sequence keeps the sequence's frame in its poses: the
// estimate starts at the first of them, so the unaligned ATE and the final
// error are those of a re-based clip, and the first pose is the ground truth's.
TEST(RunSequence, EstimateStartsAtTheGroundTruthsFirstPose) {
  RunSequenceOptions options = SampleOptions();
  absl::StatusOr<RunReport> rebased = RunSequence(options);
  ASSERT_TRUE(rebased.ok()) << rebased.status();
  ASSERT_TRUE(rebased->evaluation.has_value());

  // The sample's poses as seen from 30 deg of yaw and 100 m away.
  const Rigid3d world_from_clip(
      Eigen::Quaterniond(Eigen::AngleAxisd(30.0 * M_PI / 180.0, Eigen::Vector3d::UnitY())),
      Eigen::Vector3d(5.0, -1.0, 100.0));
  absl::StatusOr<Trajectory> gt =
      ReadTrajectory(vo::testing::RepoDataDir("kitti00_sample") + "/poses.txt");
  ASSERT_TRUE(gt.ok()) << gt.status();
  for (StampedPose& pose : *gt) pose.world_from_cam = world_from_clip * pose.world_from_cam;
  const std::string path = vo::testing::MakeTempDir("run_sequence") + "/far_gt.txt";
  ASSERT_TRUE(WriteTrajectory(path, *gt, TrajectoryFormat::kKitti).ok());
  options.ground_truth_path = path;

  absl::StatusOr<RunReport> far = RunSequence(options);
  ASSERT_TRUE(far.ok()) << far.status();
  ASSERT_TRUE(far->evaluation.has_value());
  const Rigid3d first = far->trajectory.front().world_from_cam;
  EXPECT_LT((first.translation - Eigen::Vector3d(5.0, -1.0, 100.0)).norm(), 1e-6);
  EXPECT_LT(first.rotation.angularDistance(world_from_clip.rotation), 1e-6);
  EXPECT_NEAR(far->evaluation->ate_rmse_m, rebased->evaluation->ate_rmse_m, 1e-3);
  EXPECT_NEAR(far->evaluation->final_err_m, rebased->evaluation->final_err_m, 1e-3);
  ASSERT_TRUE(far->evaluation->t_err_pct.has_value());
  EXPECT_NEAR(*far->evaluation->t_err_pct, *rebased->evaluation->t_err_pct, 1e-3);
  // Not a trivially small figure: the clip moves 25 m.
  EXPECT_GT(far->evaluation->ate_rmse_m, 0.05);
}

TEST(RunSequence, InvalidEngineOptionsAreInvalidArgument) {
  RunSequenceOptions options = SampleOptions();
  options.engine.dense.num_disparities = 100;
  absl::StatusOr<RunReport> report = RunSequence(options);
  ASSERT_FALSE(report.ok());
  EXPECT_EQ(report.status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace vo::client
