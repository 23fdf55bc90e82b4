#include "warped_tracker.h"

#include <gtest/gtest.h>

#include <cmath>
#include <iostream>
#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>
#include <vector>

namespace vo::internal {
namespace {

// Blurred noise: texture at every scale a 13 px window sees, fixed seed.
cv::Mat Texture() {
  cv::Mat noise(240, 320, CV_8U);
  cv::RNG rng(20261222);
  rng.fill(noise, cv::RNG::UNIFORM, 0, 256);
  cv::Mat texture;
  cv::GaussianBlur(noise, texture, cv::Size(0, 0), 1.5);
  cv::normalize(texture, texture, 0, 255, cv::NORM_MINMAX);
  return texture;
}

// `ref` grown by `scale` about `centre` and moved by `shift`: what a near
// surface does when the camera drives towards it.
struct Zoom {
  double scale;
  cv::Point2d centre, shift;
  cv::Point2f operator()(cv::Point2f p) const {
    return cv::Point2f(static_cast<float>(scale * (p.x - centre.x) + centre.x + shift.x),
                       static_cast<float>(scale * (p.y - centre.y) + centre.y + shift.y));
  }
  cv::Mat Apply(const cv::Mat& ref) const {
    const cv::Matx23d m(scale, 0, centre.x * (1 - scale) + shift.x, 0, scale,
                        centre.y * (1 - scale) + shift.y);
    cv::Mat out;
    cv::warpAffine(ref, out, m, ref.size(), cv::INTER_LINEAR, cv::BORDER_REFLECT);
    return out;
  }
};

constexpr int kRadius = 6;  // the engine's 13 px window

TEST(TrackWarpedPatch, FollowsAPatchThatGrowsByAQuarter) {
  const cv::Mat ref = Texture();
  const Zoom zoom{1.25, {160, 120}, {3.2, -1.7}};
  const cv::Mat cur = zoom.Apply(ref);
  const Eigen::Matrix2d warp = 1.25 * Eigen::Matrix2d::Identity();
  double worst = 0.0, worst_klt = 0.0;
  for (const cv::Point2f q :
       {cv::Point2f(190, 100), cv::Point2f(120, 150), cv::Point2f(210, 160)}) {
    const cv::Point2f truth = zoom(q);
    cv::Point2f p = truth + cv::Point2f(1.5f, -1.0f);  // a prediction a little off
    ASSERT_TRUE(TrackWarpedPatch(ref, cur, q, warp, kRadius, 6.f, &p));
    worst = std::max(worst, static_cast<double>(cv::norm(p - truth)));

    // Why it exists: translational KLT from the same start, same window.
    std::vector<cv::Point2f> from = {q}, to = {truth + cv::Point2f(1.5f, -1.0f)};
    std::vector<uint8_t> status;
    std::vector<float> err;
    cv::calcOpticalFlowPyrLK(
        ref, cur, from, to, status, err, cv::Size(13, 13), 0,
        cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 30, 0.01),
        cv::OPTFLOW_USE_INITIAL_FLOW);
    worst_klt =
        std::max(worst_klt, status[0] ? static_cast<double>(cv::norm(to[0] - truth)) : 99.0);
  }
  EXPECT_LT(worst, 0.05);
  EXPECT_GT(worst_klt, 0.2);
  std::cerr << "[ measured ] warped " << worst << " px, KLT " << worst_klt << " px\n";
}

TEST(TrackWarpedPatch, WithoutDeformationItIsPlainSubpixelTracking) {
  const cv::Mat ref = Texture();
  const Zoom shift{1.0, {0, 0}, {2.35, 1.6}};
  const cv::Mat cur = shift.Apply(ref);
  const cv::Point2f q(150, 110);
  cv::Point2f p = q;  // no prediction: start where the point was
  ASSERT_TRUE(TrackWarpedPatch(ref, cur, q, Eigen::Matrix2d::Identity(), kRadius, 6.f, &p));
  EXPECT_LT(cv::norm(p - shift(q)), 0.05);
}

TEST(TrackWarpedPatch, RefusesWhatItCannotTrack) {
  const cv::Mat ref = Texture();
  const cv::Mat flat(ref.size(), CV_8U, cv::Scalar(90));
  const Eigen::Matrix2d identity = Eigen::Matrix2d::Identity();
  const cv::Point2f q(150, 110);
  cv::Point2f p = q;
  // No texture in the reference patch.
  EXPECT_FALSE(TrackWarpedPatch(flat, ref, q, identity, kRadius, 6.f, &p));
  // A singular or non-finite warp.
  EXPECT_FALSE(TrackWarpedPatch(ref, ref, q, Eigen::Matrix2d::Zero(), kRadius, 6.f, &p));
  Eigen::Matrix2d nan_warp = identity;
  nan_warp(0, 1) = std::nan("");
  EXPECT_FALSE(TrackWarpedPatch(ref, ref, q, nan_warp, kRadius, 6.f, &p));
  // The start at the border, or the template reaching outside the reference.
  p = cv::Point2f(2, 2);
  EXPECT_FALSE(TrackWarpedPatch(ref, ref, q, identity, kRadius, 6.f, &p));
  EXPECT_FALSE(TrackWarpedPatch(ref, ref, cv::Point2f(3, 100), identity, kRadius, 6.f, &p));
  // The patch is 3 px from the start, but only 2 px of travel are allowed.
  const Zoom shift{1.0, {0, 0}, {3.0, 0.0}};
  p = q;
  EXPECT_FALSE(TrackWarpedPatch(ref, shift.Apply(ref), q, identity, kRadius, 2.f, &p));
  EXPECT_EQ(p, q);  // a refusal leaves the point as it was
}

}  // namespace
}  // namespace vo::internal
