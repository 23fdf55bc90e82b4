// The engine's private state and the steps of Track(), shared by the files
// that implement them:
//   stereo_odometry.cc      Track(): prepare -> predict -> associate ->
//                           estimate -> accept -> update the reference
//   frame_preparation.cc    validation, gain-corrected KLT pyramids, dense depth
//   association.cc          the association strategies tried in one loop
//   klt_association.cc      KLT tracks from a predicted motion, turn guesses
//   warped_association.cc   re-tracking from reference patches warped by a motion
//   motion_acceptance.cc    plausibility and the acceleration limit
//   reference_frame.cc      stereo matching and triangulation of a new reference
//   odometry_state.cc       SaveState / RestoreState
#ifndef VO_CORE_SRC_STEREO_ODOMETRY_IMPL_H_
#define VO_CORE_SRC_STEREO_ODOMETRY_IMPL_H_

#include <Eigen/Core>
#include <chrono>
#include <functional>
#include <opencv2/core.hpp>
#include <optional>
#include <string>
#include <vector>

#include "descriptor_tracker.h"
#include "motion_estimator.h"
#include "self_calibration.h"
#include "thread_pool.h"
#include "vo/core/stereo_odometry.h"

namespace vo {
namespace internal {

// Points nearer than this (metres) are mostly stereo-matching noise on the
// car's hood: not triangulated, not predicted into the images.
inline constexpr double kMinFeatureDepthM = 0.5;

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
  DescriptorFrame descriptors;  // descriptor matcher only
};

// The current frame's images, pyramids and optional dense disparity.
struct CurrentFrame {
  const StereoFrame* frame = nullptr;
  std::vector<cv::Mat> left_pyramid, right_pyramid;
  double left_klt_median = 0.0, right_klt_median = 0.0;
  cv::Mat disparity;            // CV_32F, empty when depth is sparse
  DescriptorFrame descriptors;  // descriptor matcher only
};

// Where the camera is expected to be, before anything of the frame is seen.
struct Prediction {
  double dt_s = 0.0;  // since the last frame
  Rigid3d world_from_prev;
  // Constant velocity, scaled when frames were dropped.
  Rigid3d world_from_curr;
  Rigid3d curr_from_ref;
  // No motion since the last frame.
  Rigid3d still_curr_from_ref;
};

// Reference features associated with the current frame, and the motion
// estimated from them.
struct Association {
  std::vector<StereoObservation> obs;
  // KLT and warped tracks: each observation's feature at its current pixels,
  // and its index in the reference (empty for descriptor matches).
  std::vector<Feature> tracked;
  std::vector<int> sources;
  // The motion the association started from, and the one estimated from it.
  Rigid3d curr_from_ref_guess;
  MotionEstimate motion;
};

// One association strategy (association.cc lists them).
struct Strategy {
  // A retry (run while the best association's motion is failed or weak)
  // rather than an improvement of a good one; retries are named in the
  // frame's message.
  bool is_retry = true;
  // What a lost frame's message lists it as having tried.
  std::string tried_as;
  // Whether it is worth running, given the best association so far.
  std::function<bool(const Association& best)> applies;
  std::function<Association(const Association& best)> run;
  // How the message names it when it wins.
  std::function<std::string()> describe;
};

// KLT pyramids deeper than the options' (for turn guesses), built on demand.
struct DeepPyramids {
  std::vector<cv::Mat> ref_left, ref_right, cur_left, cur_right;
  int levels = 0;
};

// later_ns - earlier_ns in seconds, for later_ns >= earlier_ns (ValidateFrame
// makes timestamps increase). Timestamps come from the wire, and the
// difference of two int64 can overflow int64 (undefined behaviour, e.g.
// -9.2e18 then 9.2e18; reproduced with tests/fuzz/fuzz_frame), so subtract as
// uint64, where wrap-around is defined and gives the exact distance.
inline double SecondsBetween(int64_t earlier_ns, int64_t later_ns) {
  return 1e-9 *
         static_cast<double>(static_cast<uint64_t>(later_ns) - static_cast<uint64_t>(earlier_ns));
}

// What the strategies of one frame share: its inputs, what decides which
// strategies apply, and what is computed once when first needed.
struct AssociationContext {
  AssociationContext(const CurrentFrame& c, const Prediction& p, TrackResult* r)
      : cur(c), prediction(p), result(r) {}
  const CurrentFrame& cur;
  const Prediction& prediction;
  TrackResult* result;
  bool klt = true;                            // KLT (or dense depth) rather than descriptors
  int num_reference = 0;                      // features of the reference
  bool can_retry = false;                     // enough features for a motion from any prediction
  bool can_warp = false;                      // warped re-tracking is on and has sparse tracks
  bool still_differs = false;                 // the no-motion prediction is another start for KLT
  std::optional<TemporalPrediction> windows;  // descriptor search windows
  std::optional<std::vector<Rigid3d>> turns;
  std::optional<DeepPyramids> deep;
};

inline double MsSince(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start)
      .count();
}

}  // namespace internal

