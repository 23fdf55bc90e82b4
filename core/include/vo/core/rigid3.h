#ifndef VO_CORE_RIGID3_H_
#define VO_CORE_RIGID3_H_

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cmath>

namespace vo {

// A rigid transform read as `target_from_source`:
//   point_in_target = target_from_source * point_in_source
// so chains check themselves: world_from_cam1 = world_from_cam0 * cam0_from_cam1.
// The rotation is a unit quaternion; translation is in metres.
struct Rigid3d {
  Eigen::Quaterniond rotation = Eigen::Quaterniond::Identity();
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();

  Rigid3d() = default;
  Rigid3d(const Eigen::Quaterniond& r, const Eigen::Vector3d& t)
      : rotation(r.normalized()), translation(t) {}

  Eigen::Vector3d operator*(const Eigen::Vector3d& point) const {
    return rotation * point + translation;
  }
  Rigid3d operator*(const Rigid3d& b_from_c) const {
    return Rigid3d(rotation * b_from_c.rotation, rotation * b_from_c.translation + translation);
  }
  Rigid3d Inverse() const {
    const Eigen::Quaterniond inv = rotation.conjugate();
    return Rigid3d(inv, -(inv * translation));
  }

  // [R | t], the layout of one KITTI pose row.
  Eigen::Matrix<double, 3, 4> ToMatrix3x4() const {
    Eigen::Matrix<double, 3, 4> m;
    m.leftCols<3>() = rotation.toRotationMatrix();
    m.col(3) = translation;
    return m;
  }
  // Re-orthonormalises the rotation block, so printed (rounded) KITTI rows are
  // accepted as they are.
  static Rigid3d FromMatrix3x4(const Eigen::Matrix<double, 3, 4>& m) {
    Eigen::Quaterniond q(Eigen::Matrix3d(m.leftCols<3>()));
    return Rigid3d(q.normalized(), m.col(3));
  }

  bool IsFinite() const { return rotation.coeffs().allFinite() && translation.allFinite(); }

  // Rotation angle in radians, in [0, pi].
  double AngleRad() const {
    const double w = std::min(1.0, std::abs(rotation.normalized().w()));
    return 2.0 * std::acos(w);
  }
};

}  // namespace vo

#endif  // VO_CORE_RIGID3_H_
