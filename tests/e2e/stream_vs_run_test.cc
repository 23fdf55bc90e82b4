// vo_client stream through a real vo_server gives the poses of the
// in-process vo_client run, byte for byte, and the same score.

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <fstream>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "process_util.h"
#include "test_support.h"
#include "vo/core/trajectory_io.h"

namespace vo::e2e {
namespace {

// The --stats rows without the columns that are times (decode_ms .. total_ms,
// columns 9-16), which differ from run to run.
std::vector<std::string> StatsWithoutTimes(const std::string& csv) {
  std::vector<std::string> rows;
  for (absl::string_view line : absl::StrSplit(csv, '\n', absl::SkipEmpty())) {
    std::vector<absl::string_view> cells = absl::StrSplit(line, ',');
    // decode_ms ... total_ms (columns 9-16) and dense_ms (the last).
    if (cells.size() > 19) cells.pop_back();
    if (cells.size() > 16) cells.erase(cells.begin() + 9, cells.begin() + 17);
    rows.push_back(absl::StrJoin(cells, ","));
  }
  return rows;
}

// The shared 100-frame KITTI clip when ../shared is there, else the
// repository's 30-frame excerpt.
std::string Sequence(int* num_frames) {
  if (std::optional<std::string> shared = vo::testing::SharedDataDir("kitti_seq00_0000-0099")) {
    *num_frames = 100;
    return *shared;
  }
  *num_frames = 30;
  return vo::testing::RepoDataDir("kitti00_sample");
}

TEST(StreamVsRun, StreamGivesTheSamePosesAsRunForEveryLosslessEncoding) {
  const std::string dir = vo::testing::MakeTempDir("e2e");
  int n = 0;
  const std::string sequence = Sequence(&n);
  const std::string lengths = "--lengths=5,10,15,20";
  ServerProcess server(dir, {"--workers=2", "--engine_threads=2"});
  ASSERT_GT(server.port(), 0);

  const CommandResult run =
      RunCommand({VO_CLIENT_BINARY, "run", "--sequence=" + sequence, "--output=" + dir + "/run.txt",
                  "--stats=" + dir + "/run.csv", lengths, "--json"},
                 dir, "run");
  ASSERT_EQ(run.exit_code, 0) << run.err;
  const std::string run_json = LastLine(run.out);
  EXPECT_EQ(JsonNumberField(run_json, "frames"), n);

  for (const std::string encoding : {"png", "raw"}) {
    SCOPED_TRACE(encoding);
    const std::string output = dir + "/stream_" + encoding + ".txt";
    const std::string stats = dir + "/stream_" + encoding + ".csv";
    const CommandResult stream = RunCommand(
        {VO_CLIENT_BINARY, "stream", "--server=" + server.address(), "--sequence=" + sequence,
         "--encoding=" + encoding, "--output=" + output, "--stats=" + stats, lengths, "--json"},
        dir, "stream_" + encoding);
    ASSERT_EQ(stream.exit_code, 0) << stream.err;
    const std::string json = LastLine(stream.out);
    // Real numbers, so two empty or equally wrong files cannot pass.
    EXPECT_EQ(JsonNumberField(json, "frames"), n) << json;
    EXPECT_EQ(JsonNumberField(json, "lost_frames"), JsonNumberField(run_json, "lost_frames"));
    EXPECT_EQ(JsonNumberField(json, "reconnects"), 0);
    EXPECT_GT(JsonNumberField(json, "fps").value_or(0), 0.0);
    EXPECT_GT(JsonNumberField(json, "latency_p50_ms").value_or(0), 0.0);
    EXPECT_GE(JsonNumberField(json, "latency_p99_ms").value_or(0),
              JsonNumberField(json, "latency_p50_ms").value_or(1));
    EXPECT_GT(JsonNumberField(json, "bytes_sent").value_or(0), 200000.0 * n);
    for (const char* key : {"segments", "t_err_pct", "r_err_deg_per_m", "ate_rmse_m",
                            "ate_aligned_rmse_m", "final_err_m"}) {
      ASSERT_TRUE(JsonNumberField(run_json, key).has_value()) << key << " in " << run_json;
      EXPECT_EQ(JsonNumberField(json, key), JsonNumberField(run_json, key)) << key;
    }
    const std::string run_poses = ReadWholeFile(dir + "/run.txt");
    EXPECT_EQ(std::count(run_poses.begin(), run_poses.end(), '\n'), n);
    EXPECT_EQ(ReadWholeFile(output), run_poses) << "stream and run poses differ";
    // The same counts, states and self-calibration per frame; a header and a
    // row per frame.
    const std::vector<std::string> run_stats = StatsWithoutTimes(ReadWholeFile(dir + "/run.csv"));
    ASSERT_EQ(run_stats.size(), n + 1u);
    EXPECT_EQ(run_stats[0],
              "frame,timestamp_ns,state,num_features,num_stereo_matches,num_temporal_matches,"
              "num_inliers,reprojection_rmse_px,keyframe,disparity_offset_px,radial_k1");
    EXPECT_EQ(StatsWithoutTimes(ReadWholeFile(stats)), run_stats);
  }

  // The stream closed its sessions; the server is healthy.
  const CommandResult sessions = RunCommand(
      {VO_CLIENT_BINARY, "sessions", "--server=" + server.address(), "--json"}, dir, "sessions");
  ASSERT_EQ(sessions.exit_code, 0) << sessions.err;
  EXPECT_EQ(JsonNumberField(LastLine(sessions.out), "sessions"), 0);
  const CommandResult health =
      RunCommand({VO_CLIENT_BINARY, "health", "--server=" + server.address()}, dir, "health");
  EXPECT_EQ(health.exit_code, 0) << health.err;
  EXPECT_EQ(health.out, "SERVING\n");
}

TEST(StreamVsRun, StatsPathThatCannotBeWrittenFailsBeforeTheSessionIsCreated) {
  const std::string dir = vo::testing::MakeTempDir("e2e");
  int n = 0;
  const std::string sequence = Sequence(&n);
  ServerProcess server(dir, {"--workers=1"});
  ASSERT_GT(server.port(), 0);
  std::ofstream(dir + "/file") << "a file, not a folder";
  const CommandResult stream =
      RunCommand({VO_CLIENT_BINARY, "stream", "--server=" + server.address(),
                  "--sequence=" + sequence, "--stats=" + dir + "/file/stats.csv"},
                 dir, "stream_bad_stats");
  EXPECT_EQ(stream.exit_code, 1);
  EXPECT_THAT(stream.err, ::testing::HasSubstr(dir + "/file"));
  const CommandResult sessions = RunCommand(
      {VO_CLIENT_BINARY, "sessions", "--server=" + server.address(), "--json"}, dir, "sessions");
  ASSERT_EQ(sessions.exit_code, 0) << sessions.err;
  EXPECT_EQ(JsonNumberField(LastLine(sessions.out), "sessions"), 0);
  EXPECT_THAT(server.Log(), ::testing::Not(::testing::HasSubstr("created")));
}

// A raw calibration for the (already rectified) KITTI excerpt: no
// distortion, identity rotation, the rectified intrinsics. The server
// rectifies (stereoRectify + remap) exactly as the in-process run does.
void WriteRawCalibration(const std::string& path) {
  cv::FileStorage fs(path, cv::FileStorage::WRITE);
  const cv::Matx33d k(718.856, 0, 607.1928, 0, 718.856, 185.2157, 0, 0, 1);
  fs << "K1" << cv::Mat(k) << "D1" << cv::Mat::zeros(1, 5, CV_64F);
  fs << "K2" << cv::Mat(k) << "D2" << cv::Mat::zeros(1, 5, CV_64F);
  fs << "R" << cv::Mat::eye(3, 3, CV_64F) << "T" << cv::Mat(cv::Vec3d(-0.537, 0.0, 0.0));
  fs << "image_width" << 1241 << "image_height" << 376;
}

TEST(StreamVsRun, RawCalibrationIsRectifiedByTheServerLikeRunDoes) {
  const std::string dir = vo::testing::MakeTempDir("e2e");
  const std::string sequence = dir + "/seq";
  MakeSubsequence(vo::testing::RepoDataDir("kitti00_sample"), 0, 12, sequence);
  const std::string calib = dir + "/raw.yaml";
  WriteRawCalibration(calib);
  ServerProcess server(dir, {"--workers=2"});
  ASSERT_GT(server.port(), 0);

  const CommandResult run =
      RunCommand({VO_CLIENT_BINARY, "run", "--sequence=" + sequence, "--calib=" + calib,
                  "--output=" + dir + "/run.txt", "--json"},
                 dir, "run");
  ASSERT_EQ(run.exit_code, 0) << run.err;
  const CommandResult stream = RunCommand(
      {VO_CLIENT_BINARY, "stream", "--server=" + server.address(), "--sequence=" + sequence,
       "--calib=" + calib, "--output=" + dir + "/stream.txt", "--json"},
      dir, "stream");
  ASSERT_EQ(stream.exit_code, 0) << stream.err;
  EXPECT_EQ(JsonNumberField(LastLine(stream.out), "frames"), 12);
  const std::string run_poses = ReadWholeFile(dir + "/run.txt");
  EXPECT_EQ(std::count(run_poses.begin(), run_poses.end(), '\n'), 12);
  EXPECT_EQ(ReadWholeFile(dir + "/stream.txt"), run_poses);

  // JPEG is lossy: the poses differ a little, but every frame is tracked.
  const CommandResult jpeg = RunCommand({VO_CLIENT_BINARY, "stream", "--server=" + server.address(),
                                         "--sequence=" + sequence, "--encoding=jpeg", "--json"},
                                        dir, "jpeg");
  ASSERT_EQ(jpeg.exit_code, 0) << jpeg.err;
  const std::string json = LastLine(jpeg.out);
  EXPECT_EQ(JsonNumberField(json, "frames"), 12);
  EXPECT_EQ(JsonNumberField(json, "lost_frames"), 0);
  EXPECT_LT(JsonNumberField(json, "bytes_sent").value_or(1e12),
            JsonNumberField(LastLine(stream.out), "bytes_sent").value_or(0));
}

// A clip cut out of a sequence keeps the sequence's poses (MakeSubsequence does
// not re-base them): run and stream both start the estimate at the first of
// them, so the two agree byte for byte and the unaligned errors are small.
TEST(StreamVsRun, BothStartAtTheFirstGroundTruthPoseOfAClip) {
  const std::string dir = vo::testing::MakeTempDir("e2e");
  const std::string sequence = dir + "/seq";
  MakeSubsequence(vo::testing::RepoDataDir("kitti00_sample"), 15, 12, sequence);
  ServerProcess server(dir, {"--workers=1"});
  ASSERT_GT(server.port(), 0);
  const std::string lengths = "--lengths=2,4,6";

  const CommandResult run = RunCommand({VO_CLIENT_BINARY, "run", "--sequence=" + sequence,
                                        "--output=" + dir + "/run.txt", lengths, "--json"},
                                       dir, "run");
  ASSERT_EQ(run.exit_code, 0) << run.err;
  const CommandResult stream =
      RunCommand({VO_CLIENT_BINARY, "stream", "--server=" + server.address(),
                  "--sequence=" + sequence, "--output=" + dir + "/stream.txt", lengths, "--json"},
                 dir, "stream");
  ASSERT_EQ(stream.exit_code, 0) << stream.err;
  const std::string run_poses = ReadWholeFile(dir + "/run.txt");
  EXPECT_EQ(ReadWholeFile(dir + "/stream.txt"), run_poses);

  // The first estimated pose is the clip's first ground-truth pose, about
  // 12 m down the road from the sequence's origin.
  const absl::StatusOr<Trajectory> gt = ReadTrajectory(sequence + "/poses.txt");
  ASSERT_TRUE(gt.ok()) << gt.status();
  ASSERT_EQ(gt->size(), 12u);
  const absl::StatusOr<Trajectory> estimate = ReadTrajectory(dir + "/run.txt");
  ASSERT_TRUE(estimate.ok()) << estimate.status();
  ASSERT_EQ(estimate->size(), 12u);
  const Rigid3d& gt0 = gt->front().world_from_cam;
  const Rigid3d& est0 = estimate->front().world_from_cam;
  EXPECT_GT(gt0.translation.z(), 10.0) << "the clip should start away from the origin";
  EXPECT_LT((est0.translation - gt0.translation).norm(), 1e-5);
  EXPECT_LT(est0.rotation.angularDistance(gt0.rotation), 1e-6);

  // 12 frames, about 10 m: metres of error would mean an estimate at the origin.
  for (const CommandResult* result : {&run, &stream}) {
    const std::string json = LastLine(result->out);
    EXPECT_LT(JsonNumberField(json, "final_err_m").value_or(1e9), 1.0) << json;
    EXPECT_LT(JsonNumberField(json, "ate_rmse_m").value_or(1e9), 1.0) << json;
  }
}

}  // namespace
}  // namespace vo::e2e
