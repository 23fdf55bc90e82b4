// SaveState / RestoreState: a restored engine continues bit for bit like the
// original, and a bad snapshot is refused without touching the engine.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <limits>
#include <string>
#include <vector>

#include "test_support.h"
#include "vo/core/kitti_sequence.h"
#include "vo/core/stereo_odometry.h"

namespace vo {
namespace {

// Byte offset of the first difference, -1 when equal (gtest would print
// megabytes of image bytes for a plain string comparison).
long FirstDifference(const std::string& a, const std::string& b) {
  const size_t n = std::min(a.size(), b.size());
  for (size_t i = 0; i < n; ++i) {
    if (a[i] != b[i]) return static_cast<long>(i);
  }
  return a.size() == b.size() ? -1 : static_cast<long>(n);
}

// `state` as an older version wrote it: without the `bytes` at `at`, and
// with that version number after the magic.
std::string AsVersion(std::string state, uint32_t version, size_t at, size_t bytes) {
  state.erase(at, bytes);
  std::memcpy(&state[4], &version, sizeof(version));
  return state;
}

class OdometryStateTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    auto seq = KittiSequence::Open(testing::RepoDataDir("kitti00_sample"));
    ASSERT_TRUE(seq.ok()) << seq.status();
    rig_ = new StereoRig(seq->rig());
    frames_ = new std::vector<StereoFrame>();
    for (int i = 0; i < kFrames; ++i) {
      auto f = seq->LoadFrame(i);
      ASSERT_TRUE(f.ok()) << f.status();
      frames_->push_back(*f);
    }
  }
  static void TearDownTestSuite() {
    delete rig_;
    delete frames_;
  }

  static std::unique_ptr<StereoOdometry> NewEngine(const StereoOdometryOptions& o = {}) {
    auto odo = StereoOdometry::Create(*rig_, o);
    EXPECT_TRUE(odo.ok()) << odo.status();
    return std::move(*odo);
  }
  // Tracks frames [begin, end) and returns their poses.
  static std::vector<Rigid3d> TrackRange(StereoOdometry* odo, int begin, int end) {
    std::vector<Rigid3d> poses;
    for (int i = begin; i < end; ++i) {
      auto r = odo->Track((*frames_)[i]);
      EXPECT_TRUE(r.ok()) << r.status();
      if (r.ok()) poses.push_back(r->world_from_cam);
    }
    return poses;
  }
  static void ExpectIdentical(const std::vector<Rigid3d>& a, const std::vector<Rigid3d>& b) {
    ASSERT_EQ(a.size(), b.size());
    for (size_t i = 0; i < a.size(); ++i) {
      EXPECT_EQ(a[i].translation, b[i].translation) << "frame " << i;
      EXPECT_EQ(a[i].rotation.coeffs(), b[i].rotation.coeffs()) << "frame " << i;
    }
  }

  static constexpr int kFrames = 16;
  static constexpr int kSplit = 7;
  static StereoRig* rig_;
  static std::vector<StereoFrame>* frames_;
};

StereoRig* OdometryStateTest::rig_ = nullptr;
std::vector<StereoFrame>* OdometryStateTest::frames_ = nullptr;

TEST_F(OdometryStateTest, RestoredEngineContinuesBitForBit) {
  auto reference = NewEngine();
  TrackRange(reference.get(), 0, kSplit);
  const std::vector<Rigid3d> tail = TrackRange(reference.get(), kSplit, kFrames);

  auto first = NewEngine();
  TrackRange(first.get(), 0, kSplit);
  const std::string state = first->SaveState();
  // Two grey images of 1241x376 plus features and a small header.
  const size_t image_bytes = 2u * 1241 * 376;
  EXPECT_GT(state.size(), image_bytes);
  EXPECT_LT(state.size(), image_bytes + 256 * 1024);

  auto resumed = NewEngine();
  ASSERT_TRUE(resumed->RestoreState(state).ok());
  EXPECT_EQ(resumed->num_frames(), kSplit);
  EXPECT_EQ(resumed->world_from_cam().translation, first->world_from_cam().translation);
  ExpectIdentical(TrackRange(resumed.get(), kSplit, kFrames), tail);
  // Saving again gives the same bytes as the engine that never stopped.
  const std::string again = resumed->SaveState(), unbroken = reference->SaveState();
  ASSERT_EQ(again.size(), unbroken.size());
  EXPECT_EQ(FirstDifference(again, unbroken), -1);
}

