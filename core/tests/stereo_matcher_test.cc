#include "stereo_matcher.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>
#include <random>
#include <vector>

#include "cpu_dispatch.h"
#include "thread_pool.h"

namespace vo::internal {
namespace {

constexpr int kScale = 4;  // supersampling of the texture

// A textured pair whose true disparity is known at every pixel: three
// fronto-parallel bands at subpixel disparities. The texture is built at 4x
// resolution and area-averaged down, so shifting it by d pixels is exact.
struct KnownPair {
  cv::Mat left, right;
  std::vector<float> band_disparity = {9.3f, 24.75f, 47.6f};
  int band_height = 0;
  float DisparityAt(float v) const {
    return band_disparity[std::min(2, static_cast<int>(v) / band_height)];
  }
};

KnownPair MakeKnownPair(int width, int height, double right_gain, double right_offset) {
  KnownPair pair;
  pair.band_height = height / 3;
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> uni(0.f, 255.f);
  const int W = (width + 64) * kScale, H = height * kScale;
  cv::Mat noise(H / 8 + 1, W / 8 + 1, CV_32F);
  for (int y = 0; y < noise.rows; ++y)
    for (int x = 0; x < noise.cols; ++x) noise.at<float>(y, x) = uni(rng);
  cv::Mat hr;
  cv::resize(noise, hr, cv::Size(W, H), 0, 0, cv::INTER_CUBIC);
  cv::GaussianBlur(hr, hr, cv::Size(0, 0), 2.0);
  cv::Mat left_hr = hr(cv::Rect(0, 0, width * kScale, H)).clone();
  cv::Mat right_hr(H, width * kScale, CV_32F);
  for (int y = 0; y < H; ++y) {
    const float d = pair.DisparityAt(static_cast<float>(y) / kScale);
    // right(u) = left(u + d): sample the texture shifted by d pixels.
    const float shift = d * kScale;
    for (int x = 0; x < width * kScale; ++x) {
      const float sx = x + shift;
      const int x0 = static_cast<int>(sx);
      const float a = sx - x0;
      right_hr.at<float>(y, x) = (1 - a) * hr.at<float>(y, x0) + a * hr.at<float>(y, x0 + 1);
    }
  }
  cv::Mat l, r;
  cv::resize(left_hr, l, cv::Size(width, height), 0, 0, cv::INTER_AREA);
  cv::resize(right_hr, r, cv::Size(width, height), 0, 0, cv::INTER_AREA);
  l.convertTo(pair.left, CV_8U);
  r.convertTo(pair.right, CV_8U, right_gain, right_offset);
  return pair;
}

std::vector<cv::Point2f> Corners(const KnownPair& pair) {
  std::vector<cv::KeyPoint> kps;
  cv::FAST(pair.left, kps, 10, true);
  std::vector<cv::Point2f> pts;
  for (const auto& k : kps) {
    const float band_pos = std::fmod(k.pt.y, static_cast<float>(pair.band_height));
    // Stay clear of the band borders, where the window sees two disparities.
    if (band_pos < 8 || band_pos > pair.band_height - 8) continue;
    if (k.pt.x < 64 || k.pt.x > pair.left.cols - 16) continue;
    pts.push_back(k.pt);
  }
  return pts;
}

double Median(std::vector<double> v) {
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

TEST(StereoMatcher, RowSearchFindsKnownDisparityWithSubpixelAccuracy) {
  const KnownPair pair = MakeKnownPair(640, 240, 1.0, 0.0);
  const std::vector<cv::Point2f> pts = Corners(pair);
  ASSERT_GT(pts.size(), 200u);
  StereoMatchOptions options;
  ThreadPool pool(2);
  std::vector<float> right_u;
  MatchAlongRows(pair.left, pair.right, pts, options, &pool, &right_u);
  std::vector<double> errors;
  int matched = 0;
  for (size_t i = 0; i < pts.size(); ++i) {
    if (!std::isfinite(right_u[i])) continue;
    ++matched;
    errors.push_back(std::abs((pts[i].x - right_u[i]) - pair.DisparityAt(pts[i].y)));
  }
  EXPECT_GT(matched, static_cast<int>(0.8 * pts.size()));
  EXPECT_LT(Median(errors), 0.2);
  // Gross errors are what the uniqueness and left-right checks are for.
  const int gross = std::count_if(errors.begin(), errors.end(), [](double e) { return e > 2; });
  EXPECT_LT(gross, static_cast<int>(0.01 * errors.size()) + 1);
}

TEST(StereoMatcher, RowRefinementIsUnbiasedUnderExposureDifference) {
  // The right camera 20 % brighter plus an offset: zero-mean matching must not care.
  const KnownPair pair = MakeKnownPair(640, 240, 1.2, 12.0);
  const std::vector<cv::Point2f> pts = Corners(pair);
  std::vector<double> errors, signed_errors;
  for (const auto& p : pts) {
    const float d = pair.DisparityAt(p.y);
    // Start half a pixel off, as the integer row search leaves it.
    const float u = RefineAlongRow(pair.left, pair.right, p, p.x - d + 0.5f, 5, 1.5f);
    if (!std::isfinite(u)) continue;
    errors.push_back(std::abs((p.x - u) - d));
    signed_errors.push_back((p.x - u) - d);
  }
  ASSERT_GT(errors.size(), 0.8 * pts.size());
  EXPECT_LT(Median(errors), 0.1);
  double mean = 0;
  for (double e : signed_errors) mean += e;
  mean /= signed_errors.size();
  EXPECT_LT(std::abs(mean), 0.05) << "a biased disparity scales the whole trajectory";
}

TEST(StereoMatcher, RefusesTexturelessRows) {
  cv::Mat flat(120, 320, CV_8U, cv::Scalar(128));
  StereoMatchOptions options;
  ThreadPool pool(1);
  std::vector<float> right_u;
  MatchAlongRows(flat, flat, {cv::Point2f(200, 60), cv::Point2f(100.5f, 30)}, options, &pool,
                 &right_u);
  ASSERT_EQ(right_u.size(), 2u);
  EXPECT_TRUE(std::isnan(right_u[0]));
  EXPECT_TRUE(std::isnan(right_u[1]));
  EXPECT_TRUE(std::isnan(RefineAlongRow(flat, flat, cv::Point2f(200, 60), 180.f, 5, 1.5f)));
}

TEST(StereoMatcher, PointsNearTheBorderAreRejectedNotRead) {
  const KnownPair pair = MakeKnownPair(320, 120, 1.0, 0.0);
  StereoMatchOptions options;
  ThreadPool pool(1);
  std::vector<float> right_u;
  MatchAlongRows(pair.left, pair.right,
                 {cv::Point2f(0, 0), cv::Point2f(319, 119), cv::Point2f(2, 60)}, options, &pool,
                 &right_u);
  for (float u : right_u) EXPECT_TRUE(std::isnan(u));
}

TEST(StereoMatcher, ResultsDoNotDependOnThreadCount) {
  const KnownPair pair = MakeKnownPair(640, 240, 1.0, 0.0);
  const std::vector<cv::Point2f> pts = Corners(pair);
  StereoMatchOptions options;
  ThreadPool one(1), two(2);
  std::vector<float> a, b;
  MatchAlongRows(pair.left, pair.right, pts, options, &one, &a);
  MatchAlongRows(pair.left, pair.right, pts, options, &two, &b);
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    if (std::isnan(a[i])) {
      EXPECT_TRUE(std::isnan(b[i]));
    } else {
      EXPECT_EQ(a[i], b[i]);
    }
  }
}

// The row search has an AVX2 version (cpu_dispatch.h); poses must not depend
// on which one the CPU picks, so both must give the same bits.
TEST(StereoMatcher, ResultsDoNotDependOnTheCpu) {
  if (!UseAvx2()) GTEST_SKIP() << "this CPU has no AVX2: only the baseline row search runs";
  // A gain and offset between the cameras, so the zero-mean part counts.
  const KnownPair pair = MakeKnownPair(640, 240, 1.15, -12.0);
  const std::vector<cv::Point2f> pts = Corners(pair);
  ASSERT_GT(pts.size(), 200u);
  StereoMatchOptions options;
  ThreadPool pool(2);
  struct Run {
    std::vector<float> row, near;
  };
  const auto run = [&] {
    Run r;
    MatchAlongRows(pair.left, pair.right, pts, options, &pool, &r.row);
    for (size_t i = 0; i < pts.size(); ++i) {
      // A guess 2 px off the truth, as a KLT track would give.
      const float guess = pts[i].x - pair.DisparityAt(pts[i].y) + 2.f;
      r.near.push_back(MatchNearGuess(pair.left, pair.right, pts[i], guess, 3, options));
    }
    return r;
  };
  const Run avx2 = run();
  SetAvx2ForTesting(false);
  const Run baseline = run();
  SetAvx2ForTesting(true);
  ASSERT_TRUE(UseAvx2());
  const auto finite = [](const std::vector<float>& v) {
    return std::count_if(v.begin(), v.end(), [](float x) { return std::isfinite(x); });
  };
  EXPECT_GT(finite(baseline.row), static_cast<long>(0.8 * pts.size()));
  EXPECT_GT(finite(baseline.near), static_cast<long>(0.8 * pts.size()));
  ASSERT_EQ(avx2.row.size(), baseline.row.size());
  // Bitwise: NaN == NaN here, and -0 != +0.
  EXPECT_EQ(std::memcmp(avx2.row.data(), baseline.row.data(), avx2.row.size() * sizeof(float)), 0);
  EXPECT_EQ(std::memcmp(avx2.near.data(), baseline.near.data(), avx2.near.size() * sizeof(float)),
            0);
}

TEST(SampleDisparity, InterpolatesValidAndRefusesHoles) {
  cv::Mat d(4, 4, CV_32F, cv::Scalar(10.f));
  d.at<float>(1, 2) = 20.f;
  EXPECT_FLOAT_EQ(SampleDisparity(d, cv::Point2f(1.5f, 1.0f)), 15.f);
  cv::Mat holes(4, 4, CV_32F, cv::Scalar(-1.f));
  EXPECT_TRUE(std::isnan(SampleDisparity(holes, cv::Point2f(1.5f, 1.5f))));
  EXPECT_TRUE(std::isnan(SampleDisparity(d, cv::Point2f(3.5f, 1.5f))));  // outside
}

}  // namespace
}  // namespace vo::internal