class StereoOdometry::Impl {
 public:
  using Association = internal::Association;
  using CurrentFrame = internal::CurrentFrame;
  using Feature = internal::Feature;
  using Prediction = internal::Prediction;
  using Reference = internal::Reference;

  Impl(const StereoRig& rig, const StereoOdometryOptions& options, const Rigid3d& world_from_cam0)
      : rig_(rig),
        options_(options),
        pool_(options.num_threads),
        calibration_(rig, options.self_calibration),
        world_from_cam_(world_from_cam0) {}

  absl::StatusOr<TrackResult> Track(const StereoFrame& frame);

  const Rigid3d& world_from_cam() const { return world_from_cam_; }
  const StereoRig& rig() const { return rig_; }
  const StereoOdometryOptions& options() const { return options_; }
  int64_t num_frames() const { return num_frames_; }

  // odometry_state.cc
  void SaveState(std::string* out) const;
  absl::Status RestoreState(absl::string_view state);

 private:
  bool UsesDescriptors() const { return options_.temporal.matcher == TemporalMatcher::kDescriptor; }

  // --- frame_preparation.cc
  absl::Status ValidateFrame(const StereoFrame& frame) const;
  // The frame's KLT pyramids (or descriptors) and dense disparity.
  void Prepare(const StereoFrame& frame, CurrentFrame* cur, TrackResult* result);
  // Builds the KLT pyramid of `image`, gain-corrected towards the reference's
  // median; returns the median of its base image.
  double BuildKltPyramid(const cv::Mat& image, double reference_median,
                         std::vector<cv::Mat>* pyramid) const;
  // levels < 0: the options' klt_pyramid_levels.
  void BuildPyramid(const cv::Mat& base, std::vector<cv::Mat>* pyramid, int levels = -1) const;
  internal::DeepPyramids BuildDeepPyramids(const CurrentFrame& cur, int levels);

  // --- stereo_odometry.cc: the steps of Track() after Prepare.
  Prediction Predict(int64_t timestamp_ns) const;
  // Moves the pose, the self-calibration and the reference on by the
  // accepted association (or, when its motion failed, by the prediction).
  void Update(const CurrentFrame& cur, const Prediction& prediction, const Association& best,
              TrackResult* result);

  // --- association.cc
  // The best association of the reference with the current frame: the
  // front end's own from the constant-velocity prediction, then the
  // fallbacks (association.cc lists them) while it is failed or weak, each
  // replacing it only under RetryWins.
  Association Associate(const CurrentFrame& cur, const Prediction& prediction, TrackResult* result);
  // The list of strategies after the front end's own association, in the
  // order they are tried.
  std::vector<internal::Strategy> Strategies(internal::AssociationContext* ctx);
  // Runs each strategy that applies and keeps its association when it wins;
  // says in the frame's message which retry won, or what a failed motion
  // also tried.
  void TryStrategies(const std::vector<internal::Strategy>& strategies,
                     const internal::AssociationContext& ctx, Association* best) const;
  // Descriptor matches of the reference in the current frame (within the
  // prediction's windows, when given) as observations of reference points.
  Association AssociateDescriptors(const CurrentFrame& cur,
                                   const internal::TemporalPrediction* windows,
                                   TrackResult* result) const;
  // EstimateMotion from the association's guess, timed into motion_ms, or a
  // failed estimate that says why there was nothing to estimate from.
  void Estimate(Association* a, TrackResult* result) const;
  // A motion with few inliers that also explains a small share of the
  // temporal matches: as likely a wrong KLT convergence (the prediction was
  // off) as the truth.
  bool IsWeak(const Association& a) const;

