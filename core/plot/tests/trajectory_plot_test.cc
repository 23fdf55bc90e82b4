#include "vo/plot/trajectory_plot.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <limits>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <string>
#include <vector>

#include "test_support.h"

namespace vo {
namespace {

using ::testing::HasSubstr;

// A quarter circle of radius 40 m in the x-z plane, and a copy drifting
// outwards by 2 %.
std::vector<Rigid3d> Arc(int num_poses, double scale) {
  std::vector<Rigid3d> poses;
  for (int i = 0; i < num_poses; ++i) {
    const double a = 0.5 * M_PI * i / (num_poses - 1);
    poses.emplace_back(Eigen::Quaterniond::Identity(),
                       scale * Eigen::Vector3d(40 * (1 - std::cos(a)), 0, 40 * std::sin(a)));
  }
  return poses;
}

// Number of pixels in `region` of exactly `color`.
int CountColor(const cv::Mat& image, const cv::Rect& region, const cv::Scalar& color) {
  const cv::Vec3b bgr(static_cast<uint8_t>(color[0]), static_cast<uint8_t>(color[1]),
                      static_cast<uint8_t>(color[2]));
  int count = 0;
  for (int v = region.y; v < region.y + region.height; ++v) {
    for (int u = region.x; u < region.x + region.width; ++u) {
      if (image.at<cv::Vec3b>(v, u) == bgr) ++count;
    }
  }
  return count;
}

// Bounding box of the pixels of `color` in `region`.
cv::Rect ColorBounds(const cv::Mat& image, const cv::Rect& region, const cv::Scalar& color) {
  const cv::Vec3b bgr(static_cast<uint8_t>(color[0]), static_cast<uint8_t>(color[1]),
                      static_cast<uint8_t>(color[2]));
  int u_min = image.cols, u_max = -1, v_min = image.rows, v_max = -1;
  for (int v = region.y; v < region.y + region.height; ++v) {
    for (int u = region.x; u < region.x + region.width; ++u) {
      if (image.at<cv::Vec3b>(v, u) != bgr) continue;
      u_min = std::min(u_min, u);
      u_max = std::max(u_max, u);
      v_min = std::min(v_min, v);
      v_max = std::max(v_max, v);
    }
  }
  if (u_max < 0) return cv::Rect();
  return cv::Rect(u_min, v_min, u_max - u_min + 1, v_max - v_min + 1);
}

TEST(RenderTrajectoryPlot, DrawsEstimateAndGroundTruthWithErrorPanel) {
  const PlotOptions options;
  const std::vector<Rigid3d> gt = Arc(200, 1.0);
  const std::vector<Rigid3d> est = Arc(200, 1.02);
  const absl::StatusOr<cv::Mat> image = RenderTrajectoryPlot(est, gt, options);
  ASSERT_TRUE(image.ok()) << image.status();
  ASSERT_EQ(image->type(), CV_8UC3);
  EXPECT_EQ(image->cols, options.width_px);
  EXPECT_EQ(image->rows, options.height_px + options.error_panel_height_px);

  const cv::Rect top(0, 0, options.width_px, options.height_px);
  const cv::Rect panel(0, options.height_px, options.width_px, options.error_panel_height_px);
  // Mostly white background.
  EXPECT_EQ(image->at<cv::Vec3b>(2, 2), cv::Vec3b(255, 255, 255));
  EXPECT_GT(CountColor(*image, top, cv::Scalar(255, 255, 255)), top.area() / 2);
  // Both paths, each drawn in its own colour (the legend adds a few pixels).
  EXPECT_GT(CountColor(*image, top, options.estimate_bgr), 300);
  EXPECT_GT(CountColor(*image, top, options.ground_truth_bgr), 300);
  // The error curve lies in the panel.
  EXPECT_GT(CountColor(*image, panel, options.estimate_bgr), 100);
}

TEST(RenderTrajectoryPlot, AxesHaveEqualScales) {
  // A straight drive 100 m to the right and 20 m forward: drawn with equal
  // scales, its bounding box is five times wider than tall, and z = 20 m is
  // above z = 0 (z up the page).
  const PlotOptions options;
  std::vector<Rigid3d> est;
  for (int i = 0; i <= 100; ++i) {
    est.emplace_back(Eigen::Quaterniond::Identity(), Eigen::Vector3d(i, 0, 0.2 * i));
  }
  const absl::StatusOr<cv::Mat> image = RenderTrajectoryPlot(est, {}, options);
  ASSERT_TRUE(image.ok()) << image.status();
  // Exclude the legend in the top-left corner of the plot area.
  const cv::Rect region(0, options.height_px / 4, options.width_px, options.height_px * 3 / 4);
  const cv::Rect bounds = ColorBounds(*image, region, options.estimate_bgr);
  ASSERT_GT(bounds.width, 500);
  // The 2 px line adds about a pixel at each end.
  EXPECT_NEAR(static_cast<double>(bounds.height - 2) / (bounds.width - 2), 0.2, 0.005);
  // The left end (x = 0, z = 0) is the lower one.
  const int v_left_end =
      ColorBounds(*image, cv::Rect(bounds.x, region.y, 3, region.height), options.estimate_bgr).y;
  const int v_right_end =
      ColorBounds(*image, cv::Rect(bounds.br().x - 3, region.y, 3, region.height),
                  options.estimate_bgr)
          .y;
  EXPECT_GT(v_left_end, v_right_end + 100);
}

TEST(RenderTrajectoryPlot, WithoutGroundTruthHasNoPanel) {
  PlotOptions options;
  options.width_px = 640;
  options.height_px = 480;
  const absl::StatusOr<cv::Mat> image = RenderTrajectoryPlot(Arc(50, 1.0), {}, options);
  ASSERT_TRUE(image.ok()) << image.status();
  EXPECT_EQ(image->size(), cv::Size(640, 480));
  EXPECT_GT(CountColor(*image, cv::Rect(0, 0, 640, 480), options.estimate_bgr), 200);
  EXPECT_EQ(CountColor(*image, cv::Rect(0, 0, 640, 480), options.ground_truth_bgr), 0);
}

TEST(RenderTrajectoryPlot, DegenerateInputs) {
  const PlotOptions options;
  // One pose, identical poses, a line along a single axis, far from the
  // origin: a minimum extent keeps the scale finite.
  const std::vector<std::vector<Rigid3d>> inputs = {
      {Rigid3d()},
      std::vector<Rigid3d>(20, Rigid3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(3, 1, -2))),
      {Rigid3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(0, 0, 0)),
       Rigid3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(0, 0, 500))},
      {Rigid3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(1e6, 0, -1e6))},
  };
  for (const std::vector<Rigid3d>& poses : inputs) {
    for (const bool with_gt : {false, true}) {
      const absl::StatusOr<cv::Mat> image =
          RenderTrajectoryPlot(poses, with_gt ? poses : std::vector<Rigid3d>{}, options);
      ASSERT_TRUE(image.ok()) << image.status();
      EXPECT_EQ(image->rows, options.height_px + (with_gt ? options.error_panel_height_px : 0));
      EXPECT_GT(CountColor(*image, cv::Rect(0, 0, options.width_px, options.height_px),
                           options.estimate_bgr),
                0);
    }
  }
  // Ground truth longer than the estimate: the panel covers common frames.
  EXPECT_TRUE(RenderTrajectoryPlot(Arc(10, 1.0), Arc(30, 1.0), options).ok());
}

