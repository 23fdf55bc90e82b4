#include "vo/core/stereo_odometry.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <functional>
#include <iostream>
#include <limits>
#include <memory>
#include <opencv2/imgproc.hpp>
#include <string>
#include <vector>

#include "absl/strings/match.h"
#include "cpu_dispatch.h"
#include "stereo_matcher.h"
#include "test_support.h"
#include "vo/core/evaluation.h"
#include "vo/core/kitti_sequence.h"
#include "vo/core/trajectory_io.h"
#include "vo/sim/synthetic_sequence.h"

namespace vo {
namespace {

using ::testing::HasSubstr;
using ::testing::Not;

struct RunOutput {
  std::vector<Rigid3d> poses;
  std::vector<TrackResult> results;
};

std::vector<StereoFrame> RenderAll(const SyntheticWorld& world, int num_frames) {
  std::vector<StereoFrame> frames;
  for (int i = 0; i < num_frames; ++i) frames.push_back(world.RenderFrame(i));
  return frames;
}

RunOutput RunEngine(const StereoRig& rig, const std::vector<StereoFrame>& frames,
                    const StereoOdometryOptions& options) {
  RunOutput out;
  auto odo = StereoOdometry::Create(rig, options);
  EXPECT_TRUE(odo.ok()) << odo.status();
  if (!odo.ok()) return out;
  for (const StereoFrame& frame : frames) {
    auto r = (*odo)->Track(frame);
    EXPECT_TRUE(r.ok()) << r.status();
    if (!r.ok()) return out;
    EXPECT_TRUE(r->world_from_cam.IsFinite());
    EXPECT_TRUE(r->prev_from_curr.IsFinite());
    out.poses.push_back(r->world_from_cam);
    out.results.push_back(*r);
  }
  return out;
}

SyntheticSequenceOptions MixedDrive(int frames) {
  SyntheticSequenceOptions o;
  o.num_frames = frames;
  o.seed = 11;
  o.trajectory = SyntheticTrajectory::kMixed;
  o.noise_sigma = 2.0;
  o.blur_sigma = 0.6;
  o.repetitive_texture = true;
  return o;
}

EvaluationOptions ShortSegments() {
  EvaluationOptions e;
  e.segment_lengths_m = {10, 20, 30, 40, 50};
  return e;
}

// How far the estimate moved, summed over the frames where ground truth
// stands still.
struct StandStill {
  int frames = 0;
  double drift_m = 0.0;
};

StandStill DriftWhileStopped(const std::vector<Rigid3d>& gt, const std::vector<Rigid3d>& poses) {
  StandStill still;
  for (size_t i = 1; i < poses.size() && i < gt.size(); ++i) {
    if ((gt[i].translation - gt[i - 1].translation).norm() < 1e-9) {
      ++still.frames;
      still.drift_m += (poses[i].translation - poses[i - 1].translation).norm();
    }
  }
  return still;
}

// A whole rendered drive through the engine with its default options,
// scored over ShortSegments.
struct ScoredDrive {
  std::vector<Rigid3d> gt;
  RunOutput run;
  int lost = 0;
  absl::StatusOr<EvaluationResult> eval = absl::UnknownError("not run");
};

ScoredDrive RunAndScore(const SyntheticSequenceOptions& options) {
  ScoredDrive drive;
  absl::StatusOr<SyntheticWorld> world = SyntheticWorld::Create(options);
  EXPECT_TRUE(world.ok()) << world.status();
  if (!world.ok()) return drive;
  drive.gt = world->world_from_cam();
  drive.run = RunEngine(world->rig(), RenderAll(*world, options.num_frames), {});
  for (const TrackResult& r : drive.run.results) drive.lost += r.state == TrackingState::kLost;
  if (drive.run.poses.size() == drive.gt.size()) {
    drive.eval = EvaluateTrajectory(drive.gt, drive.run.poses, ShortSegments());
  }
  return drive;
}

// The whole pipeline on a rendered drive with turns, a stop, sensor noise,
// blur and repetitive texture.
TEST(StereoOdometry, RecoversTrajectoryOnSyntheticDriveWithTurnsAndStop) {
  const ScoredDrive drive = RunAndScore(MixedDrive(160));
  ASSERT_EQ(drive.run.poses.size(), 160u);
  EXPECT_EQ(drive.lost, 0);
  const auto& eval = drive.eval;
  ASSERT_TRUE(eval.ok()) << eval.status();
  ASSERT_GT(eval->num_segments, 0);
  EXPECT_LT(*eval->t_err_pct, 0.2);
  EXPECT_LT(*eval->r_err_deg_per_m, 0.005);
  std::cerr << "[ measured ] synthetic mixed drive: t_err " << *eval->t_err_pct << " %, r_err "
            << *eval->r_err_deg_per_m << " deg/m over " << eval->num_segments << " segments\n";

  // No drift while stopped.
  const StandStill still = DriftWhileStopped(drive.gt, drive.run.poses);
  ASSERT_GE(still.frames, 10) << "the mixed drive should contain a stop";
  EXPECT_LT(still.drift_m, 0.01) << "over " << still.frames << " stopped frames";
  std::cerr << "[ measured ] drift while stopped: " << still.drift_m << " m over " << still.frames
            << " frames\n";
}

// Traffic beside the car: the world is not all static. A truck in the left
// lane covers a third of the view while the car waits at the stop (frames
// 96-115); its features move together, a second motion that RANSAC must not
// take for the car's. An oncoming car passes before it.
TEST(StereoOdometry, TrafficPassingTheWaitingCarIsNotFollowed) {
  SyntheticSequenceOptions o = MixedDrive(130);
  o.num_vehicles = 3;
  const ScoredDrive drive = RunAndScore(o);
  ASSERT_EQ(drive.run.poses.size(), 130u);
  EXPECT_EQ(drive.lost, 0);
  const auto& eval = drive.eval;
  ASSERT_TRUE(eval.ok()) << eval.status();
  ASSERT_GT(eval->num_segments, 0);
  EXPECT_LT(*eval->t_err_pct, 0.15);
  const StandStill still = DriftWhileStopped(drive.gt, drive.run.poses);
  ASSERT_GE(still.frames, 10);
  EXPECT_LT(still.drift_m, 0.01) << "over " << still.frames << " stopped frames";
  std::cerr << "[ measured ] with traffic: t_err " << *eval->t_err_pct << " %, r_err "
            << *eval->r_err_deg_per_m << " deg/m; drift while stopped " << still.drift_m
            << " m over " << still.frames << " frames\n";
}

// A dim scene (dusk, a tunnel, an under-exposed camera): every image of the
// drive scaled by 0.12 and requantized to 8 bits, with a grey level of sensor
// noise on top, so the brightest pixel is about 30 and most FAST corners of
// the default threshold are gone. The detector halves its threshold until it
// finds enough corners (16, 8, 4). With one halving only, this drive kept 41
// inliers per frame (412 bright) and scored t_err 0.157 %, r_err 0.0050 deg/m;
// with as many as needed 201 and 0.085 %, 0.0021. docs/BENCHMARKS.md has the
// same on KITTI.
TEST(StereoOdometry, DimSceneKeepsTracking) {
  constexpr int kFrames = 60;
  const SyntheticSequenceOptions options = MixedDrive(kFrames);
  absl::StatusOr<SyntheticWorld> world = SyntheticWorld::Create(options);
  ASSERT_TRUE(world.ok()) << world.status();
  const std::vector<StereoFrame> bright = RenderAll(*world, kFrames);
  std::vector<StereoFrame> dim = bright;
  cv::RNG rng(20261222);
  for (StereoFrame& f : dim) {
    for (cv::Mat* image : {&f.left, &f.right}) {
      cv::Mat scaled, noise(image->size(), CV_32F);
      image->convertTo(scaled, CV_32F, 0.12);
      rng.fill(noise, cv::RNG::NORMAL, 0.0, 1.0);
      cv::Mat out;
      cv::Mat(scaled + noise).convertTo(out, CV_8U);
      *image = out;
    }
  }
  double max_grey = 0.0;
  cv::minMaxLoc(dim[0].left, nullptr, &max_grey);
  EXPECT_LE(max_grey, 40.0);

  const RunOutput normal = RunEngine(world->rig(), bright, {});
  const RunOutput dark = RunEngine(world->rig(), dim, {});
  ASSERT_EQ(dark.poses.size(), static_cast<size_t>(kFrames));
  ASSERT_EQ(normal.poses.size(), static_cast<size_t>(kFrames));
  int lost = 0;
  double inliers_dark = 0.0, inliers_normal = 0.0;
  for (int i = 0; i < kFrames; ++i) {
    lost += dark.results[i].state == TrackingState::kLost;
    inliers_dark += dark.results[i].num_inliers;
    inliers_normal += normal.results[i].num_inliers;
  }
  EXPECT_EQ(lost, 0);
  EXPECT_GT(inliers_dark / kFrames, 120.0);
  const auto eval = EvaluateTrajectory(world->world_from_cam(), dark.poses, ShortSegments());
  ASSERT_TRUE(eval.ok()) << eval.status();
  ASSERT_GT(eval->num_segments, 0);
  EXPECT_LT(*eval->t_err_pct, 0.12);
  EXPECT_LT(*eval->r_err_deg_per_m, 0.0035);
  std::cerr << "[ measured ] dim scene (gain 0.12): t_err " << *eval->t_err_pct << " %, r_err "
            << *eval->r_err_deg_per_m << " deg/m; inliers per frame " << inliers_dark / kFrames
            << " against " << inliers_normal / kFrames << " in the bright drive\n";
}

// Every 5th frame of a drive through sharp turns: the view turns by up to
// 20 deg between frames, which moves the image further than the KLT pyramid
// reaches from either the constant-velocity or the no-motion prediction.
// Before the turn guesses (TurnGuesses) the same drive through vo_client
// synth --seed=11 --trajectory=turns and vo_bench_engine --stride=5 lost 11
// of 60 frames and scored t_err 16.9 %. Where the turn starts or ends, the
// constant-velocity prediction can also lead KLT to a wrong motion that a
// few matches agree with; such a weak motion now gives way to another
// prediction's if that one has more inliers: t_err 0.417 % before, 0.317 %
// with it, 0.127 % with the warped re-tracking of fast frames, 0.124 % with
// its road model (2026-12-22).
TEST(StereoOdometry, SharpTurnsAtFiveTimesTheSpeedAreNotLost) {
  constexpr int kStride = 5, kRendered = 300;
  SyntheticSequenceOptions o = MixedDrive(kRendered);
  o.trajectory = SyntheticTrajectory::kTurns;
  auto world = SyntheticWorld::Create(o);
  ASSERT_TRUE(world.ok()) << world.status();
  std::vector<StereoFrame> frames;
  std::vector<Rigid3d> gt;
  for (int i = 0; i < kRendered; i += kStride) {
    frames.push_back(world->RenderFrame(i));
    gt.push_back(world->world_from_cam()[i]);
  }
  // The turn logic alone: on pinhole images the radial-distortion estimate
  // can only add noise (0.317 -> 0.396 % here; docs/BENCHMARKS.md).
  StereoOdometryOptions options;
  options.self_calibration.estimate_radial_distortion = false;
  const RunOutput run = RunEngine(world->rig(), frames, options);
  ASSERT_EQ(run.poses.size(), frames.size());
  int lost = 0, weak_retried = 0;
  double max_turn_deg = 0.0;
  for (size_t i = 0; i < frames.size(); ++i) {
    lost += run.results[i].state == TrackingState::kLost;
    const std::string& message = run.results[i].message;
    weak_retried += absl::StartsWith(message, "tracked from") &&
                    absl::StrContains(message, "the constant-velocity one gave only");
    if (i > 0) {
      max_turn_deg =
          std::max(max_turn_deg, (gt[i - 1].Inverse() * gt[i]).AngleRad() * 180.0 / M_PI);
    }
  }
  ASSERT_GT(max_turn_deg, 15.0) << "the drive should turn sharply between sampled frames";
  EXPECT_EQ(lost, 0);
  auto eval = EvaluateTrajectory(gt, run.poses, ShortSegments());
  ASSERT_TRUE(eval.ok()) << eval.status();
  ASSERT_GT(eval->num_segments, 0);
  EXPECT_LT(*eval->t_err_pct, 0.2);
  EXPECT_GE(weak_retried, 1) << "the drive should contain a weak constant-velocity motion";
  std::cerr << "[ measured ] turns at 5x: " << lost << " lost, t_err " << *eval->t_err_pct
            << " %, r_err " << *eval->r_err_deg_per_m << " deg/m, largest turn " << max_turn_deg
            << " deg per frame, " << weak_retried << " weak motions replaced\n";
}

// A 30 Hz camera at 10 m/s moves 0.33 m between frames. Each new reference
// adds the noise of one frame pair, so the engine keeps a reference until it
// has moved half a metre (KeyframeOptions): every other frame, which halves
// the pairs integrated per metre. Here: t_err 0.030 % against 0.035 % frame
// to frame (thresholds 0); over the 900-frame 30 Hz mixed drive of
// docs/BENCHMARKS.md, 0.044 % against 0.063 %.
TEST(StereoOdometry, HighFrameRateCameraKeepsItsReferenceForHalfAMetre) {
  constexpr int kFrames = 150;
  SyntheticSequenceOptions o = MixedDrive(kFrames);
  o.trajectory = SyntheticTrajectory::kStraight;
  o.frame_rate_hz = 30.0;
  auto world = SyntheticWorld::Create(o);
  ASSERT_TRUE(world.ok()) << world.status();
  const auto& gt = world->world_from_cam();
  const double step_m = (gt[kFrames - 1].translation - gt[0].translation).norm() / (kFrames - 1);
  ASSERT_GT(step_m, 0.25);
  ASSERT_LT(step_m, 0.5) << "the test needs frames closer than the 0.5 m threshold";
  const std::vector<StereoFrame> frames = RenderAll(*world, kFrames);

  auto score = [&](const StereoOdometryOptions& options, int* keyframes) {
    const RunOutput run = RunEngine(world->rig(), frames, options);
    EXPECT_EQ(run.poses.size(), frames.size());
    *keyframes = 0;
    for (size_t i = 0; i < run.results.size(); ++i) {
      if (i > 0) {
        EXPECT_EQ(run.results[i].state, TrackingState::kTracking) << i;
      }
      *keyframes += run.results[i].is_keyframe;
    }
    auto eval =
        EvaluateTrajectory({gt.begin(), gt.begin() + run.poses.size()}, run.poses, ShortSegments());
    EXPECT_TRUE(eval.ok() && eval->t_err_pct.has_value());
    return eval.ok() && eval->t_err_pct ? *eval->t_err_pct : 1e9;
  };
  int keyframes = 0, every_frame = 0;
  const double t_err = score({}, &keyframes);
  StereoOdometryOptions frame_to_frame;
  frame_to_frame.keyframe.min_translation_m = 0.0;
  frame_to_frame.keyframe.min_rotation_deg = 0.0;
  const double t_err_frame_to_frame = score(frame_to_frame, &every_frame);
  std::cerr << "[ measured ] 30 Hz straight drive, " << step_m << " m per frame: " << keyframes
            << " references in " << kFrames << " frames, t_err " << t_err
            << " % (frame to frame: " << every_frame << ", " << t_err_frame_to_frame << " %)\n";
  EXPECT_EQ(every_frame, kFrames);
  // Two frames (0.66 m) per reference; a third now and then is allowed.
  EXPECT_GE(keyframes, kFrames / 3);
  EXPECT_LE(keyframes, kFrames / 2 + 2);
  EXPECT_LT(t_err, 0.1);
}

TEST(StereoOdometry, FirstFrameInitialisesAtTheGivenPose) {
  auto world = SyntheticWorld::Create(MixedDrive(3));
  ASSERT_TRUE(world.ok());
  const Rigid3d start(Eigen::Quaterniond(Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitY())),
                      Eigen::Vector3d(1, 2, 3));
  auto odo = StereoOdometry::Create(world->rig(), {}, start);
  ASSERT_TRUE(odo.ok());
  auto r = (*odo)->Track(world->RenderFrame(0));
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->state, TrackingState::kInitializing);
  EXPECT_THAT(r->world_from_cam, testing::Rigid3dNear(start, 1e-9, 1e-12));
  EXPECT_GT(r->num_stereo_matches, 200);
}