  // --- klt_association.cc
  // KLT tracks of the reference features started where curr_from_ref_guess
  // puts them, kept when they pass the circular check. `deep`: track on
  // these instead of the frames' own pyramids.
  Association AssociateKlt(const CurrentFrame& cur, const Rigid3d& curr_from_ref_guess,
                           const internal::DeepPyramids* deep, TrackResult* result);
  // Which of the tracks (`tracked`: KLT converged in both images) end inside
  // the images and pass the circular check (or, with dense depth, get their
  // right end from the disparity, written into *right).
  std::vector<uint8_t> CheckTracks(const CurrentFrame& cur, const std::vector<uint8_t>& tracked,
                                   std::vector<cv::Point2f>* left, std::vector<cv::Point2f>* right);
  // The circular check of a sparse track ending at left/right in `frame`: on
  // one row, and the row search from the left end lands where the right
  // track did.
  bool ClosesLoop(const StereoFrame& frame, cv::Point2f left, cv::Point2f right) const;
  // Where each reference point falls in the current images (pixels of the
  // ideal pinhole, before the radial-distortion estimate) if the camera is at
  // curr_from_ref: KLT's starting points and the descriptor matcher's
  // windows. NaN for a point behind the camera or nearer than
  // kMinFeatureDepthM.
  void PredictReference(const Rigid3d& curr_from_ref, std::vector<cv::Point2f>* left,
                        std::vector<cv::Point2f>* right) const;
  // curr_from_ref_guess with its rotation replaced by the yaws and pitches
  // that best explain the shift of the whole left image since the reference
  // (most likely first), for re-seeding KLT after a sharp turn.
  std::vector<Rigid3d> TurnGuesses(const CurrentFrame& cur,
                                   const Rigid3d& curr_from_ref_guess) const;

  // --- warped_association.cc
  // Re-tracks from reference patches warped by `curr_from_ref` the features
  // whose patches it deforms and those `klt` lost (null: every feature), and
  // merges them with klt's tracks (the warped one where there is one).
  Association AssociateWarped(const CurrentFrame& cur, const Association* klt,
                              const Rigid3d& curr_from_ref, TrackResult* result);

  // --- motion_acceptance.cc
  // Fails a motion that is implausibly fast or not finite, and applies the
  // acceleration limit (PreferPredictedMotion).
  void Accept(const Prediction& prediction, int64_t timestamp_ns, Association* best,
              TrackResult* result) const;
  // When the motion is further from the prediction than
  // options.max_acceleration_mps2 allows within dt_s (the time since the last
  // tracked frame), replaces it by the motion of the observations that agree
  // with the prediction, if they give one within the limit; says so in
  // result->message either way.
  void PreferPredictedMotion(const Rigid3d& curr_from_ref_guess, double dt_s, Association* best,
                             TrackResult* result) const;

  // --- reference_frame.cc
  // Builds the next reference from the current frame: `kept` features
  // (tracked, with current positions) plus new corners in the empty buckets.
  Reference MakeReference(const CurrentFrame& cur, std::vector<Feature> kept,
                          const Rigid3d& world_from_cam, TrackResult* result);
  // Stereo pairs of `kept` and of fresh `corners` by the row search, refined;
  // appends the triangulated ones to *kept_out and *fresh.
  void MatchSparse(const CurrentFrame& cur, const std::vector<Feature>& kept,
                   const std::vector<cv::Point2f>& corners, std::vector<Feature>* kept_out,
                   std::vector<Feature>* fresh);
  // Subpixel right positions by a brightness-invariant row refinement from
  // right_guess (NaN where it fails). Plain Lucas-Kanade here would be biased
  // on edges by the exposure difference of the two cameras.
  std::vector<cv::Point2f> RefineStereo(const CurrentFrame& cur,
                                        const std::vector<cv::Point2f>& left,
                                        const std::vector<cv::Point2f>& right_guess);
  // Triangulates a left/right pair; false when depth is out of the usable range.
  bool Triangulate(cv::Point2f left, cv::Point2f right, Eigen::Vector3d* point) const;
  // The observation of a reference point at these measured pixels of the
  // current frame, corrected like the reference's pixels in Triangulate
  // (radial distortion) and with the right u shifted by the disparity offset.
  internal::StereoObservation Observe(const Eigen::Vector3d& point_in_ref, cv::Point2f left,
                                      cv::Point2f right) const;

  const StereoRig rig_;
  const StereoOdometryOptions options_;
  internal::ThreadPool pool_;
  internal::SelfCalibration calibration_;

  Rigid3d world_from_cam_;
  bool has_reference_ = false;
  Reference reference_;
  bool has_velocity_ = false;
  Rigid3d velocity_prev_from_curr_;
  double velocity_dt_s_ = 0.1;
  int64_t last_timestamp_ns_ = 0;
  int64_t last_tracked_timestamp_ns_ = 0;
  int64_t num_frames_ = 0;
};

}  // namespace vo

#endif  // VO_CORE_SRC_STEREO_ODOMETRY_IMPL_H_
