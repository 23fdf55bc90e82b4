#include "motion_refinement.h"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"

namespace vo::internal {
namespace {

// Levenberg-Marquardt schedule. The start comes from RANSAC, close to the
// optimum, so the damping starts tiny (the first step is nearly Gauss-Newton)
// and only grows when a step fails to lower the cost.
constexpr double kInitialLambda = 1e-6;
constexpr double kMaxLambda = 1e8;
// Convergence. A step of 1e-6 (metres and radians together) moves no pixel
// by more than ~1e-3 px at KITTI focal lengths, and Gauss-Newton's next step
// would be far smaller still; a relative cost decrease below 1e-6 (Ceres's
// default function tolerance) means the remaining steps only polish digits
// that the pixel noise does not support. Each iteration is a pass over all
// inliers, the most expensive part of EstimateMotion.
constexpr double kMinStepSquaredNorm = 1e-12;
constexpr double kMinRelativeCostDecrease = 1e-6;
// Smallest accepted eigenvalue ratio of the Jacobi-scaled (unit diagonal)
// normal matrix. The scaling removes the metre-versus-radian units, so what
// is left measures how close two motion directions are to being
// indistinguishable. Measured on synthetic KITTI-rig scenes: ~0.2 for points
// over the whole image at 3..60 m, ~6e-3 at 50..80 m, ~5e-4 for a 20x20 px
// patch, ~3e-5 for a 3x3 px patch; exact degeneracy (all points on one spot
// or one 3D line) gives ~1e-15. 1e-6 refuses only the hopeless cases; finer
// judgements are the caller's, from MotionEstimate::information.
constexpr double kMinReciprocalCondition = 1e-6;

double HuberCost(double norm, double huber) {
  return norm <= huber ? 0.5 * norm * norm : huber * (norm - 0.5 * huber);
}

}  // namespace

// Exp(delta) * pose for delta = (v, w): translation first, then rotation. Uses
// the exact SE(3) exponential, so long damped steps in the refinement follow
// the screw motion rather than a first-order approximation of it.
Rigid3d ExpLeft(const Vector6d& delta, const Rigid3d& pose) {
  const Eigen::Vector3d v = delta.head<3>();
  const Eigen::Vector3d w = delta.tail<3>();
  const double theta2 = w.squaredNorm();
  const double theta = std::sqrt(theta2);
  Eigen::Matrix3d w_hat;
  w_hat << 0.0, -w.z(), w.y(), w.z(), 0.0, -w.x(), -w.y(), w.x(), 0.0;
  Eigen::Quaterniond dq;
  double a, b;  // V = I + a [w]x + b [w]x^2.
  if (theta < 1e-8) {
    // Taylor expansions; the quaternion is renormalised by Rigid3d.
    dq = Eigen::Quaterniond(1.0, 0.5 * w.x(), 0.5 * w.y(), 0.5 * w.z());
    a = 0.5;
    b = 1.0 / 6.0;
  } else {
    const double half_sin = std::sin(0.5 * theta) / theta;
    dq = Eigen::Quaterniond(std::cos(0.5 * theta), half_sin * w.x(), half_sin * w.y(),
                            half_sin * w.z());
    a = (1.0 - std::cos(theta)) / theta2;
    b = (theta - std::sin(theta)) / (theta2 * theta);
  }
  const Eigen::Vector3d v_left = v + a * (w_hat * v) + b * (w_hat * (w_hat * v));
  return Rigid3d(dq * pose.rotation, dq * pose.translation + v_left);
}

namespace {

// The sums Linearize accumulates: the upper triangles of H_tt (A01 is
// always 0) and H_rr, all of H_tr, the gradient and the cost.
struct NormalSums {
  double tt00 = 0.0, tt02 = 0.0, tt11 = 0.0, tt12 = 0.0, tt22 = 0.0;
  double tr[3][3] = {};
  double rr00 = 0.0, rr01 = 0.0, rr02 = 0.0, rr11 = 0.0, rr12 = 0.0, rr22 = 0.0;
  double gt[3] = {};
  double gr[3] = {};
  double cost = 0.0;

