// Whole-image shift between two frames, for re-seeding tracking after a turn
// moved everything further than the KLT pyramid searches.
#ifndef VO_CORE_SRC_IMAGE_SHIFT_H_
#define VO_CORE_SRC_IMAGE_SHIFT_H_

#include <opencv2/core.hpp>
#include <vector>

namespace vo {
namespace internal {

// The shifts s, strongest first, for which `to`(x) ~ `from`(x - s): the
// highest peaks of the phase correlation of the two (grey, same size) images,
// computed at `scale` of their resolution and returned in full-resolution
// pixels. More than one, because a repetitive texture or a near wall can
// outvote the shift of the scene as a whole; the caller tries them in turn.
// Peaks below `min_relative_peak` of the strongest are dropped.
std::vector<cv::Point2d> ImageShiftCandidates(const cv::Mat& from, const cv::Mat& to,
                                              int max_candidates, double scale = 0.25,
                                              double min_relative_peak = 0.3);

// The rotation curr_from_ref = Ry(yaw) * Rx(pitch) about the camera centre
// (x right, y down, z forward): a positive yaw moves far points right in the
// image (the camera turned left), a positive pitch moves them up.
struct RotationCandidate {
  double yaw_rad = 0.0;
  double pitch_rad = 0.0;
};

// Rotations, most likely first, that best align `from` with `to` (grey
// images of one pinhole camera with focal lengths fx, fy and principal point
// cx, cy). A yaw does not shift a pinhole image uniformly (at KITTI's 80 deg
// field of view, a 20 deg turn moves the centre 260 px, the edges 350 and 660),
// so both are first warped onto a cylinder around the camera's y axis, where
// a yaw is one shift, and phase-correlated there (ImageShiftCandidates).
std::vector<RotationCandidate> RotationCandidates(const cv::Mat& from, const cv::Mat& to, double fx,
                                                  double fy, double cx, double cy,
                                                  int max_candidates, double scale = 0.25);

}  // namespace internal
}  // namespace vo

#endif  // VO_CORE_SRC_IMAGE_SHIFT_H_