TEST(RenderTrajectoryPlot, RejectsBadInput) {
  const absl::StatusOr<cv::Mat> empty = RenderTrajectoryPlot({}, {}, {});
  EXPECT_EQ(empty.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(empty.status().message()), HasSubstr("empty estimate"));

  std::vector<Rigid3d> nan = Arc(5, 1.0);
  nan[3].translation.z() = std::numeric_limits<double>::quiet_NaN();
  const absl::StatusOr<cv::Mat> bad = RenderTrajectoryPlot(nan, {}, {});
  EXPECT_THAT(std::string(bad.status().message()), HasSubstr("estimate pose 3 is not finite"));

  PlotOptions tiny;
  tiny.width_px = 10;
  const absl::StatusOr<cv::Mat> small = RenderTrajectoryPlot(Arc(5, 1.0), {}, tiny);
  EXPECT_EQ(small.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(small.status().message()), HasSubstr("width_px"));
}

TEST(WriteTrajectoryPlot, WritesAPngThatDecodes) {
  const std::string dir = testing::MakeTempDir("plot");
  const std::string path = dir + "/trajectory.png";
  PlotOptions options;
  options.width_px = 800;
  options.height_px = 600;
  ASSERT_TRUE(WriteTrajectoryPlot(path, Arc(100, 1.02), Arc(100, 1.0), options).ok());
  const cv::Mat decoded = cv::imread(path, cv::IMREAD_COLOR);
  ASSERT_FALSE(decoded.empty());
  EXPECT_EQ(decoded.size(), cv::Size(800, 600 + options.error_panel_height_px));
  const absl::StatusOr<cv::Mat> rendered =
      RenderTrajectoryPlot(Arc(100, 1.02), Arc(100, 1.0), options);
  ASSERT_TRUE(rendered.ok());
  EXPECT_EQ(cv::norm(decoded, *rendered, cv::NORM_INF), 0.0);

  const absl::Status missing =
      WriteTrajectoryPlot(dir + "/no/such/dir/plot.png", Arc(5, 1.0), {}, options);
  EXPECT_EQ(missing.code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(std::string(missing.message()), HasSubstr(dir + "/no/such/dir"));
  const absl::Status not_png = WriteTrajectoryPlot(dir + "/plot.jpg", Arc(5, 1.0), {}, options);
  EXPECT_EQ(not_png.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(not_png.message()), HasSubstr(".png"));
}

}  // namespace
}  // namespace vo
