#include "warped_tracker.h"

#include <Eigen/LU>
#include <cmath>
#include <vector>

#include "stereo_matcher.h"

namespace vo::internal {
namespace {

constexpr int kMaxIterations = 15;
constexpr float kConvergedPx = 0.01f;
// Mean squared (mean-free) gradient per pixel along the weaker direction
// below which the position is not determined: a flat patch or a straight edge.
constexpr double kMinTexture = 1.0;

}  // namespace

bool TrackWarpedPatch(const cv::Mat& ref, const cv::Mat& cur, cv::Point2f ref_point,
                      const Eigen::Matrix2d& warp, int radius, float max_shift_px,
                      cv::Point2f* cur_point) {
  const double det_warp = warp.determinant();
  if (!warp.allFinite() || !(std::abs(det_warp) > 1e-3)) return false;
  const Eigen::Matrix2d to_ref = warp.inverse();
  const int side = 2 * radius + 1;
  const int n = side * side;

  // The template with a one-pixel rim, for its central-difference gradients.
  const int rim_side = side + 2;
  std::vector<float> rim(static_cast<size_t>(rim_side * rim_side));
  for (int y = -radius - 1, k = 0; y <= radius + 1; ++y) {
    for (int x = -radius - 1; x <= radius + 1; ++x, ++k) {
      const Eigen::Vector2d o = to_ref * Eigen::Vector2d(x, y);
      const float sx = ref_point.x + static_cast<float>(o.x());
      const float sy = ref_point.y + static_cast<float>(o.y());
      if (!(sx >= 0.f && sy >= 0.f && sx < ref.cols - 2 && sy < ref.rows - 2)) return false;
      rim[k] = SampleBilinear(ref, sx, sy);
    }
  }
  std::vector<float> t(n), gx(n), gy(n);
  double mean_t = 0.0, mean_gx = 0.0, mean_gy = 0.0;
  for (int y = 0, k = 0; y < side; ++y) {
    for (int x = 0; x < side; ++x, ++k) {
      const int c = (y + 1) * rim_side + (x + 1);
      t[k] = rim[c];
      gx[k] = 0.5f * (rim[c + 1] - rim[c - 1]);
      gy[k] = 0.5f * (rim[c + rim_side] - rim[c - rim_side]);
      mean_t += t[k];
      mean_gx += gx[k];
      mean_gy += gy[k];
    }
  }
  mean_t /= n;
  mean_gx /= n;
  mean_gy /= n;
  double hxx = 0.0, hxy = 0.0, hyy = 0.0;
  for (int k = 0; k < n; ++k) {
    gx[k] -= static_cast<float>(mean_gx);
    gy[k] -= static_cast<float>(mean_gy);
    hxx += gx[k] * gx[k];
    hxy += gx[k] * gy[k];
    hyy += gy[k] * gy[k];
  }
  const double det = hxx * hyy - hxy * hxy;
  const double trace = hxx + hyy;
  const double min_eigen = 0.5 * (trace - std::sqrt(std::max(0.0, trace * trace - 4.0 * det)));
  if (!(min_eigen / n > kMinTexture)) return false;

  const float margin = static_cast<float>(radius + 2);
  const cv::Point2f start = *cur_point;
  cv::Point2f p = start;
  std::vector<float> c(n);
  for (int iter = 0; iter < kMaxIterations; ++iter) {
    if (!(p.x >= margin && p.y >= margin && p.x < cur.cols - margin && p.y < cur.rows - margin)) {
      return false;
    }
    double mean_c = 0.0;
    for (int y = -radius, k = 0; y <= radius; ++y) {
      for (int x = -radius; x <= radius; ++x, ++k) {
        c[k] = SampleBilinear(cur, p.x + x, p.y + y);
        mean_c += c[k];
      }
    }
    mean_c /= n;
    double bx = 0.0, by = 0.0;
    for (int k = 0; k < n; ++k) {
      const double e = (c[k] - mean_c) - (t[k] - mean_t);
      bx += gx[k] * e;
      by += gy[k] * e;
    }
    const float dx = static_cast<float>((hyy * bx - hxy * by) / det);
    const float dy = static_cast<float>((hxx * by - hxy * bx) / det);
    p.x -= dx;
    p.y -= dy;
    if (!(std::hypot(p.x - start.x, p.y - start.y) <= max_shift_px)) return false;
    if (dx * dx + dy * dy < kConvergedPx * kConvergedPx) break;
  }
  *cur_point = p;
  return true;
}

}  // namespace vo::internal
