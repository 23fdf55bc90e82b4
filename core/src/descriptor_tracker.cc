#include "descriptor_tracker.h"

#include <algorithm>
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

// The nearest and second-nearest of the candidates offered, for Lowe's
// ratio test.
struct BestTwo {
  double best = std::numeric_limits<double>::infinity();
  double second = std::numeric_limits<double>::infinity();
  int arg = -1;
  void Offer(double d, int index) {
    if (d < best) {
      second = best;
      best = d;
      arg = index;
    } else if (d < second) {
      second = d;
    }
  }
  // A lone candidate passes (its second is infinite).
  bool Passes(double ratio) const { return arg >= 0 && best < ratio * second; }
};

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
  // The nearest right keypoints to left descriptor `desc` at `p`, within the
  // disparity range and +-2 rows.
  auto best_in_band = [&](const cv::Mat& desc, cv::Point2f p) {
    BestTwo m;
    const int row = static_cast<int>(std::lround(p.y));
    for (int y = std::max(0, row - 2); y <= std::min(right.rows - 1, row + 2); ++y) {
      for (int j : by_row[y]) {
        const double disparity = p.x - kr[j].pt.x;
        if (disparity < so.min_disparity_px || disparity > so.max_disparity_px) continue;
        m.Offer(cv::norm(desc, dr.row(j), norm), j);
      }
    }
    return m;
  };

  DescriptorFrame out;
  out.num_left_keypoints = selected.size();
  std::vector<int> right_of(kl.size(), -1);
  std::vector<int> best_left_of_right(kr.size(), -1);
  std::vector<double> best_left_dist(kr.size(), std::numeric_limits<double>::infinity());
  for (int i : selected) {
    const BestTwo m = best_in_band(dl.row(i), kl[i].pt);
    const int j = m.arg;
    const double b = m.best;
    if (j < 0 || b > options.temporal.ratio * m.second) continue;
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
                                                       const StereoOdometryOptions& options,
                                                       const TemporalPrediction* prediction) {
  std::vector<std::pair<int, int>> out;
  if (ref.left_descriptors.empty() || cur.left_descriptors.empty()) return out;
  const int n_ref = ref.left_descriptors.rows, n_cur = cur.left_descriptors.rows;
  const int norm = NormType(options.features);
  // Every pair's distance, both sides (a few hundred points each: cheaper
  // than any index). OpenCV gives Hamming distances as integers only.
  const int dtype = norm == cv::NORM_HAMMING ? CV_32S : CV_32F;
  cv::Mat left_d, right_d;
  cv::batchDistance(ref.left_descriptors, cur.left_descriptors, left_d, dtype, cv::noArray(), norm);
  cv::batchDistance(ref.right_descriptors, cur.right_descriptors, right_d, dtype, cv::noArray(),
                    norm);
  left_d.convertTo(left_d, CV_32F);
  right_d.convertTo(right_d, CV_32F);
  // A prediction of another point set than `ref` would index out of range.
  const bool windowed = prediction && static_cast<int>(prediction->left.size()) == n_ref &&
                        static_cast<int>(prediction->right.size()) == n_ref;
  const float r2 = windowed ? prediction->radius_px * prediction->radius_px : 0.f;
  // Whether current point p may be reference point i's match, on the side
  // whose predictions are `predicted` (false for a NaN prediction: the
  // comparison fails).
  auto near = [&](const std::vector<cv::Point2f>* predicted, int i, cv::Point2f p) {
    if (!windowed) return true;
    const cv::Point2f d = p - (*predicted)[i];
    return d.dot(d) <= r2;
  };
  const std::vector<cv::Point2f>* left_pred = windowed ? &prediction->left : nullptr;
  const std::vector<cv::Point2f>* right_pred = windowed ? &prediction->right : nullptr;
  // Reference -> current on the left: each reference point's best match.
  std::vector<int> cur_of_ref(n_ref, -1);
  for (int i = 0; i < n_ref; ++i) {
    BestTwo m;
    const float* row = left_d.ptr<float>(i);
    for (int j = 0; j < n_cur; ++j) {
      if (near(left_pred, i, cur.left_points[j])) m.Offer(row[j], j);
    }
    if (m.Passes(options.temporal.ratio)) cur_of_ref[i] = m.arg;
  }
  // Current -> reference on the right closes the circle.
  for (int j = 0; j < n_cur; ++j) {
    BestTwo m;
    for (int i = 0; i < n_ref; ++i) {
      if (near(right_pred, i, cur.right_points[j])) m.Offer(right_d.at<float>(i, j), i);
    }
    if (m.Passes(options.temporal.ratio) && cur_of_ref[m.arg] == j) out.emplace_back(m.arg, j);
  }
  std::sort(out.begin(), out.end());
  return out;
}

}  // namespace vo::internal
