#include "vo/core/evaluation.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include "test_support.h"
#include "vo/core/trajectory_io.h"

namespace vo {
namespace {

using ::testing::HasSubstr;

constexpr double kDegPerRad = 180.0 / M_PI;

Eigen::Quaterniond Yaw(double angle_rad) {
  // KITTI cameras: y points down, so a yaw (turn in the x-z plane) is a
  // rotation about y.
  return Eigen::Quaterniond(Eigen::AngleAxisd(angle_rad, Eigen::Vector3d::UnitY()));
}

// Straight drive along z (the camera's forward axis), one metre per frame.
std::vector<Rigid3d> StraightLine(int num_frames) {
  std::vector<Rigid3d> poses;
  for (int i = 0; i < num_frames; ++i) {
    poses.emplace_back(Eigen::Quaterniond::Identity(), Eigen::Vector3d(0, 0, i));
  }
  return poses;
}

// A drive along a circle of radius 50 m, facing along the tangent, with a
// little height change so nothing is planar by accident.
std::vector<Rigid3d> Curve(int num_frames) {
  std::vector<Rigid3d> poses;
  for (int i = 0; i < num_frames; ++i) {
    const double a = 0.02 * i;
    poses.emplace_back(Yaw(a), Eigen::Vector3d(50 * (1 - std::cos(a)), 0.01 * i, 50 * std::sin(a)));
  }
  return poses;
}

EvaluationOptions Lengths(std::vector<double> lengths) {
  EvaluationOptions options;
  options.segment_lengths_m = std::move(lengths);
  return options;
}

TEST(EvaluateTrajectory, IdenticalTrajectoriesHaveNoError) {
  const std::vector<Rigid3d> gt = Curve(200);
  const absl::StatusOr<EvaluationResult> result =
      EvaluateTrajectory(gt, gt, Lengths({10, 50, 100}));
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->num_frames, 200);
  EXPECT_GT(result->num_segments, 0);
  ASSERT_TRUE(result->t_err_pct.has_value());
  ASSERT_TRUE(result->r_err_deg_per_m.has_value());
  EXPECT_NEAR(*result->t_err_pct, 0.0, 1e-10);
  EXPECT_NEAR(*result->r_err_deg_per_m, 0.0, 1e-6);
  EXPECT_EQ(result->ate_rmse_m, 0.0);
  EXPECT_NEAR(result->ate_aligned_rmse_m, 0.0, 1e-9);
  EXPECT_EQ(result->final_err_m, 0.0);
  ASSERT_EQ(result->position_error_m.size(), 200u);
}

TEST(EvaluateTrajectory, ScaledCopyOfGroundTruth) {
  // Estimate = ground truth with every position scaled by 1.1. Over a segment
  // from `first` to `last` the relative translation is 1.1 times too long,
  // so |t(pose_error)| = 0.1 * d, d the straight-line length of the segment.
  // The devkit takes the first frame *beyond* `length`, so on 1 m steps a
  // 10 m segment spans d = 11 m and a 20 m one d = 21 m, and it divides by
  // the nominal length: 0.1 * 11 / 10 = 11 % and 0.1 * 21 / 20 = 10.5 %.
  // 50 frames, a start every 10: four 10 m segments (starts 0..30) and three
  // 20 m segments (starts 0..20).
  const std::vector<Rigid3d> gt = StraightLine(50);
  std::vector<Rigid3d> est = gt;
  for (Rigid3d& pose : est) pose.translation *= 1.1;
  const absl::StatusOr<EvaluationResult> result = EvaluateTrajectory(gt, est, Lengths({10, 20}));
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->num_segments, 7);
  EXPECT_NEAR(*result->t_err_pct, 100.0 * (4 * 0.11 + 3 * 0.105) / 7, 1e-9);
  EXPECT_NEAR(*result->t_err_pct, 10.785714285714, 1e-9);
  EXPECT_NEAR(*result->r_err_deg_per_m, 0.0, 1e-12);