  // One observation of a point at p (current camera, in front of it).
  void Add(const StereoObservation& o, const Eigen::Vector3d& p, const Camera& cam, double huber,
           double huber2);
  // Into H (both triangles), g and the cost; false when anything is not finite.
  bool WriteTo(NormalEquations* ne) const;
};

inline void NormalSums::Add(const StereoObservation& o, const Eigen::Vector3d& p, const Camera& cam,
                            double huber, double huber2) {
  const double w = o.weight;
  const double x = p.x();
  const double y = p.y();
  const double z = p.z();
  const double inv_z = 1.0 / z;
  const double xn = x * inv_z;
  const double yn = y * inv_z;
  const double u_left = cam.fx * xn + cam.cx;
  const double v = cam.fy * yn + cam.cy;
  const double u_right = u_left - cam.fx_baseline * inv_z;
  const double r0 = u_left - o.left_px.x();
  const double r1 = v - o.left_px.y();
  const double r2 = u_right - o.right_px.x();
  const double r3 = v - o.right_px.y();
  const double s2 = r0 * r0 + r1 * r1 + r2 * r2 + r3 * r3;
  double ww = w;
  if (s2 <= huber2) {
    cost += w * 0.5 * s2;
  } else {
    const double s = std::sqrt(s2);
    ww = w * huber / s;
    cost += w * huber * (s - 0.5 * huber);
  }
  // Pixel gradients: uL (f, 0, c_left), vL = vR (0, g, d), uR (f, 0,
  // c_right).
  const double f = cam.fx * inv_z;
  const double g = cam.fy * inv_z;
  const double c_left = -cam.fx * xn * inv_z;
  const double c_right = -(u_right - cam.cx) * inv_z;
  const double d = -cam.fy * yn * inv_z;
  const double a00 = 2.0 * ww * f * f;
  const double a02 = ww * f * (c_left + c_right);
  const double a11 = 2.0 * ww * g * g;
  const double a12 = 2.0 * ww * g * d;
  const double a22 = ww * (c_left * c_left + c_right * c_right + 2.0 * d * d);
  const double r_v = r1 + r3;
  const double q0 = ww * f * (r0 + r2);
  const double q1 = ww * g * r_v;
  const double q2 = ww * (c_left * r0 + c_right * r2 + d * r_v);
  // C = A P; the columns of P are (0, -z, y), (z, 0, -x), (-y, x, 0).
  const double c00 = y * a02;
  const double c10 = -z * a11 + y * a12;
  const double c20 = -z * a12 + y * a22;
  const double c01 = z * a00 - x * a02;
  const double c11 = -x * a12;
  const double c21 = z * a02 - x * a22;
  const double c02 = -y * a00;
  const double c12 = x * a11;
  const double c22 = -y * a02 + x * a12;
  tt00 += a00;
  tt02 += a02;
  tt11 += a11;
  tt12 += a12;
  tt22 += a22;
  tr[0][0] += c00;
  tr[0][1] += c01;
  tr[0][2] += c02;
  tr[1][0] += c10;
  tr[1][1] += c11;
  tr[1][2] += c12;
  tr[2][0] += c20;
  tr[2][1] += c21;
  tr[2][2] += c22;
  // P^T C, upper triangle.
  rr00 += -z * c10 + y * c20;
  rr01 += -z * c11 + y * c21;
  rr02 += -z * c12 + y * c22;
  rr11 += z * c01 - x * c21;
  rr12 += z * c02 - x * c22;
  rr22 += -y * c02 + x * c12;
  gt[0] += q0;
  gt[1] += q1;
  gt[2] += q2;
  gr[0] += y * q2 - z * q1;
  gr[1] += z * q0 - x * q2;
  gr[2] += x * q1 - y * q0;
}

bool NormalSums::WriteTo(NormalEquations* ne) const {
  Matrix6d& h = ne->hessian;
  h.setZero();
  h(0, 0) = tt00;
  h(0, 2) = tt02;
  h(1, 1) = tt11;
  h(1, 2) = tt12;
  h(2, 2) = tt22;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) h(i, 3 + j) = tr[i][j];
  }
  h(3, 3) = rr00;
  h(3, 4) = rr01;
  h(3, 5) = rr02;
  h(4, 4) = rr11;
  h(4, 5) = rr12;
  h(5, 5) = rr22;
  h.triangularView<Eigen::StrictlyLower>() = h.transpose();
  ne->gradient << gt[0], gt[1], gt[2], gr[0], gr[1], gr[2];
  ne->cost = cost;
  return std::isfinite(cost) && h.allFinite() && ne->gradient.allFinite();
}

}  // namespace