TEST_F(OdometryStateTest, DescriptorMatcherStateRoundTrips) {
  StereoOdometryOptions o;
  o.features.detector = DetectorType::kOrb;
  o.temporal.matcher = TemporalMatcher::kDescriptor;
  auto reference = NewEngine(o);
  TrackRange(reference.get(), 0, 5);
  const std::string state = reference->SaveState();
  const std::vector<Rigid3d> tail = TrackRange(reference.get(), 5, 9);
  auto resumed = NewEngine(o);
  ASSERT_TRUE(resumed->RestoreState(state).ok());
  ExpectIdentical(TrackRange(resumed.get(), 5, 9), tail);
}

// The exposure compensation scales images for KLT; it once scaled the
// caller's buffer in place (cv::Mat::convertTo into a shared header).
TEST_F(OdometryStateTest, TrackLeavesTheCallersImagesUntouched) {
  auto odo = NewEngine();
  for (int i = 0; i < 4; ++i) {
    StereoFrame frame = (*frames_)[i];
    // Every other frame 30 % darker, so the gain correction runs.
    if (i % 2) {
      frame.left = frame.left * 0.7;
      frame.right = frame.right * 0.7;
    }
    const cv::Mat left = frame.left.clone(), right = frame.right.clone();
    auto r = odo->Track(frame);
    ASSERT_TRUE(r.ok()) << r.status();
    EXPECT_EQ(cv::norm(frame.left, left, cv::NORM_INF), 0.0) << "frame " << i;
    EXPECT_EQ(cv::norm(frame.right, right, cv::NORM_INF), 0.0) << "frame " << i;
    EXPECT_NE(r->state, TrackingState::kLost) << "frame " << i;
  }
}

TEST_F(OdometryStateTest, FreshEngineStateRoundTrips) {
  auto a = NewEngine();
  const std::string state = a->SaveState();
  auto b = NewEngine();
  ASSERT_TRUE(b->RestoreState(state).ok());
  EXPECT_EQ(b->num_frames(), 0);
  ExpectIdentical(TrackRange(b.get(), 0, 4), TrackRange(a.get(), 0, 4));
}

