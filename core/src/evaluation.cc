#include "vo/core/evaluation.h"

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "absl/strings/ascii.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"

namespace vo {
namespace {

constexpr double kRadToDeg = 180.0 / M_PI;

// Path length travelled by the ground truth up to each frame (devkit:
// trajectoryDistances).
std::vector<double> TrajectoryDistances(const std::vector<Rigid3d>& poses, int num_frames) {
  std::vector<double> dist(num_frames, 0.0);
  for (int i = 1; i < num_frames; ++i) {
    dist[i] = dist[i - 1] + (poses[i].translation - poses[i - 1].translation).norm();
  }
  return dist;
}

// First frame whose path distance exceeds dist[first] + length, or -1 (devkit:
// lastFrameFromSegmentLength). Strictly greater, as in the devkit, so a
// segment is always at least `length` long.
int LastFrameFromSegmentLength(const std::vector<double>& dist, int first, double length) {
  for (int i = first; i < static_cast<int>(dist.size()); ++i) {
    if (dist[i] > dist[first] + length) return i;
  }
  return -1;
}

// The devkit's rotationError: the angle from the trace of the rotation
// matrix, with the cosine clamped so round-off never gives NaN.
double RotationErrorRad(const Eigen::Matrix3d& r) {
  const double d = 0.5 * (r(0, 0) + r(1, 1) + r(2, 2) - 1.0);
  return std::acos(std::max(std::min(d, 1.0), -1.0));
}

Eigen::Matrix4d ToMatrix4(const Rigid3d& pose) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = pose.rotation.toRotationMatrix();
  m.topRightCorner<3, 1>() = pose.translation;
  return m;
}

// Inverse of a rigid 4x4 [R t; 0 1], exactly [R^T -R^T t; 0 1]; the devkit
// uses a general inverse, which agrees to round-off.
Eigen::Matrix4d InverseRigid(const Eigen::Matrix4d& m) {
  Eigen::Matrix4d inv = Eigen::Matrix4d::Identity();
  const Eigen::Matrix3d rt = m.topLeftCorner<3, 3>().transpose();
  inv.topLeftCorner<3, 3>() = rt;
  inv.topRightCorner<3, 1>() = -rt * m.topRightCorner<3, 1>();
  return inv;
}

double Rmse(const Eigen::Matrix3Xd& a, const Eigen::Matrix3Xd& b) {
  return std::sqrt((a - b).colwise().squaredNorm().mean());
}

// The inputs EvaluateTrajectory can score: enough common, finite poses and
// sensible segment options.
absl::Status CheckEvaluationInputs(const std::vector<Rigid3d>& ground_truth,
                                   const std::vector<Rigid3d>& estimate,
                                   const EvaluationOptions& options) {
  if (estimate.size() > ground_truth.size()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "estimate has ", estimate.size(), " poses but ground truth only ", ground_truth.size()));
  }
  const int n = static_cast<int>(std::min(ground_truth.size(), estimate.size()));
  if (n < 2) {
    return absl::InvalidArgumentError(
        absl::StrCat("need at least 2 frames in common to evaluate, got ", n));
  }
  if (options.step_frames <= 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("step_frames must be > 0, got ", options.step_frames));
  }
  for (double length : options.segment_lengths_m) {
    if (!std::isfinite(length) || length <= 0.0) {
      return absl::InvalidArgumentError(
          absl::StrCat("segment lengths must be finite and > 0, got ", length));
    }
  }
  for (int i = 0; i < n; ++i) {
    if (!ground_truth[i].IsFinite()) {
      return absl::InvalidArgumentError(absl::StrCat("ground-truth pose ", i, " is not finite"));
    }
    if (!estimate[i].IsFinite()) {
      return absl::InvalidArgumentError(absl::StrCat("estimated pose ", i, " is not finite"));
    }
  }
  return absl::OkStatus();
}

