// A stopped vehicle must not drift, also when something large moves through
// the view: a lorry crossing in front at a junction, covering most of the
// image and most of the features.
#include <gtest/gtest.h>

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <iostream>
#include <memory>
#include <opencv2/imgproc.hpp>
#include <optional>
#include <vector>

#include "test_support.h"
#include "vo/core/evaluation.h"
#include "vo/core/stereo_odometry.h"
#include "vo/sim/synthetic_sequence.h"

namespace vo {
namespace {

// Texture of the lorry's side: blotches and fine grain.
cv::Mat SideTexture(int width, int height) {
  return testing::NoiseTexture(width, height, 17, {40, 10, 3});
}

// Pastes the side (a plane facing the camera at one depth, so one disparity)
// with its left edge at column `x` of the left image, clipped to the image.
void Paste(const cv::Mat& side, int x, int y, cv::Mat* image) {
  const cv::Rect target =
      cv::Rect(x, y, side.cols, side.rows) & cv::Rect(0, 0, image->cols, image->rows);
  if (target.empty()) return;
  side(cv::Rect(target.x - x, target.y - y, target.width, target.height)).copyTo((*image)(target));
}

// A drive of the renderer and an engine for its rig. `world` and `odometry`
// are empty (after a test failure) when either cannot be made.
struct Drive {
  SyntheticSequenceOptions options;
  std::optional<SyntheticWorld> world;
  std::unique_ptr<StereoOdometry> odometry;
};

Drive StartDrive(SyntheticTrajectory trajectory, int num_frames, uint32_t seed,
                 double max_acceleration_mps2, bool warped_templates = true) {
  Drive drive;
  drive.options.num_frames = num_frames;
  drive.options.seed = seed;
  drive.options.trajectory = trajectory;
  auto world = SyntheticWorld::Create(drive.options);
  EXPECT_TRUE(world.ok()) << world.status();
  if (!world.ok()) return drive;
  StereoOdometryOptions options;
  options.max_acceleration_mps2 = max_acceleration_mps2;
  options.temporal.warped_templates = warped_templates;
  auto odometry = StereoOdometry::Create(world->rig(), options);
  EXPECT_TRUE(odometry.ok()) << odometry.status();
  if (!odometry.ok()) return drive;
  drive.world.emplace(*std::move(world));
  drive.odometry = *std::move(odometry);
  return drive;
}

struct CrossingRun {
  double drift_m = 0.0;  // furthest the estimate got from where it stopped
  double path_m = 0.0;   // sum of the per-frame translations while stopped
  int stopped_frames = 0;
  int covered_frames = 0;  // with over half the lorry in view
  int lost = 0;
};

// The renderer's stop drive; from 3 frames into its stop a lorry side (a
// plane facing the camera `depth_m` away, so one disparity) crosses from
// the left at `speed_mps`. It covers 75 % of the image height and 70 % of
// its width. The engine starts 12 frames before the stop (braking) and runs
// 5 frames past it.
CrossingRun RunWithCrossingLorry(
    double speed_mps, double depth_m,
    double max_acceleration_mps2 = StereoOdometryOptions{}.max_acceleration_mps2,
    bool warped_templates = true) {
  CrossingRun run;
  Drive drive =
      StartDrive(SyntheticTrajectory::kStop, 110, 3, max_acceleration_mps2, warped_templates);
  if (!drive.odometry) return run;
  const SyntheticSequenceOptions& o = drive.options;
  auto& world = drive.world;
  auto& odo = drive.odometry;
  const auto& gt = world->world_from_cam();
  std::vector<bool> stopped(o.num_frames, false);
  for (int i = 1; i < o.num_frames; ++i) {
    stopped[i] = (gt[i].translation - gt[i - 1].translation).norm() < 1e-9;
  }
  const int stop_begin =
      static_cast<int>(std::find(stopped.begin(), stopped.end(), true) - stopped.begin());
  const int stop_end = static_cast<int>(
      std::find(stopped.begin() + stop_begin, stopped.end(), false) - stopped.begin());
  EXPECT_GE(stop_begin, 12);
  EXPECT_GE(stop_end - stop_begin, 20) << "the drive should stop for 20+ frames";
  EXPECT_LE(stop_end + 5, o.num_frames);

  const StereoRig& rig = world->rig();
  const int disparity = static_cast<int>(std::lround(rig.fx * rig.baseline_m / depth_m));
  const double step_px = speed_mps / o.frame_rate_hz * rig.fx / depth_m;
  const cv::Mat side = SideTexture(rig.image_size.width * 7 / 10, rig.image_size.height * 3 / 4);
  const int top = rig.image_size.height / 8;

  Eigen::Vector3d stop_position = Eigen::Vector3d::Zero();
  for (int i = stop_begin - 12; i < stop_end + 5; ++i) {
    StereoFrame f = world->RenderFrame(i);
    const int k = i - (stop_begin + 3);
    if (stopped[i] && k >= 0) {
      const int x = static_cast<int>(std::lround(-side.cols + k * step_px));
      Paste(side, x, top, &f.left);
      Paste(side, x - disparity, top, &f.right);
      run.covered_frames += x > -side.cols / 2 && x < rig.image_size.width - side.cols / 2;
    }
    auto r = odo->Track(f);
    EXPECT_TRUE(r.ok()) << r.status();
    if (!r.ok()) return run;
    EXPECT_TRUE(r->world_from_cam.IsFinite());
    run.lost += r->state == TrackingState::kLost;
    if (i == stop_begin - 1) stop_position = r->world_from_cam.translation;
    if (stopped[i]) {
      ++run.stopped_frames;
      run.path_m += r->prev_from_curr.translation.norm();
      run.drift_m = std::max(run.drift_m, (r->world_from_cam.translation - stop_position).norm());
    }
  }
  std::cerr << "[ measured ] lorry at " << speed_mps << " m/s, " << depth_m
            << " m away, max_acceleration_mps2 " << max_acceleration_mps2 << ": drift "
            << "at most " << run.drift_m << " m (path " << run.path_m << " m) over "
            << run.stopped_frames << " stopped frames (" << run.covered_frames
            << " with over half the lorry in view), " << run.lost << " lost\n";
  return run;
}

// 4 m/s, 7 m away (41 px per frame). Without the acceleration limit and
// without warped re-tracking the estimate follows the lorry once its features
// outnumber the background's. Either one alone keeps the car still (measured
// 0.004 m of drift with warped re-tracking and no limit, 2026-12-22).
TEST(CrossingObject, StoppedVehicleDoesNotFollowALorryCrossingMostOfTheView) {
  const CrossingRun unguarded = RunWithCrossingLorry(4.0, 7.0, /*max_acceleration_mps2=*/0.0,
                                                     /*warped_templates=*/false);
  EXPECT_GT(unguarded.drift_m, 0.3) << "the scene should fool an engine without either guard";
  const CrossingRun limit_only =
      RunWithCrossingLorry(4.0, 7.0, StereoOdometryOptions{}.max_acceleration_mps2,
                           /*warped_templates=*/false);
  ASSERT_GE(limit_only.covered_frames, 10);
  EXPECT_LT(limit_only.drift_m, 0.03);
  EXPECT_EQ(limit_only.lost, 0);
  const CrossingRun warped_only = RunWithCrossingLorry(4.0, 7.0, /*max_acceleration_mps2=*/0.0);
  EXPECT_LT(warped_only.drift_m, 0.03);
  EXPECT_EQ(warped_only.lost, 0);
  const CrossingRun run = RunWithCrossingLorry(4.0, 7.0);
  EXPECT_LT(run.drift_m, 0.03);
  EXPECT_EQ(run.lost, 0);
}

// Driving behind a lorry at the same speed: its back, 7 m ahead, stands
// still in the image and covers the middle 60 % of it for 30 frames, so
// "no motion" is what most features say. Returns the t_err (%) of the drive
// against ground truth over 10-40 m segments, and counts lost frames.
double FollowLorry(double max_acceleration_mps2, int* lost) {
  Drive drive = StartDrive(SyntheticTrajectory::kStraight, 70, 5, max_acceleration_mps2);
  if (!drive.odometry) return 1e9;
  const SyntheticSequenceOptions& o = drive.options;
  auto& world = drive.world;
  auto& odo = drive.odometry;
  const StereoRig& rig = world->rig();
  const int disparity = static_cast<int>(std::lround(rig.fx * rig.baseline_m / 7.0));
  const cv::Mat back = SideTexture(rig.image_size.width * 6 / 10, rig.image_size.height * 6 / 10);
  const int x = (rig.image_size.width - back.cols) / 2, y = rig.image_size.height / 5;
  std::vector<Rigid3d> poses;
  *lost = 0;
  for (int i = 0; i < o.num_frames; ++i) {
    StereoFrame f = world->RenderFrame(i);
    if (i >= 20 && i < 50) {
      Paste(back, x, y, &f.left);
      Paste(back, x - disparity, y, &f.right);
    }
    auto r = odo->Track(f);
    EXPECT_TRUE(r.ok()) << r.status();
    if (!r.ok()) return 1e9;
    *lost += r->state == TrackingState::kLost;
    poses.push_back(r->world_from_cam);
  }
  EvaluationOptions e;
  e.segment_lengths_m = {10, 20, 30, 40};
  auto eval = EvaluateTrajectory(world->world_from_cam(), poses, e);
  EXPECT_TRUE(eval.ok() && eval->t_err_pct.has_value());
  const double t_err = eval.ok() && eval->t_err_pct ? *eval->t_err_pct : 1e9;
  std::cerr << "[ measured ] following a lorry at the same speed, max_acceleration_mps2 "
            << max_acceleration_mps2 << ": t_err " << t_err << " %, " << *lost << " lost\n";
  return t_err;
}

// Without the acceleration limit the engine "stops" behind the lorry: t_err
// 59 %.
TEST(CrossingObject, DrivingBehindALorryAtTheSameSpeedKeepsTheOwnMotion) {
  int lost_unlimited = 0, lost = 0;
  const double unlimited = FollowLorry(/*max_acceleration_mps2=*/0.0, &lost_unlimited);
  EXPECT_GT(unlimited, 10.0) << "the scene should fool an engine without the limit";
  const double limited = FollowLorry(StereoOdometryOptions().max_acceleration_mps2, &lost);
  EXPECT_EQ(lost, 0);
  EXPECT_LT(limited, 0.2);
}

}  // namespace
}  // namespace vo
