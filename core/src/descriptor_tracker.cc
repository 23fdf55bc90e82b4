#include "descriptor_tracker.h"

#include <cmath>
#include <limits>
#include <opencv2/features2d.hpp>

#include "feature_detector.h"
#include "stereo_matcher.h"

namespace vo::internal {
namespace {

cv::Ptr<cv::Feature2D> MakeDetector(const FeatureOptions& o, cv::Size size) {
  const int cells = ((size.width + o.bucket_width_px - 1) / o.bucket_width_px) *
                    ((size.height + o.bucket_height_px - 1) / o.bucket_height_px);
  // Over-detect, then bucket: the detector's own ranking is global.
  const int budget = std::max(500, 3 * cells * o.max_features_per_bucket);
  if (o.detector == DetectorType::kSift) return cv::SIFT::create(budget);
  return cv::ORB::create(budget, 1.2f, 8, 31, 0, 2, cv::ORB::FAST_SCORE, 31, o.fast_threshold);
}

void Detect(const cv::Mat& image, const FeatureOptions& o, std::vector<cv::KeyPoint>* kps,
            cv::Mat* desc) {
  cv::Ptr<cv::Feature2D> detector = MakeDetector(o, image.size());
  detector->detectAndCompute(image, cv::noArray(), *kps, *desc);
}

int NormType(const FeatureOptions& o) {
  return o.detector == DetectorType::kSift ? cv::NORM_L2 : cv::NORM_HAMMING;
}

}  // namespace

DescriptorFrame DetectAndMatchStereo(const cv::Mat& left, const cv::Mat& right,
                                     const StereoOdometryOptions& options, ThreadPool* pool) {
  const FeatureOptions& fo = options.features;
  std::vector<cv::KeyPoint> kl, kr;
  cv::Mat dl, dr;
  pool->Run({[&] { Detect(left, fo, &kl, &dl); }, [&] { Detect(right, fo, &kr, &dr); }});

  // Bucket the left keypoints by response.
  std::vector<cv::Point2f> pts;
  std::vector<float> rank;
  for (const auto& k : kl) {
    pts.push_back(k.pt);
    rank.push_back(-k.response);
  }
  const std::vector<int> selected = BucketSelect(pts, rank, left.size(), fo);

  // Right keypoints by row for the epipolar search.
  std::vector<std::vector<int>> by_row(right.rows);
  for (int j = 0; j < static_cast<int>(kr.size()); ++j) {
    const int row = std::clamp(static_cast<int>(std::lround(kr[j].pt.y)), 0, right.rows - 1);
    by_row[row].push_back(j);
  }
  const int norm = NormType(fo);
  const StereoMatchOptions& so = options.stereo;
  auto best_in_band = [&](const cv::Mat& desc, cv::Point2f p, bool to_right, double* best_d,
                          double* second_d) {
    int best = -1;
    *best_d = *second_d = std::numeric_limits<double>::infinity();
    const int row = static_cast<int>(std::lround(p.y));
    for (int y = std::max(0, row - 2); y <= std::min(right.rows - 1, row + 2); ++y) {
      const auto& candidates = to_right ? by_row[y] : std::vector<int>();
      for (int j : candidates) {
        const double disparity = p.x - kr[j].pt.x;
        if (disparity < so.min_disparity_px || disparity > so.max_disparity_px) continue;
        const double d = cv::norm(desc, dr.row(j), norm);
        if (d < *best_d) {
          *second_d = *best_d;
          *best_d = d;
          best = j;
        } else if (d < *second_d) {
          *second_d = d;
        }
      }
    }
    return best;
  };

  DescriptorFrame out;
  out.num_left_keypoints = selected.size();
  std::vector<int> right_of(kl.size(), -1);
  std::vector<int> best_left_of_right(kr.size(), -1);
  std::vector<double> best_left_dist(kr.size(), std::numeric_limits<double>::infinity());
  for (int i : selected) {
    double b, s;
    const int j = best_in_band(dl.row(i), kl[i].pt, true, &b, &s);
    if (j < 0 || b > options.temporal.ratio * s) continue;
    right_of[i] = j;
    if (b < best_left_dist[j]) {
      best_left_dist[j] = b;
      best_left_of_right[j] = i;
    }
  }
  std::vector<cv::Mat> left_rows, right_rows;
  for (int i : selected) {
    const int j = right_of[i];
    if (j < 0 || best_left_of_right[j] != i) continue;  // mutual best only
    const float u = MatchNearGuess(left, right, kl[i].pt, kr[j].pt.x, 2, so);
    const float ur = std::isfinite(u) && std::abs(u - kr[j].pt.x) < 1.5f ? u : kr[j].pt.x;
    if (!(kl[i].pt.x - ur > 0.f)) continue;
    out.left_points.push_back(kl[i].pt);
    out.right_points.push_back(cv::Point2f(ur, kl[i].pt.y));
    left_rows.push_back(dl.row(i));
    right_rows.push_back(dr.row(j));
  }
  if (!left_rows.empty()) {
    cv::vconcat(left_rows, out.left_descriptors);
    cv::vconcat(right_rows, out.right_descriptors);
  }
  return out;
}

std::vector<std::pair<int, int>> MatchTemporalCircular(const DescriptorFrame& ref,
                                                       const DescriptorFrame& cur,
                                                       const StereoOdometryOptions& options) {
  std::vector<std::pair<int, int>> out;
  if (ref.left_descriptors.empty() || cur.left_descriptors.empty()) return out;
  const int norm = NormType(options.features);
  cv::BFMatcher matcher(norm);
  std::vector<std::vector<cv::DMatch>> left_knn, right_knn;
  matcher.knnMatch(ref.left_descriptors, cur.left_descriptors, left_knn, 2);
  // Backwards on the right: current right -> reference right closes the loop.
  matcher.knnMatch(cur.right_descriptors, ref.right_descriptors, right_knn, 2);
  auto passes = [&](const std::vector<cv::DMatch>& m) {
    return !m.empty() && (m.size() < 2 || m[0].distance < options.temporal.ratio * m[1].distance);
  };
  for (int i = 0; i < static_cast<int>(left_knn.size()); ++i) {
    if (!passes(left_knn[i])) continue;
    const int j = left_knn[i][0].trainIdx;
    if (!passes(right_knn[j]) || right_knn[j][0].trainIdx != i) continue;
    out.emplace_back(i, j);
  }
  return out;
}

}  // namespace vo::internal