// Relative-pose errors over segments of the first n frames, following the
// KITTI devkit's calcSequenceErrors, but in double precision.
void AddSegmentErrors(const std::vector<Rigid3d>& ground_truth,
                      const std::vector<Rigid3d>& estimate, int n, const EvaluationOptions& options,
                      EvaluationResult* result) {
  std::vector<Eigen::Matrix4d> gt(n), est(n);
  for (int i = 0; i < n; ++i) {
    gt[i] = ToMatrix4(ground_truth[i]);
    est[i] = ToMatrix4(estimate[i]);
  }
  const std::vector<double> dist = TrajectoryDistances(ground_truth, n);
  double sum_t_err = 0.0;
  double sum_r_err = 0.0;
  int num_segments = 0;
  for (int first = 0; first < n; first += options.step_frames) {
    for (double length : options.segment_lengths_m) {
      const int last = LastFrameFromSegmentLength(dist, first, length);
      if (last == -1) continue;
      const Eigen::Matrix4d delta_gt = InverseRigid(gt[first]) * gt[last];
      const Eigen::Matrix4d delta_est = InverseRigid(est[first]) * est[last];
      const Eigen::Matrix4d error = InverseRigid(delta_est) * delta_gt;
      // Divided by the nominal length, not the distance actually covered:
      // that is what the published KITTI numbers mean.
      sum_r_err += RotationErrorRad(error.topLeftCorner<3, 3>()) / length;
      sum_t_err += error.topRightCorner<3, 1>().norm() / length;
      ++num_segments;
    }
  }
  result->num_segments = num_segments;
  if (num_segments > 0) {
    result->t_err_pct = 100.0 * sum_t_err / num_segments;
    result->r_err_deg_per_m = kRadToDeg * sum_r_err / num_segments;
  }
}

}  // namespace

absl::StatusOr<EvaluationResult> EvaluateTrajectory(const std::vector<Rigid3d>& ground_truth,
                                                    const std::vector<Rigid3d>& estimate,
                                                    const EvaluationOptions& options) {
  if (absl::Status s = CheckEvaluationInputs(ground_truth, estimate, options); !s.ok()) return s;
  const int n = static_cast<int>(estimate.size());
  EvaluationResult result;
  result.num_frames = n;
  AddSegmentErrors(ground_truth, estimate, n, options, &result);

  // Absolute position errors.
  Eigen::Matrix3Xd p_gt(3, n), p_est(3, n);
  for (int i = 0; i < n; ++i) {
    p_gt.col(i) = ground_truth[i].translation;
    p_est.col(i) = estimate[i].translation;
  }
  result.position_error_m.resize(n);
  for (int i = 0; i < n; ++i) {
    result.position_error_m[i] = (p_est.col(i) - p_gt.col(i)).norm();
  }
  result.ate_rmse_m = Rmse(p_est, p_gt);
  result.final_err_m = result.position_error_m.back();

  // Best rigid alignment of the estimate onto the ground truth (no scale: a
  // stereo rig observes metric scale, so a scale error is an error). With
  // collinear or coincident positions the rotation is not unique, but any
  // minimiser gives the same residual.
  const Eigen::Matrix4d gt_from_est = Eigen::umeyama(p_est, p_gt, /*with_scaling=*/false);
  const Eigen::Matrix3Xd p_est_aligned =
      (gt_from_est.topLeftCorner<3, 3>() * p_est).colwise() + gt_from_est.topRightCorner<3, 1>();
  result.ate_aligned_rmse_m = Rmse(p_est_aligned, p_gt);
  if (!std::isfinite(result.ate_aligned_rmse_m)) {
    // Umeyama's SVD cannot fail on finite input; guard anyway so no NaN ever
    // reaches a report. The unaligned value is an upper bound.
    result.ate_aligned_rmse_m = result.ate_rmse_m;
  }
  return result;
}

absl::StatusOr<std::vector<double>> ParseSegmentLengths(const std::string& csv) {
  std::vector<double> lengths;
  for (absl::string_view token : absl::StrSplit(csv, ',')) {
    token = absl::StripAsciiWhitespace(token);
    double length = 0.0;
    if (!absl::SimpleAtod(token, &length) || !std::isfinite(length) || length <= 0.0) {
      return absl::InvalidArgumentError(absl::StrCat("segment length '", token, "' in '", csv,
                                                     "' is not a positive number of metres"));
    }
    lengths.push_back(length);
  }
  return lengths;
}

}  // namespace vo
