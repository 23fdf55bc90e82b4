#ifndef VO_CORE_SRC_WARPED_TRACKER_H_
#define VO_CORE_SRC_WARPED_TRACKER_H_

#include <Eigen/Core>
#include <opencv2/core.hpp>

namespace vo::internal {

// Finds where the patch of `ref` around `ref_point` lies in `cur` when the
// patch changes shape between the two images. `warp` maps an offset from
// ref_point in the reference image to the offset in the current image (the
// local Jacobian of the predicted image motion). The template is the
// reference patch resampled through that warp, so a patch that grows by a
// quarter, as a near surface does at speed, is compared with what it has
// become; pyramidal KLT compares it unscaled and drifts or fails.
//
// Translation-only Gauss-Newton (inverse compositional: the template's
// gradients are computed once) on mean-free patches of (2 radius + 1)^2
// pixels at full resolution, starting at *cur_point, so the start must be
// within a few pixels (a motion estimate's prediction). Returns false, with
// *cur_point unchanged, when the patch has too little texture, leaves either
// image, or moves more than max_shift_px from the start.
bool TrackWarpedPatch(const cv::Mat& ref, const cv::Mat& cur, cv::Point2f ref_point,
                      const Eigen::Matrix2d& warp, int radius, float max_shift_px,
                      cv::Point2f* cur_point);

}  // namespace vo::internal

#endif  // VO_CORE_SRC_WARPED_TRACKER_H_
