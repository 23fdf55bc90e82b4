#include "feature_detector.h"

#include <algorithm>
#include <functional>
#include <numeric>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

namespace vo::internal {
namespace {

// Occupancy at min-distance resolution: a cell is taken when a kept point lies
// in it; a new point must find its 3x3 neighbourhood free.
class OccupancyGrid {
 public:
  OccupancyGrid(cv::Size size, int cell) : cell_(std::max(1, cell)) {
    cols_ = size.width / cell_ + 1;
    rows_ = size.height / cell_ + 1;
    taken_.assign(static_cast<size_t>(cols_) * rows_, 0);
  }
  bool Free(cv::Point2f p) const {
    const int cx = static_cast<int>(p.x) / cell_, cy = static_cast<int>(p.y) / cell_;
    for (int y = std::max(0, cy - 1); y <= std::min(rows_ - 1, cy + 1); ++y) {
      for (int x = std::max(0, cx - 1); x <= std::min(cols_ - 1, cx + 1); ++x) {
        if (taken_[y * cols_ + x]) return false;
      }
    }
    return true;
  }
  void Take(cv::Point2f p) {
    const int cx = std::clamp(static_cast<int>(p.x) / cell_, 0, cols_ - 1);
    const int cy = std::clamp(static_cast<int>(p.y) / cell_, 0, rows_ - 1);
    taken_[cy * cols_ + cx] = 1;
  }

