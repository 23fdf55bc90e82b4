// Online self-calibration of the stereo rig: a constant disparity offset (a
// small yaw between the rectified cameras) and a residual radial distortion
// of both images, each estimated from every tracked frame's evidence.
#ifndef VO_CORE_SRC_SELF_CALIBRATION_H_
#define VO_CORE_SRC_SELF_CALIBRATION_H_

#include <opencv2/core.hpp>
#include <vector>

#include "motion_estimator.h"
#include "vo/core/options.h"
#include "vo/core/rigid3.h"
#include "vo/core/stereo_rig.h"

namespace vo::internal {

// The prior at k1 = 0 weighs about as much as 25 turning or 80 straight KITTI
// frames (in the units of a frame's evidence, px^2 per unit k1^2): a weaker
// one lets the estimate wander on pinhole images at speed, and a full
// sequence has thousands of frames to overrule it. The estimate is clamped to
// +-kMaxRadialK1 (4 % at KITTI's corners: beyond that the images are not
// rectified).
inline constexpr double kRadialPriorInformation = 2e6;
inline constexpr double kMaxRadialK1 = 0.05;

// What one frame says about a constant offset added to every measured
// disparity (KITTI's factory calibration is off by a few tenths of a pixel,
// differently for each recording day). The offset scales near and far depths
// differently, so no single rigid motion fits both once it is wrong; with the
// pose re-optimised (Schur complement), the frame's Huber cost is, to second
// order, cost(e) = cost(0) + gradient e + information e^2 / 2 for an extra
// offset e on top of the one the observations were built with (their
// point_in_ref triangulated and their right_px shifted with it).
struct ScalarEvidence {
  double gradient = 0.0;
  double information = 0.0;
};
ScalarEvidence EstimateDisparityOffsetEvidence(const std::vector<StereoObservation>& observations,
                                               const std::vector<int>& inliers,
                                               const StereoRig& rig, const Rigid3d& curr_from_ref,
                                               double huber_px);
// The same for a residual radial distortion of both images: every measured
// pixel (observations and the reference pixels the points were triangulated
// from, recovered by projection) is corrected as x (1 + k1 |x|^2) in
// normalised coordinates about the principal point; this is the evidence for
// an extra k1 on top of the correction already applied. The observations'
// right u were shifted by -disparity_offset_px after their correction.
ScalarEvidence EstimateRadialK1Evidence(const std::vector<StereoObservation>& observations,
                                        const std::vector<int>& inliers, const StereoRig& rig,
                                        const Rigid3d& curr_from_ref, double huber_px,
                                        double disparity_offset_px);

// One self-calibrated value: the information-weighted mean of a prior and of
// every frame's own minimum. Keeping the sums (not the mean) lets a frame
// with almost no evidence (standing still) add nothing instead of dividing
// by almost nothing.
struct ScalarEstimate {
  double value = 0.0;         // in use
  double information = 0.0;   // sum of the frames' information
  double weighted_sum = 0.0;  // sum of their information-weighted minima
};

// Both estimates and the pixel corrections they imply. Not thread-safe; one
// per engine.
class SelfCalibration {
 public:
  SelfCalibration(const StereoRig& rig, const SelfCalibrationOptions& options);

  double disparity_offset_px() const { return offset_.value; }
  double radial_k1() const { return k1_.value; }
  const ScalarEstimate& offset() const { return offset_; }
  const ScalarEstimate& k1() const { return k1_; }
  // For RestoreState, which has checked the values.
  void Restore(const ScalarEstimate& offset, const ScalarEstimate& k1) {
    offset_ = offset;
    k1_ = k1;
  }

  // Rectified pixel -> ideal pinhole pixel (the estimated radial distortion
  // removed), and its first-order inverse (for predictions in the images).
  cv::Point2f Undistort(cv::Point2f p) const { return ScaledAboutCentre(p, RadialFactor(p)); }
  cv::Point2f Distort(cv::Point2f p) const { return ScaledAboutCentre(p, 1.0 / RadialFactor(p)); }

  // Adds one tracked frame's evidence (its observations, the motion's
  // inliers and the motion) to the enabled estimates.
  void AddFrame(const std::vector<StereoObservation>& obs, const std::vector<int>& inliers,
                const Rigid3d& curr_from_ref, double huber_px);

 private:
  // 1 + k1 |x|^2, x normalised about the principal point.
  double RadialFactor(cv::Point2f p) const {
    const double x = (p.x - rig_.cx) / rig_.fx, y = (p.y - rig_.cy) / rig_.fx;
    return 1.0 + k1_.value * (x * x + y * y);
  }
  cv::Point2f ScaledAboutCentre(cv::Point2f p, double s) const {
    return cv::Point2f(static_cast<float>(rig_.cx + (p.x - rig_.cx) * s),
                       static_cast<float>(rig_.cy + (p.y - rig_.cy) * s));
  }

  const StereoRig rig_;
  const SelfCalibrationOptions options_;
  ScalarEstimate offset_;
  ScalarEstimate k1_;
};

}  // namespace vo::internal

#endif  // VO_CORE_SRC_SELF_CALIBRATION_H_
