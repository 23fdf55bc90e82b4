#include "image_shift.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <opencv2/core/eigen.hpp>
#include <opencv2/imgproc.hpp>

#include "test_support.h"

namespace vo::internal {
namespace {

constexpr double kFx = 718.856, kFy = 718.856, kCx = 607.19, kCy = 185.22;
constexpr int kWidth = 1241, kHeight = 376;

cv::Mat Texture(int width, int height, uint32_t seed) {
  return testing::NoiseTexture(width, height, seed, {64, 16, 4});
}

// What a camera rotated by `curr_from_ref` sees of a scene far away, drawn
// from a wider image so the borders hold real texture.
cv::Mat Rotated(const cv::Mat& wide, const Eigen::Matrix3d& curr_from_ref, int pad) {
  Eigen::Matrix3d k;
  k << kFx, 0, kCx + pad, 0, kFy, kCy + pad, 0, 0, 1;
  Eigen::Matrix3d k_out;
  k_out << kFx, 0, kCx, 0, kFy, kCy, 0, 0, 1;
  // x_curr = K_out R K^-1 x_wide.
  const Eigen::Matrix3d h = k_out * curr_from_ref * k.inverse();
  cv::Mat hcv;
  cv::eigen2cv(h, hcv);
  cv::Mat out;
  cv::warpPerspective(wide, out, hcv, cv::Size(kWidth, kHeight), cv::INTER_LINEAR);
  return out;
}

TEST(ImageShiftCandidates, FindsAKnownShiftFirst) {
  const cv::Mat wide = Texture(kWidth + 200, kHeight + 200, 3);
  const cv::Mat from = wide(cv::Rect(100, 100, kWidth, kHeight)).clone();
  // `to`(x) = `from`(x - s) with s = (+48, -20).
  const cv::Mat to = wide(cv::Rect(100 - 48, 100 + 20, kWidth, kHeight)).clone();
  const auto shifts = ImageShiftCandidates(from, to, 3);
  ASSERT_GE(shifts.size(), 1u);
  EXPECT_NEAR(shifts[0].x, 48.0, 2.0);
  EXPECT_NEAR(shifts[0].y, -20.0, 2.0);
}

TEST(ImageShiftCandidates, RefusesMismatchedOrEmptyImages) {
  const cv::Mat a = Texture(200, 100, 1);
  EXPECT_TRUE(ImageShiftCandidates(a, Texture(100, 100, 1), 3).empty());
  EXPECT_TRUE(ImageShiftCandidates(cv::Mat(), cv::Mat(), 3).empty());
  EXPECT_TRUE(ImageShiftCandidates(a, a, 0).empty());
}

TEST(RotationCandidates, RecoversSharpYawsAndASmallPitch) {
  constexpr int kPad = 700;
  const cv::Mat wide = Texture(kWidth + 2 * kPad, kHeight + 2 * kPad, 5);
  const cv::Mat from = Rotated(wide, Eigen::Matrix3d::Identity(), kPad);
  for (double yaw_deg : {-20.0, -12.0, 8.0, 21.0}) {
    const double pitch_deg = 1.5;
    const Eigen::Matrix3d r = (Eigen::AngleAxisd(yaw_deg * M_PI / 180, Eigen::Vector3d::UnitY()) *
                               Eigen::AngleAxisd(pitch_deg * M_PI / 180, Eigen::Vector3d::UnitX()))
                                  .toRotationMatrix();
    const cv::Mat to = Rotated(wide, r, kPad);
    const auto rotations = RotationCandidates(from, to, kFx, kFy, kCx, kCy, 3);
    ASSERT_GE(rotations.size(), 1u);
    EXPECT_NEAR(rotations[0].yaw_rad * 180 / M_PI, yaw_deg, 0.5) << "yaw " << yaw_deg;
    EXPECT_NEAR(rotations[0].pitch_rad * 180 / M_PI, pitch_deg, 0.5) << "yaw " << yaw_deg;
  }
}

}  // namespace
}  // namespace vo::internal
