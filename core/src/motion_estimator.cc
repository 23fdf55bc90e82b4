#include "motion_estimator.h"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <Eigen/SVD>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <random>
#include <utility>

#include "absl/strings/str_cat.h"
#include "motion_refinement.h"

namespace vo::internal {
namespace {

// Only observations whose disparity is at least this can seed a minimal
// sample: the sample is triangulated in the current frame, and below a
// fraction of a pixel the depth is mostly noise. Such points still vote and
// still take part in the refinement, which does not need their disparity.
constexpr double kMinSampleDisparityPx = 0.25;
// Minimal-sample shape test: twice the triangle area over the squared longest
// edge (the height relative to the longest edge). Slivers give a rotation
// about their long axis that is barely constrained, and they waste a scoring
// pass, so they are redrawn.
constexpr double kMinSampleShape = 0.02;
constexpr double kMinSampleEdgeM = 1e-3;
// Gauss-Newton steps on the 3 points' reprojection error after the closed-form
// alignment (see MinimalHypothesis).
constexpr int kHypothesisGaussNewtonSteps = 2;
// Max over the two images of the squared 2D reprojection error, or +inf for a
// point at or behind the camera. The max (rather than the 4D norm) means a
// point is an inlier only if it agrees in both images: a bad right match
// corrupts the point's depth even when the left match is perfect.
inline double MaxSquaredImageError(const StereoObservation& o, const Camera& cam,
                                   const PoseMatrix& pose) {
  const Eigen::Vector3d p = pose.rotation * o.point_in_ref + pose.translation;
  if (!(p.z() > kMinDepthM)) return std::numeric_limits<double>::infinity();
  const double inv_z = 1.0 / p.z();
  const double u_left = cam.fx * p.x() * inv_z + cam.cx;
  const double v = cam.fy * p.y() * inv_z + cam.cy;
  const double u_right = u_left - cam.fx_baseline * inv_z;
  const double dul = u_left - o.left_px.x();
  const double dvl = v - o.left_px.y();
  const double dur = u_right - o.right_px.x();
  const double dvr = v - o.right_px.y();
  return std::max(dul * dul + dvl * dvl, dur * dur + dvr * dvr);
}

// Number of inliers of `pose` among observations[valid[...]], and the sum of
// their squared errors (for tie-breaking). Returns -1 as soon as it is clear
// that fewer than `min_count` inliers can be reached: most random hypotheses
// are wrong, and this stops their scoring pass early.
int CountInliers(const std::vector<StereoObservation>& observations, const std::vector<int>& valid,
                 const Camera& cam, const PoseMatrix& pose, double threshold2, int min_count,
                 double* sum_squared_error) {
  const int n = static_cast<int>(valid.size());
  int count = 0;
  double sum = 0.0;
  for (int j = 0; j < n; ++j) {
    const double e2 = MaxSquaredImageError(observations[valid[j]], cam, pose);
    if (e2 < threshold2) {
      ++count;
      sum += e2;
    } else if (count + (n - 1 - j) < min_count) {
      return -1;
    }
  }
  *sum_squared_error = sum;
  return count;
}

void SelectInliers(const std::vector<StereoObservation>& observations,
                   const std::vector<int>& valid, const Camera& cam, const Rigid3d& pose,
                   double threshold_px, std::vector<int>* inliers) {
  const PoseMatrix pose_matrix(pose);
  const double threshold2 = threshold_px * threshold_px;
  inliers->clear();
  for (const int i : valid) {
    if (MaxSquaredImageError(observations[i], cam, pose_matrix) < threshold2) {
      inliers->push_back(i);
    }
  }
}

// Points of the current frame triangulated from their disparity, in the
// current left camera. False when the disparity is too small to trust.
bool TriangulateCurrent(const StereoObservation& o, const Camera& cam,
                        Eigen::Vector3d* point_in_curr) {
  const double disparity = o.left_px.x() - o.right_px.x();
  if (!(disparity >= kMinSampleDisparityPx)) return false;
  const double z = cam.fx_baseline / disparity;
  const double v = 0.5 * (o.left_px.y() + o.right_px.y());
  *point_in_curr << (o.left_px.x() - cam.cx) * z / cam.fx, (v - cam.cy) * z / cam.fy, z;
  return true;
}

// Rejects collinear, sliver and coincident triples.
bool IsWellShapedTriangle(const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                          const Eigen::Vector3d& c) {
  const double longest2 =
      std::max({(b - a).squaredNorm(), (c - a).squaredNorm(), (c - b).squaredNorm()});
  if (!(longest2 > kMinSampleEdgeM * kMinSampleEdgeM)) return false;
  const double twice_area = (b - a).cross(c - a).norm();
  return twice_area > kMinSampleShape * longest2;
}

// Hypothesis from a minimal sample. The three points are triangulated in the
// current frame from their disparity and aligned with their reference points
// in closed form (Kabsch: SVD of the 3x3 cross-covariance), which needs no
// starting guess, so large motions are found as easily as small ones. That
// alignment treats both point sets as equally accurate, but the current
// triangulation has depth noise growing with z^2, so a few Gauss-Newton steps
// on the three points' reprojection error (the error the final estimate
// minimises) follow. They cost about a microsecond and matter: on the 1000
// point, 30 % outlier, 0.3 px test scene RANSAC needs 122 samples without
// them and 17 with two (a third step changes little), and at 1 px noise the
// bare alignment let RANSAC settle on a wrong motion.
bool MinimalHypothesis(const std::vector<StereoObservation>& observations,
                       const std::array<int, 3>& sample, const Camera& cam, Rigid3d* hypothesis) {
  std::array<Eigen::Vector3d, 3> in_ref, in_curr;
  for (int k = 0; k < 3; ++k) {
    in_ref[k] = observations[sample[k]].point_in_ref;
    if (!TriangulateCurrent(observations[sample[k]], cam, &in_curr[k])) {
      return false;
    }
  }
  if (!IsWellShapedTriangle(in_ref[0], in_ref[1], in_ref[2]) ||
      !IsWellShapedTriangle(in_curr[0], in_curr[1], in_curr[2])) {
    return false;
  }
  const Eigen::Vector3d centroid_ref = (in_ref[0] + in_ref[1] + in_ref[2]) / 3;
  const Eigen::Vector3d centroid_curr = (in_curr[0] + in_curr[1] + in_curr[2]) / 3;
  Eigen::Matrix3d cross_covariance = Eigen::Matrix3d::Zero();
  for (int k = 0; k < 3; ++k) {
    cross_covariance.noalias() +=
        (in_curr[k] - centroid_curr) * (in_ref[k] - centroid_ref).transpose();
  }
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(cross_covariance,
                                              Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d u = svd.matrixU();
  const Eigen::Matrix3d& v = svd.matrixV();
  if ((u * v.transpose()).determinant() < 0.0) u.col(2) = -u.col(2);
  const Eigen::Matrix3d rotation = u * v.transpose();
  Rigid3d pose(Eigen::Quaterniond(rotation), centroid_curr - rotation * centroid_ref);
  if (!pose.IsFinite()) return false;

  // Plain least squares (no Huber): all three are assumed inliers here.
  constexpr double kNoRobustLoss = std::numeric_limits<double>::infinity();
  NormalEquations ne;
  if (!Linearize(observations, sample.data(), 3, cam, pose, kNoRobustLoss, &ne)) {
    return false;
  }
  for (int step = 0; step < kHypothesisGaussNewtonSteps; ++step) {
    const Vector6d delta = ne.hessian.ldlt().solve(-ne.gradient);
    if (!delta.allFinite()) break;
    const Rigid3d candidate = ExpLeft(delta, pose);
    NormalEquations next;
    if (!Linearize(observations, sample.data(), 3, cam, candidate, kNoRobustLoss, &next) ||
        !(next.cost < ne.cost)) {
      break;
    }
    pose = candidate;
    ne = next;
  }
  *hypothesis = pose;
  return true;
}

// RANSAC iterations needed so that, with probability `confidence`, at least
// one all-inlier minimal sample has been drawn.
int RequiredIterations(double inlier_ratio, double confidence, int max_iterations) {
  if (inlier_ratio >= 1.0) return 0;
  const double all_inliers = inlier_ratio * inlier_ratio * inlier_ratio;
  if (!(all_inliers > 0.0)) return max_iterations;
  const double p = std::clamp(confidence, 0.0, 1.0 - 1e-12);
  const double n = std::log1p(-p) / std::log1p(-all_inliers);
  if (!(n < static_cast<double>(max_iterations))) return max_iterations;
  return std::max(0, static_cast<int>(std::ceil(n)));
}

// Failure result: the prior (or identity) as pose, never NaN.
MotionEstimate Failure(MotionEstimate estimate, const Rigid3d& prior, std::string message) {
  estimate.success = false;
  estimate.curr_from_ref = prior.IsFinite() ? prior : Rigid3d();
  estimate.inlier_indices.clear();
  estimate.rmse_px = 0.0;
  estimate.information.setZero();
  estimate.message = std::move(message);
  return estimate;
}

std::string ValidateInputs(const StereoRig& rig, const RansacOptions& ransac,
                           const RefinementOptions& refinement) {
  const auto positive = [](double x) { return std::isfinite(x) && x > 0.0; };
  if (!positive(rig.fx) || !positive(rig.fy) || !positive(rig.baseline_m) ||
      !std::isfinite(rig.cx) || !std::isfinite(rig.cy)) {
    return absl::StrCat("invalid rig: fx=", rig.fx, " fy=", rig.fy, " cx=", rig.cx, " cy=", rig.cy,
                        " baseline_m=", rig.baseline_m);
  }
  if (!positive(ransac.inlier_threshold_px) || ransac.max_iterations < 0 ||
      !std::isfinite(ransac.confidence)) {
    return "invalid RansacOptions (see RansacOptions::Validate)";
  }
  if (!positive(refinement.huber_px) || !positive(refinement.final_inlier_threshold_px) ||
      refinement.max_iterations < 0) {
    return "invalid RefinementOptions (see RefinementOptions::Validate)";
  }
  return "";
}

}  // namespace

bool IsValidObservation(const StereoObservation& o) {
  return o.point_in_ref.allFinite() && o.left_px.allFinite() && o.right_px.allFinite() &&
         std::isfinite(o.weight) && o.weight > 0.0;
}

void StereoReprojectionResidual(const StereoObservation& obs, const StereoRig& rig,
                                const Rigid3d& curr_from_ref, Eigen::Vector4d* residual,
                                Eigen::Matrix<double, 4, 6>* jacobian) {
  const Eigen::Vector3d p = curr_from_ref * obs.point_in_ref;
  if (!(p.z() > kMinDepthM)) {
    residual->setConstant(kBehindCameraResidualPx);
    if (jacobian != nullptr) jacobian->setZero();
    return;
  }
  const double inv_z = 1.0 / p.z();
  const double u_left = rig.fx * p.x() * inv_z + rig.cx;
  const double v = rig.fy * p.y() * inv_z + rig.cy;
  const double u_right = rig.fx * (p.x() - rig.baseline_m) * inv_z + rig.cx;
  *residual << u_left - obs.left_px.x(), v - obs.left_px.y(), u_right - obs.right_px.x(),
      v - obs.right_px.y();
  if (jacobian == nullptr) return;
  // Chain rule: d residual / d p (4x3) times d p / d delta = [I, -[p]x].
  Eigen::Matrix<double, 4, 3> d_pixel_d_point;
  d_pixel_d_point << rig.fx * inv_z, 0.0, -rig.fx * p.x() * inv_z * inv_z,  //
      0.0, rig.fy * inv_z, -rig.fy * p.y() * inv_z * inv_z,                 //
      rig.fx * inv_z, 0.0,
      -rig.fx * (p.x() - rig.baseline_m) * inv_z * inv_z,  //
      0.0, rig.fy * inv_z, -rig.fy * p.y() * inv_z * inv_z;
  Eigen::Matrix3d minus_p_hat;
  minus_p_hat << 0.0, p.z(), -p.y(), -p.z(), 0.0, p.x(), p.y(), -p.x(), 0.0;
  jacobian->leftCols<3>() = d_pixel_d_point;
  jacobian->rightCols<3>() = d_pixel_d_point * minus_p_hat;
}

namespace {

// The observations that can be used, and those with enough disparity to
// seed a minimal sample.
struct UsableObservations {
  std::vector<int> valid;
  std::vector<int> sampleable;
};

UsableObservations SelectUsable(const std::vector<StereoObservation>& observations) {
  UsableObservations usable;
  usable.valid.reserve(observations.size());
  usable.sampleable.reserve(observations.size());
  for (int i = 0; i < static_cast<int>(observations.size()); ++i) {
    const StereoObservation& o = observations[i];
    if (!IsValidObservation(o)) continue;
    usable.valid.push_back(i);
    if (o.left_px.x() - o.right_px.x() >= kMinSampleDisparityPx) {
      usable.sampleable.push_back(i);
    }
  }
  return usable;
}

// RANSAC's best hypothesis and its inlier count (-1: none was finite).
struct RansacBest {
  Rigid3d pose;
  int count = -1;
  double sum = std::numeric_limits<double>::infinity();
};

// The prior, identity and minimal 3-point samples, scored by their inliers.
// More inliers wins; equal counts go to the lower sum of squared inlier
// errors, then to the earlier hypothesis. The order is fixed (prior,
// identity, samples in RNG order), so the result is deterministic.
RansacBest Ransac(const std::vector<StereoObservation>& observations,
                  const UsableObservations& usable, const Camera& cam, const RansacOptions& ransac,
                  const Rigid3d& prior, int* num_iterations) {
  const int num_valid = static_cast<int>(usable.valid.size());
  const double threshold2 = ransac.inlier_threshold_px * ransac.inlier_threshold_px;
  RansacBest best;
  int required = ransac.max_iterations;
  const auto evaluate = [&](const Rigid3d& hypothesis) {
    if (!hypothesis.IsFinite()) return;
    double sum = 0.0;
    const int count = CountInliers(observations, usable.valid, cam, PoseMatrix(hypothesis),
                                   threshold2, std::max(best.count, 0), &sum);
    if (count > best.count || (count == best.count && sum < best.sum)) {
      best.count = count;
      best.sum = sum;
      best.pose = hypothesis;
      // The ratio is over all valid observations although samples come from
      // the sampleable subset: far points (the difference) are inliers about
      // as often as near ones, and this errs towards more samples when not.
      required = RequiredIterations(static_cast<double>(count) / num_valid, ransac.confidence,
                                    ransac.max_iterations);
    }
  };
  evaluate(prior);
  evaluate(Rigid3d());

  const std::vector<int>& sampleable = usable.sampleable;
  const uint64_t num_sampleable = sampleable.size();
  if (num_sampleable < 3) return best;
  std::mt19937_64 rng(ransac.seed);
  // Modulo, not std::uniform_int_distribution: mt19937_64's output is fixed
  // by the standard but the distributions are not, and the bias of a 64-bit
  // modulo is negligible (< 1e-15 for any realistic n).
  std::array<int, 3> sample;
  Rigid3d hypothesis;
  while (*num_iterations < required) {
    ++*num_iterations;
    sample[0] = sampleable[rng() % num_sampleable];
    do {
      sample[1] = sampleable[rng() % num_sampleable];
    } while (sample[1] == sample[0]);
    do {
      sample[2] = sampleable[rng() % num_sampleable];
    } while (sample[2] == sample[0] || sample[2] == sample[1]);
    if (MinimalHypothesis(observations, sample, cam, &hypothesis)) {
      evaluate(hypothesis);
    }
  }
  return best;
}

// Refines *pose on RANSAC's inliers, re-selects the inliers with the final
// threshold and refines again when they changed. Fills *inliers (of the pose
// returned) and *information; an error message, or empty on success.
std::string RefineOnInliers(const std::vector<StereoObservation>& observations,
                            const std::vector<int>& valid, const Camera& cam,
                            const RansacOptions& ransac, const RefinementOptions& refinement,
                            int needed, Rigid3d* pose, std::vector<int>* inliers,
                            Matrix6d* information, int* num_iterations) {
  SelectInliers(observations, valid, cam, *pose, ransac.inlier_threshold_px, inliers);
  RefinementResult refined = Refine(observations, *inliers, cam, refinement, pose, num_iterations);
  if (!refined.ok) return std::move(refined.message);
  std::vector<int> reselected;
  SelectInliers(observations, valid, cam, *pose, refinement.final_inlier_threshold_px, &reselected);
  if (static_cast<int>(reselected.size()) < needed) {
    return absl::StrCat("only ", reselected.size(), " inliers after refinement, need ", needed);
  }
  // The first round already converged on this set; a second one would only
  // repeat it.
  if (reselected != *inliers) {
    refined = Refine(observations, reselected, cam, refinement, pose, num_iterations);
    if (!refined.ok) return std::move(refined.message);
    // Report the inliers of the pose actually returned.
    SelectInliers(observations, valid, cam, *pose, refinement.final_inlier_threshold_px, inliers);
  } else {
    *inliers = std::move(reselected);
  }
  if (static_cast<int>(inliers->size()) < needed) {
    return absl::StrCat("only ", inliers->size(), " inliers after the final refinement, need ",
                        needed);
  }
  *information = refined.information;
  return std::string();
}

}  // namespace

MotionEstimate EstimateMotion(const std::vector<StereoObservation>& observations,
                              const StereoRig& rig, const RansacOptions& ransac,
                              const RefinementOptions& refinement,
                              const Rigid3d& curr_from_ref_prior, int min_inliers) {
  MotionEstimate estimate;
  if (std::string error = ValidateInputs(rig, ransac, refinement); !error.empty()) {
    return Failure(std::move(estimate), curr_from_ref_prior, std::move(error));
  }
  // A stereo observation pins down a 3D point, and two 3D points leave the
  // rotation about the line through them free: three is the least that can
  // determine a motion at all.
  const int needed = std::max(min_inliers, 3);
  const Camera cam{rig.fx, rig.fy, rig.cx, rig.cy, rig.fx * rig.baseline_m};
  const UsableObservations usable = SelectUsable(observations);
  const int num_valid = static_cast<int>(usable.valid.size());
  if (num_valid < needed) {
    return Failure(std::move(estimate), curr_from_ref_prior,
                   absl::StrCat("only ", num_valid, " valid observations of ", observations.size(),
                                ", need ", needed));
  }
  const RansacBest best = Ransac(observations, usable, cam, ransac, curr_from_ref_prior,
                                 &estimate.num_ransac_iterations);
  if (best.count < needed) {
    return Failure(std::move(estimate), curr_from_ref_prior,
                   absl::StrCat("RANSAC found ", std::max(best.count, 0), " inliers of ", num_valid,
                                " valid observations (", usable.sampleable.size(),
                                " usable for sampling) after ", estimate.num_ransac_iterations,
                                " samples, need ", needed));
  }

  Rigid3d pose = best.pose;
  std::vector<int> inliers;
  Matrix6d information;
  if (std::string error =
          RefineOnInliers(observations, usable.valid, cam, ransac, refinement, needed, &pose,
                          &inliers, &information, &estimate.num_refinement_iterations);
      !error.empty()) {
    return Failure(std::move(estimate), curr_from_ref_prior, std::move(error));
  }
  double sum_squared = 0.0;
  Eigen::Vector4d residual;
  for (const int i : inliers) {
    StereoReprojectionResidual(observations[i], rig, pose, &residual, nullptr);
    sum_squared += residual.squaredNorm();
  }
  const double rmse = std::sqrt(sum_squared / (4.0 * inliers.size()));
  if (!pose.IsFinite() || !std::isfinite(rmse) || !information.allFinite()) {
    return Failure(std::move(estimate), curr_from_ref_prior, "non-finite result after refinement");
  }
  estimate.success = true;
  estimate.curr_from_ref = pose;
  estimate.inlier_indices = std::move(inliers);
  estimate.rmse_px = rmse;
  estimate.information = information;
  return estimate;
}

}  // namespace vo::internal
