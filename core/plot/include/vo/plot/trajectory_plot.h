#ifndef VO_PLOT_TRAJECTORY_PLOT_H_
#define VO_PLOT_TRAJECTORY_PLOT_H_

#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "vo/core/rigid3.h"

namespace vo {

struct PlotOptions {
  int width_px = 1000;
  int height_px = 800;  // the top view; the error panel is added below it.
  // Height of the per-frame position error panel drawn below the top view when
  // ground truth is given: the image is height_px + error_panel_height_px tall.
  int error_panel_height_px = 250;
  // Line colours (BGR). The error curve uses the estimate colour.
  cv::Scalar estimate_bgr = cv::Scalar(200, 80, 0);
  cv::Scalar ground_truth_bgr = cv::Scalar(0, 150, 0);
  std::string title = "stereo-vo trajectory (top view, x-z)";
};

// Top view (x right, z up the page) of the estimate and, if not empty, the
// ground truth, with metre axes, a grid and a legend; with ground truth a
// panel of per-frame position error is drawn below. Equal axis scales.
absl::StatusOr<cv::Mat> RenderTrajectoryPlot(const std::vector<Rigid3d>& estimate,
                                             const std::vector<Rigid3d>& ground_truth,
                                             const PlotOptions& options = {});
absl::Status WriteTrajectoryPlot(const std::string& png_path, const std::vector<Rigid3d>& estimate,
                                 const std::vector<Rigid3d>& ground_truth,
                                 const PlotOptions& options = {});

}  // namespace vo

#endif  // VO_PLOT_TRAJECTORY_PLOT_H_
