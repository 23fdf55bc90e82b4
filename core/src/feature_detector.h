#ifndef VO_CORE_SRC_FEATURE_DETECTOR_H_
#define VO_CORE_SRC_FEATURE_DETECTOR_H_

#include <opencv2/core.hpp>
#include <vector>

#include "thread_pool.h"
#include "vo/core/options.h"

namespace vo::internal {

struct Corner {
  cv::Point2f pt;
  float response = 0.f;
};

// All corners of the configured detector inside the border, in the
// detector's (deterministic) order. With a pool, FAST runs on one horizontal
// band of the image per thread; the corners are the same.
std::vector<Corner> DetectCorners(const cv::Mat& image, const FeatureOptions& options,
                                  ThreadPool* pool = nullptr);

// Keeps the strongest few corners per bucket, skipping buckets (and
// neighbourhoods) already occupied by `existing` points.
std::vector<cv::Point2f> SelectBucketedCorners(const std::vector<Corner>& corners,
                                               cv::Size image_size, const FeatureOptions& options,
                                               const std::vector<cv::Point2f>& existing);

// DetectCorners + SelectBucketedCorners. Detects corners and keeps the strongest few per bucket,
// skipping buckets (and neighbourhoods) already occupied by `existing` points, so tracked features
// are kept and only the gaps are refilled. Deterministic: ties in response are broken by position.
std::vector<cv::Point2f> DetectBucketedCorners(const cv::Mat& image, const FeatureOptions& options,
                                               const std::vector<cv::Point2f>& existing);

// Keeps at most `max_per_bucket` of `points` per bucket, preferring lower
// `rank` (e.g. older tracks first); returns the kept indices in input order.
std::vector<int> BucketSelect(const std::vector<cv::Point2f>& points,
                              const std::vector<float>& rank, cv::Size image_size,
                              const FeatureOptions& options);

}  // namespace vo::internal

#endif  // VO_CORE_SRC_FEATURE_DETECTOR_H_