 private:
  int cell_, cols_ = 0, rows_ = 0;
  std::vector<uint8_t> taken_;
};

// Below this many corners a frame is dark or flat: the threshold is halved
// until it finds them (16, 8, 4 by default). A dusk or tunnel frame at an
// eighth of the light needs two halvings; one left a synthetic drive with
// a tenth of its inliers (StereoOdometry.DimSceneKeepsTracking).
constexpr int kMinFastCorners = 400;
// The lowest threshold tried: a few grey levels above sensor noise.
constexpr int kMinFastThreshold = 4;

// FAST corners of rows [row_begin, row_end), inside the border. FAST reads a
// circle of radius 3 around a pixel and its non-maximum suppression compares
// scores one pixel further, so a band detected with 4 rows of margin and then
// trimmed holds exactly the whole image's corners of those rows: the bands of
// a partition can be detected on different threads.
std::vector<Corner> FastCornersInRows(const cv::Mat& image, int threshold, int border,
                                      int row_begin, int row_end) {
  constexpr int kMargin = 4;
  const int top = std::max(0, row_begin - kMargin);
  const int bottom = std::min(image.rows, row_end + kMargin);
  std::vector<cv::KeyPoint> keypoints;
  if (bottom > top) cv::FAST(image.rowRange(top, bottom), keypoints, threshold, true);
  const float y_lo = static_cast<float>(std::max(row_begin, border));
  const float y_hi = static_cast<float>(std::min(row_end, image.rows - border));
  const float x_lo = static_cast<float>(border);
  const float x_hi = static_cast<float>(image.cols - border);
  std::vector<Corner> out;
  out.reserve(keypoints.size());
  for (const auto& k : keypoints) {
    const cv::Point2f p(k.pt.x, k.pt.y + static_cast<float>(top));
    if (p.x < x_lo || p.y < y_lo || p.x >= x_hi || p.y >= y_hi) continue;
    out.push_back({p, k.response});
  }
  return out;
}

// FAST over the whole image in one band per thread, concatenated top to bottom:
// the same corners, in the same order, as one call on the whole image.
std::vector<Corner> FastCorners(const cv::Mat& image, int threshold, int border, ThreadPool* pool) {
  const int bands = pool ? pool->num_threads() : 1;
  std::vector<std::vector<Corner>> found(bands);
  std::vector<std::function<void()>> tasks;
  for (int b = 0; b < bands; ++b) {
    const int row_begin = image.rows * b / bands, row_end = image.rows * (b + 1) / bands;
    tasks.push_back([&, b, row_begin, row_end] {
      found[b] = FastCornersInRows(image, threshold, border, row_begin, row_end);
    });
  }
  if (pool) {
    pool->Run(tasks);
  } else {
    tasks[0]();
  }
  std::vector<Corner> out = std::move(found[0]);
  for (int b = 1; b < bands; ++b) out.insert(out.end(), found[b].begin(), found[b].end());
  return out;
}

std::vector<Corner> GfttCorners(const cv::Mat& image, const FeatureOptions& o) {
  std::vector<cv::Point2f> points;
  // Shi-Tomasi: the corner measure KLT itself relies on.
  cv::goodFeaturesToTrack(image, points, 4000, 0.001, std::max(1, o.min_distance_px / 2),
                          cv::noArray(), 3, false);
  std::vector<Corner> out;
  out.reserve(points.size());
  const float w = static_cast<float>(image.cols - o.border_px);
  const float h = static_cast<float>(image.rows - o.border_px);
  for (size_t i = 0; i < points.size(); ++i) {
    const cv::Point2f& p = points[i];
    if (p.x < o.border_px || p.y < o.border_px || p.x >= w || p.y >= h) continue;
    // goodFeaturesToTrack returns corners sorted by quality: keep that order.
    out.push_back({p, 4000.f - static_cast<float>(i)});
  }
  return out;
}

}  // namespace

std::vector<Corner> DetectCorners(const cv::Mat& image, const FeatureOptions& options,
                                  ThreadPool* pool) {
  if (options.detector == DetectorType::kGftt) return GfttCorners(image, options);
  // FAST for FAST and for the descriptor detectors' keypoint-free paths.
  int threshold = options.fast_threshold;
  std::vector<Corner> corners = FastCorners(image, threshold, options.border_px, pool);
  while (static_cast<int>(corners.size()) < kMinFastCorners && threshold > kMinFastThreshold) {
    threshold = std::max(kMinFastThreshold, threshold / 2);
    corners = FastCorners(image, threshold, options.border_px, pool);
  }
  return corners;
}

std::vector<cv::Point2f> SelectBucketedCorners(const std::vector<Corner>& corners,
                                               cv::Size image_size, const FeatureOptions& options,
                                               const std::vector<cv::Point2f>& existing) {
  const int bw = options.bucket_width_px, bh = options.bucket_height_px;
  const int cols = (image_size.width + bw - 1) / bw, rows = (image_size.height + bh - 1) / bh;
  const int num_buckets = cols * rows;
  auto bucket_of = [&](cv::Point2f p) {
    const int bx = std::clamp(static_cast<int>(p.x) / bw, 0, cols - 1);
    const int by = std::clamp(static_cast<int>(p.y) / bh, 0, rows - 1);
    return by * cols + bx;
  };
  std::vector<int> count(num_buckets, 0);
  OccupancyGrid grid(image_size, options.min_distance_px);
  for (const auto& p : existing) {
    ++count[bucket_of(p)];
    grid.Take(p);
  }
  // Group by bucket first (a counting sort), then sort each small group: a
  // global sort of every corner of a leafy frame costs milliseconds.
  std::vector<int> start(num_buckets + 1, 0);
  for (const auto& c : corners) ++start[bucket_of(c.pt) + 1];
  for (int b = 0; b < num_buckets; ++b) start[b + 1] += start[b];
  std::vector<int> fill(start.begin(), start.end() - 1);
  std::vector<int> order(corners.size());
  for (int i = 0; i < static_cast<int>(corners.size()); ++i) {
    order[fill[bucket_of(corners[i].pt)]++] = i;
  }
  auto stronger = [&](int ia, int ib) {
    const Corner& a = corners[ia];
    const Corner& b = corners[ib];
    if (a.response != b.response) return a.response > b.response;
    if (a.pt.y != b.pt.y) return a.pt.y < b.pt.y;
    return a.pt.x < b.pt.x;
  };
  std::vector<cv::Point2f> out;
  for (int b = 0; b < num_buckets; ++b) {
    if (count[b] >= options.max_features_per_bucket) continue;
    const auto first = order.begin() + start[b], last = order.begin() + start[b + 1];
    std::sort(first, last, stronger);
    for (auto it = first; it != last && count[b] < options.max_features_per_bucket; ++it) {
      const cv::Point2f p = corners[*it].pt;
      if (!grid.Free(p)) continue;
      ++count[b];
      grid.Take(p);
      out.push_back(p);
    }
  }
  return out;
}

std::vector<cv::Point2f> DetectBucketedCorners(const cv::Mat& image, const FeatureOptions& options,
                                               const std::vector<cv::Point2f>& existing) {
  return SelectBucketedCorners(DetectCorners(image, options), image.size(), options, existing);
}

std::vector<int> BucketSelect(const std::vector<cv::Point2f>& points,
                              const std::vector<float>& rank, cv::Size image_size,
                              const FeatureOptions& options) {
  const int bw = options.bucket_width_px, bh = options.bucket_height_px;
  const int cols = (image_size.width + bw - 1) / bw, rows = (image_size.height + bh - 1) / bh;
  std::vector<int> order(points.size());
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return rank[a] < rank[b]; });
  std::vector<int> count(static_cast<size_t>(cols) * rows, 0);
  std::vector<int> kept;
  for (int i : order) {
    const int bx = std::clamp(static_cast<int>(points[i].x) / bw, 0, cols - 1);
    const int by = std::clamp(static_cast<int>(points[i].y) / bh, 0, rows - 1);
    if (count[by * cols + bx]++ < options.max_features_per_bucket) kept.push_back(i);
  }
  std::sort(kept.begin(), kept.end());
  return kept;
}

}  // namespace vo::internal
