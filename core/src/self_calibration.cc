#include "self_calibration.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>

namespace vo::internal {
namespace {

// The Huber cost's gradient and information in one scalar calibration
// parameter with the pose re-optimised (Schur complement of the 7x7 normal
// equations). `d_residual(o, p_ref_to_curr_rotation, pixel_jacobian)` is the
// observation's d residual / d parameter.
template <typename DResidual>
ScalarEvidence EstimateScalarEvidence(const std::vector<StereoObservation>& observations,
                                      const std::vector<int>& inliers, const StereoRig& rig,
                                      const Rigid3d& curr_from_ref, double huber_px,
                                      const DResidual& d_residual) {
  ScalarEvidence evidence;
  if (!(rig.fx * rig.baseline_m > 0.0) || !curr_from_ref.IsFinite()) return evidence;
  const Eigen::Matrix3d rotation = curr_from_ref.rotation.toRotationMatrix();
  using Matrix7d = Eigen::Matrix<double, 7, 7>;
  using Vector7d = Eigen::Matrix<double, 7, 1>;
  Matrix7d h = Matrix7d::Zero();
  Vector7d g = Vector7d::Zero();
  Eigen::Vector4d residual;
  Eigen::Matrix<double, 4, 6> jacobian_pose;
  Eigen::Matrix<double, 4, 7> jacobian;
  for (const int i : inliers) {
    const StereoObservation& o = observations[i];
    if (!IsValidObservation(o)) continue;
    StereoReprojectionResidual(o, rig, curr_from_ref, &residual, &jacobian_pose);
    const Eigen::Vector3d p = curr_from_ref * o.point_in_ref;
    if (!(p.z() > kMinDepthM) || !(o.point_in_ref.z() > 0.0)) continue;
    jacobian.leftCols<6>() = jacobian_pose;
    // The translation block of the pose Jacobian is d pixel / d p.
    jacobian.col(6) = d_residual(o, rotation, jacobian_pose.leftCols<3>());
    const double norm = residual.norm();
    const double w = o.weight * (norm <= huber_px ? 1.0 : huber_px / norm);
    h.noalias() += w * jacobian.transpose() * jacobian;
    g.noalias() += w * jacobian.transpose() * residual;
  }
  const Eigen::Matrix<double, 6, 6> h_pose = h.topLeftCorner<6, 6>();
  const Eigen::LDLT<Eigen::Matrix<double, 6, 6>> ldlt(h_pose);
  if (ldlt.info() != Eigen::Success) return evidence;
  const Eigen::Matrix<double, 6, 1> h_pose_param = h.block<6, 1>(0, 6);
  const Eigen::Matrix<double, 6, 1> solved = ldlt.solve(h_pose_param);
  const double information = h(6, 6) - h_pose_param.dot(solved);
  const double gradient = g(6) - solved.dot(g.head<6>());
  if (!std::isfinite(information) || !std::isfinite(gradient) || !(information > 0.0)) {
    return evidence;
  }
  evidence.gradient = gradient;
  evidence.information = information;
  return evidence;
}

// Adds one frame's evidence to `estimate`, clamped to +-max_abs. The frame's
// own minimum is value - gradient / information; weighting it by the
// information avoids the division.
void AddEvidence(const ScalarEvidence& e, double prior_information, double prior_value,
                 double max_abs, ScalarEstimate* estimate) {
  const double weighted = e.information * estimate->value - e.gradient;
  if (!(e.information > 0.0) || !std::isfinite(weighted)) return;
  estimate->information += e.information;
  estimate->weighted_sum += weighted;
  const double value = (prior_information * prior_value + estimate->weighted_sum) /
                       (prior_information + estimate->information);
  if (std::isfinite(value)) estimate->value = std::clamp(value, -max_abs, max_abs);
}

}  // namespace

ScalarEvidence EstimateDisparityOffsetEvidence(const std::vector<StereoObservation>& observations,
                                               const std::vector<int>& inliers,
                                               const StereoRig& rig, const Rigid3d& curr_from_ref,
                                               double huber_px) {
  const double fx_baseline = rig.fx * rig.baseline_m;
  return EstimateScalarEvidence(observations, inliers, rig, curr_from_ref, huber_px,
                                [&](const StereoObservation& o, const Eigen::Matrix3d& rotation,
                                    const Eigen::Matrix<double, 4, 3>& d_pixel) -> Eigen::Vector4d {
                                  // A point triangulated from disparity d + offset scales as
                                  // 1 / (d + offset): d point / d offset = -point z / (fx b).
                                  const Eigen::Vector3d d_point_ref =
                                      -o.point_in_ref * (o.point_in_ref.z() / fx_baseline);
                                  Eigen::Vector4d d = d_pixel * (rotation * d_point_ref);
                                  // The observed right u was shifted by -offset, so its residual
                                  // grows with it.
                                  d(2) += 1.0;
                                  return d;
                                });
}

ScalarEvidence EstimateRadialK1Evidence(const std::vector<StereoObservation>& observations,
                                        const std::vector<int>& inliers, const StereoRig& rig,
                                        const Rigid3d& curr_from_ref, double huber_px,
                                        double disparity_offset_px) {
  const double fx_baseline = rig.fx * rig.baseline_m;
  const double b = rig.baseline_m, cx = rig.cx, cy = rig.cy, f2 = rig.fx * rig.fx;
  const double y_scale = rig.fx / rig.fy;
  // d (corrected - measured) / d k1 of a pixel: its offset from the
  // principal point times its squared normalised radius.
  const auto shift = [&](double u, double v) {
    const double r2 = ((u - cx) * (u - cx) + (v - cy) * (v - cy)) / f2;
    return Eigen::Vector2d((u - cx) * r2, (v - cy) * r2);
  };
  return EstimateScalarEvidence(
      observations, inliers, rig, curr_from_ref, huber_px,
      [&](const StereoObservation& o, const Eigen::Matrix3d& rotation,
          const Eigen::Matrix<double, 4, 3>& d_pixel) -> Eigen::Vector4d {
        // The reference point moves with its own two (corrected) pixels,
        // recovered by projecting it.
        const Eigen::Vector3d& p = o.point_in_ref;
        const double ul = rig.fx * p.x() / p.z() + cx;
        const double v = rig.fy * p.y() / p.z() + cy;
        const double d = fx_baseline / p.z();
        const double ur = ul - d;
        const Eigen::Vector2d sl = shift(ul, v), sr = shift(ur, v);
        const double d2 = d * d;
        // Triangulation: x = (ul - cx) b / d, y = (v - cy) b fx / (fy d),
        // z = fx b / d with d = ul - ur and v the mean of the two rows.
        const Eigen::Vector3d d_ul(b / d - (ul - cx) * b / d2, -(v - cy) * y_scale * b / d2,
                                   -fx_baseline / d2);
        const Eigen::Vector3d d_ur((ul - cx) * b / d2, (v - cy) * y_scale * b / d2,
                                   fx_baseline / d2);
        const Eigen::Vector3d d_v(0.0, y_scale * b / d, 0.0);
        const Eigen::Vector3d d_point_ref =
            d_ul * sl.x() + d_ur * sr.x() + d_v * (0.5 * (sl.y() + sr.y()));
        Eigen::Vector4d dr = d_pixel * (rotation * d_point_ref);
        // The observations move too (the right one measured before the offset).
        const Eigen::Vector2d ol = shift(o.left_px.x(), o.left_px.y());
        const Eigen::Vector2d orr = shift(o.right_px.x() + disparity_offset_px, o.right_px.y());
        dr -= Eigen::Vector4d(ol.x(), ol.y(), orr.x(), orr.y());
        return dr;
      });
}

SelfCalibration::SelfCalibration(const StereoRig& rig, const SelfCalibrationOptions& options)
    : rig_(rig), options_(options) {
  offset_.value = options.initial_disparity_offset_px;
}

void SelfCalibration::AddFrame(const std::vector<StereoObservation>& obs,
                               const std::vector<int>& inliers, const Rigid3d& curr_from_ref,
                               double huber_px) {
  // k1 first: its evidence is computed with the offset the observations
  // were built with.
  if (options_.estimate_radial_distortion) {
    AddEvidence(
        EstimateRadialK1Evidence(obs, inliers, rig_, curr_from_ref, huber_px, offset_.value),
        kRadialPriorInformation, 0.0, kMaxRadialK1, &k1_);
  }
  if (options_.estimate_disparity_offset) {
    AddEvidence(EstimateDisparityOffsetEvidence(obs, inliers, rig_, curr_from_ref, huber_px),
                options_.prior_information, options_.initial_disparity_offset_px,
                options_.max_disparity_offset_px, &offset_);
  }
}

}  // namespace vo::internal
