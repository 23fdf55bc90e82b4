// Track(): one frame through prepare -> predict -> associate -> estimate ->
// accept -> update the reference (stereo_odometry_impl.h names the file of
// each step), and the public API's forwarding.
#include "vo/core/stereo_odometry.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "stereo_odometry_impl.h"

namespace vo {
namespace {

// Scales a motion by `s` on the manifold (s = dt_now / dt_then), for the
// constant-velocity prediction when frames are dropped.
Rigid3d ScaleMotion(const Rigid3d& m, double s) {
  const Eigen::AngleAxisd aa(m.rotation);
  return Rigid3d(Eigen::Quaterniond(Eigen::AngleAxisd(aa.angle() * s, aa.axis())),
                 m.translation * s);
}

}  // namespace

absl::StatusOr<TrackResult> StereoOdometry::Impl::Track(const StereoFrame& frame) {
  if (absl::Status s = ValidateFrame(frame); !s.ok()) return s;
  const auto start = std::chrono::steady_clock::now();
  TrackResult result;
  result.timestamp_ns = frame.timestamp_ns;
  result.disparity_offset_px = calibration_.disparity_offset_px();
  result.radial_k1 = calibration_.radial_k1();
  try {
    CurrentFrame cur;
    Prepare(frame, &cur, &result);
    if (!has_reference_) {
      // The first frame only becomes the reference.
      reference_ = MakeReference(cur, {}, world_from_cam_, &result);
      has_reference_ = true;
      result.state = TrackingState::kInitializing;
      result.is_keyframe = true;
      result.world_from_cam = world_from_cam_;
    } else {
      const Prediction prediction = Predict(frame.timestamp_ns);
      Association best = Associate(cur, prediction, &result);
      Accept(prediction, frame.timestamp_ns, &best, &result);
      Update(cur, prediction, best, &result);
    }
  } catch (const cv::Exception& e) {
    return absl::InternalError(absl::StrCat("OpenCV failed while tracking: ", e.what()));
  }
  last_timestamp_ns_ = frame.timestamp_ns;
  ++num_frames_;
  result.timings.total_ms = internal::MsSince(start);
  return result;
}

internal::Prediction StereoOdometry::Impl::Predict(int64_t timestamp_ns) const {
  Prediction p;
  p.dt_s = internal::SecondsBetween(last_timestamp_ns_, timestamp_ns);
  p.world_from_prev = world_from_cam_;
  Rigid3d prev_from_curr;
  if (has_velocity_) {
    const double s = std::clamp(p.dt_s / std::max(1e-6, velocity_dt_s_), 0.0, 5.0);
    prev_from_curr = ScaleMotion(velocity_prev_from_curr_, s);
  }
  p.world_from_curr = p.world_from_prev * prev_from_curr;
  p.curr_from_ref = p.world_from_curr.Inverse() * reference_.world_from_cam;
  p.still_curr_from_ref = p.world_from_prev.Inverse() * reference_.world_from_cam;
  return p;
}

void StereoOdometry::Impl::Update(const CurrentFrame& cur, const Prediction& prediction,
                                  const Association& best, TrackResult* result) {
  const internal::MotionEstimate& motion = best.motion;
  if (motion.success) {
    calibration_.AddFrame(best.obs, motion.inlier_indices, motion.curr_from_ref,
                          options_.refinement.huber_px);
    result->state = TrackingState::kTracking;
    result->num_inliers = static_cast<int>(motion.inlier_indices.size());
    result->reprojection_rmse_px = motion.rmse_px;
    world_from_cam_ = reference_.world_from_cam * motion.curr_from_ref.Inverse();
    const bool moved =
        motion.curr_from_ref.translation.norm() >= options_.keyframe.min_translation_m ||
        motion.curr_from_ref.AngleRad() * 180.0 / M_PI >= options_.keyframe.min_rotation_deg;
    // Keep the reference while standing still, unless its features are
    // running out (then a fresh reference costs nothing in accuracy).
    const bool running_out = result->num_inliers < 3 * options_.min_inliers;
    if (moved || running_out || UsesDescriptors()) {
      std::vector<Feature> kept;
      if (!UsesDescriptors()) {
        for (int idx : motion.inlier_indices) {
          Feature f = best.tracked[idx];
          if (!Triangulate(f.left, f.right, &f.point_in_cam)) continue;
          ++f.age;
          kept.push_back(f);
        }
      }
      reference_ = MakeReference(cur, std::move(kept), world_from_cam_, result);
      result->is_keyframe = true;
    } else {
      result->num_features = static_cast<int>(reference_.features.size());
      result->num_stereo_matches = result->num_temporal_matches;
    }
  } else {
    // Lost: follow the prediction and start afresh from this frame so the
    // next good frame recovers.
    result->state = TrackingState::kLost;
    result->message = motion.message;
    world_from_cam_ = prediction.world_from_curr;
    reference_ = MakeReference(cur, {}, world_from_cam_, result);
    result->is_keyframe = true;
  }
  result->world_from_cam = world_from_cam_;
  result->prev_from_curr = prediction.world_from_prev.Inverse() * world_from_cam_;
  if (result->state == TrackingState::kTracking) {
    last_tracked_timestamp_ns_ = cur.frame->timestamp_ns;
    if (prediction.dt_s > 0) {
      velocity_prev_from_curr_ = result->prev_from_curr;
      velocity_dt_s_ = prediction.dt_s;
      has_velocity_ = true;
    }
  }
}

StereoOdometry::StereoOdometry(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
StereoOdometry::~StereoOdometry() = default;

absl::StatusOr<std::unique_ptr<StereoOdometry>> StereoOdometry::Create(
    const StereoRig& rig, const StereoOdometryOptions& options, const Rigid3d& world_from_cam0) {
  if (absl::Status s = rig.Validate(); !s.ok()) return s;
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  // OpenCV's StereoBM refuses a window larger than the image (every frame
  // would fail inside OpenCV; found by tests/fuzz/fuzz_session_config).
  if (options.depth == DepthSource::kStereoBm &&
      (options.dense.block_size > rig.image_size.width ||
       options.dense.block_size > rig.image_size.height)) {
    return absl::InvalidArgumentError(absl::StrCat("dense.block_size ", options.dense.block_size,
                                                   " is larger than the ", rig.image_size.width,
                                                   "x", rig.image_size.height, " image"));
  }
  if (!world_from_cam0.IsFinite()) {
    return absl::InvalidArgumentError("initial pose world_from_cam0 is not finite");
  }
  // Rigid3d normalises its quaternion, but normalising one whose squared norm
  // overflows (a component of 1e200) gives zero, not a rotation (found by
  // tests/fuzz/fuzz_session_config through the server's Rigid3FromProto).
  if (std::abs(world_from_cam0.rotation.norm() - 1.0) > 1e-6) {
    return absl::InvalidArgumentError(
        absl::StrCat("initial pose world_from_cam0 has a rotation of norm ",
                     world_from_cam0.rotation.norm(), ", expected a unit quaternion"));
  }
  return std::unique_ptr<StereoOdometry>(
      new StereoOdometry(std::make_unique<Impl>(rig, options, world_from_cam0)));
}

absl::StatusOr<TrackResult> StereoOdometry::Track(const StereoFrame& frame) {
  return impl_->Track(frame);
}
const Rigid3d& StereoOdometry::world_from_cam() const { return impl_->world_from_cam(); }
std::string StereoOdometry::SaveState() const {
  std::string out;
  impl_->SaveState(&out);
  return out;
}
void StereoOdometry::SaveState(std::string* out) const { impl_->SaveState(out); }
absl::Status StereoOdometry::RestoreState(absl::string_view state) {
  return impl_->RestoreState(state);
}
const StereoRig& StereoOdometry::rig() const { return impl_->rig(); }
const StereoOdometryOptions& StereoOdometry::options() const { return impl_->options(); }
int64_t StereoOdometry::num_frames() const { return impl_->num_frames(); }

}  // namespace vo
