#include "feature_detector.h"

#include <gtest/gtest.h>

#include <map>
#include <opencv2/imgproc.hpp>
#include <random>

namespace vo::internal {
namespace {

cv::Mat RandomTexture(int w, int h, int seed) {
  cv::Mat small(h / 4, w / 4, CV_8U);
  cv::randu(small, 0, 255);
  cv::theRNG().state = seed;
  cv::Mat img;
  cv::resize(small, img, cv::Size(w, h), 0, 0, cv::INTER_NEAREST);
  cv::GaussianBlur(img, img, cv::Size(3, 3), 0.8);
  return img;
}

TEST(DetectBucketedCorners, RespectsBucketLimitBorderAndSpacing) {
  const cv::Mat img = RandomTexture(640, 320, 3);
  FeatureOptions o;
  const auto pts = DetectBucketedCorners(img, o, {});
  ASSERT_GT(pts.size(), 200u);
  std::map<std::pair<int, int>, int> per_bucket;
  for (const auto& p : pts) {
    ++per_bucket[{static_cast<int>(p.x) / o.bucket_width_px,
                  static_cast<int>(p.y) / o.bucket_height_px}];
    EXPECT_GE(p.x, o.border_px);
    EXPECT_GE(p.y, o.border_px);
    EXPECT_LT(p.x, img.cols - o.border_px);
    EXPECT_LT(p.y, img.rows - o.border_px);
  }
  for (const auto& [bucket, n] : per_bucket) EXPECT_LE(n, o.max_features_per_bucket);
  // Buckets are spread: most of the 10 x 7 grid is used on a uniform texture.
  EXPECT_GT(per_bucket.size(), 50u);
}

TEST(DetectBucketedCorners, ExistingPointsFillTheirBuckets) {
  const cv::Mat img = RandomTexture(640, 320, 4);
  FeatureOptions o;
  std::vector<cv::Point2f> existing;
  // Fill bucket (0, 0) completely.
  for (int i = 0; i < o.max_features_per_bucket; ++i) existing.emplace_back(14 + 8 * i, 20);
  const auto pts = DetectBucketedCorners(img, o, existing);
  for (const auto& p : pts) {
    const bool in_first = p.x < o.bucket_width_px && p.y < o.bucket_height_px;
    EXPECT_FALSE(in_first) << p;
  }
}

TEST(DetectBucketedCorners, IsDeterministicAndHandlesFlatImages) {
  const cv::Mat img = RandomTexture(320, 240, 5);
  FeatureOptions o;
  EXPECT_EQ(DetectBucketedCorners(img, o, {}), DetectBucketedCorners(img, o, {}));
  const cv::Mat flat(240, 320, CV_8U, cv::Scalar(0));
  EXPECT_TRUE(DetectBucketedCorners(flat, o, {}).empty());
}

TEST(BucketSelect, PrefersLowerRank) {
  FeatureOptions o;
  o.max_features_per_bucket = 1;
  const std::vector<cv::Point2f> pts = {{10, 10}, {12, 12}, {200, 100}};
  const std::vector<float> rank = {5, 1, 0};
  EXPECT_EQ(BucketSelect(pts, rank, cv::Size(320, 240), o), (std::vector<int>{1, 2}));
}

}  // namespace
}  // namespace vo::internal
