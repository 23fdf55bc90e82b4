// Online estimation of the rig's disparity offset and of a residual radial
// distortion (SelfCalibrationOptions): the evidence and the estimator on
// exact observations, then the engine on rendered drives whose cameras are
// slightly off.
#include "self_calibration.h"

#include <gtest/gtest.h>

#include <cmath>
#include <iostream>
#include <opencv2/imgproc.hpp>
#include <random>
#include <vector>

#include "vo/core/evaluation.h"
#include "vo/core/stereo_odometry.h"
#include "vo/sim/synthetic_sequence.h"

namespace vo {

namespace internal {
namespace {

StereoRig KittiLikeRig() {
  StereoRig rig;
  rig.fx = rig.fy = 718.856;
  rig.cx = 607.1928;
  rig.cy = 185.2157;
  rig.baseline_m = 0.537;
  rig.image_size = cv::Size(1241, 376);
  return rig;
}

// Forward by forward_m with a yaw, as curr_from_ref.
Rigid3d Drive(double forward_m, double yaw_deg) {
  const Rigid3d ref_from_curr(
      Eigen::Quaterniond(Eigen::AngleAxisd(yaw_deg * M_PI / 180.0, Eigen::Vector3d::UnitY())),
      Eigen::Vector3d(0.02 * forward_m, 0.0, forward_m));
  return ref_from_curr.Inverse();
}

// Exact observations of points 3-60 m away, seen by a rig whose measured
// disparities are all `offset_px` too small (a small yaw between the
// rectified cameras): every reference point is triangulated too far, every
// current right pixel sits offset_px to the right.
std::vector<StereoObservation> MiscalibratedObservations(const StereoRig& rig,
                                                         const Rigid3d& curr_from_ref,
                                                         double offset_px, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(50.0, rig.image_size.width - 50.0);
  std::uniform_real_distribution<double> v(20.0, rig.image_size.height - 20.0);
  std::uniform_real_distribution<double> z(3.0, 60.0);
  const double fxb = rig.fx * rig.baseline_m;
  std::vector<StereoObservation> obs;
  while (obs.size() < 400) {
    const double zc = z(rng), uc = u(rng), vc = v(rng);
    const Eigen::Vector3d in_curr((uc - rig.cx) / rig.fx * zc, (vc - rig.cy) / rig.fy * zc, zc);
    StereoObservation o;
    o.point_in_ref = curr_from_ref.Inverse() * in_curr;
    if (o.point_in_ref.z() < 2.0) continue;
    const double d_ref = fxb / o.point_in_ref.z();
    o.point_in_ref *= d_ref / (d_ref - offset_px);
    o.left_px = Eigen::Vector2d(uc, vc);
    o.right_px = Eigen::Vector2d(uc - fxb / zc + offset_px, vc);
    obs.push_back(o);
  }
  return obs;
}

std::vector<int> All(size_t n) {
  std::vector<int> all(n);
  for (size_t i = 0; i < n; ++i) all[i] = static_cast<int>(i);
  return all;
}

TEST(DisparityOffsetEvidence, MeasuresTheOffsetOfAMiscalibratedRig) {
  const StereoRig rig = KittiLikeRig();
  const Rigid3d truth = Drive(1.0, 1.0);
  for (const double offset : {-0.4, -0.1, 0.0, 0.3}) {
    const std::vector<StereoObservation> obs = MiscalibratedObservations(rig, truth, offset, 7);
    const MotionEstimate e =
        EstimateMotion(obs, rig, RansacOptions(), RefinementOptions(), Rigid3d(), 12);
    ASSERT_TRUE(e.success) << e.message;
    const ScalarEvidence evidence = EstimateDisparityOffsetEvidence(
        obs, e.inlier_indices, rig, e.curr_from_ref, RefinementOptions().huber_px);
    ASSERT_GT(evidence.information, 0.0);
    // One Gauss-Newton step from offset 0: exact up to the second-order terms.
    const double measured = -evidence.gradient / evidence.information;
    EXPECT_NEAR(measured, offset, 0.02 + 0.1 * std::abs(offset)) << "true offset " << offset;
  }
}

TEST(DisparityOffsetEvidence, HasNoInformationWithoutMotionOrInliers) {
  const StereoRig rig = KittiLikeRig();
  // Standing still, the offset scales both frames' points alike and nothing
  // tells it apart.
  const std::vector<StereoObservation> still = MiscalibratedObservations(rig, Rigid3d(), 0.3, 3);
  const ScalarEvidence none = EstimateDisparityOffsetEvidence(
      still, All(still.size()), rig, Rigid3d(), RefinementOptions().huber_px);
  EXPECT_LT(none.information, 1e-6);
  const ScalarEvidence empty =
      EstimateDisparityOffsetEvidence(still, {}, rig, Rigid3d(), RefinementOptions().huber_px);
  EXPECT_EQ(empty.information, 0.0);
  EXPECT_EQ(empty.gradient, 0.0);
}

// The estimator: frames of evidence pull the offset from its start to the
// truth, within its clamp, and an estimate that is off stays where it starts.
TEST(SelfCalibrationEstimator, ConvergesOnTheOffsetOverFrames) {
  const StereoRig rig = KittiLikeRig();
  SelfCalibrationOptions options;
  options.estimate_radial_distortion = false;
  SelfCalibration calibration(rig, options);
  EXPECT_EQ(calibration.disparity_offset_px(), 0.0);
  const Rigid3d truth = Drive(1.0, 0.5);
  for (int frame = 0; frame < 40; ++frame) {
    // The observations are built with the offset in use, as the engine does:
    // what remains is the truth minus the estimate.
    const double remaining = 0.35 - calibration.disparity_offset_px();
    const std::vector<StereoObservation> obs =
        MiscalibratedObservations(rig, truth, remaining, 100 + frame);
    calibration.AddFrame(obs, All(obs.size()), truth, RefinementOptions().huber_px);
  }
  EXPECT_NEAR(calibration.disparity_offset_px(), 0.35, 0.03);
  EXPECT_GT(calibration.offset().information, 0.0);
  EXPECT_EQ(calibration.radial_k1(), 0.0);
  EXPECT_EQ(calibration.k1().information, 0.0);
}

TEST(SelfCalibrationEstimator, ClampsToTheLargestOffsetAndKeepsItsStartWhenOff) {
  const StereoRig rig = KittiLikeRig();
  const Rigid3d truth = Drive(1.0, 0.0);
  SelfCalibrationOptions clamped;
  clamped.max_disparity_offset_px = 0.1;
  clamped.prior_information = 1.0;
  SelfCalibration calibration(rig, clamped);
  for (int frame = 0; frame < 10; ++frame) {
    const std::vector<StereoObservation> obs =
        MiscalibratedObservations(rig, truth, 0.8 - calibration.disparity_offset_px(), frame);
    calibration.AddFrame(obs, All(obs.size()), truth, RefinementOptions().huber_px);
  }
  EXPECT_DOUBLE_EQ(calibration.disparity_offset_px(), 0.1);

  SelfCalibrationOptions off;
  off.estimate_disparity_offset = false;
  off.estimate_radial_distortion = false;
  off.initial_disparity_offset_px = 0.25;
  SelfCalibration fixed(rig, off);
  const std::vector<StereoObservation> obs = MiscalibratedObservations(rig, truth, 0.5, 1);
  fixed.AddFrame(obs, All(obs.size()), truth, RefinementOptions().huber_px);
  EXPECT_EQ(fixed.disparity_offset_px(), 0.25);
  EXPECT_EQ(fixed.offset().information, 0.0);
}

TEST(SelfCalibrationEstimator, DistortIsTheInverseOfUndistortToFirstOrder) {
  const StereoRig rig = KittiLikeRig();
  SelfCalibration calibration(rig, SelfCalibrationOptions());
  calibration.Restore({0.0, 0.0, 0.0}, {-0.01, 0.0, 0.0});
  EXPECT_EQ(calibration.radial_k1(), -0.01);
  // The principal point does not move; a pixel moves inwards by a = k1 |x|^2
  // of its offset d from it, and Distort brings it back up to the
  // second-order term, about 2 a^2 d (0.065 px at KITTI's corner).
  const cv::Point2f centre(static_cast<float>(rig.cx), static_cast<float>(rig.cy));
  EXPECT_EQ(calibration.Undistort(centre), centre);
  for (const cv::Point2f p : {cv::Point2f(1200.f, 360.f), cv::Point2f(800.f, 250.f)}) {
    const double x = (p.x - rig.cx) / rig.fx, y = (p.y - rig.cy) / rig.fx;
    const double a = -0.01 * (x * x + y * y);
    const cv::Point2f undistorted = calibration.Undistort(p);
    EXPECT_NEAR(undistorted.x, rig.cx + (p.x - rig.cx) * (1.0 + a), 1e-3);
    EXPECT_NEAR(undistorted.y, rig.cy + (p.y - rig.cy) * (1.0 + a), 1e-3);
    const cv::Point2f back = calibration.Distort(undistorted);
    EXPECT_NEAR(back.x, p.x, 2.5 * a * a * std::abs(p.x - rig.cx) + 1e-3) << p;
    EXPECT_NEAR(back.y, p.y, 2.5 * a * a * std::abs(p.y - rig.cy) + 1e-3) << p;
  }
}

}  // namespace
}  // namespace internal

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