TEST(StereoOdometry, ReportsLostOnTexturelessImagesThenRecovers) {
  auto world = SyntheticWorld::Create(MixedDrive(30));
  ASSERT_TRUE(world.ok());
  auto odo = StereoOdometry::Create(world->rig(), {});
  ASSERT_TRUE(odo.ok());
  std::vector<TrackingState> states;
  for (int i = 0; i < 30; ++i) {
    StereoFrame f = world->RenderFrame(i);
    if (i >= 10 && i < 14) {  // lens cap on
      f.left.setTo(0);
      f.right.setTo(0);
    }
    auto r = (*odo)->Track(f);
    ASSERT_TRUE(r.ok()) << r.status();
    ASSERT_TRUE(r->world_from_cam.IsFinite());
    ASSERT_TRUE(r->prev_from_curr.IsFinite());
    states.push_back(r->state);
    if (r->state == TrackingState::kLost) {
      EXPECT_FALSE(r->message.empty());
    }
    // Frame 10 is tracked against the last textured frame, so the other
    // predictions are worth a try; frames 11-13 against a black one, where
    // none can succeed and none is tried.
    if (i == 10) {
      EXPECT_THAT(r->message, HasSubstr("also tried the no-motion prediction"));
    }
    if (i > 10 && i < 15) {
      EXPECT_THAT(r->message, HasSubstr("the reference frame has only 0 features")) << i;
      EXPECT_THAT(r->message, Not(HasSubstr("also tried"))) << i;
    }
  }
  for (int i = 10; i < 14; ++i) EXPECT_EQ(states[i], TrackingState::kLost) << i;
  // Frame 14 is the first textured one again (a fresh reference), 15 tracks.
  for (int i = 15; i < 30; ++i) EXPECT_EQ(states[i], TrackingState::kTracking) << i;
}

