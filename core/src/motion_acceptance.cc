// Acceptance: a motion the association found is checked against what the
// platform can do before it moves the pose.
#include <algorithm>
#include <cmath>

#include "absl/strings/str_format.h"
#include "stereo_odometry_impl.h"

namespace vo {
namespace {

// Above this speed a measured motion is treated as a failure, not as motion:
// 250 km/h is beyond any platform this engine is meant for.
constexpr double kMaxSpeedMps = 70.0;
// PreferPredictedMotion: the prediction's own error, a fixed part (metres)
// and one growing with the time predicted over (m/s); observations agree
// with the prediction within this many RANSAC inlier thresholds.
constexpr double kPredictionSlackM = 0.05;
constexpr double kVelocityErrorMps = 0.3;
constexpr double kAgreeWithPredictionGain = 3.0;

}  // namespace

void StereoOdometry::Impl::Accept(const Prediction& prediction, int64_t timestamp_ns,
                                  Association* best, TrackResult* result) const {
  internal::MotionEstimate& motion = best->motion;
  const double ref_dt_s = internal::SecondsBetween(reference_.timestamp_ns, timestamp_ns);
  if (motion.success && motion.curr_from_ref.IsFinite() &&
      motion.curr_from_ref.translation.norm() > kMaxSpeedMps * std::max(ref_dt_s, 0.01)) {
    motion.success = false;
    motion.message = absl::StrFormat("implausible motion of %.2f m in %.3f s",
                                     motion.curr_from_ref.translation.norm(), ref_dt_s);
  }
  if (motion.success && !motion.curr_from_ref.IsFinite()) {
    motion.success = false;
    motion.message = "motion estimate is not finite";
  }
  if (motion.success && has_velocity_) {
    PreferPredictedMotion(prediction.curr_from_ref,
                          internal::SecondsBetween(last_tracked_timestamp_ns_, timestamp_ns), best,
                          result);
  }
}

void StereoOdometry::Impl::PreferPredictedMotion(const Rigid3d& curr_from_ref_guess, double dt_s,
                                                 Association* best, TrackResult* result) const {
  const double a = options_.max_acceleration_mps2;
  if (!(a > 0.0) || !(dt_s > 0.0)) return;
  const std::vector<internal::StereoObservation>& obs = best->obs;
  internal::MotionEstimate& motion = best->motion;
  // Where the camera is, seen from the reference frame.
  const auto deviation = [&](const Rigid3d& curr_from_ref) {
    return (curr_from_ref.Inverse().translation - curr_from_ref_guess.Inverse().translation).norm();
  };
  // Half a t^2, plus what the velocity's own error adds over dt.
  const double allowed = 0.5 * a * dt_s * dt_s + kPredictionSlackM + kVelocityErrorMps * dt_s;
  const double measured = deviation(motion.curr_from_ref);
  if (measured <= allowed) return;

  // The observations the prediction explains, and their own motion.
  Association agreeing;
  agreeing.curr_from_ref_guess = curr_from_ref_guess;
  std::vector<int> source;
  const double gate2 = std::pow(kAgreeWithPredictionGain * options_.ransac.inlier_threshold_px, 2);
  Eigen::Vector4d residual;
  for (int i = 0; i < static_cast<int>(obs.size()); ++i) {
    internal::StereoReprojectionResidual(obs[i], rig_, curr_from_ref_guess, &residual, nullptr);
    if (residual.head<2>().squaredNorm() <= gate2 && residual.tail<2>().squaredNorm() <= gate2) {
      agreeing.obs.push_back(obs[i]);
      source.push_back(i);
    }
  }
  const int num_agreeing = static_cast<int>(agreeing.obs.size());
  const int best_inliers = static_cast<int>(motion.inlier_indices.size());
  if (num_agreeing < options_.min_inliers) {
    result->message = absl::StrFormat(
        "motion %.2f m from the prediction (more than %.2f m: %.0f m/s^2 allows), but only %d "
        "observations agree with the prediction: kept",
        measured, allowed, a, num_agreeing);
    return;
  }
  Estimate(&agreeing, result);
  const internal::MotionEstimate& alternative = agreeing.motion;
  if (!alternative.success || !alternative.curr_from_ref.IsFinite() ||
      deviation(alternative.curr_from_ref) > allowed) {
    result->message = absl::StrFormat(
        "motion %.2f m from the prediction (more than %.2f m: %.0f m/s^2 allows); the %d "
        "observations that agree with the prediction give no motion within it: kept",
        measured, allowed, a, num_agreeing);
    return;
  }
  result->message = absl::StrFormat(
      "kept the motion of the %d inliers that agree with the prediction; RANSAC's best (%d "
      "inliers, %.2f m from the prediction, more than %.0f m/s^2 allows) is taken for a "
      "moving object",
      static_cast<int>(alternative.inlier_indices.size()), best_inliers, measured, a);
  // The inliers index the agreeing observations: map them back.
  motion = std::move(agreeing.motion);
  for (int& i : motion.inlier_indices) i = source[i];
}

}  // namespace vo
