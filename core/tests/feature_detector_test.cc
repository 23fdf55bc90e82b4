#include "feature_detector.h"

#include <gtest/gtest.h>

#include <map>
#include <opencv2/features2d.hpp>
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

// cv::FAST on the whole image, trimmed to the border: what the banded
// detection must reproduce exactly.
std::vector<Corner> WholeImageFast(const cv::Mat& img, int threshold, int border) {
  std::vector<cv::KeyPoint> keypoints;
  cv::FAST(img, keypoints, threshold, true);
  std::vector<Corner> out;
  for (const auto& k : keypoints) {
    if (k.pt.x < border || k.pt.y < border || k.pt.x >= img.cols - border ||
        k.pt.y >= img.rows - border) {
      continue;
    }
    out.push_back({k.pt, k.response});
  }
  return out;
}

void ExpectSameCorners(const std::vector<Corner>& a, const std::vector<Corner>& b) {
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].pt, b[i].pt) << i;
    EXPECT_EQ(a[i].response, b[i].response) << i;
  }
}

TEST(DetectCorners, BandsOnEveryThreadCountGiveTheWholeImageCorners) {
  // 241 rows: the bands of 2 and 3 threads have unequal heights.
  const cv::Mat img = RandomTexture(400, 241, 6);
  FeatureOptions o;
  const std::vector<Corner> expected = WholeImageFast(img, o.fast_threshold, o.border_px);
  ASSERT_GT(expected.size(), 400u);  // no low-threshold retry on this texture
  ExpectSameCorners(DetectCorners(img, o), expected);
  for (int threads : {1, 2, 3}) {
    SCOPED_TRACE(threads);
    ThreadPool pool(threads);
    ExpectSameCorners(DetectCorners(img, o, &pool), expected);
  }
}

TEST(DetectCorners, LowContrastFramesRetryAtHalfTheThreshold) {
  cv::Mat img = RandomTexture(400, 241, 7);
  img.convertTo(img, CV_8U, 0.08, 100);  // a dark, flat frame
  FeatureOptions o;
  ASSERT_LT(WholeImageFast(img, o.fast_threshold, o.border_px).size(), 400u);
  const std::vector<Corner> expected = WholeImageFast(img, o.fast_threshold / 2, o.border_px);
  ASSERT_GT(expected.size(), 0u);
  ThreadPool pool(2);
  ExpectSameCorners(DetectCorners(img, o, &pool), expected);
}

// Darker still: half the threshold is not enough either, so it halves again,
// down to 4 grey levels (and no further).
TEST(DetectCorners, VeryDarkFramesKeepHalvingDownToFourGreyLevels) {
  cv::Mat img = RandomTexture(400, 241, 7);
  img.convertTo(img, CV_8U, 0.035, 100);
  FeatureOptions o;
  ASSERT_EQ(o.fast_threshold, 16);
  ASSERT_LT(WholeImageFast(img, 8, o.border_px).size(), 400u);
  const std::vector<Corner> expected = WholeImageFast(img, 4, o.border_px);
  ASSERT_GT(expected.size(), 0u);
  ThreadPool pool(2);
  ExpectSameCorners(DetectCorners(img, o, &pool), expected);

  cv::Mat flat(241, 400, CV_8UC1, cv::Scalar(90));
  EXPECT_TRUE(DetectCorners(flat, o, &pool).empty());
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
