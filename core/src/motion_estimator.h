#ifndef VO_CORE_SRC_MOTION_ESTIMATOR_H_
#define VO_CORE_SRC_MOTION_ESTIMATOR_H_

#include <Eigen/Core>
#include <string>
#include <vector>

#include "vo/core/options.h"
#include "vo/core/rigid3.h"
#include "vo/core/stereo_rig.h"

namespace vo::internal {

// One 3D-2D-2D association between the reference (previous) frame and the
// current rectified stereo pair.
struct StereoObservation {
  // 3D point in the reference (previous) left camera, metres.
  Eigen::Vector3d point_in_ref = Eigen::Vector3d::Zero();
  // Its observation in the current left image, pixels.
  Eigen::Vector2d left_px = Eigen::Vector2d::Zero();
  // Its observation in the current right image (rectified: same row up to
  // noise), pixels.
  Eigen::Vector2d right_px = Eigen::Vector2d::Zero();
  // Per-point weight in the refinement (e.g. down-weight far or border
  // points). Observations with a weight <= 0 or anything non-finite are
  // ignored. RANSAC counts inliers unweighted.
  double weight = 1.0;
};

struct MotionEstimate {
  bool success = false;
  // point_in_curr = curr_from_ref * point_in_ref. On failure this is the prior
  // (identity if the prior was not finite), never NaN.
  Rigid3d curr_from_ref;
  // Indices into the observations that agree with curr_from_ref within
  // RefinementOptions::final_inlier_threshold_px. Empty on failure.
  std::vector<int> inlier_indices;
  // Over the inliers, all 4 residuals (uL, vL, uR, vR), pixels.
  double rmse_px = 0.0;
  // Minimal samples drawn by RANSAC (degenerate ones included); the prior and
  // identity hypotheses are not counted.
  int num_ransac_iterations = 0;
  // Levenberg-Marquardt iterations over both refinement rounds.
  int num_refinement_iterations = 0;
  // Why it failed; empty on success.
  std::string message;
  // J^T W J at the solution, W = per-point weight x Huber weight, in the
  // tangent parametrisation of StereoReprojectionResidual (translation first,
  // then rotation), units px^2/m^2 and px^2/rad^2. Zero on failure.
  Eigen::Matrix<double, 6, 6> information = Eigen::Matrix<double, 6, 6>::Zero();
};

// Estimates the motion between the reference and the current stereo frame:
// RANSAC on minimal 3-point sets (plus the prior and identity as hypotheses),
// then a Huber-robust Levenberg-Marquardt refinement of the reprojection error
// in both images on the inliers, a re-selection of the inliers among all
// observations with refinement.final_inlier_threshold_px and a second
// refinement.
//
// curr_from_ref_prior is a guess (e.g. constant velocity); it is only a
// hypothesis, so a bad prior costs nothing but a wasted evaluation.
// Fails (success = false, message set) with fewer than min_inliers inliers
// (at least 3 are always required), on an invalid rig, on degenerate geometry
// (ill-conditioned normal equations) or when anything non-finite shows up.
// Deterministic: the same input gives bit-identical output (fixed seed
// ransac.seed, no threads, no clocks). Thread-safe (no shared state).
MotionEstimate EstimateMotion(const std::vector<StereoObservation>& observations,
                              const StereoRig& rig, const RansacOptions& ransac,
                              const RefinementOptions& refinement,
                              const Rigid3d& curr_from_ref_prior, int min_inliers);

// Whether an observation can be used at all: finite, with a positive weight.
bool IsValidObservation(const StereoObservation& o);

// Points with a depth at or below this in the current left camera count as
// behind the camera, metres.
inline constexpr double kMinDepthM = 1e-3;
// Residual reported on all four components for a point behind the camera.
inline constexpr double kBehindCameraResidualPx = 1e4;

// Residual (predicted - observed) of one observation, in pixels, ordered
// (uL, vL, uR, vR), with p = curr_from_ref * point_in_ref:
//   uL = fx x/z + cx, vL = fy y/z + cy, uR = fx (x - b)/z + cx, vR = vL.
// jacobian (may be null) is d residual / d delta for the left-multiplied
// perturbation curr_from_ref <- Exp(delta) * curr_from_ref, with
// delta = (v, w): translation (m) first, then rotation (rad), so that
// d p / d delta = [I, -[p]x] at delta = 0.
// A point with z <= kMinDepthM gets kBehindCameraResidualPx on every component
// and a zero Jacobian: finite, and far outside any inlier threshold.
void StereoReprojectionResidual(const StereoObservation& obs, const StereoRig& rig,
                                const Rigid3d& curr_from_ref, Eigen::Vector4d* residual,
                                Eigen::Matrix<double, 4, 6>* jacobian);

}  // namespace vo::internal

#endif  // VO_CORE_SRC_MOTION_ESTIMATOR_H_
