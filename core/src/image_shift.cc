#include "image_shift.h"

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>

namespace vo {
namespace internal {
namespace {

cv::Mat Spectrum(const cv::Mat& image, const cv::Mat& window) {
  cv::Mat small, real;
  cv::resize(image, small, window.size(), 0, 0, cv::INTER_AREA);
  small.convertTo(real, CV_32F);
  // Without the mean removed and the window, the image borders dominate the
  // correlation with a peak at zero shift.
  real -= cv::mean(real)[0];
  real = real.mul(window);
  cv::Mat spectrum;
  cv::dft(real, spectrum, cv::DFT_COMPLEX_OUTPUT);
  return spectrum;
}

}  // namespace

std::vector<cv::Point2d> ImageShiftCandidates(const cv::Mat& from, const cv::Mat& to,
                                              int max_candidates, double scale,
                                              double min_relative_peak) {
  std::vector<cv::Point2d> shifts;
  if (from.empty() || from.size() != to.size() || max_candidates <= 0 || !(scale > 0.0)) {
    return shifts;
  }
  const cv::Size size(std::max(8, static_cast<int>(std::lround(from.cols * scale))),
                      std::max(8, static_cast<int>(std::lround(from.rows * scale))));
  cv::Mat window;
  cv::createHanningWindow(window, size, CV_32F);
  const cv::Mat a = Spectrum(from, window);
  const cv::Mat b = Spectrum(to, window);

  // Normalised cross-power spectrum: only the phase, i.e. only the shift.
  cv::Mat cross;
  cv::mulSpectrums(b, a, cross, 0, /*conjB=*/true);
  std::vector<cv::Mat> parts(2);
  cv::split(cross, parts);
  cv::Mat magnitude;
  cv::magnitude(parts[0], parts[1], magnitude);
  magnitude += 1e-9f;
  cv::divide(parts[0], magnitude, parts[0]);
  cv::divide(parts[1], magnitude, parts[1]);
  cv::merge(parts, cross);
  cv::Mat surface;
  cv::idft(cross, surface, cv::DFT_REAL_OUTPUT | cv::DFT_SCALE);

  const double sx = static_cast<double>(from.cols) / size.width;
  const double sy = static_cast<double>(from.rows) / size.height;
  double strongest = 0.0;
  for (int k = 0; k < max_candidates; ++k) {
    double value;
    cv::Point at;
    cv::minMaxLoc(surface, nullptr, &value, nullptr, &at);
    if (!(value > 0.0)) break;
    if (k == 0) strongest = value;
    if (value < min_relative_peak * strongest) break;
    // Sub-cell position: centroid of the 3x3 neighbourhood (wrapping).
    double wsum = 0.0, dx = 0.0, dy = 0.0;
    for (int j = -1; j <= 1; ++j) {
      for (int i = -1; i <= 1; ++i) {
        const int x = (at.x + i + size.width) % size.width;
        const int y = (at.y + j + size.height) % size.height;
        const double w = std::max(0.0f, surface.at<float>(y, x));
        wsum += w;
        dx += w * i;
        dy += w * j;
      }
    }
    if (wsum > 0.0) {
      dx /= wsum;
      dy /= wsum;
    }
    // The surface is periodic: past half the size is a negative shift.
    double x = at.x + dx, y = at.y + dy;
    if (x > size.width / 2.0) x -= size.width;
    if (y > size.height / 2.0) y -= size.height;
    shifts.emplace_back(x * sx, y * sy);
    // Suppress the peak's neighbourhood so the next one is another shift.
    constexpr int kRadius = 2;
    for (int j = -kRadius; j <= kRadius; ++j) {
      for (int i = -kRadius; i <= kRadius; ++i) {
        const int xx = (at.x + i + size.width) % size.width;
        const int yy = (at.y + j + size.height) % size.height;
        surface.at<float>(yy, xx) = -1.0f;
      }
    }
  }
  return shifts;
}

std::vector<RotationCandidate> RotationCandidates(const cv::Mat& from, const cv::Mat& to, double fx,
                                                  double fy, double cx, double cy,
                                                  int max_candidates, double scale) {
  std::vector<RotationCandidate> rotations;
  if (from.empty() || from.size() != to.size() || !(fx > 0.0) || !(fy > 0.0) || !(scale > 0.0)) {
    return rotations;
  }
  // The cylinder has the image's angular extent, sampled at the scaled focal
  // length: one pixel is 1 / (fx * scale) radians in both directions.
  const double f = fx * scale;
  const double left = std::atan2(-cx, fx), right = std::atan2(from.cols - cx, fx);
  const cv::Size size(std::max(8, static_cast<int>(std::lround((right - left) * f))),
                      std::max(8, static_cast<int>(std::lround(from.rows * scale))));
  const double row0 = cy * scale;
  cv::Mat map_x(size, CV_32F), map_y(size, CV_32F);
  for (int y = 0; y < size.height; ++y) {
    for (int x = 0; x < size.width; ++x) {
      const double phi = left + (x + 0.5) / f;
      const double h = (y + 0.5 - row0) / f;  // height on the unit cylinder
      map_x.at<float>(y, x) = static_cast<float>(cx + fx * std::tan(phi));
      map_y.at<float>(y, x) = static_cast<float>(cy + fy * h / std::cos(phi));
    }
  }
  // Area-average first so the remap samples a band-limited image.
  cv::Mat from_small, to_small, from_cyl, to_cyl;
  cv::resize(from, from_small, cv::Size(), scale, scale, cv::INTER_AREA);
  cv::resize(to, to_small, cv::Size(), scale, scale, cv::INTER_AREA);
  map_x = map_x * scale;
  map_y = map_y * scale;
  cv::remap(from_small, from_cyl, map_x, map_y, cv::INTER_LINEAR, cv::BORDER_REPLICATE);
  cv::remap(to_small, to_cyl, map_x, map_y, cv::INTER_LINEAR, cv::BORDER_REPLICATE);
  for (const cv::Point2d& s : ImageShiftCandidates(from_cyl, to_cyl, max_candidates, 1.0)) {
    rotations.push_back({s.x / f, -s.y / f});
  }
  return rotations;
}

}  // namespace internal
}  // namespace vo
