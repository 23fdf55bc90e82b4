// Online estimation of the rig's disparity offset and of a residual radial
// distortion (SelfCalibrationOptions) on rendered drives whose cameras are
// slightly off.
#include <gtest/gtest.h>

#include <cmath>
#include <iostream>
#include <opencv2/imgproc.hpp>
#include <vector>

#include "vo/core/evaluation.h"
#include "vo/core/stereo_odometry.h"
#include "vo/sim/synthetic_sequence.h"

namespace vo {
namespace {

constexpr int kFrames = 100;

// Shifting the right image's content right by `shift_px` lowers every
// disparity by as much: what a small yaw of the right camera after
// rectification does, and what the engine should measure as an offset of
// +shift_px.
std::vector<StereoFrame> RenderWithRightShift(const SyntheticWorld& world, double shift_px) {
  const cv::Matx23d shift(1.0, 0.0, shift_px, 0.0, 1.0, 0.0);
  std::vector<StereoFrame> frames;
  for (int i = 0; i < kFrames; ++i) {
    StereoFrame f = world.RenderFrame(i);
    if (shift_px != 0.0) {
      cv::Mat shifted;
      cv::warpAffine(f.right, shifted, shift, f.right.size(), cv::INTER_LINEAR,
                     cv::BORDER_REPLICATE);
      f.right = shifted;
    }
    frames.push_back(f);
  }
  return frames;
}

// Both images as a camera whose rectification left a radial distortion k1
// would see them: the pixel at u shows what a pinhole camera sees at
// cx + (u - cx) (1 + k1 |x|^2), x = (u - c) / fx, the engine's model.
std::vector<StereoFrame> RenderWithRadialDistortion(const SyntheticWorld& world, double k1) {
  const StereoRig& rig = world.rig();
  cv::Mat map_x(rig.image_size, CV_32F), map_y(rig.image_size, CV_32F);
  for (int v = 0; v < rig.image_size.height; ++v) {
    for (int u = 0; u < rig.image_size.width; ++u) {
      const double x = (u - rig.cx) / rig.fx, y = (v - rig.cy) / rig.fx;
      const double s = 1.0 + k1 * (x * x + y * y);
      map_x.at<float>(v, u) = static_cast<float>(rig.cx + (u - rig.cx) * s);
      map_y.at<float>(v, u) = static_cast<float>(rig.cy + (v - rig.cy) * s);
    }
  }
  std::vector<StereoFrame> frames;
  for (int i = 0; i < kFrames; ++i) {
    StereoFrame f = world.RenderFrame(i);
    for (cv::Mat* image : {&f.left, &f.right}) {
      cv::Mat warped;
      cv::remap(*image, warped, map_x, map_y, cv::INTER_LINEAR, cv::BORDER_REPLICATE);
      *image = warped;
    }
    frames.push_back(f);
  }
  return frames;
}

struct RunResult {
  double t_err_pct = 0.0;
  double r_err_deg_per_m = 0.0;
  double final_offset_px = 0.0;
  double final_k1 = 0.0;
  int lost = 0;
};

RunResult Track(const SyntheticWorld& world, const std::vector<StereoFrame>& frames,
                const StereoOdometryOptions& options) {
  RunResult run;
  auto odo = StereoOdometry::Create(world.rig(), options);
  EXPECT_TRUE(odo.ok()) << odo.status();
  if (!odo.ok()) return run;
  std::vector<Rigid3d> poses;
  for (const StereoFrame& frame : frames) {
    auto r = (*odo)->Track(frame);
    EXPECT_TRUE(r.ok()) << r.status();
    if (!r.ok()) return run;
    EXPECT_TRUE(std::isfinite(r->disparity_offset_px));
    run.lost += r->state == TrackingState::kLost;
    run.final_offset_px = r->disparity_offset_px;
    run.final_k1 = r->radial_k1;
    poses.push_back(r->world_from_cam);
  }
  EvaluationOptions eval_options;
  eval_options.segment_lengths_m = {10, 20, 30, 40};
  const auto& gt = world.world_from_cam();
  auto eval = EvaluateTrajectory({gt.begin(), gt.begin() + kFrames}, poses, eval_options);
  EXPECT_TRUE(eval.ok()) << eval.status();
  if (eval.ok() && eval->num_segments > 0) {
    run.t_err_pct = *eval->t_err_pct;
    run.r_err_deg_per_m = *eval->r_err_deg_per_m;
  }
  return run;
}

SyntheticSequenceOptions Drive() {
  SyntheticSequenceOptions o;
  o.num_frames = kFrames;
  o.seed = 5;
  o.trajectory = SyntheticTrajectory::kStraight;
  return o;
}

TEST(SelfCalibration, MeasuresTheOffsetOfAShiftedRightCameraAndRemovesTheScaleError) {
  auto world = SyntheticWorld::Create(Drive());
  ASSERT_TRUE(world.ok()) << world.status();
  for (const double shift : {0.3, -0.3}) {
    const std::vector<StereoFrame> frames = RenderWithRightShift(*world, shift);
    StereoOdometryOptions fixed;
    fixed.self_calibration.estimate_disparity_offset = false;
    const RunResult without = Track(*world, frames, fixed);
    const RunResult with = Track(*world, frames, StereoOdometryOptions());
    std::cerr << "[ measured ] right image shifted by " << shift << " px: offset estimate "
              << with.final_offset_px << " px, t_err " << with.t_err_pct << " % (without "
              << without.t_err_pct << " %)\n";
    EXPECT_EQ(without.lost, 0);
    EXPECT_EQ(with.lost, 0);
    EXPECT_EQ(without.final_offset_px, 0.0);
    EXPECT_NEAR(with.final_offset_px, shift, 0.06);
    // 0.3 px on disparities of 5-60 px is a scale error of several percent.
    EXPECT_GT(without.t_err_pct, 0.5);
    EXPECT_LT(with.t_err_pct, 0.5 * without.t_err_pct);
  }
}

TEST(SelfCalibration, StaysNearZeroOnAPerfectRigAndStartsFromTheGivenValue) {
  auto world = SyntheticWorld::Create(Drive());
  ASSERT_TRUE(world.ok()) << world.status();
  const std::vector<StereoFrame> frames = RenderWithRightShift(*world, 0.0);
  const RunResult run = Track(*world, frames, StereoOdometryOptions());
  EXPECT_EQ(run.lost, 0);
  EXPECT_LT(std::abs(run.final_offset_px), 0.05);

  // A known offset, not re-estimated: used as given from the first frame.
  StereoOdometryOptions known;
  known.self_calibration.estimate_disparity_offset = false;
  known.self_calibration.initial_disparity_offset_px = 0.25;
  auto odo = StereoOdometry::Create(world->rig(), known);
  ASSERT_TRUE(odo.ok()) << odo.status();
  for (int i = 0; i < 3; ++i) {
    auto r = (*odo)->Track(frames[i]);
    ASSERT_TRUE(r.ok()) << r.status();
    EXPECT_EQ(r->disparity_offset_px, 0.25);
  }
}

TEST(SelfCalibration, OptionsOutsideTheirRangeAreRefused) {
  StereoOdometryOptions o;
  o.self_calibration.max_disparity_offset_px = -1.0;
  EXPECT_EQ(o.Validate().code(), absl::StatusCode::kInvalidArgument);
  o = StereoOdometryOptions();
  o.self_calibration.initial_disparity_offset_px = 2.0;  // beyond the default 1.5 clamp.
  EXPECT_EQ(o.Validate().code(), absl::StatusCode::kInvalidArgument);
  o = StereoOdometryOptions();
  o.self_calibration.prior_information = std::nan("");
  EXPECT_EQ(o.Validate().code(), absl::StatusCode::kInvalidArgument);
  o = StereoOdometryOptions();
  o.self_calibration.prior_information = 0.0;
  EXPECT_EQ(o.Validate().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_TRUE(StereoOdometryOptions().Validate().ok());
}

SyntheticSequenceOptions TurnsDrive() {
  SyntheticSequenceOptions o = Drive();
  o.seed = 11;
  o.trajectory = SyntheticTrajectory::kTurns;
  return o;
}

TEST(SelfCalibration, MeasuresAResidualRadialDistortionAndRemovesTheTurnError) {
  auto world = SyntheticWorld::Create(TurnsDrive());
  ASSERT_TRUE(world.ok()) << world.status();
  // KITTI's sequences 04-10 want about -0.01 (docs/BENCHMARKS.md).
  constexpr double kK1 = -0.01;
  const std::vector<StereoFrame> frames = RenderWithRadialDistortion(*world, kK1);
  StereoOdometryOptions fixed;
  fixed.self_calibration.estimate_radial_distortion = false;
  const RunResult without = Track(*world, frames, fixed);
  const RunResult with = Track(*world, frames, StereoOdometryOptions());
  std::cerr << "[ measured ] radial distortion k1 " << kK1 << ": estimate " << with.final_k1
            << ", r_err " << with.r_err_deg_per_m << " deg/m, t_err " << with.t_err_pct
            << " % (without: " << without.r_err_deg_per_m << " deg/m, " << without.t_err_pct
            << " %)\n";
  EXPECT_EQ(without.lost, 0);
  EXPECT_EQ(with.lost, 0);
  EXPECT_EQ(without.final_k1, 0.0);
  EXPECT_NEAR(with.final_k1, kK1, 0.003);
  EXPECT_LT(with.r_err_deg_per_m, 0.7 * without.r_err_deg_per_m);
  EXPECT_LT(with.t_err_pct, without.t_err_pct);
}

TEST(SelfCalibration, FindsNoRadialDistortionInPinholeImages) {
  auto world = SyntheticWorld::Create(TurnsDrive());
  ASSERT_TRUE(world.ok()) << world.status();
  const RunResult run = Track(*world, RenderWithRightShift(*world, 0.0), StereoOdometryOptions());
  std::cerr << "[ measured ] pinhole images: k1 estimate " << run.final_k1 << "\n";
  EXPECT_EQ(run.lost, 0);
  EXPECT_LT(std::abs(run.final_k1), 0.0015);
}

}  // namespace
}  // namespace vo
