// The estimator's least-squares core: the normal equations of the robust
// stereo reprojection error and the Levenberg-Marquardt refinement over them
// (motion_estimator.cc runs RANSAC and calls these).
#ifndef VO_CORE_SRC_MOTION_REFINEMENT_H_
#define VO_CORE_SRC_MOTION_REFINEMENT_H_

#include <Eigen/Core>
#include <string>
#include <vector>

#include "motion_estimator.h"
#include "vo/core/options.h"
#include "vo/core/rigid3.h"

namespace vo::internal {

using Vector6d = Eigen::Matrix<double, 6, 1>;
using Matrix6d = Eigen::Matrix<double, 6, 6>;

struct Camera {
  double fx, fy, cx, cy, fx_baseline;
};

// The estimator's view of a pose: the rotation as a matrix, because every
// scoring pass applies it to hundreds of points.
struct PoseMatrix {
  explicit PoseMatrix(const Rigid3d& pose)
      : rotation(pose.rotation.toRotationMatrix()), translation(pose.translation) {}
  Eigen::Matrix3d rotation;
  Eigen::Vector3d translation;
};

// Exp(delta) * pose for delta = (v, w): translation first, then rotation.
Rigid3d ExpLeft(const Vector6d& delta, const Rigid3d& pose);

// Gauss-Newton normal equations H delta = -g of the weighted Huber cost.
struct NormalEquations {
  Matrix6d hessian;
  Vector6d gradient;
  double cost = 0.0;
};

// Builds the normal equations over observations[indices[0..n)] at `pose`
// (iteratively reweighted: each observation's weight times the Huber weight of
// its 4D residual norm). Returns false if anything is non-finite.
bool Linearize(const std::vector<StereoObservation>& observations, const int* indices, int n,
               const Camera& cam, const Rigid3d& pose, double huber, NormalEquations* ne);

struct RefinementResult {
  bool ok = false;
  std::string message;
  Matrix6d information = Matrix6d::Zero();
};

// Levenberg-Marquardt on the weighted Huber cost over observations[indices],
// starting at and updating *pose (motion_refinement.cc says how).
RefinementResult Refine(const std::vector<StereoObservation>& observations,
                        const std::vector<int>& indices, const Camera& cam,
                        const RefinementOptions& options, Rigid3d* pose, int* num_iterations);

}  // namespace vo::internal

#endif  // VO_CORE_SRC_MOTION_REFINEMENT_H_