  // Frame i is 0.1 * i m off: ATE = 0.1 * sqrt(mean(i^2)) = 0.1 * sqrt(808.5).
  EXPECT_NEAR(result->ate_rmse_m, 0.1 * std::sqrt(808.5), 1e-9);
  EXPECT_NEAR(result->final_err_m, 4.9, 1e-9);
  EXPECT_NEAR(result->position_error_m[10], 1.0, 1e-12);
  // Rigid alignment can only centre the line: errors 0.1 * (i - 24.5), whose
  // RMS is 0.1 * sqrt((50^2 - 1) / 12).
  EXPECT_NEAR(result->ate_aligned_rmse_m, 0.1 * std::sqrt(2499.0 / 12.0), 1e-9);
}

TEST(EvaluateTrajectory, WorldFrameOffsetOnlyAffectsUnalignedAte) {
  // est_i = offset * gt_i: the same motion seen from a rotated and shifted
  // world frame. Relative poses inv(est_a) * est_b are exactly those of the
  // ground truth, so the devkit errors vanish, as does the aligned ATE.
  const std::vector<Rigid3d> gt = Curve(150);
  const Rigid3d offset(
      Yaw(0.3) * Eigen::Quaterniond(Eigen::AngleAxisd(0.1, Eigen::Vector3d::UnitX())),
      Eigen::Vector3d(5, -2, 3));
  std::vector<Rigid3d> est;
  for (const Rigid3d& pose : gt) est.push_back(offset * pose);
  const absl::StatusOr<EvaluationResult> result = EvaluateTrajectory(gt, est, Lengths({10, 40}));
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_GT(result->num_segments, 0);
  EXPECT_NEAR(*result->t_err_pct, 0.0, 1e-9);
  EXPECT_NEAR(*result->r_err_deg_per_m, 0.0, 1e-6);
  EXPECT_NEAR(result->ate_aligned_rmse_m, 0.0, 1e-9);
  EXPECT_GT(result->ate_rmse_m, 5.0);
  EXPECT_NEAR(result->position_error_m[0], std::sqrt(25.0 + 4.0 + 9.0), 1e-9);
}

TEST(EvaluateTrajectory, MountingYawOffsetGivesAnalyticTranslationError) {
  // est_i = gt_i * (Ry(theta), 0): the camera is believed to look theta to
  // the side of where it does. Positions are unchanged (ATE 0), relative
  // rotations are R^T I R = I (r_err 0), but each relative translation is
  // rotated: t_est = R^T t_gt. On a straight line with |t_gt| = d,
  // |t_gt - R^T t_gt| = 2 d sin(theta / 2). With 1 m steps a 10 m segment
  // spans d = 11 m, so t_err = 11 * 2 sin(theta / 2) / 10 for every segment.
  const double theta = 10.0 / kDegPerRad;
  const std::vector<Rigid3d> gt = StraightLine(50);
  std::vector<Rigid3d> est;
  for (const Rigid3d& pose : gt) est.push_back(pose * Rigid3d(Yaw(theta), Eigen::Vector3d::Zero()));
  const absl::StatusOr<EvaluationResult> result = EvaluateTrajectory(gt, est, Lengths({10}));
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->num_segments, 4);
  const double expected_pct = 100.0 * 11.0 * 2.0 * std::sin(theta / 2.0) / 10.0;
  EXPECT_NEAR(expected_pct, 19.174263, 1e-6);
  EXPECT_NEAR(*result->t_err_pct, expected_pct, 1e-9);
  EXPECT_NEAR(*result->r_err_deg_per_m, 0.0, 1e-6);
  EXPECT_NEAR(result->ate_rmse_m, 0.0, 1e-12);
}

TEST(EvaluateTrajectory, HeadingDriftGivesAnalyticRotationError) {
  // The estimate turns alpha per frame while the car drives straight: over a
  // 10 m segment (11 frames) the rotation error is 11 alpha, divided by the
  // nominal 10 m.
  const double alpha = 0.001;
  const std::vector<Rigid3d> gt = StraightLine(50);
  std::vector<Rigid3d> est = gt;
  for (size_t i = 0; i < est.size(); ++i) est[i].rotation = Yaw(alpha * i);
  const absl::StatusOr<EvaluationResult> result = EvaluateTrajectory(gt, est, Lengths({10}));
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->num_segments, 4);
  EXPECT_NEAR(*result->r_err_deg_per_m, 11.0 * alpha / 10.0 * kDegPerRad, 1e-9);
  EXPECT_NEAR(*result->r_err_deg_per_m, 0.0630254, 1e-7);
}