// Builds the normal equations over observations[indices[0..n)] at `pose`
// (iteratively reweighted: each observation's weight times the Huber weight of
// its 4D residual norm, one weight per point because a mismatch corrupts the
// point as a whole). Returns false if anything is non-finite.
//
// This is the hot loop of the refinement, so it does not go through
// StereoReprojectionResidual's 4x6 Jacobian. Every row of that Jacobian is
// a^T [I, -[p]x] for a pixel gradient a = d pixel / d p, so per point
//   H += M^T A M,  g += M^T q,  M = [I, -[p]x],
// with the 3x3 A = sum_rows w a a^T and q = sum_rows w a r. Blockwise that is
// H_tt += A, H_tr += A P, H_rr += P^T A P, g_t += q, g_r += p x q, where
// P = [p]x^T. About half the flops of accumulating the 4x6 rows, and A is
// sparse: the v rows of both images are equal and the u rows have no y part.
bool Linearize(const std::vector<StereoObservation>& observations, const int* indices, int n,
               const Camera& cam, const Rigid3d& pose, double huber, NormalEquations* ne) {
  const PoseMatrix pm(pose);
  const double huber2 = huber * huber;
  const double behind_cost = HuberCost(2.0 * kBehindCameraResidualPx, huber);
  NormalSums sums;
  for (int k = 0; k < n; ++k) {
    const StereoObservation& o = observations[indices[k]];
    const Eigen::Vector3d p = pm.rotation * o.point_in_ref + pm.translation;
    if (!(p.z() > kMinDepthM)) {
      // A constant penalty with no gradient: a step that pushes an inlier
      // behind the camera is then never mistaken for a cost decrease.
      sums.cost += o.weight * behind_cost;
      continue;
    }
    sums.Add(o, p, cam, huber, huber2);
  }
  return sums.WriteTo(ne);
}

namespace {

// Eigenvalue ratio of H scaled to a unit diagonal; 0 when a direction has no
// information at all.
double ReciprocalCondition(const Matrix6d& hessian) {
  const Vector6d diagonal = hessian.diagonal();
  if (!(diagonal.minCoeff() > 0.0) || !hessian.allFinite()) return 0.0;
  const Vector6d scale = diagonal.cwiseSqrt().cwiseInverse();
  const Matrix6d scaled = scale.asDiagonal() * hessian * scale.asDiagonal();
  const Eigen::SelfAdjointEigenSolver<Matrix6d> eig(scaled, Eigen::EigenvaluesOnly);
  if (eig.info() != Eigen::Success) return 0.0;
  const Vector6d& values = eig.eigenvalues();  // Ascending.
  if (!(values(5) > 0.0)) return 0.0;
  return std::max(0.0, values(0)) / values(5);
}

}  // namespace

// Levenberg-Marquardt on the weighted Huber cost over observations[indices],
// starting at and updating *pose. Steps are left-multiplied SE(3) increments.
// Marquardt's diagonal scaling makes the damping independent of the
// metre/radian units.
RefinementResult Refine(const std::vector<StereoObservation>& observations,
                        const std::vector<int>& indices, const Camera& cam,
                        const RefinementOptions& options, Rigid3d* pose, int* num_iterations) {
  RefinementResult result;
  const int n = static_cast<int>(indices.size());
  NormalEquations current;
  if (!Linearize(observations, indices.data(), n, cam, *pose, options.huber_px, &current)) {
    result.message = "non-finite normal equations at the refinement start";
    return result;
  }
  double lambda = kInitialLambda;
  for (int iteration = 0; iteration < options.max_iterations; ++iteration) {
    ++*num_iterations;
    Matrix6d damped = current.hessian;
    damped.diagonal() *= 1.0 + lambda;
    const Vector6d delta = damped.ldlt().solve(-current.gradient);
    const Rigid3d candidate = ExpLeft(delta, *pose);
    NormalEquations next;
    const bool finite =
        delta.allFinite() && candidate.IsFinite() &&
        Linearize(observations, indices.data(), n, cam, candidate, options.huber_px, &next);
    if (!finite || !(next.cost <= current.cost)) {
      lambda *= 10.0;
      if (lambda > kMaxLambda) break;  // No descent left at this precision.
      continue;
    }
    const double decrease = current.cost - next.cost;
    *pose = candidate;
    current = next;
    lambda = std::max(lambda * 0.1, 1e-12);
    if (delta.squaredNorm() < kMinStepSquaredNorm ||
        decrease <= kMinRelativeCostDecrease * current.cost) {
      break;
    }
  }
  const double rcond = ReciprocalCondition(current.hessian);
  if (!(rcond >= kMinReciprocalCondition)) {
    result.message = absl::StrCat("degenerate geometry: normal equations over ", n,
                                  " inliers have reciprocal condition ", rcond,
                                  " (need >= ", kMinReciprocalCondition, ")");
    return result;
  }
  result.ok = true;
  result.information = current.hessian;
  return result;
}

}  // namespace vo::internal
