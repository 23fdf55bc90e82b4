// The engine's private state, shared by stereo_odometry.cc (tracking) and
// odometry_state.cc (SaveState / RestoreState).
#ifndef VO_CORE_SRC_STEREO_ODOMETRY_IMPL_H_
#define VO_CORE_SRC_STEREO_ODOMETRY_IMPL_H_

#include <Eigen/Core>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "descriptor_tracker.h"
#include "feature_detector.h"
#include "motion_estimator.h"
#include "thread_pool.h"
#include "vo/core/stereo_odometry.h"

namespace vo {
namespace internal {

// Residual radial distortion (SelfCalibrationOptions::estimate_radial_distortion):
// the prior at k1 = 0 weighs about as much as 25 turning or 80 straight KITTI
// frames (in the units of a frame's evidence, px^2 per unit k1^2): a weaker
// one (5e5) lets the estimate wander on pinhole images at speed, and a full
// sequence has thousands of frames to overrule it. The estimate is clamped to
// +-kMaxRadialK1 (4 % at KITTI's corners: beyond that the images are not
// rectified).
inline constexpr double kRadialPriorInformation = 2e6;
inline constexpr double kMaxRadialK1 = 0.05;

struct Feature {
  cv::Point2f left;
  cv::Point2f right;
  Eigen::Vector3d point_in_cam;  // triangulated in the frame that observed it
  int age = 0;                   // frames this feature has been tracked
};

// A frame features are tracked from.
struct Reference {
  int64_t timestamp_ns = 0;
  Rigid3d world_from_cam;
  std::vector<cv::Mat> left_pyramid, right_pyramid;
  double left_klt_median = 0.0, right_klt_median = 0.0;  // of the pyramids' base images
  std::vector<Feature> features;
  internal::DescriptorFrame descriptors;  // descriptor matcher only
};

// The current frame's images, pyramids and optional dense disparity.
struct CurrentFrame {
  const StereoFrame* frame = nullptr;
  std::vector<cv::Mat> left_pyramid, right_pyramid;
  double left_klt_median = 0.0, right_klt_median = 0.0;
  cv::Mat disparity;  // CV_32F, empty when depth is sparse
};

}  // namespace internal

class StereoOdometry::Impl {
 public:
  using Feature = internal::Feature;
  using Reference = internal::Reference;
  using CurrentFrame = internal::CurrentFrame;

  Impl(const StereoRig& rig, const StereoOdometryOptions& options, const Rigid3d& world_from_cam0)
      : rig_(rig),
        options_(options),
        pool_(options.num_threads),
        world_from_cam_(world_from_cam0),
        disparity_offset_px_(options.self_calibration.initial_disparity_offset_px) {}

  absl::StatusOr<TrackResult> Track(const StereoFrame& frame);

  const Rigid3d& world_from_cam() const { return world_from_cam_; }
  const StereoRig& rig() const { return rig_; }
  const StereoOdometryOptions& options() const { return options_; }
  int64_t num_frames() const { return num_frames_; }

  // odometry_state.cc
  void SaveState(std::string* out) const;
  absl::Status RestoreState(absl::string_view state);