TEST(EvaluateTrajectory, SegmentMustExceedItsLength) {
  // 0..10 m in 1 m steps: no frame lies strictly beyond 10 m from frame 0.
  const std::vector<Rigid3d> gt = StraightLine(11);
  absl::StatusOr<EvaluationResult> result = EvaluateTrajectory(gt, gt, Lengths({10}));
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->num_segments, 0);
  // One more frame gives exactly one segment.
  result = EvaluateTrajectory(StraightLine(12), StraightLine(12), Lengths({10}));
  ASSERT_TRUE(result.ok());
  EXPECT_EQ(result->num_segments, 1);
}

TEST(EvaluateTrajectory, NoSegmentsGivesNoRelativeErrorsAndNoNan) {
  // 20 m of driving, devkit lengths 100..800 m: no segment fits.
  const std::vector<Rigid3d> gt = StraightLine(21);
  std::vector<Rigid3d> est = gt;
  for (Rigid3d& pose : est) pose.translation.x() += 0.5;
  const absl::StatusOr<EvaluationResult> result = EvaluateTrajectory(gt, est);
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->num_segments, 0);
  EXPECT_FALSE(result->t_err_pct.has_value());
  EXPECT_FALSE(result->r_err_deg_per_m.has_value());
  EXPECT_NEAR(result->ate_rmse_m, 0.5, 1e-12);
  EXPECT_NEAR(result->ate_aligned_rmse_m, 0.0, 1e-9);
  EXPECT_NEAR(result->final_err_m, 0.5, 1e-12);

  // All poses identical (a car that never moved): still finite everywhere.
  const std::vector<Rigid3d> parked(30, Rigid3d());
  const absl::StatusOr<EvaluationResult> still = EvaluateTrajectory(parked, parked, Lengths({1}));
  ASSERT_TRUE(still.ok()) << still.status();
  EXPECT_EQ(still->num_segments, 0);
  EXPECT_TRUE(std::isfinite(still->ate_aligned_rmse_m));
  EXPECT_EQ(still->ate_aligned_rmse_m, 0.0);
}

TEST(EvaluateTrajectory, ShorterEstimateIsEvaluatedOnCommonFrames) {
  const std::vector<Rigid3d> gt = StraightLine(50);
  const std::vector<Rigid3d> est = StraightLine(30);
  const absl::StatusOr<EvaluationResult> result = EvaluateTrajectory(gt, est, Lengths({10}));
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->num_frames, 30);
  // Starts 0 and 10 (ending at 11 and 21); start 20 would need frame 31.
  EXPECT_EQ(result->num_segments, 2);
  EXPECT_EQ(result->position_error_m.size(), 30u);
}

void ExpectInvalid(const std::vector<Rigid3d>& gt, const std::vector<Rigid3d>& est,
                   const EvaluationOptions& options, const std::string& expected) {
  const absl::StatusOr<EvaluationResult> result = EvaluateTrajectory(gt, est, options);
  EXPECT_EQ(result.status().code(), absl::StatusCode::kInvalidArgument) << expected;
  EXPECT_THAT(std::string(result.status().message()), HasSubstr(expected));
}

TEST(EvaluateTrajectory, RejectsBadInput) {
  const std::vector<Rigid3d> gt = StraightLine(20);
  std::vector<Rigid3d> nan_pose = gt;
  nan_pose[7].translation.y() = std::numeric_limits<double>::quiet_NaN();
  EvaluationOptions bad_step;
  bad_step.step_frames = 0;
  ExpectInvalid(gt, StraightLine(21), {}, "estimate has 21 poses but ground truth only 20");
  ExpectInvalid(gt, StraightLine(1), {}, "at least 2 frames");
  ExpectInvalid(gt, nan_pose, {}, "estimated pose 7 is not finite");
  ExpectInvalid(nan_pose, gt, {}, "ground-truth pose 7 is not finite");
  ExpectInvalid(gt, gt, Lengths({10, 0}), "segment lengths must be finite and > 0, got 0");
  ExpectInvalid(gt, gt, Lengths({-5}), "got -5");
  ExpectInvalid(gt, gt, bad_step, "step_frames must be > 0");
}