TEST(StereoOdometry, LostFramesFollowConstantVelocity) {
  auto world = SyntheticWorld::Create(MixedDrive(12));
  ASSERT_TRUE(world.ok());
  auto odo = StereoOdometry::Create(world->rig(), {});
  ASSERT_TRUE(odo.ok());
  TrackResult before, lost;
  for (int i = 0; i < 11; ++i) {
    StereoFrame f = world->RenderFrame(i);
    if (i == 10) {
      f.left.setTo(0);
      f.right.setTo(0);
    }
    auto r = (*odo)->Track(f);
    ASSERT_TRUE(r.ok());
    (i == 9 ? before : lost) = *r;
  }
  ASSERT_EQ(lost.state, TrackingState::kLost);
  EXPECT_THAT(lost.prev_from_curr, testing::Rigid3dNear(before.prev_from_curr, 1e-6, 1e-6));
  // Moving, the no-motion prediction is a second, different start for KLT.
  EXPECT_THAT(lost.message, HasSubstr("also tried the no-motion prediction"));
}

TEST(StereoOdometry, StandingStillTheNoMotionPredictionIsNotTriedTwice) {
  auto world = SyntheticWorld::Create(MixedDrive(1));
  ASSERT_TRUE(world.ok());
  auto odo = StereoOdometry::Create(world->rig(), {});
  ASSERT_TRUE(odo.ok());
  const StereoFrame first = world->RenderFrame(0);
  TrackResult lost;
  for (int i = 0; i < 6; ++i) {
    StereoFrame f = first;  // the same view: a car waiting at a junction
    f.left = first.left.clone();
    f.right = first.right.clone();
    f.timestamp_ns = first.timestamp_ns + i * 100'000'000;
    if (i == 5) {
      f.left.setTo(0);
      f.right.setTo(0);
    }
    auto r = (*odo)->Track(f);
    ASSERT_TRUE(r.ok()) << r.status();
    if (i > 0 && i < 5) {
      ASSERT_EQ(r->state, TrackingState::kTracking) << i;
    }
    lost = *r;
  }
  ASSERT_EQ(lost.state, TrackingState::kLost);
  // The constant-velocity prediction is "no motion" already: one KLT pass,
  // and the message does not claim a second.
  EXPECT_THAT(lost.message, Not(HasSubstr("no-motion")));
  EXPECT_THAT(lost.prev_from_curr, testing::Rigid3dNear(Rigid3d(), 1e-3, 1e-4));
}