 private:
  absl::Status ValidateFrame(const StereoFrame& frame) const;
  bool UsesDenseDepth(const StereoFrame& frame) const {
    return !frame.disparity.empty() || options_.depth != DepthSource::kSparse;
  }
  bool UsesDescriptors() const { return options_.temporal.matcher == TemporalMatcher::kDescriptor; }
  void Prepare(const StereoFrame& frame, CurrentFrame* cur, TrackResult* result);
  // Builds the KLT pyramid of `image`, gain-corrected towards the reference's
  // median (0: no reference yet); returns the median of its base image.
  double BuildKltPyramid(const cv::Mat& image, double reference_median,
                         std::vector<cv::Mat>* pyramid) const;
  // levels < 0: the options' klt_pyramid_levels.
  void BuildPyramid(const cv::Mat& base, std::vector<cv::Mat>* pyramid, int levels = -1) const;
  // Triangulates a left/right pair; false when depth is out of the usable range.
  bool Triangulate(cv::Point2f left, cv::Point2f right, Eigen::Vector3d* point) const;
  // Builds the next reference from the current frame: `kept` features
  // (tracked, with current positions) plus new corners in the empty buckets.
  Reference MakeReference(const CurrentFrame& cur, std::vector<Feature> kept,
                          const Rigid3d& world_from_cam, TrackResult* result);
  // Subpixel right positions by a brightness-invariant row refinement from
  // right_guess (NaN where it fails). Plain Lucas-Kanade here would be biased
  // on edges by the exposure difference of the two cameras; on KITTI that
  // showed up as a ~0.5 % scale error.
  std::vector<cv::Point2f> RefineStereo(const CurrentFrame& cur,
                                        const std::vector<cv::Point2f>& left,
                                        const std::vector<cv::Point2f>& right_guess);
  // EstimateMotion, or a failed estimate that says why there was nothing to estimate from.
  internal::MotionEstimate EstimateOrExplain(const std::vector<internal::StereoObservation>& obs,
                                             const Rigid3d& curr_from_ref_guess) const {
    if (static_cast<int>(obs.size()) < options_.min_inliers) {
      internal::MotionEstimate failed;
      failed.curr_from_ref = curr_from_ref_guess;
      failed.message =
          absl::StrCat("only ", obs.size(), " temporal matches (need ", options_.min_inliers, ")");
      return failed;
    }
    return internal::EstimateMotion(obs, rig_, options_.ransac, options_.refinement,
                                    curr_from_ref_guess, options_.min_inliers);
  }
  // curr_from_ref_guess with its rotation replaced by the yaws and pitches
  // that best explain the shift of the whole left image since the reference
  // (most likely first), for re-seeding KLT after a sharp turn.
  std::vector<Rigid3d> TurnGuesses(const CurrentFrame& cur,
                                   const Rigid3d& curr_from_ref_guess) const;
  // When `motion` is further from the prediction than
  // options.max_acceleration_mps2 allows within dt_s (the time since the last
  // tracked frame), replaces it by the motion of the observations that agree
  // with the prediction, if they give one within the limit; says so in
  // result->message either way.
  void PreferPredictedMotion(const std::vector<internal::StereoObservation>& obs,
                             const Rigid3d& curr_from_ref_guess, double dt_s,
                             internal::MotionEstimate* motion, TrackResult* result) const;
  // A motion with few inliers that also explains a small share of the
  // temporal matches: as likely a wrong KLT convergence (the prediction was
  // off) as the truth.
  bool IsWeak(const internal::MotionEstimate& motion, int num_matches) const;
  // Where each reference point falls in the current images (pixels of the
  // ideal pinhole, before the radial-distortion estimate) if the camera is at
  // curr_from_ref: KLT's starting points and the descriptor matcher's
  // windows. NaN for a point behind the camera or nearer than
  // kMinFeatureDepthM.
  void PredictReference(const Rigid3d& curr_from_ref, std::vector<cv::Point2f>* left,
                        std::vector<cv::Point2f>* right) const;
  // The windowed descriptor matches gave no motion or a weak one (the
  // velocity changed more than the windows allow): matches `current`
  // anywhere, and keeps that if it has more inliers.
  void RetryDescriptorsAnywhere(const internal::DescriptorFrame& current,
                                const Rigid3d& curr_from_ref_guess,
                                internal::MotionEstimate* motion,
                                std::vector<internal::StereoObservation>* obs,
                                TrackResult* result) const;
  // Descriptor matches of the reference in `current` (within the
  // prediction's windows, when given) as observations of reference points.
  void AssociateDescriptors(const internal::DescriptorFrame& current,
                            const internal::TemporalPrediction* prediction,
                            std::vector<internal::StereoObservation>* obs,
                            TrackResult* result) const;
  // KLT searches only as far as its pyramid reaches from the prediction. When
  // the constant-velocity prediction failed or gave a weak motion, tracks
  // again from `still_guess` (no motion since the last frame) and then from
  // the turn guesses, until one tracks well; a weak motion gives way only to
  // one with more inliers. Replaces motion, obs, tracked and result when a
  // retry wins, and says which in result->message.
  void RetryOtherPredictions(const CurrentFrame& cur, const Rigid3d& still_guess,
                             const Rigid3d& curr_from_ref_guess, internal::MotionEstimate* motion,
                             std::vector<internal::StereoObservation>* obs,
                             std::vector<Feature>* tracked, TrackResult* result);
  // The observation of a reference point at these measured pixels of the
  // current frame, corrected like the reference's pixels in Triangulate
  // (radial distortion) and with the right u shifted by the disparity offset.
  internal::StereoObservation Observe(const Eigen::Vector3d& point_in_ref, cv::Point2f left,
                                      cv::Point2f right) const;
  // Adds one tracked frame's evidence to the disparity-offset and the
  // radial-distortion estimates.
  void UpdateSelfCalibration(const std::vector<internal::StereoObservation>& obs,
                             const internal::MotionEstimate& motion);
  // Associates reference features with the current frame (KLT or dense).
  // KLT pyramids deeper than the options' (see TurnGuesses), built on demand.
  struct DeepPyramids {
    std::vector<cv::Mat> ref_left, ref_right, cur_left, cur_right;
    int levels = 0;
  };
  DeepPyramids BuildDeepPyramids(const CurrentFrame& cur, int levels);
  // `deep`: track on these instead of the frames' own pyramids. `sources`
  // (may be null): the reference feature index of each observation.
  void AssociateKlt(const CurrentFrame& cur, const Rigid3d& curr_from_ref_guess,
                    const DeepPyramids* deep, std::vector<internal::StereoObservation>* obs,
                    std::vector<Feature>* tracked, TrackResult* result,
                    std::vector<int>* sources = nullptr);
  // The circular check of a sparse track ending at left/right in `frame`: on
  // one row, and the row search from the left end lands where the right
  // track did.
  bool ClosesLoop(const StereoFrame& frame, cv::Point2f left, cv::Point2f right) const;
  // options.temporal.warped_templates: re-tracks from reference patches
  // warped by the predicted `curr_from_ref` the features whose patches it
  // deforms and those KLT lost (`klt_sources`: the reference index of each
  // KLT observation; empty re-tracks every feature), estimates the motion
  // again from the merged observations, and replaces `motion` when it failed
  // or when the new one has more inliers.
  void RetrackWarped(const CurrentFrame& cur, const std::vector<int>& klt_sources,
                     const Rigid3d& curr_from_ref, internal::MotionEstimate* motion,
                     std::vector<internal::StereoObservation>* obs, std::vector<Feature>* tracked,
                     TrackResult* result);

