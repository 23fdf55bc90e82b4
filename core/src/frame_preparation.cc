// The first step of Track(): check the frame, then build what every later
// step reads (gain-corrected KLT pyramids or descriptors, dense disparity).
#include <algorithm>
#include <cmath>
#include <functional>
#include <opencv2/video/tracking.hpp>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "stereo_matcher.h"
#include "stereo_odometry_impl.h"

namespace vo {
namespace {

// Auto-exposure changes the brightness of whole frames, and Lucas-Kanade has
// no gain term: a 30 % jump biases every track. The pyramids KLT sees are
// therefore scaled so that their median grey level follows the reference's,
// within these bounds (beyond them the frame is too different to trust a
// global gain). Below kMinGainChange nothing is scaled, so steady exposure
// costs nothing and gives the same tracks as before.
constexpr double kMaxGainCorrection = 1.6;
constexpr double kMinGainChange = 0.03;

// Median grey level of an 8-bit image from a subsampled histogram (every 4th
// pixel of every 4th row: plenty for a global statistic).
double MedianGrey(const cv::Mat& image) {
  int hist[256] = {0};
  int count = 0;
  for (int y = 0; y < image.rows; y += 4) {
    const uint8_t* row = image.ptr<uint8_t>(y);
    for (int x = 0; x < image.cols; x += 4, ++count) ++hist[row[x]];
  }
  int acc = 0;
  for (int v = 0; v < 256; ++v) {
    acc += hist[v];
    if (2 * acc >= count) return std::max(1, v);
  }
  return 255.0;
}

// The gain that brings `current_median` to `reference_median`, or 1 when the
// change is too small to matter or too large to be exposure alone.
double ExposureGain(double reference_median, double current_median) {
  if (!(reference_median > 0.0) || !(current_median > 0.0)) return 1.0;
  const double g = reference_median / current_median;
  if (std::abs(g - 1.0) < kMinGainChange) return 1.0;
  return std::clamp(g, 1.0 / kMaxGainCorrection, kMaxGainCorrection);
}

absl::Status CheckImage(const cv::Mat& image, const char* name, const cv::Size& expected) {
  if (image.empty()) return absl::InvalidArgumentError(absl::StrCat(name, " image is empty"));
  if (image.type() != CV_8UC1) {
    return absl::InvalidArgumentError(absl::StrCat(name, " image has OpenCV type ", image.type(),
                                                   ", expected 8-bit grey (CV_8UC1)"));
  }
  if (image.size() != expected) {
    return absl::InvalidArgumentError(
        absl::StrFormat("%s image is %dx%d, calibration expects %dx%d", name, image.cols,
                        image.rows, expected.width, expected.height));
  }
  return absl::OkStatus();
}

}  // namespace

absl::Status StereoOdometry::Impl::ValidateFrame(const StereoFrame& frame) const {
  if (auto s = CheckImage(frame.left, "left", rig_.image_size); !s.ok()) return s;
  if (auto s = CheckImage(frame.right, "right", rig_.image_size); !s.ok()) return s;
  if (!frame.disparity.empty() &&
      (frame.disparity.type() != CV_32FC1 || frame.disparity.size() != rig_.image_size)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("disparity map is %dx%d of OpenCV type %d, expected %dx%d CV_32FC1",
                        frame.disparity.cols, frame.disparity.rows, frame.disparity.type(),
                        rig_.image_size.width, rig_.image_size.height));
  }
  if (num_frames_ > 0 && frame.timestamp_ns <= last_timestamp_ns_) {
    return absl::FailedPreconditionError(absl::StrCat("timestamp ", frame.timestamp_ns,
                                                      " ns does not increase (last was ",
                                                      last_timestamp_ns_, " ns)"));
  }
  return absl::OkStatus();
}

void StereoOdometry::Impl::Prepare(const StereoFrame& frame, CurrentFrame* cur,
                                   TrackResult* result) {
  cur->frame = &frame;
  // The pool runs these side by side, so each stage is timed by its own
  // task: the stage times are work, and may add up to more than the wall time.
  double left_ms = 0.0, right_ms = 0.0, dense_ms = 0.0;
  std::vector<std::function<void()>> tasks;
  if (!UsesDescriptors()) {
    tasks.push_back([&] {
      const auto start = std::chrono::steady_clock::now();
      cur->left_klt_median =
          BuildKltPyramid(frame.left, reference_.left_klt_median, &cur->left_pyramid);
      left_ms = internal::MsSince(start);
    });
    tasks.push_back([&] {
      const auto start = std::chrono::steady_clock::now();
      cur->right_klt_median =
          BuildKltPyramid(frame.right, reference_.right_klt_median, &cur->right_pyramid);
      right_ms = internal::MsSince(start);
    });
  }
  if (!frame.disparity.empty()) {
    cur->disparity = frame.disparity;
  } else if (options_.depth != DepthSource::kSparse) {
    tasks.push_back([&] {
      const auto start = std::chrono::steady_clock::now();
      cur->disparity =
          internal::ComputeDenseDisparity(frame.left, frame.right, options_.depth, options_.dense);
      dense_ms = internal::MsSince(start);
    });
  }
  pool_.Run(tasks);
  result->timings.pyramid_ms = std::max(left_ms, right_ms);
  result->timings.dense_ms = dense_ms;
  if (UsesDescriptors()) {
    const auto start = std::chrono::steady_clock::now();
    cur->descriptors = internal::DetectAndMatchStereo(frame.left, frame.right, options_, &pool_);
    result->timings.detect_ms += internal::MsSince(start);
  }
}

double StereoOdometry::Impl::BuildKltPyramid(const cv::Mat& image, double reference_median,
                                             std::vector<cv::Mat>* pyramid) const {
  const double median = MedianGrey(image);
  const double gain = has_reference_ ? ExposureGain(reference_median, median) : 1.0;
  // Never convertTo into a header of `image`: OpenCV would reuse its buffer
  // and scale the caller's frame in place.
  cv::Mat base;
  if (gain == 1.0) {
    base = image;
  } else {
    image.convertTo(base, CV_8U, gain);
  }
  BuildPyramid(base, pyramid);
  return median * gain;
}

void StereoOdometry::Impl::BuildPyramid(const cv::Mat& base, std::vector<cv::Mat>* pyramid,
                                        int levels) const {
  const cv::Size win(options_.temporal.klt_window_px, options_.temporal.klt_window_px);
  cv::buildOpticalFlowPyramid(base, *pyramid, win,
                              levels < 0 ? options_.temporal.klt_pyramid_levels : levels);
}

internal::DeepPyramids StereoOdometry::Impl::BuildDeepPyramids(const CurrentFrame& cur,
                                                               int levels) {
  internal::DeepPyramids deep;
  deep.levels = levels;
  std::vector<std::function<void()>> tasks;
  tasks.push_back([&] {
    BuildPyramid(reference_.left_pyramid[0], &deep.ref_left, levels);
    BuildPyramid(cur.left_pyramid[0], &deep.cur_left, levels);
  });
  tasks.push_back([&] {
    BuildPyramid(reference_.right_pyramid[0], &deep.ref_right, levels);
    BuildPyramid(cur.right_pyramid[0], &deep.cur_right, levels);
  });
  pool_.Run(tasks);
  return deep;
}

}  // namespace vo
