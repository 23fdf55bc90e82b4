#ifndef VO_CORE_SRC_DESCRIPTOR_TRACKER_H_
#define VO_CORE_SRC_DESCRIPTOR_TRACKER_H_

#include <opencv2/core.hpp>
#include <utility>
#include <vector>

#include "thread_pool.h"
#include "vo/core/options.h"

namespace vo::internal {

// Stereo-matched keypoints of one frame for the descriptor matcher: row i of
// each descriptor matrix belongs to left_points[i] / right_points[i].
struct DescriptorFrame {
  std::vector<cv::Point2f> left_points, right_points;
  cv::Mat left_descriptors, right_descriptors;
  size_t num_left_keypoints = 0;
};

// ORB or SIFT on both images (bucketed on the left), matched along the rows:
// best descriptor within the disparity range and +-2 rows, Lowe ratio test,
// mutual best, then the right column refined to subpixel by a row search.
DescriptorFrame DetectAndMatchStereo(const cv::Mat& left, const cv::Mat& right,
                                     const StereoOdometryOptions& options, ThreadPool* pool);

// Where each reference point is expected in the current frame (left and
// right image), and how far from it a match may lie. A point without a
// prediction (NaN: no depth, or expected off the image) matches nothing.
struct TemporalPrediction {
  std::vector<cv::Point2f> left, right;
  float radius_px = 0.f;
};

// Temporal matches (reference index, current index) that close the circle
// left(ref) -> left(t) -> right(t) -> right(ref) -> left(ref): both temporal
// matches pass the ratio test and agree on the pair. With a prediction
// (non-null, one entry per reference point), the candidates of each search,
// and so the second best of the ratio test, are only those within its
// radius: a prediction removes the look-alikes elsewhere in the image.
std::vector<std::pair<int, int>> MatchTemporalCircular(const DescriptorFrame& ref,
                                                       const DescriptorFrame& cur,
                                                       const StereoOdometryOptions& options,
                                                       const TemporalPrediction* prediction);

}  // namespace vo::internal

#endif  // VO_CORE_SRC_DESCRIPTOR_TRACKER_H_