  const StereoRig rig_;
  const StereoOdometryOptions options_;
  internal::ThreadPool pool_;

  Rigid3d world_from_cam_;
  bool has_reference_ = false;
  Reference reference_;
  bool has_velocity_ = false;
  Rigid3d velocity_prev_from_curr_;
  double velocity_dt_s_ = 0.1;
  int64_t last_timestamp_ns_ = 0;
  int64_t last_tracked_timestamp_ns_ = 0;
  int64_t num_frames_ = 0;
  // Disparity offset in use (added to every measured disparity), and the
  // evidence behind it: the sum of the frames' information and of their
  // information-weighted measurements (SelfCalibrationOptions).
  double disparity_offset_px_ = 0.0;
  double offset_information_ = 0.0;
  double offset_weighted_sum_ = 0.0;
  double radial_k1_ = 0.0;
  double k1_information_ = 0.0;
  double k1_weighted_sum_ = 0.0;
  // Rectified pixel -> pinhole pixel, with the estimated residual radial
  // distortion removed; and its first-order inverse (for KLT's predictions).
  cv::Point2f Undistort(cv::Point2f p) const { return ScaledAboutCentre(p, RadialFactor(p)); }
  cv::Point2f Distort(cv::Point2f p) const { return ScaledAboutCentre(p, 1.0 / RadialFactor(p)); }
  // 1 + k1 |x|^2, x normalised about the principal point.
  double RadialFactor(cv::Point2f p) const {
    const double x = (p.x - rig_.cx) / rig_.fx, y = (p.y - rig_.cy) / rig_.fx;
    return 1.0 + radial_k1_ * (x * x + y * y);
  }
  cv::Point2f ScaledAboutCentre(cv::Point2f p, double s) const {
    return cv::Point2f(static_cast<float>(rig_.cx + (p.x - rig_.cx) * s),
                       static_cast<float>(rig_.cy + (p.y - rig_.cy) * s));
  }
};

}  // namespace vo

#endif  // VO_CORE_SRC_STEREO_ODOMETRY_IMPL_H_
