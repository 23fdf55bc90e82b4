#ifndef VO_CORE_OPTIONS_H_
#define VO_CORE_OPTIONS_H_

#include <cstdint>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

namespace vo {

enum class DetectorType { kFast, kGftt, kOrb, kSift };
enum class DepthSource {
  kSparse,      // row search on the rectified pair, subpixel, left-right check.
  kStereoBm,    // OpenCV StereoBM dense disparity, sampled at the features.
  kStereoSgbm,  // OpenCV StereoSGBM dense disparity, sampled at the features.
};
enum class TemporalMatcher {
  kKlt,         // pyramidal Lucas-Kanade on both images, predicted by the last motion.
  kDescriptor,  // descriptor matching with a ratio test (needs ORB or SIFT).
};

// Names used by the CLI, the YAML config and the wire: "fast", "gftt", "orb",
// "sift"; "sparse", "bm", "sgbm"; "klt", "descriptor".
absl::string_view ToString(DetectorType v);
absl::string_view ToString(DepthSource v);
absl::string_view ToString(TemporalMatcher v);
absl::StatusOr<DetectorType> ParseDetectorType(absl::string_view name);
absl::StatusOr<DepthSource> ParseDepthSource(absl::string_view name);
absl::StatusOr<TemporalMatcher> ParseTemporalMatcher(absl::string_view name);

struct FeatureOptions {
  DetectorType detector = DetectorType::kFast;
  // Bucketing: the image is cut into cells and each keeps its strongest
  // corners, so the motion is constrained by the whole field of view rather
  // than by the most textured patch (libviso2, Kitt 2010).
  int bucket_width_px = 64;
  int bucket_height_px = 48;
  int max_features_per_bucket = 6;
  // FAST threshold; lowered in a cell-free retry when a frame is weak.
  int fast_threshold = 16;
  // Minimum distance between two kept corners, pixels.
  int min_distance_px = 8;
  // Corners closer than this to the border are dropped: their patches and KLT
  // windows would leave the image.
  int border_px = 12;

  absl::Status Validate() const;
};

struct StereoMatchOptions {
  // Half size of the matching window: (2r+1)^2 pixels.
  int patch_radius_px = 4;
  int min_disparity_px = 1;
  int max_disparity_px = 192;
  // Zero-mean SAD acceptance: mean absolute difference per pixel.
  double max_mean_abs_diff = 18.0;
  // The best cost must beat the second best (away from the minimum) by this
  // ratio, to refuse repetitive texture.
  double uniqueness_ratio = 0.9;
  // Left-right check tolerance, pixels.
  double max_lr_error_px = 1.0;

  absl::Status Validate() const;
};

struct DenseStereoOptions {
  int num_disparities = 128;  // multiple of 16.
  int block_size = 11;        // odd; SGBM uses it as its window too.

  absl::Status Validate() const;
};

struct TemporalOptions {
  TemporalMatcher matcher = TemporalMatcher::kKlt;
  int klt_window_px = 13;  // odd.
  int klt_pyramid_levels = 3;
  int klt_max_iterations = 10;
  // Circular check (left t-1 -> left t -> right t -> right t-1 -> left t-1):
  // largest loop-closure error accepted, pixels.
  double max_circular_error_px = 1.0;
  // Largest row difference between left and right at time t, pixels.
  double max_row_error_px = 1.0;
  // Lowe ratio test for descriptor matching.
  double ratio = 0.8;
  // KLT (sparse depth) only: when KLT kept fewer than 70 % of the reference's
  // features (fast motion), re-track from the reference patch warped by KLT's
  // motion every feature whose patch that motion deforms by more than 6 %
  // (near surfaces, the road) and every feature KLT lost, then estimate the
  // motion again. Translational KLT compares such a patch with itself
  // undeformed: it drifts or fails.
  bool warped_templates = true;
  // Warped re-tracking: a point at least this far below the camera (metres,
  // camera frame) is taken to lie on a level road, whose patches stretch
  // vertically as the car approaches, not evenly as a wall does. KITTI's
  // camera is 1.65 m above the road; 0 turns the road model off. Assumes a
  // camera looking level (its y axis down the road's normal).
  double road_below_camera_m = 1.3;

  absl::Status Validate() const;
};

struct RansacOptions {
  int max_iterations = 200;
  double inlier_threshold_px = 1.5;
  double confidence = 0.999;
  uint64_t seed = 42;