TEST(StereoOdometry, BadFramesAreRejectedWithoutChangingState) {
  auto world = SyntheticWorld::Create(MixedDrive(3));
  ASSERT_TRUE(world.ok());
  auto odo = StereoOdometry::Create(world->rig(), {});
  ASSERT_TRUE(odo.ok());
  StereoFrame good = world->RenderFrame(0);
  ASSERT_TRUE((*odo)->Track(good).ok());

  StereoFrame small = world->RenderFrame(1);
  cv::resize(small.left, small.left, cv::Size(640, 200));
  auto r = (*odo)->Track(small);
  EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(r.status().message()), HasSubstr("left image is 640x200"));

  StereoFrame empty = world->RenderFrame(1);
  empty.right = cv::Mat();
  EXPECT_EQ((*odo)->Track(empty).status().code(), absl::StatusCode::kInvalidArgument);

  StereoFrame colour = world->RenderFrame(1);
  cv::cvtColor(colour.left, colour.left, cv::COLOR_GRAY2BGR);
  EXPECT_EQ((*odo)->Track(colour).status().code(), absl::StatusCode::kInvalidArgument);

  StereoFrame bad_disparity = world->RenderFrame(1);
  bad_disparity.disparity = cv::Mat(10, 10, CV_32F, cv::Scalar(1));
  EXPECT_EQ((*odo)->Track(bad_disparity).status().code(), absl::StatusCode::kInvalidArgument);

  StereoFrame replay = world->RenderFrame(1);
  replay.timestamp_ns = good.timestamp_ns;
  r = (*odo)->Track(replay);
  EXPECT_EQ(r.status().code(), absl::StatusCode::kFailedPrecondition);

  EXPECT_EQ((*odo)->num_frames(), 1);
  auto next = (*odo)->Track(world->RenderFrame(1));
  ASSERT_TRUE(next.ok());
  EXPECT_EQ(next->state, TrackingState::kTracking);
}

