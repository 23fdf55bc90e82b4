#include "vo/plot/trajectory_plot.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <system_error>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"

namespace vo {
namespace {

// Smallest extent shown on either axis. A trajectory of one pose, or of
// identical poses, has zero extent; without a floor the scale would be
// infinite. 1 m is about the smallest motion worth looking at for a car or a
// robot.
constexpr double kMinExtentM = 1.0;
// Smallest error range of the error panel, for a perfect estimate.
constexpr double kMinErrorRangeM = 0.1;
// Share of the plot area left free around the data so lines do not touch
// the frame.
constexpr double kPadding = 0.05;

constexpr int kMinWidthPx = 300;
constexpr int kMinHeightPx = 200;
constexpr int kMinPanelHeightPx = 100;
// Keeps a typo in the options from allocating gigabytes.
constexpr int kMaxSidePx = 10000;

const cv::Scalar kWhite(255, 255, 255);
const cv::Scalar kBlack(0, 0, 0);
const cv::Scalar kTextColor(40, 40, 40);
const cv::Scalar kGridColor(225, 225, 225);
const cv::Scalar kFrameColor(120, 120, 120);
constexpr int kFont = cv::FONT_HERSHEY_SIMPLEX;
constexpr double kTickFontScale = 0.42;
constexpr double kLabelFontScale = 0.5;
constexpr double kTitleFontScale = 0.6;

// Margins of a plot area inside its panel: room for the title, tick labels
// and the axis labels.
constexpr int kMarginLeft = 90;
constexpr int kMarginRight = 20;
constexpr int kMarginTop = 40;
constexpr int kMarginBottom = 50;

// 1, 2 or 5 times a power of ten, at least `raw`: grid spacings that are easy
// to read off.
double NiceStep(double raw) {
  if (!(raw > 0.0) || !std::isfinite(raw)) return 1.0;
  const double magnitude = std::pow(10.0, std::floor(std::log10(raw)));
  const double fraction = raw / magnitude;
  double nice = 10.0;
  if (fraction <= 1.0) {
    nice = 1.0;
  } else if (fraction <= 2.0) {
    nice = 2.0;
  } else if (fraction <= 5.0) {
    nice = 5.0;
  }
  return nice * magnitude;
}

// Enough decimals to tell neighbouring ticks apart ("0.05" for step 0.05, "20"
// for step 20).
std::string FormatTick(double value, double step) {
  const int decimals = std::max(0, static_cast<int>(-std::floor(std::log10(step) + 1e-9)));
  // Avoid printing "-0".
  if (std::abs(value) < 0.5 * step) value = 0.0;
  return absl::StrFormat("%.*f", decimals, value);
}

void PutText(cv::Mat* image, const std::string& text, cv::Point origin, double scale,
             const cv::Scalar& color = kTextColor) {
  cv::putText(*image, text, origin, kFont, scale, color, 1, cv::LINE_AA);
}

cv::Size TextSize(const std::string& text, double scale) {
  int baseline = 0;
  return cv::getTextSize(text, kFont, scale, 1, &baseline);
}

// Draws `text` rotated by 90 degrees (reading bottom to top) centred on
// `center`: OpenCV's putText only writes horizontally.
void PutVerticalText(cv::Mat* image, const std::string& text, cv::Point center, double scale) {
  const cv::Size size = TextSize(text, scale);
  cv::Mat horizontal(size.height + 8, size.width + 4, CV_8UC3, kWhite);
  PutText(&horizontal, text, cv::Point(2, size.height + 3), scale);
  cv::Mat vertical;
  cv::rotate(horizontal, vertical, cv::ROTATE_90_COUNTERCLOCKWISE);
  cv::Rect roi(center.x - vertical.cols / 2, center.y - vertical.rows / 2, vertical.cols,
               vertical.rows);
  roi &= cv::Rect(0, 0, image->cols, image->rows);
  if (roi.area() == 0) return;
  vertical(cv::Rect(0, 0, roi.width, roi.height)).copyTo((*image)(roi));
}

// Maps data coordinates to pixels of a plot area: u grows right with `a`, v
// grows up the page with `b`.
struct Axes {
  cv::Rect area;
  double a_min = 0.0, a_max = 1.0;
  double b_min = 0.0, b_max = 1.0;