TEST(ParseSegmentLengths, ParsesAndRejects) {
  const absl::StatusOr<std::vector<double>> lengths = ParseSegmentLengths("10, 20,30.5");
  ASSERT_TRUE(lengths.ok()) << lengths.status();
  EXPECT_EQ(*lengths, (std::vector<double>{10, 20, 30.5}));
  for (const std::string bad : {"", "10,,20", "10,-5", "abc", "10,nan", "0"}) {
    const absl::StatusOr<std::vector<double>> parsed = ParseSegmentLengths(bad);
    EXPECT_EQ(parsed.status().code(), absl::StatusCode::kInvalidArgument) << bad;
    EXPECT_THAT(std::string(parsed.status().message()), HasSubstr("segment length"));
  }
}

// The reference scores of ../shared/data/kitti_seq00_0000-0099/reference/
// README.md, from the KITTI devkit's evaluate_odometry.cpp on a libviso2 run.
class GoldenEvaluation : public ::testing::Test {
 protected:
  void SetUp() override {
    const std::optional<std::string> dir = testing::SharedDataDir("kitti_seq00_0000-0099");
    if (!dir) {
      GTEST_SKIP() << "../shared/data/kitti_seq00_0000-0099 not found: skipping "
                      "the devkit golden case";
    }
    const absl::StatusOr<Trajectory> gt = ReadTrajectory(*dir + "/poses.txt");
    ASSERT_TRUE(gt.ok()) << gt.status();
    const absl::StatusOr<Trajectory> est =
        ReadTrajectory(*dir + "/reference/libviso2_estimate.txt");
    ASSERT_TRUE(est.ok()) << est.status();
    gt_ = PosesOf(*gt);
    est_ = PosesOf(*est);
    ASSERT_EQ(gt_.size(), 100u);
    ASSERT_EQ(est_.size(), 100u);
  }

  std::vector<Rigid3d> gt_, est_;
};

TEST_F(GoldenEvaluation, Lengths10To80) {
  const absl::StatusOr<EvaluationResult> result =
      EvaluateTrajectory(gt_, est_, Lengths({10, 20, 30, 40, 50, 60, 70, 80}));
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->num_segments, 37);
  EXPECT_NEAR(*result->t_err_pct, 2.4233, 1e-3);
  // The devkit computes in float; double differs by ~0.2 % (README).
  EXPECT_NEAR(*result->r_err_deg_per_m, 0.027535, 0.005 * 0.027535);
  EXPECT_NEAR(result->ate_rmse_m, 1.9098, 1e-3);
  EXPECT_NEAR(result->final_err_m, 2.6978, 1e-3);
  EXPECT_LE(result->ate_aligned_rmse_m, result->ate_rmse_m);
  RecordProperty("t_err_pct", std::to_string(*result->t_err_pct));
  RecordProperty("r_err_deg_per_m", std::to_string(*result->r_err_deg_per_m));
  RecordProperty("ate_rmse_m", std::to_string(result->ate_rmse_m));
  RecordProperty("ate_aligned_rmse_m", std::to_string(result->ate_aligned_rmse_m));
  RecordProperty("final_err_m", std::to_string(result->final_err_m));
}

TEST_F(GoldenEvaluation, Lengths10To40) {
  const absl::StatusOr<EvaluationResult> result =
      EvaluateTrajectory(gt_, est_, Lengths({10, 20, 30, 40}));
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->num_segments, 27);
  EXPECT_NEAR(*result->t_err_pct, 2.4255, 1e-3);
  EXPECT_NEAR(*result->r_err_deg_per_m, 0.029341, 0.005 * 0.029341);
  RecordProperty("t_err_pct", std::to_string(*result->t_err_pct));
  RecordProperty("r_err_deg_per_m", std::to_string(*result->r_err_deg_per_m));
}

TEST_F(GoldenEvaluation, DevkitDefaultLengthsGiveNoSegments) {
  const absl::StatusOr<EvaluationResult> result = EvaluateTrajectory(gt_, est_);
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->num_segments, 0);
  EXPECT_FALSE(result->t_err_pct.has_value());
  EXPECT_NEAR(result->ate_rmse_m, 1.9098, 1e-3);
}

}  // namespace
}  // namespace vo