  absl::Status Validate() const;
};

struct RefinementOptions {
  int max_iterations = 15;
  // Huber loss width, pixels: quadratic inside, linear outside.
  double huber_px = 1.0;
  // After refinement the inliers are re-selected with this threshold and the
  // pose refined once more.
  double final_inlier_threshold_px = 1.5;

  absl::Status Validate() const;
};

struct KeyframeOptions {
  // The reference frame is kept until the camera has moved or turned this far
  // from it (or its features run low). Every new reference adds the noise of
  // one frame pair, so a stopped vehicle integrates none, and a slow or
  // high-frame-rate camera integrates it per half metre rather than per frame
  // (at 10 Hz and driving speed nearly every frame is a new reference anyway;
  // docs/BENCHMARKS.md has the 30 Hz figures).
  double min_translation_m = 0.5;
  double min_rotation_deg = 2.0;

  absl::Status Validate() const;
};

// Online self-calibration of the rig.
//
// A small yaw between the rectified cameras adds the same offset to every
// measured disparity. Depth is z = f b / d, so the offset stretches far
// depths more than near ones and shows up as a scale error that depends on
// the scene (KITTI's factory calibrations are off by a few tenths of a pixel,
// differently for each recording day: seq 00 and seq 05 want offsets of
// opposite sign). No single rigid motion fits near and far points once the
// offset is wrong, so every tracked frame measures it; the engine keeps the
// information-weighted mean of those measurements and triangulates with it.
struct SelfCalibrationOptions {
  bool estimate_disparity_offset = true;
  // Where the estimate starts (e.g. the value a previous run of the same rig
  // ended with, TrackResult::disparity_offset_px), pixels.
  double initial_disparity_offset_px = 0.0;
  // The start value counts as this much evidence, in the units of one frame's
  // (Huber-weighted px^2 per px^2 of offset; a moving KITTI frame brings
  // 10-70): small, so a few dozen frames decide, large enough that the first
  // frames alone do not.
  double prior_information = 150.0;
  // The estimate is clamped to +-this: a larger error is not a small yaw and
  // calls for a new calibration.
  double max_disparity_offset_px = 1.5;

  // Residual radial distortion of the rectified images: a measured position x
  // (normalised, about the principal point) is taken to be x (1 + k1 |x|^2).
  // KITTI's sequences 04-10 keep a small negative k1: uncorrected, a long turn
  // comes out a fraction of a degree too sharp, and the images' own
  // reprojection error is lowest at that k1 (docs/BENCHMARKS.md). It is estimated like
  // the disparity offset (information-weighted mean of every tracked frame's
  // evidence, from a prior at 0 worth kRadialPriorInformation, clamped to
  // +-kMaxRadialK1 in core/src/self_calibration.h); off keeps k1 at 0.
  bool estimate_radial_distortion = true;

  absl::Status Validate() const;
};

struct StereoOdometryOptions {
  FeatureOptions features;
  DepthSource depth = DepthSource::kSparse;
  StereoMatchOptions stereo;
  DenseStereoOptions dense;
  TemporalOptions temporal;
  RansacOptions ransac;
  RefinementOptions refinement;
  KeyframeOptions keyframe;
  SelfCalibrationOptions self_calibration;
  // Fewer inliers than this: the frame is kLost and the pose follows the
  // constant-velocity prediction.
  int min_inliers = 12;
  // Only points closer than this many baselines are used (depth noise grows
  // with z^2): 107 m on KITTI. Far points pin down the rotation and, at
  // highway speed, are much of what is left to track; a lower bound was
  // better only while an uncorrected disparity offset biased far depths
  // (docs/EXPERIMENTS.md has the sweep).
  double max_depth_baselines = 200.0;
  // The most the platform can accelerate, m/s^2 (0: no limit). A measured
  // motion further from the constant-velocity prediction than this allows
  // (plus the prediction's own error) is taken for an independently moving
  // object: a lorry crossing in front of a car waiting at a junction fills
  // most of the view and wins RANSAC. If the observations that agree with
  // the prediction give a motion of their own within the limit, that one is
  // kept. 15 is 1.5 g, beyond a car's braking; on the KITTI clips even 5
  // never triggers. A handheld or aerial platform may need more.
  double max_acceleration_mps2 = 15.0;
  // Worker threads inside one Track() call. Results are identical for any value.
  int num_threads = 2;

  absl::Status Validate() const;
};

}  // namespace vo

#endif  // VO_CORE_OPTIONS_H_