  cv::Point ToPixel(double a, double b) const {
    const double u = area.x + (a - a_min) / (a_max - a_min) * area.width;
    const double v = area.y + area.height - (b - b_min) / (b_max - b_min) * area.height;
    return cv::Point(static_cast<int>(std::lround(u)), static_cast<int>(std::lround(v)));
  }
};

// Grid lines with tick labels every `a_step` / `b_step`, the frame and the
// axis labels.
void DrawGrid(cv::Mat* image, const Axes& axes, double a_step, double b_step,
              const std::string& a_label, const std::string& b_label) {
  const cv::Rect& r = axes.area;
  for (double k = std::ceil(axes.a_min / a_step); k * a_step <= axes.a_max; ++k) {
    const double a = k * a_step;
    const int u = axes.ToPixel(a, axes.b_min).x;
    cv::line(*image, cv::Point(u, r.y), cv::Point(u, r.y + r.height), kGridColor, 1);
    const std::string label = FormatTick(a, a_step);
    const cv::Size size = TextSize(label, kTickFontScale);
    PutText(image, label, cv::Point(u - size.width / 2, r.y + r.height + 6 + size.height),
            kTickFontScale);
  }
  for (double k = std::ceil(axes.b_min / b_step); k * b_step <= axes.b_max; ++k) {
    const double b = k * b_step;
    const int v = axes.ToPixel(axes.a_min, b).y;
    cv::line(*image, cv::Point(r.x, v), cv::Point(r.x + r.width, v), kGridColor, 1);
    const std::string label = FormatTick(b, b_step);
    const cv::Size size = TextSize(label, kTickFontScale);
    PutText(image, label, cv::Point(r.x - 6 - size.width, v + size.height / 2), kTickFontScale);
  }
  cv::rectangle(*image, r, kFrameColor, 1);

  const cv::Size a_size = TextSize(a_label, kLabelFontScale);
  PutText(image, a_label, cv::Point(r.x + r.width / 2 - a_size.width / 2, r.y + r.height + 40),
          kLabelFontScale);
  PutVerticalText(image, b_label, cv::Point(r.x - kMarginLeft + 18, r.y + r.height / 2),
                  kLabelFontScale);
}

void DrawPath(cv::Mat* image, const Axes& axes, const std::vector<cv::Point2d>& path,
              const cv::Scalar& color) {
  if (path.empty()) return;
  std::vector<cv::Point> pixels;
  pixels.reserve(path.size());
  for (const cv::Point2d& p : path) pixels.push_back(axes.ToPixel(p.x, p.y));
  // LINE_8 rather than LINE_AA: the lines keep their exact colour, so they
  // stay distinguishable where they cross (and are easy to find in tests).
  if (pixels.size() == 1) {
    cv::circle(*image, pixels[0], 2, color, cv::FILLED, cv::LINE_8);
  } else {
    cv::polylines(*image, pixels, /*isClosed=*/false, color, 2, cv::LINE_8);
  }
}

std::vector<cv::Point2d> TopView(const std::vector<Rigid3d>& poses) {
  std::vector<cv::Point2d> points;
  points.reserve(poses.size());
  for (const Rigid3d& pose : poses) {
    points.emplace_back(pose.translation.x(), pose.translation.z());
  }
  return points;
}

// Centres [lo, hi] in a range of at least `min_extent`.
void EnsureExtent(double min_extent, double* lo, double* hi) {
  if (*hi - *lo >= min_extent) return;
  const double mid = 0.5 * (*lo + *hi);
  *lo = mid - 0.5 * min_extent;
  *hi = mid + 0.5 * min_extent;
}

void DrawTopView(cv::Mat* image, const cv::Rect& panel, const std::vector<Rigid3d>& estimate,
                 const std::vector<Rigid3d>& ground_truth, const PlotOptions& options) {
  const std::vector<cv::Point2d> est = TopView(estimate);
  const std::vector<cv::Point2d> gt = TopView(ground_truth);

  double x_min = est[0].x, x_max = est[0].x, z_min = est[0].y, z_max = est[0].y;
  for (const auto* path : {&est, &gt}) {
    for (const cv::Point2d& p : *path) {
      x_min = std::min(x_min, p.x);
      x_max = std::max(x_max, p.x);
      z_min = std::min(z_min, p.y);
      z_max = std::max(z_max, p.y);
    }
  }
  EnsureExtent(kMinExtentM, &x_min, &x_max);
  EnsureExtent(kMinExtentM, &z_min, &z_max);

  Axes axes;
  axes.area =
      cv::Rect(panel.x + kMarginLeft, panel.y + kMarginTop,
               panel.width - kMarginLeft - kMarginRight, panel.height - kMarginTop - kMarginBottom);
  // Equal scales: one metre is the same number of pixels on both axes, so
  // turns keep their shape. The tighter axis sets the scale and the other one
  // is widened around its centre.
  const double scale_px_per_m =
      (1.0 - 2.0 * kPadding) *
      std::min(axes.area.width / (x_max - x_min), axes.area.height / (z_max - z_min));
  const double x_mid = 0.5 * (x_min + x_max);
  const double z_mid = 0.5 * (z_min + z_max);
  const double half_width_m = 0.5 * axes.area.width / scale_px_per_m;
  const double half_height_m = 0.5 * axes.area.height / scale_px_per_m;
  axes.a_min = x_mid - half_width_m;
  axes.a_max = x_mid + half_width_m;
  axes.b_min = z_mid - half_height_m;
  axes.b_max = z_mid + half_height_m;

  // One spacing for both axes keeps the grid square.
  const double step = NiceStep(2.0 * std::max(half_width_m, half_height_m) / 10.0);
  DrawGrid(image, axes, step, step, "x [m]", "z [m]");

  DrawPath(image, axes, gt, options.ground_truth_bgr);
  DrawPath(image, axes, est, options.estimate_bgr);
  // A ring, not a disc, so the first metres of both paths stay visible.
  const cv::Point start = axes.ToPixel(est[0].x, est[0].y);
  cv::circle(*image, start, 6, kBlack, 2, cv::LINE_AA);

  const std::string& title = options.title;
  PutText(image, title,
          cv::Point(panel.x + panel.width / 2 - TextSize(title, kTitleFontScale).width / 2,
                    panel.y + 25),
          kTitleFontScale);

  // Legend in the top-left corner of the plot area, drawn last so it stays
  // readable over the lines.
  struct Entry {
    std::string label;
    cv::Scalar color;
    bool marker;
  };
  std::vector<Entry> entries = {{"estimate", options.estimate_bgr, false}};
  if (!gt.empty()) entries.push_back({"ground truth", options.ground_truth_bgr, false});
  entries.push_back({"start", kBlack, true});
  const int row_height = 20;
  const cv::Rect box(axes.area.x + 10, axes.area.y + 10, 150,
                     row_height * static_cast<int>(entries.size()) + 10);
  cv::rectangle(*image, box, kWhite, cv::FILLED);
  cv::rectangle(*image, box, kFrameColor, 1);
  for (size_t i = 0; i < entries.size(); ++i) {
    const int y = box.y + 15 + row_height * static_cast<int>(i);
    if (entries[i].marker) {
      cv::circle(*image, cv::Point(box.x + 22, y), 6, entries[i].color, 2, cv::LINE_AA);
    } else {
      cv::line(*image, cv::Point(box.x + 8, y), cv::Point(box.x + 36, y), entries[i].color, 2,
               cv::LINE_8);
    }
    PutText(image, entries[i].label, cv::Point(box.x + 46, y + 5), kLabelFontScale);
  }
}

void DrawErrorPanel(cv::Mat* image, const cv::Rect& panel, const std::vector<Rigid3d>& estimate,
                    const std::vector<Rigid3d>& ground_truth, const PlotOptions& options) {
  const size_t n = std::min(estimate.size(), ground_truth.size());
  std::vector<cv::Point2d> curve;
  curve.reserve(n);
  double max_error = 0.0;
  for (size_t i = 0; i < n; ++i) {
    const double error = (estimate[i].translation - ground_truth[i].translation).norm();
    curve.emplace_back(static_cast<double>(i), error);
    max_error = std::max(max_error, error);
  }

  Axes axes;
  axes.area =
      cv::Rect(panel.x + kMarginLeft, panel.y + kMarginTop,
               panel.width - kMarginLeft - kMarginRight, panel.height - kMarginTop - kMarginBottom);
  axes.a_min = 0.0;
  axes.a_max = std::max(1.0, static_cast<double>(n) - 1.0);
  const double b_step = NiceStep(std::max(max_error, kMinErrorRangeM) / 4.0);
  axes.b_min = 0.0;
  axes.b_max = b_step * std::max(1.0, std::ceil(max_error / b_step));
  // Frame indices are integers: never a step below one frame.
  const double a_step = std::max(1.0, NiceStep(axes.a_max / 8.0));
  DrawGrid(image, axes, a_step, b_step, "frame", "error [m]");
  DrawPath(image, axes, curve, options.estimate_bgr);

  const std::string title = "position error per frame (m, no alignment)";
  PutText(image, title,
          cv::Point(panel.x + panel.width / 2 - TextSize(title, kLabelFontScale).width / 2,
                    panel.y + 25),
          kLabelFontScale);
}

absl::Status CheckOptions(const PlotOptions& options, bool with_panel) {
  if (options.width_px < kMinWidthPx || options.width_px > kMaxSidePx) {
    return absl::InvalidArgumentError(absl::StrCat("plot width_px must be in [", kMinWidthPx, ", ",
                                                   kMaxSidePx, "], got ", options.width_px));
  }
  if (options.height_px < kMinHeightPx || options.height_px > kMaxSidePx) {
    return absl::InvalidArgumentError(absl::StrCat("plot height_px must be in [", kMinHeightPx,
                                                   ", ", kMaxSidePx, "], got ", options.height_px));
  }
  if (with_panel && (options.error_panel_height_px < kMinPanelHeightPx ||
                     options.error_panel_height_px > kMaxSidePx)) {
    return absl::InvalidArgumentError(absl::StrCat("plot error_panel_height_px must be in [",
                                                   kMinPanelHeightPx, ", ", kMaxSidePx, "], got ",
                                                   options.error_panel_height_px));
  }
  return absl::OkStatus();
}

absl::Status CheckPoses(const std::vector<Rigid3d>& poses, const char* name) {
  for (size_t i = 0; i < poses.size(); ++i) {
    if (!poses[i].IsFinite()) {
      return absl::InvalidArgumentError(absl::StrCat(name, " pose ", i, " is not finite"));
    }
  }
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<cv::Mat> RenderTrajectoryPlot(const std::vector<Rigid3d>& estimate,
                                             const std::vector<Rigid3d>& ground_truth,
                                             const PlotOptions& options) {
  const bool with_panel = !ground_truth.empty();
  if (absl::Status s = CheckOptions(options, with_panel); !s.ok()) return s;
  if (estimate.empty()) {
    return absl::InvalidArgumentError("cannot plot an empty estimate");
  }
  if (absl::Status s = CheckPoses(estimate, "estimate"); !s.ok()) return s;
  if (absl::Status s = CheckPoses(ground_truth, "ground-truth"); !s.ok()) return s;

  const int total_height = options.height_px + (with_panel ? options.error_panel_height_px : 0);
  cv::Mat image(total_height, options.width_px, CV_8UC3, kWhite);
  DrawTopView(&image, cv::Rect(0, 0, options.width_px, options.height_px), estimate, ground_truth,
              options);
  if (with_panel) {
    DrawErrorPanel(&image,
                   cv::Rect(0, options.height_px, options.width_px, options.error_panel_height_px),
                   estimate, ground_truth, options);
  }
  return image;
}

absl::Status WriteTrajectoryPlot(const std::string& png_path, const std::vector<Rigid3d>& estimate,
                                 const std::vector<Rigid3d>& ground_truth,
                                 const PlotOptions& options) {
  // imwrite picks the encoder from the extension; insist on PNG so the file
  // is what its caller asked for (lossless, readable everywhere).
  if (!absl::EndsWithIgnoreCase(png_path, ".png")) {
    return absl::InvalidArgumentError(absl::StrCat("plot path '", png_path, "' must end in .png"));
  }
  const std::filesystem::path parent = std::filesystem::path(png_path).parent_path();
  std::error_code ec;
  if (!parent.empty() && !std::filesystem::is_directory(parent, ec)) {
    return absl::NotFoundError(
        absl::StrCat("folder '", parent.string(), "' for the plot does not exist"));
  }
  absl::StatusOr<cv::Mat> image = RenderTrajectoryPlot(estimate, ground_truth, options);
  if (!image.ok()) return image.status();
  bool written = false;
  try {
    written = cv::imwrite(png_path, *image);
  } catch (const cv::Exception& e) {
    return absl::InternalError(absl::StrCat("could not write plot '", png_path, "': ", e.what()));
  }
  if (!written) {
    return absl::InternalError(absl::StrCat("could not write plot '", png_path, "'"));
  }
  return absl::OkStatus();
}

}  // namespace vo
