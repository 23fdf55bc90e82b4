#ifndef VO_CORE_SRC_STEREO_MATCHER_H_
#define VO_CORE_SRC_STEREO_MATCHER_H_

#include <cstdint>
#include <opencv2/core.hpp>
#include <vector>

#include "thread_pool.h"
#include "vo/core/options.h"

namespace vo::internal {

// Sparse stereo on a rectified pair: for each left point, search its row in
// the right image over [min_disparity, max_disparity] with zero-mean SAD
// (robust to the exposure difference between the two cameras), refuse
// ambiguous minima (uniqueness ratio), check left-right consistency by
// searching back from the best right position, and interpolate the minimum
// with a parabola. Writes the subpixel right column, or NaN for no match.
void MatchAlongRows(const cv::Mat& left, const cv::Mat& right,
                    const std::vector<cv::Point2f>& left_points, const StereoMatchOptions& options,
                    ThreadPool* pool, std::vector<float>* right_u);

// Row search restricted to [guess - radius, guess + radius] (no uniqueness
// test): the subpixel right column, or NaN. Used to close the circular check
// for tracked points.
float MatchNearGuess(const cv::Mat& left, const cv::Mat& right, cv::Point2f left_point,
                     float right_u_guess, int radius, const StereoMatchOptions& options);

// Subpixel right column for a left point by Gauss-Newton along the row on
// zero-mean patches of (2 radius + 1)^2 pixels, bilinearly sampled: unlike
// plain Lucas-Kanade it is blind to the brightness offset between the two
// cameras, which would otherwise bias every match on an edge. Starts at
// right_u_guess; NaN when it does not converge within max_shift_px of it.
float RefineAlongRow(const cv::Mat& left, const cv::Mat& right, cv::Point2f left_point,
                     float right_u_guess, int radius, float max_shift_px);

// The grey level of a CV_8U image at (x, y) by bilinear interpolation. The
// caller keeps (x, y) at least one pixel inside the right and bottom borders.
inline float SampleBilinear(const cv::Mat& image, float x, float y) {
  const int x0 = static_cast<int>(x), y0 = static_cast<int>(y);
  const float ax = x - x0, ay = y - y0;
  const uint8_t* r0 = image.ptr<uint8_t>(y0) + x0;
  const uint8_t* r1 = image.ptr<uint8_t>(y0 + 1) + x0;
  return (1.f - ay) * ((1.f - ax) * r0[0] + ax * r0[1]) + ay * ((1.f - ax) * r1[0] + ax * r1[1]);
}

// Dense disparity (StereoBM / StereoSGBM) of the left image in pixels, CV_32F,
// invalid pixels <= 0.
cv::Mat ComputeDenseDisparity(const cv::Mat& left, const cv::Mat& right, DepthSource source,
                              const DenseStereoOptions& options);

// Disparity at a subpixel location from a CV_32F map: nearest valid value of
// the 2x2 neighbourhood average, or NaN.
float SampleDisparity(const cv::Mat& disparity, cv::Point2f p);

}  // namespace vo::internal

#endif  // VO_CORE_SRC_STEREO_MATCHER_H_
