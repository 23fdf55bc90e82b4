#ifndef VO_CORE_EVALUATION_H_
#define VO_CORE_EVALUATION_H_

#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "vo/core/rigid3.h"

namespace vo {

struct EvaluationOptions {
  // Segment lengths in metres; the KITTI devkit uses 100, 200, ..., 800.
  std::vector<double> segment_lengths_m = {100, 200, 300, 400, 500, 600, 700, 800};
  // A segment starts every this many frames (devkit: 10).
  int step_frames = 10;
};

struct EvaluationResult {
  int num_frames = 0;
  int num_segments = 0;
  // Devkit metric: relative-pose errors of every segment divided by its
  // nominal length, averaged over all segments. Empty when num_segments == 0.
  std::optional<double> t_err_pct;
  std::optional<double> r_err_deg_per_m;
  double ate_rmse_m = 0.0;               // positions compared as they are.
  double ate_aligned_rmse_m = 0.0;       // after the best SE(3) alignment (Horn/Umeyama, no scale).
  double final_err_m = 0.0;              // |p_est(last) - p_gt(last)|.
  std::vector<double> position_error_m;  // per frame, unaligned.
};

// Compares world_from_cam trajectories frame by frame over the first
// min(gt, estimate) frames. InvalidArgument when fewer than 2 frames are
// common, the estimate is longer than the ground truth, a length is <= 0,
// or a pose is not finite.
absl::StatusOr<EvaluationResult> EvaluateTrajectory(const std::vector<Rigid3d>& ground_truth,
                                                    const std::vector<Rigid3d>& estimate,
                                                    const EvaluationOptions& options = {});

// "10,20,30" -> {10, 20, 30}; InvalidArgument on a bad or non-positive entry.
absl::StatusOr<std::vector<double>> ParseSegmentLengths(const std::string& csv);

}  // namespace vo

#endif  // VO_CORE_EVALUATION_H_
