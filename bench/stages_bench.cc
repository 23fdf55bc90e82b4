// Google Benchmark of the engine's stages in isolation, on synthetic data:
//   build/bin/vo_bench_stages [--benchmark_repetitions=5]
#include <benchmark/benchmark.h>

#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>
#include <random>
#include <vector>

#include "cpu_dispatch.h"
#include "feature_detector.h"
#include "motion_estimator.h"
#include "stereo_matcher.h"
#include "thread_pool.h"

namespace vo::internal {
namespace {

StereoRig KittiRig() {
  StereoRig rig;
  rig.fx = rig.fy = 718.856;
  rig.cx = 607.19;
  rig.cy = 185.22;
  rig.baseline_m = 0.537;
  rig.image_size = cv::Size(1241, 376);
  return rig;
}

// 1000 observations of a 1 m / 2 deg motion, 0.3 px noise, 30 % outliers.
std::vector<StereoObservation> MakeObservations(const StereoRig& rig, Rigid3d* truth) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(0, 1);
  std::normal_distribution<double> noise(0, 0.3);
  *truth = Rigid3d(Eigen::Quaterniond(Eigen::AngleAxisd(0.035, Eigen::Vector3d::UnitY())),
                   Eigen::Vector3d(0.02, -0.01, -1.0));
  std::vector<StereoObservation> obs;
  while (obs.size() < 1000) {
    const double z = 3 + 57 * u(rng);
    const Eigen::Vector3d p((u(rng) * rig.image_size.width - rig.cx) * z / rig.fx,
                            (u(rng) * rig.image_size.height - rig.cy) * z / rig.fy, z);
    const Eigen::Vector3d c = *truth * p;
    if (c.z() < 1) continue;
    StereoObservation o;
    o.point_in_ref = p;
    o.left_px = Eigen::Vector2d(rig.fx * c.x() / c.z() + rig.cx, rig.fy * c.y() / c.z() + rig.cy);
    o.right_px = Eigen::Vector2d(rig.fx * (c.x() - rig.baseline_m) / c.z() + rig.cx, o.left_px.y());
    if (u(rng) < 0.3) {
      o.left_px = Eigen::Vector2d(u(rng) * 1241, u(rng) * 376);
      o.right_px = o.left_px - Eigen::Vector2d(u(rng) * 50, 0);
    } else {
      o.left_px += Eigen::Vector2d(noise(rng), noise(rng));
      o.right_px += Eigen::Vector2d(noise(rng), noise(rng));
    }
    obs.push_back(o);
  }
  return obs;
}

void BM_EstimateMotion1000(benchmark::State& state) {
  const StereoRig rig = KittiRig();
  Rigid3d truth;
  const auto obs = MakeObservations(rig, &truth);
  for (auto _ : state) {
    benchmark::DoNotOptimize(
        EstimateMotion(obs, rig, RansacOptions(), RefinementOptions(), Rigid3d(), 12));
  }
}
BENCHMARK(BM_EstimateMotion1000)->Unit(benchmark::kMillisecond);

cv::Mat Texture(int seed) {
  cv::Mat small(376 / 4, 1241 / 4 + 1, CV_8U);
  cv::theRNG().state = seed;
  cv::randu(small, 0, 255);
  cv::Mat img;
  cv::resize(small, img, cv::Size(1241, 376), 0, 0, cv::INTER_CUBIC);
  return img;
}

void BM_DetectBucketedCorners(benchmark::State& state) {
  const cv::Mat img = Texture(1);
  FeatureOptions o;
  for (auto _ : state) benchmark::DoNotOptimize(DetectBucketedCorners(img, o, {}));
}
BENCHMARK(BM_DetectBucketedCorners)->Unit(benchmark::kMillisecond);

// Row search with left-right check for 300 corners (a typical refill), on
// 1 or 2 threads, with the baseline or the AVX2 cost loop (avx2:1 is the
// baseline too on a CPU without AVX2).
void BM_MatchAlongRows300(benchmark::State& state) {
  const cv::Mat left = Texture(2);
  cv::Mat right;
  const cv::Mat shift = (cv::Mat_<double>(2, 3) << 1, 0, -20.3, 0, 1, 0);
  cv::warpAffine(left, right, shift, left.size());
  FeatureOptions fo;
  std::vector<cv::Point2f> pts = DetectBucketedCorners(left, fo, {});
  pts.resize(std::min<size_t>(pts.size(), 300));
  ThreadPool pool(static_cast<int>(state.range(0)));
  std::vector<float> right_u;
  SetAvx2ForTesting(state.range(1) != 0);
  for (auto _ : state) {
    MatchAlongRows(left, right, pts, StereoMatchOptions(), &pool, &right_u);
    benchmark::DoNotOptimize(right_u.data());
  }
  SetAvx2ForTesting(true);
}
BENCHMARK(BM_MatchAlongRows300)
    ->ArgsProduct({{1, 2}, {0, 1}})
    ->ArgNames({"threads", "avx2"})
    ->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace vo::internal

BENCHMARK_MAIN();