// Timestamps are wire data: the first near INT64_MIN and the next near
// INT64_MAX used to overflow the int64 difference in Track() (undefined
// behaviour, an abort under scripts/test.sh --sanitize=address; the input is
// tests/fuzz/corpus/fuzz_frame/regress_timestamp_overflow.pb). The frames are
// accepted (they do increase) and the poses stay finite.
TEST(StereoOdometry, ExtremeTimestampsDoNotOverflow) {
  auto world = SyntheticWorld::Create(MixedDrive(3));
  ASSERT_TRUE(world.ok());
  auto odo = StereoOdometry::Create(world->rig(), {});
  ASSERT_TRUE(odo.ok());
  const int64_t timestamps_ns[] = {std::numeric_limits<int64_t>::min() + 5, 0,
                                   std::numeric_limits<int64_t>::max()};
  for (int i = 0; i < 3; ++i) {
    StereoFrame f = world->RenderFrame(i);
    f.timestamp_ns = timestamps_ns[i];
    auto r = (*odo)->Track(f);
    ASSERT_TRUE(r.ok()) << i << ": " << r.status();
    EXPECT_EQ(r->timestamp_ns, timestamps_ns[i]);
    EXPECT_TRUE(r->world_from_cam.IsFinite()) << i;
    EXPECT_TRUE(r->prev_from_curr.IsFinite()) << i;
  }
}