TEST_F(OdometryStateTest, TruncatedOrCorruptStateIsRefusedAndChangesNothing) {
  auto source = NewEngine();
  TrackRange(source.get(), 0, 3);
  const std::string state = source->SaveState();

  auto target = NewEngine();
  TrackRange(target.get(), 0, 2);
  const std::string before = target->SaveState();

  std::vector<size_t> cuts = {0, 1, 4, 8, 20, 40, 100, 200, state.size() / 2, state.size() - 1};
  for (size_t cut : cuts) {
    const absl::Status s = target->RestoreState(state.substr(0, cut));
    EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << "cut at " << cut;
  }
  EXPECT_EQ(target->RestoreState(state + "x").code(), absl::StatusCode::kInvalidArgument);
  std::string bad_magic = state;
  bad_magic[0] ^= 0x5a;
  EXPECT_EQ(target->RestoreState(bad_magic).code(), absl::StatusCode::kInvalidArgument);
  std::string bad_version = state;
  bad_version[4] ^= 0x01;
  EXPECT_EQ(target->RestoreState(bad_version).code(), absl::StatusCode::kInvalidArgument);
  // A NaN in the pose (first double after the header and the two flags).
  std::string nan_pose = state;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  std::memcpy(&nan_pose[4 + 4 + 7 * 4 + 2], &nan, sizeof(nan));
  EXPECT_EQ(target->RestoreState(nan_pose).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(FirstDifference(target->SaveState(), before), -1);
}

// Byte offset of the disparity-offset estimate in a state: magic, version,
// the 7-field fingerprint, two flags, two poses (4 + 3 doubles each), the
// velocity's dt, the last timestamp and the frame count.
constexpr size_t kOffsetAt = 4 + 4 + 7 * 4 + 2 + 2 * 7 * 8 + 3 * 8;

TEST_F(OdometryStateTest, DisparityOffsetIsSavedAndVersionOneStatesStillLoad) {
  auto source = NewEngine();
  TrackRange(source.get(), 0, kSplit);
  const std::string state = source->SaveState();
  double saved_offset = 0.0;
  std::memcpy(&saved_offset, &state[kOffsetAt], sizeof(saved_offset));
  auto next = source->Track((*frames_)[kSplit]);
  ASSERT_TRUE(next.ok()) << next.status();
  EXPECT_EQ(next->disparity_offset_px, saved_offset);
  EXPECT_NE(saved_offset, 0.0) << "seven real frames should have moved the estimate";

  // A version 1 state (no estimate: three doubles fewer, no time of the last
  // tracked frame and no radial-distortion estimate) loads and starts from the
  // options' initial offset.
  const std::string v1 =
      AsVersion(state, 1, kOffsetAt, 3 * sizeof(double) + sizeof(int64_t) + 3 * sizeof(double));
  auto old = NewEngine();
  ASSERT_TRUE(old->RestoreState(v1).ok());
  auto first = old->Track((*frames_)[kSplit]);
  ASSERT_TRUE(first.ok()) << first.status();
  EXPECT_EQ(first->disparity_offset_px, 0.0);

  // An estimate that is not finite, or beyond the clamp, is corrupt.
  auto target = NewEngine();
  for (const double bad : {std::numeric_limits<double>::quiet_NaN(), 2.0}) {
    std::string damaged = state;
    std::memcpy(&damaged[kOffsetAt], &bad, sizeof(bad));
    EXPECT_EQ(target->RestoreState(damaged).code(), absl::StatusCode::kInvalidArgument) << bad;
  }
}

// Version 3 added the time of the last tracked frame, after the estimate.
constexpr size_t kLastTrackedAt = kOffsetAt + 3 * 8;

TEST_F(OdometryStateTest, LastTrackedTimeIsSavedAndVersionTwoStatesStillLoad) {
  // Without the radial-distortion estimate, which version 2 lacks as well.
  StereoOdometryOptions options;
  options.self_calibration.estimate_radial_distortion = false;
  auto source = NewEngine(options);
  TrackRange(source.get(), 0, kSplit);
  const std::string state = source->SaveState();
  int64_t saved = 0;
  std::memcpy(&saved, &state[kLastTrackedAt], sizeof(saved));
  EXPECT_EQ(saved, (*frames_)[kSplit - 1].timestamp_ns);

  // Version 2 (without it) loads, and the engine goes on as the source does.
  const std::string v2 = AsVersion(state, 2, kLastTrackedAt, sizeof(int64_t) + 3 * sizeof(double));
  auto old = NewEngine(options);
  ASSERT_TRUE(old->RestoreState(v2).ok());
  auto from_old = old->Track((*frames_)[kSplit]);
  auto from_source = source->Track((*frames_)[kSplit]);
  ASSERT_TRUE(from_old.ok() && from_source.ok());
  EXPECT_THAT(from_old->world_from_cam, testing::Rigid3dNear(from_source->world_from_cam, 0, 0));

  // Truncated right after the estimate: corrupt, not a version 2 state.
  std::string truncated = state.substr(0, kLastTrackedAt + 3);
  EXPECT_EQ(NewEngine()->RestoreState(truncated).code(), absl::StatusCode::kInvalidArgument);
}

// Version 4 added the radial-distortion estimate, after the last tracked time.
constexpr size_t kRadialAt = kLastTrackedAt + 8;

TEST_F(OdometryStateTest, RadialDistortionIsSavedAndVersionThreeStatesStillLoad) {
  auto source = NewEngine();
  TrackRange(source.get(), 0, kSplit);
  const std::string state = source->SaveState();
  double saved_k1 = 0.0;
  std::memcpy(&saved_k1, &state[kRadialAt], sizeof(saved_k1));
  EXPECT_NE(saved_k1, 0.0) << "seven real frames should have moved the estimate";
  auto next = source->Track((*frames_)[kSplit]);
  ASSERT_TRUE(next.ok()) << next.status();
  EXPECT_EQ(next->radial_k1, saved_k1);

  // Version 3 (without it) loads, and k1 starts from 0 again.
  const std::string v3 = AsVersion(state, 3, kRadialAt, 3 * sizeof(double));
  auto old = NewEngine();
  ASSERT_TRUE(old->RestoreState(v3).ok());
  auto first = old->Track((*frames_)[kSplit]);
  ASSERT_TRUE(first.ok()) << first.status();
  EXPECT_EQ(first->radial_k1, 0.0);

  // An estimate that is not finite, or beyond the clamp, is corrupt.
  for (const double bad : {std::numeric_limits<double>::quiet_NaN(), 0.2}) {
    std::string damaged = state;
    std::memcpy(&damaged[kRadialAt], &bad, sizeof(bad));
    EXPECT_EQ(NewEngine()->RestoreState(damaged).code(), absl::StatusCode::kInvalidArgument) << bad;
  }
}

TEST_F(OdometryStateTest, StateOfAnotherPipelineIsRefused) {
  auto orb = NewEngine([] {
    StereoOdometryOptions o;
    o.features.detector = DetectorType::kOrb;
    o.temporal.matcher = TemporalMatcher::kDescriptor;
    return o;
  }());
  TrackRange(orb.get(), 0, 2);
  auto klt = NewEngine();
  const absl::Status s = klt->RestoreState(orb->SaveState());
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("saved for 1241x376"), std::string::npos) << s;

  StereoRig small = *rig_;
  small.image_size = cv::Size(640, 200);
  auto other = StereoOdometry::Create(small, {});
  ASSERT_TRUE(other.ok());
  EXPECT_EQ((*other)->RestoreState(klt->SaveState()).code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace vo
