// The sensor model: Gaussian blur, Gaussian noise from a per-row hash, and
// rounding to 8 bits, deterministic for any thread count.

#include <algorithm>
#include <array>
#include <cmath>
#include <opencv2/core.hpp>
#include <vector>

#include "synthetic_math.h"
#include "synthetic_scene_impl.h"

namespace vo::synthetic_internal {
namespace {

int Reflect101(int i, int n) {
  if (n == 1) return 0;
  const int period = 2 * n - 2;
  i = WrapIndex(i, period);
  return i < n ? i : period - i;
}

std::vector<float> GaussianKernel(double sigma) {
  const int radius = std::max(1, static_cast<int>(std::ceil(3.0 * sigma)));
  std::vector<float> weights(2 * radius + 1);
  double sum = 0.0;
  for (int k = -radius; k <= radius; ++k) sum += std::exp(-0.5 * k * k / (sigma * sigma));
  for (int k = -radius; k <= radius; ++k) {
    weights[k + radius] = static_cast<float>(std::exp(-0.5 * k * k / (sigma * sigma)) / sum);
  }
  return weights;
}

// Standard normal deviates from 32 random bits by a table of the inverse
// normal CDF at 4096 equal-probability nodes, linearly interpolated (and
// scaled to unit variance): an order of magnitude cheaper than
// cv::RNG::gaussian, which was 15% of a frame, and indistinguishable from a
// Gaussian for sensor noise (the tails are cut at 3.5 sigma).
class NormalTable {
 public:
  NormalTable() {
    for (int i = 0; i < kNodes; ++i) {
      const double p = (i + 0.5) / kNodes;
      // Invert p = erfc(-x / sqrt 2) / 2 by bisection.
      double lo = -10.0, hi = 10.0;
      for (int it = 0; it < 100; ++it) {
        const double mid = 0.5 * (lo + hi);
        if (0.5 * std::erfc(-mid / std::sqrt(2.0)) < p) {
          lo = mid;
        } else {
          hi = mid;
        }
      }
      nodes_[i] = 0.5 * (lo + hi);
    }
    // Variance of the piecewise-uniform density between the nodes.
    double variance = 0.0;
    for (int i = 0; i + 1 < kNodes; ++i) {
      const double a = nodes_[i], b = nodes_[i + 1];
      variance += (a * a + a * b + b * b) / 3.0;
    }
    variance /= kNodes - 1;
    for (int i = 0; i < kNodes; ++i) {
      table_[i] = static_cast<float>(nodes_[i] / std::sqrt(variance));
    }
  }

  // bits: 32 uniform random bits.
  float Deviate(uint32_t bits) const {
    const uint32_t scaled =
        static_cast<uint32_t>((static_cast<uint64_t>(bits) * (kNodes - 1)) >> 12);
    const uint32_t index = scaled >> 20;
    const float fraction = static_cast<float>(scaled & 0xfffff) * (1.0f / 1048576.0f);
    return table_[index] + fraction * (table_[index + 1] - table_[index]);
  }

 private:
  static constexpr int kNodes = 4096;
  std::array<double, kNodes> nodes_{};
  std::array<float, kNodes> table_{};
};

const NormalTable& Normals() {
  static const NormalTable table;
  return table;
}

}  // namespace

// Blur (separable Gaussian, reflect-101 borders like OpenCV's default), then
// noise, then rounding to 8 bits, fused into two passes. Written out rather
// than calling cv::GaussianBlur so the arithmetic per pixel is fixed and the
// output cannot depend on how rows are split between threads. `scratch`
// holds the horizontal pass.
void SensorEffectsInto(const cv::Mat& radiance, double blur_sigma, double noise_sigma,
                       uint64_t noise_seed, cv::Mat* scratch, cv::Mat* out) {
  const int w = radiance.cols, h = radiance.rows;
  out->create(h, w, CV_8UC1);
  const bool blur = blur_sigma > 0.0;
  const std::vector<float> weights = blur ? GaussianKernel(blur_sigma) : std::vector<float>{1.0f};
  const int radius = static_cast<int>(weights.size() / 2);
  const NormalTable& normals = Normals();
  if (blur) {
    scratch->create(h, w, CV_32FC1);
    cv::parallel_for_(
        cv::Range(0, h),
        [&](const cv::Range& rows) {
          for (int y = rows.start; y < rows.end; ++y) {
            const float* in = radiance.ptr<float>(y);
            float* o = scratch->ptr<float>(y);
            // Interior: tap-major loops, which the compiler vectorises.
            const int x_begin = std::min(radius, w), x_end = std::max(x_begin, w - radius);
            for (int x = x_begin; x < x_end; ++x) o[x] = 0.0f;
            for (int k = -radius; k <= radius; ++k) {
              const float wk = weights[k + radius];
              const float* src = in + k;
              for (int x = x_begin; x < x_end; ++x) o[x] += wk * src[x];
            }
            auto border = [&](int x) {
              float acc = 0.0f;
              for (int k = -radius; k <= radius; ++k) {
                acc += weights[k + radius] * in[Reflect101(x + k, w)];
              }
              o[x] = acc;
            };
            for (int x = 0; x < x_begin; ++x) border(x);
            for (int x = x_end; x < w; ++x) border(x);
          }
        },
        NumStripes(h));
  }
  cv::parallel_for_(
      cv::Range(0, h),
      [&](const cv::Range& rows) {
        std::vector<float> row(w);
        for (int y = rows.start; y < rows.end; ++y) {
          if (blur) {
            std::fill(row.begin(), row.end(), 0.0f);
            for (int k = -radius; k <= radius; ++k) {
              const float wk = weights[k + radius];
              const float* in = scratch->ptr<float>(Reflect101(y + k, h));
              for (int x = 0; x < w; ++x) row[x] += wk * in[x];
            }
          } else {
            const float* in = radiance.ptr<float>(y);
            std::copy(in, in + w, row.begin());
          }
          uchar* o = out->ptr<uchar>(y);
          if (noise_sigma > 0.0) {
            // One generator per row, seeded from the image seed and the row:
            // the same numbers whichever thread renders the row.
            uint64_t state = Hash(noise_seed, static_cast<uint64_t>(y));
            const float sigma = static_cast<float>(noise_sigma);
            for (int x = 0; x < w; x += 2) {
              state = Mix64(state);
              o[x] = cv::saturate_cast<uchar>(
                  row[x] + sigma * normals.Deviate(static_cast<uint32_t>(state)));
              if (x + 1 < w) {
                o[x + 1] = cv::saturate_cast<uchar>(
                    row[x + 1] + sigma * normals.Deviate(static_cast<uint32_t>(state >> 32)));
              }
            }
          } else {
            for (int x = 0; x < w; ++x) o[x] = cv::saturate_cast<uchar>(row[x]);
          }
        }
      },
      NumStripes(h));
}

uint64_t NoiseSeed(uint64_t sequence_seed, int frame_index, Camera camera) {
  return Hash(sequence_seed, static_cast<uint64_t>(frame_index),
              0xc0ffee + static_cast<int>(camera));
}

cv::Mat ApplySensorEffects(const cv::Mat& radiance, double blur_sigma, double noise_sigma,
                           uint64_t noise_seed) {
  cv::Mat scratch, out;
  SensorEffectsInto(radiance, blur_sigma, noise_sigma, noise_seed, &scratch, &out);
  return out;
}

}  // namespace vo::synthetic_internal