TEST(StereoOdometry, CreateRejectsBadRigAndOptions) {
  StereoRig rig;
  rig.fx = rig.fy = 700;
  rig.cx = 320;
  rig.cy = 120;
  rig.baseline_m = 0;
  rig.image_size = cv::Size(640, 240);
  EXPECT_EQ(StereoOdometry::Create(rig).status().code(), absl::StatusCode::kInvalidArgument);
  rig.baseline_m = 0.5;
  StereoOdometryOptions bad;
  bad.num_threads = 0;
  EXPECT_EQ(StereoOdometry::Create(rig, bad).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_TRUE(StereoOdometry::Create(rig).ok());
  // A dense-stereo window taller than the image: OpenCV would refuse every
  // frame (found by tests/fuzz/fuzz_session_config).
  StereoOdometryOptions dense;
  dense.depth = DepthSource::kStereoBm;
  dense.dense.block_size = 51;
  rig.image_size = cv::Size(64, 48);
  rig.cx = 32;
  rig.cy = 24;
  const auto too_small = StereoOdometry::Create(rig, dense);
  EXPECT_EQ(too_small.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(too_small.status().message()),
              HasSubstr("dense.block_size 51 is larger than the 64x48 image"));
  dense.dense.block_size = 47;
  EXPECT_TRUE(StereoOdometry::Create(rig, dense).ok());

  // A quaternion whose squared norm overflows normalises to zero, which is
  // finite but not a rotation (found by tests/fuzz/fuzz_session_config).
  const Rigid3d zero_rotation(Eigen::Quaterniond(1e200, 0.0, 0.02, 0.0), Eigen::Vector3d::Zero());
  ASSERT_TRUE(zero_rotation.IsFinite());
  const auto not_unit = StereoOdometry::Create(rig, {}, zero_rotation);
  EXPECT_EQ(not_unit.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(not_unit.status().message()), HasSubstr("expected a unit quaternion"));
}

TEST(StereoOdometry, ResultsDoNotDependOnThreadCount) {
  auto world = SyntheticWorld::Create(MixedDrive(15));
  ASSERT_TRUE(world.ok());
  StereoOdometryOptions one, two;
  one.num_threads = 1;
  two.num_threads = 2;
  const std::vector<StereoFrame> frames = RenderAll(*world, 15);
  const RunOutput a = RunEngine(world->rig(), frames, one);
  const RunOutput b = RunEngine(world->rig(), frames, two);
  ASSERT_EQ(a.poses.size(), b.poses.size());
  for (size_t i = 0; i < a.poses.size(); ++i) {
    EXPECT_EQ(a.poses[i].translation, b.poses[i].translation) << i;
    EXPECT_EQ(a.poses[i].rotation.coeffs(), b.poses[i].rotation.coeffs()) << i;
    EXPECT_EQ(a.results[i].num_inliers, b.results[i].num_inliers) << i;
  }
}

// Whole engine, AVX2 loops on and off (cpu_dispatch.h): the same poses to the
// bit, so a machine without AVX2 (or a future dispatched loop that rounds
// differently) cannot change a trajectory.
TEST(StereoOdometry, ResultsDoNotDependOnTheCpu) {
  if (!internal::UseAvx2()) GTEST_SKIP() << "this CPU has no AVX2: only the baseline loops run";
  auto world = SyntheticWorld::Create(MixedDrive(15));
  ASSERT_TRUE(world.ok());
  const std::vector<StereoFrame> frames = RenderAll(*world, 15);
  const RunOutput avx2 = RunEngine(world->rig(), frames, {});
  internal::SetAvx2ForTesting(false);
  const RunOutput baseline = RunEngine(world->rig(), frames, {});
  internal::SetAvx2ForTesting(true);
  ASSERT_EQ(avx2.poses.size(), baseline.poses.size());
  ASSERT_GT(avx2.poses.back().translation.norm(), 5.0);
  for (size_t i = 0; i < avx2.poses.size(); ++i) {
    EXPECT_EQ(avx2.poses[i].translation, baseline.poses[i].translation) << i;
    EXPECT_EQ(avx2.poses[i].rotation.coeffs(), baseline.poses[i].rotation.coeffs()) << i;
    EXPECT_EQ(avx2.results[i].num_stereo_matches, baseline.results[i].num_stereo_matches) << i;
    EXPECT_EQ(avx2.results[i].num_inliers, baseline.results[i].num_inliers) << i;
  }
}

// The alternative front ends work end to end (looser bounds: they are options,
// not the default).
TEST(StereoOdometry, AlternativeFrontEndsTrackSyntheticDrive) {
  auto world = SyntheticWorld::Create(MixedDrive(60));
  ASSERT_TRUE(world.ok());
  const auto& gt = world->world_from_cam();
  struct Variant {
    const char* name;
    StereoOdometryOptions options;
    double max_t_err_pct;
  };
  std::vector<Variant> variants;
  {
    Variant v{"sgbm depth", {}, 3.0};
    v.options.depth = DepthSource::kStereoSgbm;
    variants.push_back(v);
  }
  {
    Variant v{"bm depth", {}, 3.0};
    v.options.depth = DepthSource::kStereoBm;
    variants.push_back(v);
  }
  {
    Variant v{"orb descriptors", {}, 0.6};  // measured 0.275 % (2026-12-22)
    v.options.features.detector = DetectorType::kOrb;
    v.options.temporal.matcher = TemporalMatcher::kDescriptor;
    variants.push_back(v);
  }
  {
    Variant v{"gftt", {}, 0.5};
    v.options.features.detector = DetectorType::kGftt;
    variants.push_back(v);
  }
  const std::vector<StereoFrame> frames = RenderAll(*world, 60);
  for (const Variant& v : variants) {
    const RunOutput run = RunEngine(world->rig(), frames, v.options);
    ASSERT_EQ(run.poses.size(), 60u) << v.name;
    EvaluationOptions e;
    e.segment_lengths_m = {10, 20};
    auto eval = EvaluateTrajectory({gt.begin(), gt.begin() + 60}, run.poses, e);
    ASSERT_TRUE(eval.ok()) << v.name;
    ASSERT_GT(eval->num_segments, 0) << v.name;
    EXPECT_LT(*eval->t_err_pct, v.max_t_err_pct) << v.name;
    std::cerr << "[ measured ] " << v.name << ": t_err " << *eval->t_err_pct << " %, r_err "
              << *eval->r_err_deg_per_m << " deg/m\n";
  }
}

// `frame` with the disparity map the engine's own SGBM depth path computes
// (default dense options), as a client with its own stereo would send it.
StereoFrame WithSgbmDisparity(const StereoFrame& frame) {
  StereoFrame with = frame;
  with.disparity = internal::ComputeDenseDisparity(frame.left, frame.right,
                                                   DepthSource::kStereoSgbm, DenseStereoOptions());
  return with;
}

TEST(StereoOdometry, ClientDisparityReplacesOwnDepth) {
  auto world = SyntheticWorld::Create(MixedDrive(20));
  ASSERT_TRUE(world.ok());
  StereoOdometryOptions sgbm;
  sgbm.depth = DepthSource::kStereoSgbm;
  auto own = StereoOdometry::Create(world->rig(), sgbm);
  auto supplied = StereoOdometry::Create(world->rig(), {});
  auto doubled = StereoOdometry::Create(world->rig(), {});
  ASSERT_TRUE(own.ok() && supplied.ok() && doubled.ok());
  double own_m = 0, doubled_m = 0;
  for (int i = 0; i < 20; ++i) {
    const StereoFrame f = world->RenderFrame(i);
    auto a = (*own)->Track(f);
    StereoFrame g = WithSgbmDisparity(f);
    auto b = (*supplied)->Track(g);
    // Twice the disparity is half the depth, so half the translation.
    g.disparity = g.disparity * 2.0;
    auto c = (*doubled)->Track(g);
    ASSERT_TRUE(a.ok() && b.ok() && c.ok());
    // The caller's map goes through exactly the engine's dense path.
    EXPECT_EQ(a->world_from_cam.translation, b->world_from_cam.translation) << i;
    own_m += a->prev_from_curr.translation.norm();
    doubled_m += c->prev_from_curr.translation.norm();
  }
  ASSERT_GT(own_m, 1.0);
  EXPECT_NEAR(doubled_m / own_m, 0.5, 0.05);
}

TEST(StereoOdometry, NonFiniteNegativeOrHugeClientDisparityIsNoDepth) {
  auto world = SyntheticWorld::Create(MixedDrive(20));
  ASSERT_TRUE(world.ok());
  StereoOdometryOptions sgbm;
  sgbm.depth = DepthSource::kStereoSgbm;
  auto own = StereoOdometry::Create(world->rig(), sgbm);
  auto supplied = StereoOdometry::Create(world->rig(), {});
  ASSERT_TRUE(own.ok() && supplied.ok());
  double own_m = 0, supplied_m = 0;
  int lost = 0;
  for (int i = 0; i < 20; ++i) {
    const StereoFrame f = world->RenderFrame(i);
    auto a = (*own)->Track(f);
    StereoFrame g = WithSgbmDisparity(f);
    // The upper half of the map in four bands of garbage; the lower half is
    // left as computed.
    const int band = g.disparity.rows / 8;
    const float garbage[4] = {std::numeric_limits<float>::quiet_NaN(),
                              std::numeric_limits<float>::infinity(), -12.5f, 1e30f};
    for (int b = 0; b < 4; ++b) {
      g.disparity.rowRange(b * band, (b + 1) * band).setTo(cv::Scalar(garbage[b]));
    }
    auto c = (*supplied)->Track(g);
    ASSERT_TRUE(a.ok() && c.ok()) << c.status();
    ASSERT_TRUE(c->world_from_cam.IsFinite()) << i;
    ASSERT_TRUE(c->prev_from_curr.IsFinite()) << i;
    lost += c->state == TrackingState::kLost;
    own_m += a->prev_from_curr.translation.norm();
    supplied_m += c->prev_from_curr.translation.norm();
  }
  EXPECT_EQ(lost, 0);
  ASSERT_GT(own_m, 1.0);
  EXPECT_NEAR(supplied_m / own_m, 1.0, 0.05);
}

// The shared KITTI clip through the engine with its default options, every
// frame first passed through `edit`; scored with the 10-80 m lengths.
struct ClipRun {
  int lost = 0;
  absl::StatusOr<EvaluationResult> eval = absl::UnknownError("not run");
  std::vector<Rigid3d> poses, ground_truth;
};

EvaluationOptions ClipLengths() {
  EvaluationOptions e;
  e.segment_lengths_m = {10, 20, 30, 40, 50, 60, 70, 80};
  return e;
}

ClipRun RunSharedClip(const std::string& dir, const std::function<void(StereoFrame*)>& edit,
                      int stride = 1) {
  ClipRun run;
  auto seq = KittiSequence::Open(dir);
  EXPECT_TRUE(seq.ok()) << seq.status();
  if (!seq.ok()) return run;
  auto odo = StereoOdometry::Create(seq->rig(), {});
  EXPECT_TRUE(odo.ok()) << odo.status();
  if (!odo.ok()) return run;
  for (int i = 0; i < seq->num_frames(); i += stride) {
    auto frame = seq->LoadFrame(i);
    EXPECT_TRUE(frame.ok()) << frame.status();
    if (!frame.ok()) return run;
    edit(&*frame);
    auto r = (*odo)->Track(*frame);
    EXPECT_TRUE(r.ok()) << r.status();
    if (!r.ok()) return run;
    run.lost += r->state == TrackingState::kLost;
    run.poses.push_back(r->world_from_cam);
  }
  auto gt = ReadTrajectory(*seq->ground_truth_path());
  EXPECT_TRUE(gt.ok()) << gt.status();
  if (!gt.ok()) return run;
  for (size_t i = 0; i < gt->size(); i += stride)
    run.ground_truth.push_back((*gt)[i].world_from_cam);
  EvaluationOptions lengths = ClipLengths();
  lengths.step_frames = std::max(1, 10 / stride);  // segments start as often in time
  run.eval = EvaluateTrajectory(run.ground_truth, run.poses, lengths);
  return run;
}

TEST(StereoOdometry, SharedKittiClipStaysAccurate) {
  const auto dir = testing::SharedDataDir("kitti_seq00_0000-0099");
  if (!dir)
    GTEST_SKIP() << "../shared/data/kitti_seq00_0000-0099 not found: skipping KITTI accuracy";
  const ClipRun run = RunSharedClip(*dir, [](StereoFrame*) {});
  EXPECT_EQ(run.lost, 0);
  ASSERT_TRUE(run.eval.ok()) << run.eval.status();
  EXPECT_EQ(run.eval->num_segments, 37);
  EXPECT_LT(*run.eval->t_err_pct, 3.0);
  EXPECT_LT(*run.eval->r_err_deg_per_m, 0.025);
  std::cerr << "[ measured ] KITTI 00 clip: t_err " << *run.eval->t_err_pct << " %, r_err "
            << *run.eval->r_err_deg_per_m << " deg/m, ATE " << run.eval->ate_rmse_m << " m\n";

  // Frames 1-14 of this ground truth are a constant-velocity fill (0.860 m and
  // -0.118 deg every step) that the images contradict (docs/BENCHMARKS.md, the
  // five-point check); it costs every method about 1.2 m. From frame 15 on
  // the bound of 2 % holds. Measured 1.602 %, r_err 0.0075
  // (2026-12-22; libviso2 1.505 %, 0.0139).
  ASSERT_EQ(run.poses.size(), 100u);
  const std::vector<Rigid3d> gt_tail(run.ground_truth.begin() + 15, run.ground_truth.end());
  const std::vector<Rigid3d> tail(run.poses.begin() + 15, run.poses.end());
  const auto after_fill = EvaluateTrajectory(gt_tail, tail, ClipLengths());
  ASSERT_TRUE(after_fill.ok()) << after_fill.status();
  EXPECT_EQ(after_fill->num_segments, 28);
  EXPECT_LT(*after_fill->t_err_pct, 2.0);
  EXPECT_LT(*after_fill->r_err_deg_per_m, 0.012);
}

// The 90 deg turn at low speed of KITTI 05 (frames 100-159): the issue's
// target is t_err <= 1.2 %. Measured 0.971 %, r_err 0.0447 (2026-12-22;
// libviso2 1.61 %).
TEST(StereoOdometry, SharedKittiTurnClipStaysAccurate) {
  const auto dir = testing::SharedDataDir("kitti_seq05_0100-0159");
  if (!dir)
    GTEST_SKIP() << "../shared/data/kitti_seq05_0100-0159 not found: skipping KITTI accuracy";
  const ClipRun run = RunSharedClip(*dir, [](StereoFrame*) {});
  EXPECT_EQ(run.lost, 0);
  ASSERT_TRUE(run.eval.ok()) << run.eval.status();
  EXPECT_EQ(run.eval->num_segments, 6);
  EXPECT_LT(*run.eval->t_err_pct, 1.2);
  EXPECT_LT(*run.eval->r_err_deg_per_m, 0.06);
}

// The turn of KITTI 05 at four times the speed (1.9 m and up to 8 deg per
// frame). The road near the car stretches down the image as it approaches;
// warping those patches as a level road, not as a wall facing the camera,
// took this from 1.157 % to 0.963 % (2026-12-22; r_err 0.0406).
TEST(StereoOdometry, SharedKittiTurnClipAtFourTimesTheSpeedStaysAccurate) {
  const auto dir = testing::SharedDataDir("kitti_seq05_0100-0159");
  if (!dir) GTEST_SKIP() << "../shared/data/kitti_seq05_0100-0159 not found: skipping";
  const ClipRun run = RunSharedClip(
      *dir, [](StereoFrame*) {}, /*stride=*/4);
  EXPECT_EQ(run.lost, 0);
  ASSERT_TRUE(run.eval.ok()) << run.eval.status();
  EXPECT_EQ(run.eval->num_segments, 7);
  EXPECT_LT(*run.eval->t_err_pct, 1.05);
  EXPECT_LT(*run.eval->r_err_deg_per_m, 0.05);
  std::cerr << "[ measured ] KITTI 05 clip at 4x: t_err " << *run.eval->t_err_pct << " %, r_err "
            << *run.eval->r_err_deg_per_m << " deg/m\n";
}

// Every third frame: 2.6 m per frame, highway speed at 10 Hz. KLT keeps
// 46-57 % of the features; the near ones, whose patches grow by 10-50 % per
// frame, are re-tracked from warped templates, the road's as a level plane.
// Measured 2.246 %, r_err 0.0163 (2026-12-22; 2.268 % without the road
// model, 2.620 % / 0.0167 without warped templates).
TEST(StereoOdometry, SharedKittiClipAtThreeTimesTheSpeedStaysAccurate) {
  const auto dir = testing::SharedDataDir("kitti_seq00_0000-0099");
  if (!dir) GTEST_SKIP() << "../shared/data/kitti_seq00_0000-0099 not found: skipping";
  const ClipRun run = RunSharedClip(
      *dir, [](StereoFrame*) {}, /*stride=*/3);
  EXPECT_EQ(run.lost, 0);
  ASSERT_TRUE(run.eval.ok()) << run.eval.status();
  EXPECT_EQ(run.eval->num_segments, 42);
  EXPECT_LT(*run.eval->t_err_pct, 2.4);
  EXPECT_LT(*run.eval->r_err_deg_per_m, 0.02);
}

// An open road with nothing on the ground to track: the lower half of both
// images (below the horizon: the road, the parked cars) is flat grey. What is
// left is mostly far, and the far-point limit (max_depth_baselines) must keep
// enough of it: at 60 baselines instead of 200 r_err is 0.031, at 40 nine
// frames are lost. Measured 2.559 %, r_err 0.0179 (2026-12-22).
TEST(StereoOdometry, SharedKittiClipWithOnlyFarPointsStaysAccurate) {
  const auto dir = testing::SharedDataDir("kitti_seq00_0000-0099");
  if (!dir) GTEST_SKIP() << "../shared/data/kitti_seq00_0000-0099 not found: skipping";
  const ClipRun run = RunSharedClip(*dir, [](StereoFrame* f) {
    for (cv::Mat* image : {&f->left, &f->right}) {
      image->rowRange(image->rows / 2, image->rows).setTo(128);
    }
  });
  EXPECT_EQ(run.lost, 0);
  ASSERT_TRUE(run.eval.ok()) << run.eval.status();
  EXPECT_LT(*run.eval->t_err_pct, 3.0);
  EXPECT_LT(*run.eval->r_err_deg_per_m, 0.025);
}

// A lorry beside the car hides the left half of the view (flat grey in both
// images): half the features, and none on that side to pin the yaw. Measured
// 2.399 %, r_err 0.0382 (2026-12-22).
TEST(StereoOdometry, SharedKittiClipWithHalfTheViewHiddenKeepsTracking) {
  const auto dir = testing::SharedDataDir("kitti_seq00_0000-0099");
  if (!dir) GTEST_SKIP() << "../shared/data/kitti_seq00_0000-0099 not found: skipping";
  const ClipRun run = RunSharedClip(*dir, [](StereoFrame* f) {
    for (cv::Mat* image : {&f->left, &f->right}) image->colRange(0, image->cols / 2).setTo(128);
  });
  EXPECT_EQ(run.lost, 0);
  ASSERT_TRUE(run.eval.ok()) << run.eval.status();
  EXPECT_LT(*run.eval->t_err_pct, 3.0);
  EXPECT_LT(*run.eval->r_err_deg_per_m, 0.05);
}

// The left 60 % hidden at twice the speed (1.7 m per frame): what is left is
// mostly the near right side, whose patches grow faster than KLT follows, so
// on five frames it kept under 12 inliers even after the other predictions.
// Re-tracking every patch warped by the constant-velocity motion keeps them:
// measured 2.505 %, r_err 0.0661, 0 lost (2026-12-22; without it 5 lost,
// 2.533 %, 0.0714: with one side hidden the yaw is pinned less well).
TEST(StereoOdometry, SharedKittiClipWithMostOfTheViewHiddenAtTwiceTheSpeedKeepsTracking) {
  const auto dir = testing::SharedDataDir("kitti_seq00_0000-0099");
  if (!dir) GTEST_SKIP() << "../shared/data/kitti_seq00_0000-0099 not found: skipping";
  const ClipRun run = RunSharedClip(
      *dir,
      [](StereoFrame* f) {
        for (cv::Mat* image : {&f->left, &f->right}) {
          image->colRange(0, static_cast<int>(0.6 * image->cols)).setTo(128);
        }
      },
      /*stride=*/2);
  EXPECT_EQ(run.lost, 0);
  ASSERT_TRUE(run.eval.ok()) << run.eval.status();
  EXPECT_LT(*run.eval->t_err_pct, 3.0);
  EXPECT_LT(*run.eval->r_err_deg_per_m, 0.085);
  std::cerr << "[ measured ] KITTI 00 clip, left 60 % hidden, 2x: t_err " << *run.eval->t_err_pct
            << " %, r_err " << *run.eval->r_err_deg_per_m << " deg/m, lost " << run.lost << "\n";
}

}  // namespace
}  // namespace vo
