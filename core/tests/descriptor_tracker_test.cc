#include "descriptor_tracker.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <limits>
#include <utility>
#include <vector>

namespace vo::internal {
namespace {

using ::testing::ElementsAre;
using ::testing::IsEmpty;
using ::testing::Pair;

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

// A 256-bit ORB-like descriptor: `base` with its first `flipped` bits inverted.
cv::Mat Descriptor(const cv::Mat& base, int flipped) {
  cv::Mat d = base.clone();
  for (int bit = 0; bit < flipped; ++bit) d.at<uint8_t>(0, bit / 8) ^= 1 << (bit % 8);
  return d;
}

// One frame of points with the same descriptor rows in both images (what a
// textured point looks like to ORB in a rectified pair).
DescriptorFrame Frame(const std::vector<cv::Point2f>& left, float disparity,
                      const std::vector<cv::Mat>& descriptors) {
  DescriptorFrame f;
  for (size_t i = 0; i < left.size(); ++i) {
    f.left_points.push_back(left[i]);
    f.right_points.push_back(cv::Point2f(left[i].x - disparity, left[i].y));
  }
  cv::vconcat(descriptors, f.left_descriptors);
  f.right_descriptors = f.left_descriptors.clone();
  return f;
}

class MatchTemporalCircularTest : public ::testing::Test {
 protected:
  void SetUp() override {
    a_ = cv::Mat(1, 32, CV_8U);
    cv::RNG rng(7);
    rng.fill(a_, cv::RNG::UNIFORM, 0, 256);
    cv::bitwise_not(a_, b_);  // 256 bits from a_: matches nothing near a_
    options_.features.detector = DetectorType::kOrb;
    options_.temporal.matcher = TemporalMatcher::kDescriptor;
    options_.temporal.ratio = 0.8;
    // Reference: point A at (100, 100), point B at (600, 200).
    ref_ = Frame({{100, 100}, {600, 200}}, 20, {a_, b_});
    // Current: A moved to (105, 100), 4 bits changed; a look-alike of A at
    // (900, 100), 5 bits from A. 4 < 0.8 * 5 fails: globally, A is refused.
    cur_ = Frame({{105, 100}, {900, 100}}, 21, {Descriptor(a_, 4), Descriptor(a_, 5)});
  }

  cv::Mat a_, b_;
  StereoOdometryOptions options_;
  DescriptorFrame ref_, cur_;
};

TEST_F(MatchTemporalCircularTest, WithoutAPredictionALookAlikeFailsTheRatioTest) {
  EXPECT_THAT(MatchTemporalCircular(ref_, cur_, options_, nullptr), IsEmpty());
}

TEST_F(MatchTemporalCircularTest, APredictionWindowLeavesTheLookAlikeOut) {
  TemporalPrediction p;
  p.left = {{104, 101}, {kNaN, kNaN}};  // B: no prediction, matches nothing
  p.right = {{83, 101}, {kNaN, kNaN}};
  p.radius_px = 40;
  EXPECT_THAT(MatchTemporalCircular(ref_, cur_, options_, &p), ElementsAre(Pair(0, 0)));
}

TEST_F(MatchTemporalCircularTest, AMatchOutsideThePredictionWindowIsNotTaken) {
  TemporalPrediction p;
  p.left = {{104, 160}, {kNaN, kNaN}};  // 60 px below where A is
  p.right = {{83, 160}, {kNaN, kNaN}};
  p.radius_px = 40;
  EXPECT_THAT(MatchTemporalCircular(ref_, cur_, options_, &p), IsEmpty());
}

TEST_F(MatchTemporalCircularTest, TheRightImageMustCloseTheCircle) {
  // The left window finds A, but in the right image A's match lies outside
  // its window (the prediction of the right image is 60 px off).
  TemporalPrediction p;
  p.left = {{104, 101}, {kNaN, kNaN}};
  p.right = {{23, 101}, {kNaN, kNaN}};
  p.radius_px = 40;
  EXPECT_THAT(MatchTemporalCircular(ref_, cur_, options_, &p), IsEmpty());
}

TEST_F(MatchTemporalCircularTest, APredictionOfAnotherPointSetIsIgnored) {
  TemporalPrediction p;
  p.left = {{104, 101}};  // one entry for two reference points
  p.right = {{83, 101}};
  p.radius_px = 40;
  EXPECT_THAT(MatchTemporalCircular(ref_, cur_, options_, &p), IsEmpty());
}

TEST_F(MatchTemporalCircularTest, AUniqueMatchNeedsNoPrediction) {
  const DescriptorFrame cur = Frame({{105, 100}}, 21, {Descriptor(a_, 4)});
  EXPECT_THAT(MatchTemporalCircular(ref_, cur, options_, nullptr), ElementsAre(Pair(0, 0)));
}

}  // namespace
}  // namespace vo::internal
