#include "stereo_matcher.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "cpu_dispatch.h"

namespace vo::internal {
namespace {

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

// Zero-mean SAD of the (2r+1)^2 patch of `a` centred at (ua, v) against the
// patches of `b` centred at (x, v) for x in [x_lo, x_hi]. Costs are per pixel
// (mean absolute difference). The caller guarantees every patch is inside.
// The loops run over candidates innermost, so they vectorise: this is the
// engine's hottest loop, so it is also compiled for AVX2 (cpu_dispatch.h),
// which runs the row search 2.7x faster (vo_bench_stages).
[[gnu::always_inline]] inline void ZsadCostsBody(const cv::Mat& a, const cv::Mat& b, int ua, int v,
                                                 int r, int x_lo, int x_hi,
                                                 std::vector<float>* costs) {
  const int side = 2 * r + 1;
  const int n = side * side;
  const int count = x_hi - x_lo + 1;
  int patch[31 * 31];
  int sum_a = 0;
  for (int dy = -r, k = 0; dy <= r; ++dy) {
    const uint8_t* row = a.ptr<uint8_t>(v + dy);
    for (int dx = -r; dx <= r; ++dx, ++k) {
      patch[k] = row[ua + dx];
      sum_a += patch[k];
    }
  }
  for (int k = 0; k < n; ++k) patch[k] = patch[k] * n - sum_a;

  // Column sums of b's band give every candidate's window sum in O(1).
  const int c_lo = x_lo - r, c_hi = x_hi + r;
  thread_local std::vector<int> colsum, window, acc;
  colsum.assign(c_hi - c_lo + 1, 0);
  for (int dy = -r; dy <= r; ++dy) {
    const uint8_t* row = b.ptr<uint8_t>(v + dy);
    for (int c = c_lo; c <= c_hi; ++c) colsum[c - c_lo] += row[c];
  }
  window.assign(count, 0);
  int w = 0;
  for (int c = 0; c < side; ++c) w += colsum[c];
  for (int i = 0; i < count; ++i) {
    if (i > 0) w += colsum[i + 2 * r] - colsum[i - 1];
    window[i] = w;
  }
  acc.assign(count, 0);
  int* acc_p = acc.data();
  const int* win_p = window.data();
  for (int dy = -r, k = 0; dy <= r; ++dy) {
    const uint8_t* row = b.ptr<uint8_t>(v + dy);
    for (int dx = -r; dx <= r; ++dx, ++k) {
      const int target = patch[k];
      const uint8_t* src = row + x_lo + dx;
      for (int i = 0; i < count; ++i) {
        const int d = target - (static_cast<int>(src[i]) * n - win_p[i]);
        acc_p[i] += d < 0 ? -d : d;
      }
    }
  }
  costs->resize(count);
  const float norm = 1.f / static_cast<float>(n * n);
  for (int i = 0; i < count; ++i) (*costs)[i] = static_cast<float>(acc_p[i]) * norm;
}

VO_TARGET_AVX2 void ZsadCostsAvx2(const cv::Mat& a, const cv::Mat& b, int ua, int v, int r,
                                  int x_lo, int x_hi, std::vector<float>* costs) {
  ZsadCostsBody(a, b, ua, v, r, x_lo, x_hi, costs);
}

void ZsadCosts(const cv::Mat& a, const cv::Mat& b, int ua, int v, int r, int x_lo, int x_hi,
               std::vector<float>* costs) {
  if (UseAvx2()) {
    ZsadCostsAvx2(a, b, ua, v, r, x_lo, x_hi, costs);
  } else {
    ZsadCostsBody(a, b, ua, v, r, x_lo, x_hi, costs);
  }
}

// Index of the minimum and the parabola offset in [-0.5, 0.5].
int ArgMin(const std::vector<float>& c) {
  return static_cast<int>(std::min_element(c.begin(), c.end()) - c.begin());
}

float ParabolaOffset(const std::vector<float>& c, int i) {
  if (i <= 0 || i + 1 >= static_cast<int>(c.size())) return 0.f;
  const float denom = c[i - 1] - 2.f * c[i] + c[i + 1];
  if (!(denom > 1e-6f)) return 0.f;
  return std::clamp(0.5f * (c[i - 1] - c[i + 1]) / denom, -0.5f, 0.5f);
}

// Smallest cost farther than one pixel from the minimum.
float SecondBest(const std::vector<float>& c, int best) {
  float second = std::numeric_limits<float>::infinity();
  for (int i = 0; i < static_cast<int>(c.size()); ++i) {
    if (std::abs(i - best) > 1) second = std::min(second, c[i]);
  }
  return second;
}

float MatchOne(const cv::Mat& left, const cv::Mat& right, cv::Point2f p,
               const StereoMatchOptions& o, std::vector<float>* costs) {
  const int r = o.patch_radius_px;
  const int u = static_cast<int>(std::lround(p.x));
  const int v = static_cast<int>(std::lround(p.y));
  if (v - r < 0 || v + r >= left.rows || u - r < 0 || u + r >= left.cols) return kNaN;
  const int x_lo = std::max(r, u - o.max_disparity_px);
  const int x_hi = std::min(right.cols - 1 - r, u - o.min_disparity_px);
  if (x_hi - x_lo < 2) return kNaN;
  ZsadCosts(left, right, u, v, r, x_lo, x_hi, costs);
  const int best = ArgMin(*costs);
  const float best_cost = (*costs)[best];
  if (best_cost > o.max_mean_abs_diff) return kNaN;
  if (best_cost > o.uniqueness_ratio * SecondBest(*costs, best)) return kNaN;
  const float sub = ParabolaOffset(*costs, best);
  const int xr = x_lo + best;

  // Left-right check: the right patch must find its way back to u.
  const int l_lo = std::max(r, xr + o.min_disparity_px);
  const int l_hi = std::min(left.cols - 1 - r, xr + o.max_disparity_px);
  if (l_hi < l_lo) return kNaN;
  ZsadCosts(right, left, xr, v, r, l_lo, l_hi, costs);
  const int back = l_lo + ArgMin(*costs);
  if (std::abs(back - u) > std::max(1.0, o.max_lr_error_px)) return kNaN;
  // The row search ran on the rounded position: shift by the rounding.
  return static_cast<float>(xr) + sub + (p.x - static_cast<float>(u));
}

}  // namespace

void MatchAlongRows(const cv::Mat& left, const cv::Mat& right,
                    const std::vector<cv::Point2f>& left_points, const StereoMatchOptions& options,
                    ThreadPool* pool, std::vector<float>* right_u) {
  right_u->assign(left_points.size(), kNaN);
  pool->ParallelFor(static_cast<int>(left_points.size()), [&](int begin, int end) {
    std::vector<float> costs;
    for (int i = begin; i < end; ++i) {
      (*right_u)[i] = MatchOne(left, right, left_points[i], options, &costs);
    }
  });
}

float MatchNearGuess(const cv::Mat& left, const cv::Mat& right, cv::Point2f p, float right_u_guess,
                     int radius, const StereoMatchOptions& o) {
  const int r = o.patch_radius_px;
  const int u = static_cast<int>(std::lround(p.x));
  const int v = static_cast<int>(std::lround(p.y));
  if (!std::isfinite(right_u_guess)) return kNaN;
  if (v - r < 0 || v + r >= left.rows || u - r < 0 || u + r >= left.cols) return kNaN;
  // Search around where the rounded left position maps.
  const int g = static_cast<int>(std::lround(right_u_guess - (p.x - u)));
  const int x_lo = std::max(r, g - radius);
  const int x_hi = std::min(right.cols - 1 - r, g + radius);
  if (x_hi - x_lo < 2) return kNaN;
  thread_local std::vector<float> costs;
  ZsadCosts(left, right, u, v, r, x_lo, x_hi, &costs);
  const int best = ArgMin(costs);
  if (best == 0 || best + 1 == static_cast<int>(costs.size())) return kNaN;  // not a minimum
  if (costs[best] > o.max_mean_abs_diff) return kNaN;
  return static_cast<float>(x_lo + best) + ParabolaOffset(costs, best) + (p.x - u);
}

float RefineAlongRow(const cv::Mat& left, const cv::Mat& right, cv::Point2f p, float right_u_guess,
                     int radius, float max_shift_px) {
  const int side = 2 * radius + 1;
  const int n = side * side;
  const float margin = static_cast<float>(radius + 3);
  auto inside = [&](float x, float y) {
    return x >= margin && y >= margin && x < left.cols - margin && y < left.rows - margin;
  };
  if (!std::isfinite(right_u_guess) || !inside(p.x, p.y) || !inside(right_u_guess, p.y)) {
    return kNaN;
  }
  float lp[31 * 31];
  float mean_l = 0.f;
  for (int dy = -radius, k = 0; dy <= radius; ++dy) {
    for (int dx = -radius; dx <= radius; ++dx, ++k) {
      lp[k] = SampleBilinear(left, p.x + dx, p.y + dy);
      mean_l += lp[k];
    }
  }
  mean_l /= n;
  float u = right_u_guess;
  // One bilinear sample per pixel: the row of samples at u + j, j in
  // [-r-1, r+1], gives both the values and the central-difference gradient.
  float samples[33];
  float rp[31 * 31], gp[31 * 31];
  for (int iter = 0; iter < 10; ++iter) {
    if (!inside(u, p.y)) return kNaN;
    float mean_r = 0.f, mean_g = 0.f;
    for (int dy = -radius, k = 0; dy <= radius; ++dy) {
      for (int j = -radius - 1; j <= radius + 1; ++j) {
        samples[j + radius + 1] = SampleBilinear(right, u + j, p.y + dy);
      }
      for (int dx = -radius; dx <= radius; ++dx, ++k) {
        rp[k] = samples[dx + radius + 1];
        gp[k] = 0.5f * (samples[dx + radius + 2] - samples[dx + radius]);
        mean_r += rp[k];
        mean_g += gp[k];
      }
    }
    mean_r /= n;
    mean_g /= n;
    float jtr = 0.f, jtj = 0.f;
    for (int k = 0; k < n; ++k) {
      const float j = gp[k] - mean_g;
      jtr += j * ((rp[k] - mean_r) - (lp[k] - mean_l));
      jtj += j * j;
    }
    if (!(jtj > 1e-3f)) return kNaN;  // no horizontal texture
    const float du = std::clamp(-jtr / jtj, -1.f, 1.f);
    u += du;
    if (std::abs(u - right_u_guess) > max_shift_px) return kNaN;
    if (std::abs(du) < 0.01f) break;
  }
  return u;
}

cv::Mat ComputeDenseDisparity(const cv::Mat& left, const cv::Mat& right, DepthSource source,
                              const DenseStereoOptions& o) {
  cv::Mat disparity16;
  if (source == DepthSource::kStereoSgbm) {
    const int b = o.block_size;
    auto sgbm = cv::StereoSGBM::create(0, o.num_disparities, b, 8 * b * b, 32 * b * b, 1, 63, 10,
                                       100, 2, cv::StereoSGBM::MODE_SGBM);
    sgbm->compute(left, right, disparity16);
  } else {
    auto bm = cv::StereoBM::create(o.num_disparities, o.block_size);
    bm->setUniquenessRatio(10);
    bm->setTextureThreshold(10);
    bm->setSpeckleWindowSize(100);
    bm->setSpeckleRange(2);
    bm->compute(left, right, disparity16);
  }
  cv::Mat disparity;
  disparity16.convertTo(disparity, CV_32F, 1.0 / 16.0);  // fixed point, 4 fractional bits
  return disparity;
}

float SampleDisparity(const cv::Mat& disparity, cv::Point2f p) {
  const int x0 = static_cast<int>(std::floor(p.x)), y0 = static_cast<int>(std::floor(p.y));
  if (x0 < 0 || y0 < 0 || x0 + 1 >= disparity.cols || y0 + 1 >= disparity.rows) return kNaN;
  const float fx = p.x - x0, fy = p.y - y0;
  float sum = 0.f, wsum = 0.f;
  for (int dy = 0; dy <= 1; ++dy) {
    for (int dx = 0; dx <= 1; ++dx) {
      const float d = disparity.at<float>(y0 + dy, x0 + dx);
      if (!(d > 0.f) || !std::isfinite(d)) continue;
      const float w = (dx ? fx : 1.f - fx) * (dy ? fy : 1.f - fy);
      sum += w * d;
      wsum += w;
    }
  }
  // Depth edges: interpolating across them would invent depth, so require
  // most of the weight to be valid.
  if (wsum < 0.5f) return kNaN;
  return sum / wsum;
}

}  // namespace vo::internal
