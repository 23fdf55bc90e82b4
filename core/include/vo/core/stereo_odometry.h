#ifndef VO_CORE_STEREO_ODOMETRY_H_
#define VO_CORE_STEREO_ODOMETRY_H_

#include <cstdint>
#include <memory>
#include <opencv2/core.hpp>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "vo/core/options.h"
#include "vo/core/rigid3.h"
#include "vo/core/stereo_rig.h"

namespace vo {

// One rectified stereo pair.
struct StereoFrame {
  int64_t timestamp_ns = 0;
  cv::Mat left;   // CV_8UC1, rig.image_size.
  cv::Mat right;  // CV_8UC1, rig.image_size.
  // Optional depth supplied by the caller (e.g. a stereo network on the
  // robot): CV_32FC1 disparity of the left image in pixels, rig.image_size;
  // values <= 0 or non-finite mean "no depth". When present it replaces the
  // engine's own depth source for this frame.
  cv::Mat disparity;
};

enum class TrackingState {
  kInitializing,  // first frame: nothing to compare against yet.
  kTracking,
  kLost,  // motion could not be measured; the pose is a prediction.
};
absl::string_view ToString(TrackingState state);

// Where Track()'s time went, milliseconds of each stage's own work. Stages
// that run side by side on the engine's threads (the two KLT pyramids and
// dense stereo) overlap, so the stages may add up to more than total_ms.
// dense_ms comes last so that code which lists the fields in order (aggregate
// initialisation) keeps its meaning.
struct StageTimings {
  double pyramid_ms = 0.0;   // KLT pyramids of the current pair (the slower image)
  double detect_ms = 0.0;    // corners or descriptors
  double stereo_ms = 0.0;    // left-right matching and triangulation of a new reference
  double temporal_ms = 0.0;  // association with the reference, every strategy tried
  double motion_ms = 0.0;    // motion estimation, every association tried
  double total_ms = 0.0;     // wall time of the whole call
  double dense_ms = 0.0;     // dense disparity (DepthSource kStereoBm / kStereoSgbm)
};

struct TrackResult {
  int64_t timestamp_ns = 0;
  TrackingState state = TrackingState::kInitializing;
  // Motion of this frame: point_in_prev = prev_from_curr * point_in_curr.
  Rigid3d prev_from_curr;
  // Accumulated pose; world is the first camera (or the initial pose given to
  // Create): point_in_world = world_from_cam * point_in_cam.
  Rigid3d world_from_cam;
  int num_features = 0;               // corners tracked into or detected in this frame.
  int num_stereo_matches = 0;         // of those, with a valid left-right match.
  int num_temporal_matches = 0;       // associations with the reference frame.
  int num_inliers = 0;                // of those, consistent with the motion.
  double reprojection_rmse_px = 0.0;  // over the inliers, left and right.
  // Disparity offset this frame was measured with, pixels (the self-calibration
  // estimate before this frame's evidence; SelfCalibrationOptions).
  double disparity_offset_px = 0.0;
  // Residual radial distortion k1 this frame was measured with (the same
  // way; SelfCalibrationOptions::estimate_radial_distortion).
  double radial_k1 = 0.0;
  // True when this frame became the new reference frame.
  bool is_keyframe = false;
  // Why a frame is kLost; for a kTracking frame, which fallback prediction
  // it was tracked from when the constant-velocity one failed (empty
  // otherwise).
  std::string message;
  StageTimings timings;
};

// Frame-to-frame stereo visual odometry for one rectified stereo rig.
//
// Each frame is compared with a reference frame (the last frame that moved
// enough; see KeyframeOptions): features from the reference (3D from its
// stereo depth) are associated with the new frame and the motion is estimated
// by RANSAC on minimal sets and a robust Gauss-Newton refinement of the
// reprojection error in both images. The first call only initialises.
//
// Not thread-safe: one instance per session, called from one thread at a time.
// Track() may use options.num_threads worker threads internally; its results do
// not depend on that number.
class StereoOdometry {
 public:
  // InvalidArgument when the rig or the options are invalid.
  static absl::StatusOr<std::unique_ptr<StereoOdometry>> Create(
      const StereoRig& rig, const StereoOdometryOptions& options = {},
      const Rigid3d& world_from_cam0 = {});
  ~StereoOdometry();

  // Images: 8-bit grey, rectified, rig.image_size. Errors leave the state
  // untouched (the frame is simply not consumed): InvalidArgument for empty
  // images, wrong type or size, a bad disparity map; FailedPrecondition for a
  // timestamp that does not strictly increase.
  // Losing track is not an error: OK with state == kLost.
  absl::StatusOr<TrackResult> Track(const StereoFrame& frame);

  // The state Track() carries from one frame to the next (reference frame,
  // its features, the velocity, the pose, the frame count) as bytes, so a
  // session can be checkpointed and continued in another process: an engine
  // created with the same rig and options, given RestoreState(SaveState()),
  // produces exactly the poses the original would have. Images are stored
  // uncompressed (about 2 bytes per pixel of one camera). The bytes use this
  // machine's byte order and are not an interchange format.
  std::string SaveState() const;
  // The same into `*out`, reusing its capacity (for a snapshot every frame).
  void SaveState(std::string* out) const;
  // InvalidArgument, with the engine unchanged, when `state` is truncated,
  // corrupt, or was saved by an engine with another image size, matcher,
  // depth source or pyramid configuration.
  absl::Status RestoreState(absl::string_view state);

  const Rigid3d& world_from_cam() const;
  const StereoRig& rig() const;
  const StereoOdometryOptions& options() const;
  int64_t num_frames() const;

 private:
  class Impl;
  explicit StereoOdometry(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace vo

#endif  // VO_CORE_STEREO_ODOMETRY_H_
