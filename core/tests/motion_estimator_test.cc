#include "motion_estimator.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "test_support.h"
#include "vo/core/options.h"
#include "vo/core/rigid3.h"
#include "vo/core/stereo_rig.h"

namespace vo::internal {
namespace {

using ::testing::HasSubstr;
using ::testing::IsEmpty;
using ::testing::Not;
using ::vo::testing::Rigid3dNear;
using ::vo::testing::RotationErrorDeg;
using ::vo::testing::TranslationError;

constexpr double kDegToRad = M_PI / 180.0;

StereoRig KittiRig() {
  StereoRig rig;
  rig.fx = 718.856;
  rig.fy = 718.856;
  rig.cx = 607.1928;
  rig.cy = 185.2157;
  rig.baseline_m = 0.537;
  rig.image_size = cv::Size(1241, 376);
  return rig;
}

// curr_from_ref for a camera that moved by `ref_from_curr`: forward (z) with a
// yaw (about y, the KITTI down axis) and a pitch (about x).
Rigid3d MotionCurrFromRef(double forward_m, double yaw_deg, double pitch_deg) {
  const Eigen::Quaterniond rotation =
      Eigen::Quaterniond(Eigen::AngleAxisd(yaw_deg * kDegToRad, Eigen::Vector3d::UnitY())) *
      Eigen::Quaterniond(Eigen::AngleAxisd(pitch_deg * kDegToRad, Eigen::Vector3d::UnitX()));
  const Rigid3d ref_from_curr(rotation,
                              Eigen::Vector3d(0.03 * forward_m, -0.01 * forward_m, forward_m));
  return ref_from_curr.Inverse();
}

struct SceneOptions {
  int num_points = 500;
  double noise_px = 0.3;
  // Every observation with (index % 10) < 10 * outlier_fraction is a gross
  // outlier, so the fraction is exact and spread over the list.
  double outlier_fraction = 0.3;
  double min_depth_m = 3.0;
  double max_depth_m = 60.0;
  uint64_t seed = 7;
};

struct Scene {
  std::vector<StereoObservation> observations;
  std::vector<bool> is_inlier;
};

bool InImage(const StereoRig& rig, double u, double v) {
  return u >= 0.0 && v >= 0.0 && u < rig.image_size.width && v < rig.image_size.height;
}

// Points drawn in the current left image with a depth in [min, max], kept
// when they are visible in both images of both frames. Inliers get Gaussian
// pixel noise; outliers get a random left pixel and a right pixel on the same
// row at a random disparity, the way a wrong temporal match looks after a
// correct stereo match.
Scene MakeScene(const StereoRig& rig, const Rigid3d& curr_from_ref, const SceneOptions& options) {
  std::mt19937_64 rng(options.seed);
  std::uniform_real_distribution<double> u_dist(0.0, rig.image_size.width);
  std::uniform_real_distribution<double> v_dist(0.0, rig.image_size.height);
  std::uniform_real_distribution<double> z_dist(options.min_depth_m, options.max_depth_m);
  std::uniform_real_distribution<double> disparity_dist(0.5, 100.0);
  std::normal_distribution<double> noise(0.0, 1.0);
  const Rigid3d ref_from_curr = curr_from_ref.Inverse();
  const double fxb = rig.fx * rig.baseline_m;
  Scene scene;
  while (static_cast<int>(scene.observations.size()) < options.num_points) {
    const double u = u_dist(rng);
    const double v = v_dist(rng);
    const double z = z_dist(rng);
    const Eigen::Vector3d point_in_curr((u - rig.cx) / rig.fx * z, (v - rig.cy) / rig.fy * z, z);
    const Eigen::Vector3d point_in_ref = ref_from_curr * point_in_curr;
    const double z_ref = point_in_ref.z();
    if (z_ref < 1.0 || !InImage(rig, u - fxb / z, v)) continue;
    const double u_ref = rig.fx * point_in_ref.x() / z_ref + rig.cx;
    const double v_ref = rig.fy * point_in_ref.y() / z_ref + rig.cy;
    if (!InImage(rig, u_ref, v_ref) || !InImage(rig, u_ref - fxb / z_ref, v_ref)) {
      continue;
    }
    const int index = static_cast<int>(scene.observations.size());
    const bool outlier = (index % 10) < std::lround(10 * options.outlier_fraction);
    StereoObservation obs;
    obs.point_in_ref = point_in_ref;
    if (outlier) {
      obs.left_px = Eigen::Vector2d(u_dist(rng), v_dist(rng));
      obs.right_px = obs.left_px - Eigen::Vector2d(disparity_dist(rng), 0.0);
    } else {
      obs.left_px = Eigen::Vector2d(u, v);
      obs.right_px = Eigen::Vector2d(u - fxb / z, v);
    }
    obs.left_px += options.noise_px * Eigen::Vector2d(noise(rng), noise(rng));
    obs.right_px += options.noise_px * Eigen::Vector2d(noise(rng), noise(rng));
    scene.observations.push_back(obs);
    scene.is_inlier.push_back(!outlier);
  }
  return scene;
}

bool IsAllFinite(const MotionEstimate& e) {
  return e.curr_from_ref.IsFinite() && std::isfinite(e.rmse_px) && e.information.allFinite();
}

// Perturbs curr_from_ref by Exp(delta) on the left, delta = (v, w), built from
// Eigen's angle-axis rather than the estimator's own exponential. It agrees
// with the SE(3) exponential to first order, which is all a derivative at
// delta = 0 sees.
Rigid3d PerturbLeft(const Rigid3d& pose, const Eigen::Matrix<double, 6, 1>& d) {
  const Eigen::Vector3d w = d.tail<3>();
  Eigen::Quaterniond dq = Eigen::Quaterniond::Identity();
  if (w.norm() > 0.0) dq = Eigen::AngleAxisd(w.norm(), w.normalized());
  return Rigid3d(dq * pose.rotation, dq * pose.translation + d.head<3>());
}

TEST(StereoReprojectionResidual, MatchesProjectionFormula) {
  const StereoRig rig = KittiRig();
  const Rigid3d pose = MotionCurrFromRef(1.0, 2.0, 0.5);
  StereoObservation obs;
  obs.point_in_ref = Eigen::Vector3d(2.0, -1.0, 15.0);
  obs.left_px = Eigen::Vector2d(700.0, 150.0);
  obs.right_px = Eigen::Vector2d(680.0, 151.0);
  Eigen::Vector4d residual;
  StereoReprojectionResidual(obs, rig, pose, &residual, nullptr);
  const Eigen::Vector3d p = pose * obs.point_in_ref;
  EXPECT_NEAR(residual(0), rig.fx * p.x() / p.z() + rig.cx - 700.0, 1e-9);
  EXPECT_NEAR(residual(1), rig.fy * p.y() / p.z() + rig.cy - 150.0, 1e-9);
  EXPECT_NEAR(residual(2), rig.fx * (p.x() - rig.baseline_m) / p.z() + rig.cx - 680.0, 1e-9);
  EXPECT_NEAR(residual(3), rig.fy * p.y() / p.z() + rig.cy - 151.0, 1e-9);
}

TEST(StereoReprojectionResidual, AnalyticJacobianMatchesCentralDifferences) {
  const StereoRig rig = KittiRig();
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  constexpr double kStep = 1e-5;
  for (int trial = 0; trial < 50; ++trial) {
    const Rigid3d pose = MotionCurrFromRef(2.0 * unit(rng), 10.0 * unit(rng), 3.0 * unit(rng));
    StereoObservation obs;
    obs.point_in_ref = Eigen::Vector3d(8.0 * unit(rng), 2.0 * unit(rng), 20.0 + 17.0 * unit(rng));
    obs.left_px = Eigen::Vector2d(600.0 + 300.0 * unit(rng), 180.0);
    obs.right_px = obs.left_px - Eigen::Vector2d(20.0, 0.0);
    Eigen::Vector4d residual;
    Eigen::Matrix<double, 4, 6> analytic;
    StereoReprojectionResidual(obs, rig, pose, &residual, &analytic);
    Eigen::Matrix<double, 4, 6> numeric;
    for (int k = 0; k < 6; ++k) {
      Eigen::Matrix<double, 6, 1> delta = Eigen::Matrix<double, 6, 1>::Zero();
      delta(k) = kStep;
      Eigen::Vector4d plus, minus;
      StereoReprojectionResidual(obs, rig, PerturbLeft(pose, delta), &plus, nullptr);
      StereoReprojectionResidual(obs, rig, PerturbLeft(pose, -delta), &minus, nullptr);
      numeric.col(k) = (plus - minus) / (2.0 * kStep);
    }
    for (int r = 0; r < 4; ++r) {
      for (int c = 0; c < 6; ++c) {
        EXPECT_NEAR(analytic(r, c), numeric(r, c), 1e-6 * std::max(1.0, std::abs(numeric(r, c))))
            << "trial " << trial << " row " << r << " col " << c;
      }
    }
  }
}

TEST(StereoReprojectionResidual, PointBehindCameraIsFiniteAndLarge) {
  const StereoRig rig = KittiRig();
  StereoObservation obs;
  obs.point_in_ref = Eigen::Vector3d(0.0, 0.0, -5.0);
  Eigen::Vector4d residual;
  Eigen::Matrix<double, 4, 6> jacobian;
  StereoReprojectionResidual(obs, rig, Rigid3d(), &residual, &jacobian);
  EXPECT_TRUE(residual.allFinite());
  EXPECT_GE(residual.cwiseAbs().minCoeff(), 100.0);
  EXPECT_TRUE(jacobian.isZero());
}

TEST(EstimateMotion, RecoversMotionWithNoiseAndOutliers) {
  const StereoRig rig = KittiRig();
  const Rigid3d truth = MotionCurrFromRef(1.0, 2.0, 0.5);
  const Scene scene = MakeScene(rig, truth, SceneOptions());
  const MotionEstimate e = EstimateMotion(scene.observations, rig, RansacOptions(),
                                          RefinementOptions(), Rigid3d(), /*min_inliers=*/12);
  ASSERT_TRUE(e.success) << e.message;
  EXPECT_THAT(e.message, IsEmpty());
  EXPECT_THAT(e.curr_from_ref, Rigid3dNear(truth, 0.05, 0.01));
  int true_positives = 0;
  for (const int i : e.inlier_indices) true_positives += scene.is_inlier[i];
  const int num_true_inliers =
      static_cast<int>(std::count(scene.is_inlier.begin(), scene.is_inlier.end(), true));
  const double precision = static_cast<double>(true_positives) / e.inlier_indices.size();
  const double recall = static_cast<double>(true_positives) / num_true_inliers;
  EXPECT_GT(precision, 0.95);
  EXPECT_GT(recall, 0.9);
  // 0.3 px noise per coordinate: the RMSE over the inliers is about that.
  EXPECT_GT(e.rmse_px, 0.2);
  EXPECT_LT(e.rmse_px, 0.4);
  EXPECT_GT(e.num_ransac_iterations, 0);
  EXPECT_LE(e.num_ransac_iterations, RansacOptions().max_iterations);
  EXPECT_TRUE(IsAllFinite(e));
  // The information matrix is symmetric positive definite.
  EXPECT_TRUE(e.information.isApprox(e.information.transpose()));
  using Matrix6d = Eigen::Matrix<double, 6, 6>;
  const Eigen::SelfAdjointEigenSolver<Matrix6d> eig(e.information);
  EXPECT_GT(eig.eigenvalues().minCoeff(), 0.0);
}

TEST(EstimateMotion, RecoversExactDataExactly) {
  const StereoRig rig = KittiRig();
  const Rigid3d truth = MotionCurrFromRef(1.0, 2.0, 0.5);
  SceneOptions options;
  options.noise_px = 0.0;
  options.outlier_fraction = 0.0;
  const Scene scene = MakeScene(rig, truth, options);
  const MotionEstimate e =
      EstimateMotion(scene.observations, rig, RansacOptions(), RefinementOptions(), Rigid3d(), 12);
  ASSERT_TRUE(e.success) << e.message;
  EXPECT_LT(RotationErrorDeg(e.curr_from_ref, truth), 1e-6);
  EXPECT_LT(TranslationError(e.curr_from_ref, truth), 1e-6);
  EXPECT_EQ(e.inlier_indices.size(), scene.observations.size());
  EXPECT_LT(e.rmse_px, 1e-6);
}

TEST(EstimateMotion, RecoversExactDataExactlyDespiteOutliers) {
  const StereoRig rig = KittiRig();
  const Rigid3d truth = MotionCurrFromRef(1.0, 2.0, 0.5);
  SceneOptions options;
  options.noise_px = 0.0;
  const Scene scene = MakeScene(rig, truth, options);
  const MotionEstimate e =
      EstimateMotion(scene.observations, rig, RansacOptions(), RefinementOptions(), truth, 12);
  ASSERT_TRUE(e.success) << e.message;
  EXPECT_LT(RotationErrorDeg(e.curr_from_ref, truth), 1e-6);
  EXPECT_LT(TranslationError(e.curr_from_ref, truth), 1e-6);
}

TEST(EstimateMotion, ConvergesFromIdentityPriorForLargeMotion) {
  const StereoRig rig = KittiRig();
  const Rigid3d truth = MotionCurrFromRef(1.5, 5.0, 1.0);
  ASSERT_NEAR(truth.AngleRad() / kDegToRad, 5.1, 0.1);
  const Scene scene = MakeScene(rig, truth, SceneOptions());
  const MotionEstimate e =
      EstimateMotion(scene.observations, rig, RansacOptions(), RefinementOptions(), Rigid3d(), 12);
  ASSERT_TRUE(e.success) << e.message;
  EXPECT_THAT(e.curr_from_ref, Rigid3dNear(truth, 0.05, 0.01));
}

TEST(EstimateMotion, IgnoresAWildlyWrongPrior) {
  const StereoRig rig = KittiRig();
  const Rigid3d truth = MotionCurrFromRef(1.0, 2.0, 0.5);
  const Scene scene = MakeScene(rig, truth, SceneOptions());
  const Rigid3d prior = MotionCurrFromRef(-3.0, -20.0, 5.0);
  const MotionEstimate e =
      EstimateMotion(scene.observations, rig, RansacOptions(), RefinementOptions(), prior, 12);
  ASSERT_TRUE(e.success) << e.message;
  EXPECT_THAT(e.curr_from_ref, Rigid3dNear(truth, 0.05, 0.01));
}

TEST(EstimateMotion, FailsWithTooFewObservations) {
  const StereoRig rig = KittiRig();
  const Rigid3d truth = MotionCurrFromRef(1.0, 2.0, 0.5);
  SceneOptions options;
  options.num_points = 2;
  options.outlier_fraction = 0.0;
  const Scene two = MakeScene(rig, truth, options);
  const MotionEstimate e =
      EstimateMotion(two.observations, rig, RansacOptions(), RefinementOptions(), truth, 0);
  EXPECT_FALSE(e.success);
  EXPECT_THAT(e.message, HasSubstr("valid observations"));
  EXPECT_TRUE(IsAllFinite(e));
  EXPECT_THAT(e.inlier_indices, IsEmpty());

  options.num_points = 10;
  const Scene ten = MakeScene(rig, truth, options);
  const MotionEstimate e10 =
      EstimateMotion(ten.observations, rig, RansacOptions(), RefinementOptions(), truth, 12);
  EXPECT_FALSE(e10.success);
  EXPECT_THAT(e10.message, HasSubstr("need 12"));

  const MotionEstimate none =
      EstimateMotion({}, rig, RansacOptions(), RefinementOptions(), truth, 12);
  EXPECT_FALSE(none.success);
  EXPECT_THAT(none.message, Not(IsEmpty()));
  EXPECT_TRUE(IsAllFinite(none));
}

TEST(EstimateMotion, FailsWhenAllObservationsAreOutliers) {
  const StereoRig rig = KittiRig();
  const Rigid3d truth = MotionCurrFromRef(1.0, 2.0, 0.5);
  SceneOptions options;
  options.outlier_fraction = 1.0;
  const Scene scene = MakeScene(rig, truth, options);
  const MotionEstimate e =
      EstimateMotion(scene.observations, rig, RansacOptions(), RefinementOptions(), truth, 12);
  EXPECT_FALSE(e.success);
  EXPECT_THAT(e.message, HasSubstr("RANSAC found"));
  EXPECT_EQ(e.num_ransac_iterations, RansacOptions().max_iterations);
  EXPECT_TRUE(IsAllFinite(e));
  EXPECT_THAT(e.curr_from_ref, Rigid3dNear(truth, 1e-6, 1e-9));  // The prior.
}

TEST(EstimateMotion, FailsWhenAllPointsAreOnOneSpot) {
  const StereoRig rig = KittiRig();
  const Rigid3d truth = MotionCurrFromRef(1.0, 2.0, 0.5);
  SceneOptions options;
  options.num_points = 1;
  options.noise_px = 0.0;
  options.outlier_fraction = 0.0;
  const Scene one = MakeScene(rig, truth, options);
  const std::vector<StereoObservation> same(100, one.observations[0]);
  // With the true motion as prior every observation is an inlier, so only the
  // conditioning check can refuse; with identity, nothing can be sampled.
  for (const Rigid3d& prior : {truth, Rigid3d()}) {
    const MotionEstimate e =
        EstimateMotion(same, rig, RansacOptions(), RefinementOptions(), prior, 12);
    EXPECT_FALSE(e.success);
    EXPECT_THAT(e.message, Not(IsEmpty()));
    EXPECT_TRUE(IsAllFinite(e));
  }
  const MotionEstimate e =
      EstimateMotion(same, rig, RansacOptions(), RefinementOptions(), truth, 12);
  EXPECT_THAT(e.message, HasSubstr("degenerate"));
}

TEST(EstimateMotion, FailsWhenAllPointsAreOnOneLine) {
  // Rotating about a 3D line that holds every point changes no observation.
  const StereoRig rig = KittiRig();
  const Rigid3d truth = MotionCurrFromRef(1.0, 2.0, 0.5);
  const Eigen::Vector3d start(-4.0, 1.0, 8.0);
  const Eigen::Vector3d direction = Eigen::Vector3d(1.0, -0.1, 0.6).normalized();
  std::vector<StereoObservation> line;
  for (int i = 0; i < 100; ++i) {
    StereoObservation obs;
    obs.point_in_ref = start + 0.08 * i * direction;
    const Eigen::Vector3d p = truth * obs.point_in_ref;
    obs.left_px = Eigen::Vector2d(rig.fx * p.x() / p.z() + rig.cx, rig.fy * p.y() / p.z() + rig.cy);
    obs.right_px = obs.left_px - Eigen::Vector2d(rig.fx * rig.baseline_m / p.z(), 0.0);
    line.push_back(obs);
  }
  const MotionEstimate e =
      EstimateMotion(line, rig, RansacOptions(), RefinementOptions(), truth, 12);
  EXPECT_FALSE(e.success);
  EXPECT_THAT(e.message, HasSubstr("degenerate"));
  EXPECT_TRUE(IsAllFinite(e));
}

TEST(EstimateMotion, FailsOnInvalidRig) {
  StereoRig rig = KittiRig();
  rig.baseline_m = 0.0;
  const Scene scene = MakeScene(KittiRig(), Rigid3d(), SceneOptions());
  const MotionEstimate e =
      EstimateMotion(scene.observations, rig, RansacOptions(), RefinementOptions(), Rigid3d(), 12);
  EXPECT_FALSE(e.success);
  EXPECT_THAT(e.message, HasSubstr("baseline_m=0"));
}

TEST(EstimateMotion, IgnoresNonFiniteAndUnweightedObservations) {
  const StereoRig rig = KittiRig();
  const Rigid3d truth = MotionCurrFromRef(1.0, 2.0, 0.5);
  Scene scene = MakeScene(rig, truth, SceneOptions());
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  scene.observations[1].point_in_ref.x() = nan;
  scene.observations[4].left_px.y() = inf;
  scene.observations[5].right_px.x() = nan;
  scene.observations[6].weight = nan;
  scene.observations[7].weight = 0.0;
  const MotionEstimate e =
      EstimateMotion(scene.observations, rig, RansacOptions(), RefinementOptions(), Rigid3d(), 12);
  ASSERT_TRUE(e.success) << e.message;
  EXPECT_TRUE(IsAllFinite(e));
  EXPECT_THAT(e.curr_from_ref, Rigid3dNear(truth, 0.05, 0.01));
  for (const int bad : {1, 4, 5, 6, 7}) {
    EXPECT_THAT(e.inlier_indices, Not(::testing::Contains(bad)));
  }
}

TEST(EstimateMotion, IsBitIdenticalOnRepeatedCalls) {
  const StereoRig rig = KittiRig();
  const Rigid3d truth = MotionCurrFromRef(1.0, 2.0, 0.5);
  const Scene scene = MakeScene(rig, truth, SceneOptions());
  const MotionEstimate a =
      EstimateMotion(scene.observations, rig, RansacOptions(), RefinementOptions(), Rigid3d(), 12);
  const MotionEstimate b =
      EstimateMotion(scene.observations, rig, RansacOptions(), RefinementOptions(), Rigid3d(), 12);
  ASSERT_TRUE(a.success);
  EXPECT_EQ(a.success, b.success);
  EXPECT_EQ(std::memcmp(a.curr_from_ref.rotation.coeffs().data(),
                        b.curr_from_ref.rotation.coeffs().data(), 4 * sizeof(double)),
            0);
  EXPECT_EQ(std::memcmp(a.curr_from_ref.translation.data(), b.curr_from_ref.translation.data(),
                        3 * sizeof(double)),
            0);
  EXPECT_EQ(std::memcmp(a.information.data(), b.information.data(), 36 * sizeof(double)), 0);
  EXPECT_EQ(std::memcmp(&a.rmse_px, &b.rmse_px, sizeof(double)), 0);
  EXPECT_EQ(a.inlier_indices, b.inlier_indices);
  EXPECT_EQ(a.num_ransac_iterations, b.num_ransac_iterations);
  EXPECT_EQ(a.num_refinement_iterations, b.num_refinement_iterations);

  // A different seed samples differently but agrees on the motion.
  RansacOptions other_seed;
  other_seed.seed = 1234;
  const MotionEstimate c =
      EstimateMotion(scene.observations, rig, other_seed, RefinementOptions(), Rigid3d(), 12);
  ASSERT_TRUE(c.success);
  EXPECT_THAT(c.curr_from_ref, Rigid3dNear(a.curr_from_ref, 1e-3, 1e-4));
}

}  // namespace
}  // namespace vo::internal
