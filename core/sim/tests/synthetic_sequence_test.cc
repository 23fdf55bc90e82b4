#include "vo/sim/synthetic_sequence.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <opencv2/core.hpp>
#include <opencv2/core/utility.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "synthetic_scene_internal.h"
#include "test_support.h"

namespace vo {
namespace {

namespace si = ::vo::synthetic_internal;
using ::testing::HasSubstr;

constexpr double kRadToDeg = 180.0 / M_PI;

// Noise-free, blur-free images: what the geometry tests compare.
SyntheticSequenceOptions CleanOptions() {
  SyntheticSequenceOptions options;
  options.noise_sigma = 0.0;
  options.blur_sigma = 0.0;
  options.repetitive_texture = false;
  return options;
}

SyntheticWorld MakeWorld(const SyntheticSequenceOptions& options) {
  absl::StatusOr<SyntheticWorld> world = SyntheticWorld::Create(options);
  EXPECT_TRUE(world.ok()) << world.status();
  return *std::move(world);
}

bool SameImage(const cv::Mat& a, const cv::Mat& b) {
  return a.size() == b.size() && a.type() == b.type() && cv::norm(a, b, cv::NORM_INF) == 0.0;
}

// Bilinear sample of an 8-bit image (the caller keeps (x, y) inside).
double SampleBilinear(const cv::Mat& image, double x, double y) {
  const int x0 = static_cast<int>(std::floor(x));
  const int y0 = static_cast<int>(std::floor(y));
  const double fx = x - x0, fy = y - y0;
  auto at = [&](int yy, int xx) { return static_cast<double>(image.at<uchar>(yy, xx)); };
  return (1 - fy) * ((1 - fx) * at(y0, x0) + fx * at(y0, x0 + 1)) +
         fy * ((1 - fx) * at(y0 + 1, x0) + fx * at(y0 + 1, x0 + 1));
}

double Ncc(const std::vector<double>& a, const std::vector<double>& b) {
  const double n = static_cast<double>(a.size());
  double ma = 0, mb = 0;
  for (size_t i = 0; i < a.size(); ++i) ma += a[i], mb += b[i];
  ma /= n, mb /= n;
  double sab = 0, saa = 0, sbb = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    sab += (a[i] - ma) * (b[i] - mb);
    saa += (a[i] - ma) * (a[i] - ma);
    sbb += (b[i] - mb) * (b[i] - mb);
  }
  return sab / std::sqrt(std::max(1e-12, saa * sbb));
}

double Percentile(std::vector<double> v, double q) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0.0 : v[std::min(v.size() - 1, static_cast<size_t>(q * v.size()))];
}

double Median(const std::vector<double>& v) { return Percentile(v, 0.5); }

// Heading (yaw about the camera y axis) of a world_from_cam pose.
double HeadingRad(const Rigid3d& world_from_cam) {
  const Eigen::Vector3d forward = world_from_cam.rotation * Eigen::Vector3d::UnitZ();
  return std::atan2(forward.x(), forward.z());
}

double WrapAngle(double a) { return std::remainder(a, 2.0 * M_PI); }

// Ground speed between consecutive frames (the camera also bounces by a
// centimetre or so, which is not driving).
std::vector<double> SpeedsMps(const std::vector<Rigid3d>& poses, double rate_hz) {
  std::vector<double> speeds;
  for (size_t i = 1; i < poses.size(); ++i) {
    const Eigen::Vector3d d = poses[i].translation - poses[i - 1].translation;
    speeds.push_back(std::hypot(d.x(), d.z()) * rate_hz);
  }
  return speeds;
}

int LongestStill(const std::vector<Rigid3d>& poses) {
  int best = 0, run = 0;
  for (size_t i = 1; i < poses.size(); ++i) {
    const bool still = (poses[i].translation - poses[i - 1].translation).norm() < 1e-9 &&
                       (poses[i - 1].Inverse() * poses[i]).AngleRad() < 1e-9;
    run = still ? run + 1 : 0;
    best = std::max(best, run);
  }
  return best;
}

// ---------------------------------------------------------------------------
// Options and names.

TEST(SyntheticSequenceOptions, DefaultsAreValid) {
  EXPECT_TRUE(SyntheticSequenceOptions().Validate().ok());
}

TEST(SyntheticSequenceOptions, RejectsBadFieldsNamingThem) {
  struct Case {
    const char* field;
    void (*spoil)(SyntheticSequenceOptions*);
  };
  const Case cases[] = {
      {"num_frames", [](SyntheticSequenceOptions* o) { o->num_frames = 0; }},
      {"image_size",
       [](SyntheticSequenceOptions* o) {
         o->image_size = {63, 376};
       }},
      {"image_size",
       [](SyntheticSequenceOptions* o) {
         o->image_size = {1241, 10};
       }},
      {"fx", [](SyntheticSequenceOptions* o) { o->fx = 0.0; }},
      {"fx", [](SyntheticSequenceOptions* o) { o->fx = std::nan(""); }},
      {"baseline_m", [](SyntheticSequenceOptions* o) { o->baseline_m = -0.5; }},
      {"frame_rate_hz", [](SyntheticSequenceOptions* o) { o->frame_rate_hz = 0.0; }},
      {"noise_sigma", [](SyntheticSequenceOptions* o) { o->noise_sigma = -1.0; }},
      {"blur_sigma", [](SyntheticSequenceOptions* o) { o->blur_sigma = -0.1; }},
      {"blur_sigma", [](SyntheticSequenceOptions* o) { o->blur_sigma = INFINITY; }},
      {"num_vehicles", [](SyntheticSequenceOptions* o) { o->num_vehicles = -1; }},
      {"num_vehicles", [](SyntheticSequenceOptions* o) { o->num_vehicles = 1001; }},
  };
  for (const Case& c : cases) {
    SyntheticSequenceOptions options;
    c.spoil(&options);
    const absl::Status status = options.Validate();
    EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument) << c.field;
    EXPECT_THAT(std::string(status.message()), HasSubstr(c.field));
    EXPECT_EQ(SyntheticWorld::Create(options).status().code(), absl::StatusCode::kInvalidArgument);
  }
}

TEST(SyntheticTrajectory, NamesRoundTrip) {
  EXPECT_EQ(SyntheticTrajectoryNames(), "mixed, straight, turns, stop, accelerate");
  for (const SyntheticTrajectory t :
       {SyntheticTrajectory::kMixed, SyntheticTrajectory::kStraight, SyntheticTrajectory::kTurns,
        SyntheticTrajectory::kStop, SyntheticTrajectory::kAccelerate}) {
    const absl::StatusOr<SyntheticTrajectory> parsed = ParseSyntheticTrajectory(ToString(t));
    ASSERT_TRUE(parsed.ok()) << parsed.status();
    EXPECT_EQ(*parsed, t);
  }
  const absl::StatusOr<SyntheticTrajectory> bad = ParseSyntheticTrajectory("loop");
  EXPECT_EQ(bad.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(bad.status().message()), HasSubstr("loop"));
  EXPECT_THAT(std::string(bad.status().message()), HasSubstr("accelerate"));
}

TEST(SyntheticWorld, RigIsKittiLike) {
  const SyntheticWorld world = MakeWorld(SyntheticSequenceOptions());
  const StereoRig& rig = world.rig();
  EXPECT_EQ(rig.image_size, cv::Size(1241, 376));
  EXPECT_DOUBLE_EQ(rig.fx, 718.856);
  EXPECT_DOUBLE_EQ(rig.fy, 718.856);
  EXPECT_DOUBLE_EQ(rig.cx, 620.0);
  EXPECT_DOUBLE_EQ(rig.cy, 187.5);
  EXPECT_DOUBLE_EQ(rig.baseline_m, 0.537);
  EXPECT_EQ(world.world_from_cam().size(), 200u);
}

// ---------------------------------------------------------------------------
// Trajectories.

TEST(SyntheticWorld, MixedTrajectoryHasStopTurnsAndRealisticSpeeds) {
  const SyntheticWorld world = MakeWorld(SyntheticSequenceOptions());
  const std::vector<Rigid3d>& poses = world.world_from_cam();
  ASSERT_EQ(poses.size(), 200u);
  EXPECT_THAT(poses[0], testing::Rigid3dNear(Rigid3d(), 0.0, 0.0));
  EXPECT_EQ(poses[0].translation, Eigen::Vector3d::Zero());
  EXPECT_EQ(poses[0].rotation.coeffs(), Rigid3d().rotation.coeffs());

  const std::vector<double> speeds = SpeedsMps(poses, 10.0);
  EXPECT_LE(*std::max_element(speeds.begin(), speeds.end()), 15.0);
  EXPECT_GE(*std::max_element(speeds.begin(), speeds.end()), 10.0);
  EXPECT_NEAR(speeds[0], 10.0, 0.1);  // ~1 m per frame while cruising.
  EXPECT_GE(LongestStill(poses), 10);

  double left = 0.0, right = 0.0, max_rate = 0.0;
  for (size_t i = 1; i < poses.size(); ++i) {
    const double d = WrapAngle(HeadingRad(poses[i]) - HeadingRad(poses[i - 1]));
    (d < 0 ? left : right) += std::abs(d);
    max_rate = std::max(max_rate, std::abs(d) * 10.0);
  }
  // Left is -x: heading decreases. One left and one right turn of ~90 deg.
  EXPECT_NEAR(left * kRadToDeg, 90.0, 3.0);
  EXPECT_NEAR(right * kRadToDeg, 90.0, 3.0);
  EXPECT_LT(max_rate * kRadToDeg, 60.0);

  for (const Rigid3d& pose : poses) {
    // On the road at camera height, looking level within a few degrees.
    EXPECT_NEAR(pose.translation.y(), 0.0, 0.05);
    const Eigen::Vector3d down = pose.rotation * Eigen::Vector3d::UnitY();
    EXPECT_LT(std::acos(std::min(1.0, down.y())) * kRadToDeg, 3.0);
  }
}

TEST(SyntheticWorld, EveryTrajectoryIsSmoothAndWithinLimits) {
  for (const SyntheticTrajectory t :
       {SyntheticTrajectory::kMixed, SyntheticTrajectory::kStraight, SyntheticTrajectory::kTurns,
        SyntheticTrajectory::kStop, SyntheticTrajectory::kAccelerate}) {
    SCOPED_TRACE(std::string(ToString(t)));
    // The paths alone: no images are needed.
    SyntheticSequenceOptions options;
    options.trajectory = t;
    options.num_frames = 400;
    const si::SyntheticPath path = si::GenerateSyntheticPath(options);
    ASSERT_EQ(path.world_from_cam.size(), 400u);
    const std::vector<double> speeds = SpeedsMps(path.world_from_cam, 10.0);
    double total_turn = 0.0, net_turn = 0.0;
    for (size_t i = 1; i < speeds.size(); ++i) {
      EXPECT_GE(speeds[i], 0.0);
      EXPECT_LE(speeds[i], 15.0 + 1e-6);
      EXPECT_LT(std::abs(speeds[i] - speeds[i - 1]) * 10.0, 6.0) << "frame " << i;
    }
    for (size_t i = 1; i < path.world_from_cam.size(); ++i) {
      const double d =
          WrapAngle(HeadingRad(path.world_from_cam[i]) - HeadingRad(path.world_from_cam[i - 1]));
      EXPECT_LT(std::abs(d) * 10.0 * kRadToDeg, 60.0) << "frame " << i;
      total_turn += std::abs(d);
      net_turn += d;
    }
    const double max_speed = *std::max_element(speeds.begin(), speeds.end());
    switch (t) {
      case SyntheticTrajectory::kStraight:
        EXPECT_LT(total_turn, 1e-9);
        EXPECT_NEAR(speeds.front(), 10.0, 1e-6);
        EXPECT_NEAR(speeds.back(), 10.0, 1e-6);
        break;
      case SyntheticTrajectory::kTurns:
        EXPECT_GT(total_turn * kRadToDeg, 270.0);
        EXPECT_LT(std::abs(net_turn) * kRadToDeg, 100.0);  // alternating.
        break;
      case SyntheticTrajectory::kStop:
        EXPECT_GE(LongestStill(path.world_from_cam), 20);
        EXPECT_LT(total_turn, 1e-9);
        break;
      case SyntheticTrajectory::kAccelerate:
        EXPECT_LT(speeds.front(), 0.1);
        EXPECT_NEAR(max_speed, 15.0, 0.01);
        EXPECT_NEAR(speeds.back(), 15.0, 0.01);
        break;
      case SyntheticTrajectory::kMixed:
        EXPECT_GE(LongestStill(path.world_from_cam), 10);
        break;
    }
    // The centre-line covers the whole drive, with margin at both ends.
    ASSERT_FALSE(path.centre_line.empty());
    EXPECT_LE(path.centre_line.front().s_m, -50.0);
    double driven = 0.0;
    for (double v : speeds) driven += v / 10.0;
    EXPECT_GE(path.centre_line.back().s_m, driven + 250.0);
  }
}

TEST(SyntheticWorld, ManyFramesAndOtherRatesWork) {
  SyntheticSequenceOptions options;
  options.num_frames = 3000;
  options.frame_rate_hz = 20.0;
  const si::SyntheticPath path = si::GenerateSyntheticPath(options);
  ASSERT_EQ(path.world_from_cam.size(), 3000u);
  const std::vector<double> speeds = SpeedsMps(path.world_from_cam, 20.0);
  EXPECT_LE(*std::max_element(speeds.begin(), speeds.end()), 15.0);
  // Scenery all along: boxes near the last pose too.
  const si::SyntheticScene scene(options, path.centre_line);
  EXPECT_GT(scene.num_boxes(), 1000);
  const SyntheticWorld world = MakeWorld(options);
  const StereoFrame last = world.RenderFrame(2999);
  ASSERT_FALSE(last.left.empty());
  EXPECT_EQ(last.timestamp_ns, 149950000000);
  std::vector<cv::KeyPoint> corners;
  cv::FAST(last.left, corners, 20, true);
  EXPECT_GT(corners.size(), 1000u);
  EXPECT_TRUE(world.RenderFrame(3000).left.empty());
  EXPECT_TRUE(world.RenderFrame(-1).left.empty());
}

// ---------------------------------------------------------------------------
// Determinism and sensor model.

TEST(SyntheticWorld, SameSeedGivesIdenticalImages) {
  SyntheticSequenceOptions options;
  options.num_frames = 50;
  const SyntheticWorld a = MakeWorld(options);
  const SyntheticWorld b = MakeWorld(options);
  const StereoFrame a_late = a.RenderFrame(37);  // rendered first, alone.
  const StereoFrame a0 = a.RenderFrame(0);
  const StereoFrame b0 = b.RenderFrame(0);
  const StereoFrame b_late = b.RenderFrame(37);
  EXPECT_TRUE(SameImage(a0.left, b0.left));
  EXPECT_TRUE(SameImage(a0.right, b0.right));
  EXPECT_TRUE(SameImage(a_late.left, b_late.left));
  EXPECT_TRUE(SameImage(a_late.right, b_late.right));
  EXPECT_EQ(a_late.timestamp_ns, 3700000000);
  EXPECT_EQ(a0.left.type(), CV_8UC1);
  EXPECT_EQ(a0.left.size(), cv::Size(1241, 376));
  EXPECT_EQ(a0.right.size(), cv::Size(1241, 376));
}

TEST(SyntheticWorld, DifferentSeedGivesDifferentImages) {
  SyntheticSequenceOptions options;
  options.num_frames = 20;
  const SyntheticWorld a = MakeWorld(options);
  options.seed = 2;
  const SyntheticWorld b = MakeWorld(options);
  EXPECT_FALSE(SameImage(a.RenderFrame(5).left, b.RenderFrame(5).left));
}

TEST(SyntheticWorld, ImagesDoNotDependOnThreadCount) {
  SyntheticSequenceOptions options;
  options.num_frames = 30;
  const SyntheticWorld world = MakeWorld(options);
  const int threads = cv::getNumThreads();
  cv::setNumThreads(1);
  const StereoFrame one = world.RenderFrame(21);
  cv::setNumThreads(std::max(2, threads));
  const StereoFrame many = world.RenderFrame(21);
  cv::setNumThreads(threads);
  EXPECT_TRUE(SameImage(one.left, many.left));
  EXPECT_TRUE(SameImage(one.right, many.right));
}

TEST(SyntheticTraffic, TrucksOvertakeAndCarsComeTheOtherWayInTheLeftLane) {
  SyntheticSequenceOptions options = CleanOptions();
  options.trajectory = SyntheticTrajectory::kStraight;
  options.num_frames = 200;
  options.num_vehicles = 4;
  const si::SyntheticPath path = si::GenerateSyntheticPath(options);
  // Vehicle k enters at 1 + 3.25 k s: frames 10, 43, 75 and 108 at 10 Hz.
  EXPECT_TRUE(si::TrafficAt(options, path, 9).empty());
  ASSERT_EQ(si::TrafficAt(options, path, 10).size(), 1u);
  ASSERT_EQ(si::TrafficAt(options, path, 43).size(), 2u);
  EXPECT_EQ(si::TrafficAt(options, path, 108).size(), 4u);
  EXPECT_TRUE(si::TrafficAt(options, path, 200).empty());

  // In the camera frame: the truck enters 12 m behind and 3.3 m to the
  // left, standing on the road, and gains 5 m/s; the car enters 100 m ahead
  // and comes at 12 m/s more than the camera's own speed.
  auto in_camera = [&](int frame, int vehicle) {
    const si::MovingBox m = si::TrafficAt(options, path, frame)[vehicle];
    return Eigen::Vector3d(path.world_from_cam[frame].Inverse() * m.world_from_box.translation);
  };
  const Eigen::Vector3d truck = in_camera(10, 0);
  EXPECT_NEAR(truck.x(), -3.3, 0.02);
  EXPECT_NEAR(truck.z(), -12.0, 0.05);
  const si::MovingBox first = si::TrafficAt(options, path, 10)[0];
  EXPECT_NEAR(first.world_from_box.translation.y() + first.half_m.y(), si::kCameraHeightM, 0.03);
  EXPECT_NEAR(in_camera(20, 0).z() - truck.z(), 5.0, 0.05);
  const Eigen::Vector3d car = in_camera(43, 1);
  EXPECT_NEAR(car.x(), -3.3, 0.05);
  EXPECT_NEAR(car.z(), 100.0, 0.1);
  const double camera_m = path.arc_length_m[48] - path.arc_length_m[43];
  EXPECT_NEAR(car.z() - in_camera(48, 1).z(), 6.0 + camera_m, 0.1);
}

TEST(SyntheticTraffic, TruckCoversTheLeftOfTheViewWhileTheCarStandsStill) {
  SyntheticSequenceOptions options = CleanOptions();
  options.num_frames = 130;
  options.num_vehicles = 3;
  const si::SyntheticPath path = si::GenerateSyntheticPath(options);
  const si::SyntheticScene scene(options, path.centre_line);
  const SyntheticWorld world = MakeWorld(options);
  // Frame 105 is in the stop (frames 96-115); the third vehicle, a truck,
  // passes then.
  ASSERT_LT((path.world_from_cam[105].translation - path.world_from_cam[100].translation).norm(),
            1e-9);
  const std::vector<si::MovingBox> traffic = si::TrafficAt(options, path, 105);
  ASSERT_EQ(traffic.size(), 3u);
  for (const si::Camera camera : {si::Camera::kLeft, si::Camera::kRight}) {
    const si::RenderedView view =
        scene.Render(path.world_from_cam[105], world.rig(), camera, traffic);
    const int first_mover_id = 2 + 8 * scene.num_boxes();
    int on_traffic = 0, on_traffic_right_half = 0;
    for (int v = 0; v < view.surface_id.rows; ++v) {
      for (int u = 0; u < view.surface_id.cols; ++u) {
        if (view.surface_id.at<int>(v, u) < first_mover_id) continue;
        ++on_traffic;
        on_traffic_right_half += u >= view.surface_id.cols / 2;
      }
    }
    const double share = on_traffic / static_cast<double>(view.surface_id.total());
    std::cerr << "[ measured ] traffic covers " << 100.0 * share << " % of the "
              << (camera == si::Camera::kLeft ? "left" : "right") << " image\n";
    EXPECT_GT(share, 0.2);
    EXPECT_LT(share, 0.5);
    EXPECT_EQ(on_traffic_right_half, 0);
  }
  // The rest of the image is the static world, unchanged.
  const si::RenderedView with =
      scene.Render(path.world_from_cam[105], world.rig(), si::Camera::kLeft, traffic);
  const si::RenderedView without =
      scene.Render(path.world_from_cam[105], world.rig(), si::Camera::kLeft);
  const cv::Mat right_half =
      cv::Mat(with.radiance,
              cv::Rect(with.radiance.cols / 2, 0, with.radiance.cols / 2, with.radiance.rows));
  const cv::Mat right_half_without =
      cv::Mat(without.radiance,
              cv::Rect(with.radiance.cols / 2, 0, with.radiance.cols / 2, with.radiance.rows));
  EXPECT_EQ(cv::norm(right_half, right_half_without, cv::NORM_INF), 0.0);
  // SyntheticWorld draws the same traffic.
  const StereoFrame frame = world.RenderFrame(105);
  const cv::Mat expected = si::ApplySensorEffects(with.radiance, 0.0, 0.0, 0);
  EXPECT_TRUE(SameImage(frame.left, expected));
}

TEST(SyntheticSensor, NoiseHasTheRequestedSigmaAndChangesWithSeed) {
  SyntheticSequenceOptions options = CleanOptions();
  options.num_frames = 10;
  const si::SyntheticPath path = si::GenerateSyntheticPath(options);
  const si::SyntheticScene scene(options, path.centre_line);
  const SyntheticWorld world = MakeWorld(options);
  const cv::Mat radiance =
      scene.Render(path.world_from_cam[3], world.rig(), si::Camera::kLeft).radiance;
  const cv::Mat clean = si::ApplySensorEffects(radiance, 0.0, 0.0, 0);
  const uint64_t seed_a = si::NoiseSeed(1, 3, si::Camera::kLeft);
  const uint64_t seed_b = si::NoiseSeed(2, 3, si::Camera::kLeft);
  EXPECT_NE(seed_a, si::NoiseSeed(1, 3, si::Camera::kRight));
  EXPECT_NE(seed_a, si::NoiseSeed(1, 4, si::Camera::kLeft));
  const cv::Mat noisy_a = si::ApplySensorEffects(radiance, 0.0, 2.0, seed_a);
  const cv::Mat noisy_a2 = si::ApplySensorEffects(radiance, 0.0, 2.0, seed_a);
  const cv::Mat noisy_b = si::ApplySensorEffects(radiance, 0.0, 2.0, seed_b);
  EXPECT_TRUE(SameImage(noisy_a, noisy_a2));
  EXPECT_FALSE(SameImage(noisy_a, noisy_b));
  // Pixel noise (against the unrounded radiance, away from 0 and 255).
  double sum = 0, sum2 = 0, cross = 0;
  int n = 0;
  for (int y = 0; y < radiance.rows; ++y) {
    for (int x = 0; x < radiance.cols; ++x) {
      const float r = radiance.at<float>(y, x);
      if (r < 10.0f || r > 245.0f) continue;
      const double ea = noisy_a.at<uchar>(y, x) - r;
      const double eb = noisy_b.at<uchar>(y, x) - r;
      sum += ea, sum2 += ea * ea, cross += ea * eb, ++n;
    }
  }
  ASSERT_GT(n, 100000);
  const double mean = sum / n;
  // Rounding adds 1/12 grey level^2 of variance.
  const double sigma = std::sqrt(sum2 / n - mean * mean - 1.0 / 12.0);
  EXPECT_NEAR(mean, 0.0, 0.02);
  EXPECT_NEAR(sigma, 2.0, 0.05);
  EXPECT_LT(std::abs(cross / n) / (sigma * sigma), 0.03);  // seeds independent.
  EXPECT_FALSE(SameImage(clean, noisy_a));
}

TEST(SyntheticSensor, BlurMatchesOpenCvGaussian) {
  cv::Mat radiance(96, 128, CV_32FC1);
  cv::randu(radiance, 0.0, 255.0);
  for (const double sigma : {0.6, 1.5}) {
    const cv::Mat ours = si::ApplySensorEffects(radiance, sigma, 0.0, 0);
    cv::Mat reference;
    cv::GaussianBlur(radiance, reference, cv::Size(0, 0), sigma, sigma, cv::BORDER_REFLECT_101);
    cv::Mat reference8;
    reference.convertTo(reference8, CV_8U);
    // Kernel truncation differs a little (ours at 3 sigma): within 1 grey
    // level after rounding.
    EXPECT_LE(cv::norm(ours, reference8, cv::NORM_INF), 1.0) << sigma;
  }
}

TEST(SyntheticScene, RenderImageEqualsRenderThenSensorEffects) {
  SyntheticSequenceOptions options;
  options.num_frames = 10;
  const si::SyntheticPath path = si::GenerateSyntheticPath(options);
  const si::SyntheticScene scene(options, path.centre_line);
  const SyntheticWorld world = MakeWorld(options);
  for (const si::Camera camera : {si::Camera::kLeft, si::Camera::kRight}) {
    const uint64_t seed = si::NoiseSeed(options.seed, 7, camera);
    const cv::Mat fused =
        scene.RenderImage(path.world_from_cam[7], world.rig(), camera, 0.6, 2.0, seed);
    const cv::Mat separate = si::ApplySensorEffects(
        scene.Render(path.world_from_cam[7], world.rig(), camera).radiance, 0.6, 2.0, seed);
    EXPECT_TRUE(SameImage(fused, separate));
    const StereoFrame frame = world.RenderFrame(7);
    EXPECT_TRUE(SameImage(fused, camera == si::Camera::kLeft ? frame.left : frame.right));
  }
}

// ---------------------------------------------------------------------------
// Geometry.

// The tiled, culled float renderer sees exactly what the brute-force double
// ray caster sees at pixel centres.
TEST(SyntheticScene, RendererAgreesWithBruteForceRayCaster) {
  SyntheticSequenceOptions options;
  const si::SyntheticPath path = si::GenerateSyntheticPath(options);
  const si::SyntheticScene scene(options, path.centre_line);
  const SyntheticWorld world = MakeWorld(options);
  const StereoRig& rig = world.rig();
  cv::RNG rng(7);
  int checked = 0, same_surface = 0, boxes = 0;
  double worst_rel_depth = 0.0;
  for (const int frame : {0, 45, 70, 105, 160, 199}) {
    for (const si::Camera camera : {si::Camera::kLeft, si::Camera::kRight}) {
      const si::RenderedView view = scene.Render(path.world_from_cam[frame], rig, camera);
      for (int k = 0; k < 600; ++k) {
        const int u = rng.uniform(0, rig.image_size.width);
        const int v = rng.uniform(0, rig.image_size.height);
        const std::optional<si::RayHit> hit =
            scene.CastRay(path.world_from_cam[frame], rig, camera, u, v);
        const int id = view.surface_id.at<int>(v, u);
        ++checked;
        if (!hit) {
          same_surface += id == si::kSkyId;
          continue;
        }
        if (hit->surface_id == id) ++same_surface;
        if (hit->surface_id >= 2) ++boxes;
        worst_rel_depth = std::max(
            worst_rel_depth, std::abs(view.depth.at<float>(v, u) - hit->depth_m) / hit->depth_m);
      }
    }
  }
  // float vs double: a ray grazing a box edge may go either way.
  EXPECT_GE(same_surface, checked - 3);
  EXPECT_GT(boxes, checked / 4);
  EXPECT_LT(worst_rel_depth, 1e-3);
}

struct PatchMatch {
  double ncc_true = 0.0;        // at the true correspondence.
  double ncc_shifted = 0.0;     // best of -3 px and +3 px along u.
  double best_offset_px = 0.0;  // offset in [-1, 1] with the highest NCC.
};

// For a patch of `radius` around (u, v) in image `a` of frame `frame_a`,
// finds where every patch pixel is seen in `image_b` (camera `camera_b` of
// frame `frame_b`) by casting rays, and compares the patches. nullopt when
// the patch straddles a depth edge, leaves the image or is occluded in b.
std::optional<PatchMatch> MatchPatch(const si::SyntheticScene& scene, const StereoRig& rig,
                                     const std::vector<Rigid3d>& poses, int frame_a,
                                     si::Camera camera_a, const cv::Mat& image_a, int frame_b,
                                     si::Camera camera_b, const cv::Mat& image_b, int u, int v,
                                     int radius) {
  const Rigid3d world_from_a = si::WorldFromCamera(poses[frame_a], rig, camera_a);
  const Rigid3d b_from_world = si::WorldFromCamera(poses[frame_b], rig, camera_b).Inverse();
  std::vector<double> patch_a;
  std::vector<Eigen::Vector2d> in_b;
  std::vector<double> depth;
  const int side = 2 * radius + 1;
  for (int dy = -radius; dy <= radius; ++dy) {
    for (int dx = -radius; dx <= radius; ++dx) {
      const int ua = u + dx, va = v + dy;
      const std::optional<si::RayHit> hit = scene.CastRay(poses[frame_a], rig, camera_a, ua, va);
      if (!hit) return std::nullopt;
      const Eigen::Vector3d point_a(hit->depth_m * (ua - rig.cx) / rig.fx,
                                    hit->depth_m * (va - rig.cy) / rig.fy, hit->depth_m);
      const Eigen::Vector3d point_b = b_from_world * (world_from_a * point_a);
      if (point_b.z() < 0.5) return std::nullopt;
      const Eigen::Vector2d uv_b(rig.fx * point_b.x() / point_b.z() + rig.cx,
                                 rig.fy * point_b.y() / point_b.z() + rig.cy);
      if (uv_b.x() < 5 || uv_b.y() < 1 || uv_b.x() > rig.image_size.width - 6 ||
          uv_b.y() > rig.image_size.height - 2) {
        return std::nullopt;
      }
      // Visible in b: the ray through uv_b ends at the same point.
      const std::optional<si::RayHit> back =
          scene.CastRay(poses[frame_b], rig, camera_b, uv_b.x(), uv_b.y());
      if (!back || std::abs(back->depth_m - point_b.z()) > 1e-3 * point_b.z()) {
        return std::nullopt;
      }
      patch_a.push_back(image_a.at<uchar>(va, ua));
      in_b.push_back(uv_b);
      depth.push_back(hit->depth_m);
    }
  }
  // No depth edge inside: neighbours within 5% (slanted planes pass).
  for (int i = 0; i < side * side; ++i) {
    if (i % side + 1 < side && std::abs(depth[i] - depth[i + 1]) > 0.05 * depth[i]) {
      return std::nullopt;
    }
    if (i + side < side * side && std::abs(depth[i] - depth[i + side]) > 0.05 * depth[i]) {
      return std::nullopt;
    }
  }
  auto ncc_at = [&](double offset) {
    std::vector<double> patch_b;
    for (const Eigen::Vector2d& p : in_b) {
      patch_b.push_back(SampleBilinear(image_b, p.x() + offset, p.y()));
    }
    return Ncc(patch_a, patch_b);
  };
  PatchMatch m;
  m.ncc_true = ncc_at(0.0);
  m.ncc_shifted = std::max(ncc_at(-3.0), ncc_at(3.0));
  double best = -2.0;
  for (int k = -10; k <= 10; ++k) {
    const double ncc = ncc_at(0.1 * k);
    if (ncc > best) best = ncc, m.best_offset_px = 0.1 * k;
  }
  return m;
}

// Corners of `image`, thinned to at most `max_count`, away from the border.
std::vector<cv::Point> Corners(const cv::Mat& image, int max_count) {
  std::vector<cv::KeyPoint> keypoints;
  cv::FAST(image, keypoints, 20, true);
  std::vector<cv::Point> points;
  const int step = std::max<int>(1, static_cast<int>(keypoints.size()) / max_count);
  for (size_t i = 0; i < keypoints.size(); i += step) {
    const cv::Point p(cvRound(keypoints[i].pt.x), cvRound(keypoints[i].pt.y));
    if (p.x >= 8 && p.y >= 8 && p.x < image.cols - 8 && p.y < image.rows - 8) points.push_back(p);
  }
  return points;
}

// Patch matches of many corners: how well the true correspondence matches,
// how well a 3 px shift does, and where the best match lies.
struct MatchStats {
  std::vector<double> ncc_true, ncc_shifted, offsets;
  int good = 0;  // clearly best at the truth.

  void Add(const PatchMatch& m) {
    ncc_true.push_back(m.ncc_true);
    ncc_shifted.push_back(m.ncc_shifted);
    offsets.push_back(std::abs(m.best_offset_px));
    if (m.ncc_true > 0.9 && m.ncc_shifted < m.ncc_true - 0.1) ++good;
  }
};

// The right image shows each left pixel at u - fx * b / z: a patch matches
// at the true disparity (to a tenth of a pixel) and clearly not 3 px off.
TEST(SyntheticWorld, StereoPairIsGeometricallyConsistent) {
  const SyntheticSequenceOptions options = CleanOptions();
  const si::SyntheticPath path = si::GenerateSyntheticPath(options);
  const si::SyntheticScene scene(options, path.centre_line);
  const SyntheticWorld world = MakeWorld(options);
  MatchStats stats;
  for (const int frame : {0, 50, 100, 150, 199}) {
    const StereoFrame images = world.RenderFrame(frame);
    for (const cv::Point& p : Corners(images.left, 60)) {
      const std::optional<PatchMatch> m =
          MatchPatch(scene, world.rig(), world.world_from_cam(), frame, si::Camera::kLeft,
                     images.left, frame, si::Camera::kRight, images.right, p.x, p.y, 4);
      if (m) stats.Add(*m);
    }
  }
  ASSERT_GE(stats.ncc_true.size(), 100u);
  EXPECT_GE(stats.good, 0.9 * stats.ncc_true.size());
  EXPECT_GT(Median(stats.ncc_true), 0.98);
  EXPECT_LT(Median(stats.ncc_shifted), 0.75);
  EXPECT_LE(Median(stats.offsets), 0.05);
  EXPECT_LE(Percentile(stats.offsets, 0.9), 0.2);
}

// A world point projected into frames i and i+1 shows the same texture
// (KLT's assumption), also while turning and accelerating.
TEST(SyntheticWorld, ConsecutiveFramesAreGeometricallyConsistent) {
  const SyntheticSequenceOptions options = CleanOptions();
  const si::SyntheticPath path = si::GenerateSyntheticPath(options);
  const si::SyntheticScene scene(options, path.centre_line);
  const SyntheticWorld world = MakeWorld(options);
  MatchStats stats;
  for (const int frame : {10, 45, 60, 135, 170}) {
    const StereoFrame a = world.RenderFrame(frame);
    const StereoFrame b = world.RenderFrame(frame + 1);
    for (const cv::Point& p : Corners(a.left, 60)) {
      const std::optional<PatchMatch> m =
          MatchPatch(scene, world.rig(), world.world_from_cam(), frame, si::Camera::kLeft, a.left,
                     frame + 1, si::Camera::kLeft, b.left, p.x, p.y, 4);
      if (m) stats.Add(*m);
    }
  }
  ASSERT_GE(stats.ncc_true.size(), 100u);
  EXPECT_GE(stats.good, 0.85 * stats.ncc_true.size());
  EXPECT_GT(Median(stats.ncc_true), 0.97);
  EXPECT_LT(Median(stats.ncc_shifted), 0.75);
  EXPECT_LE(Median(stats.offsets), 0.05);
  EXPECT_LE(Percentile(stats.offsets, 0.9), 0.2);
}

// The fence stretch repeats along the road: its patches also match one
// stripe period away from the true disparity, which is the point of it.
TEST(SyntheticWorld, RepetitiveStretchIsStereoAmbiguous) {
  SyntheticSequenceOptions options = CleanOptions();
  options.repetitive_texture = true;
  const si::SyntheticPath path = si::GenerateSyntheticPath(options);
  const si::SyntheticScene with_fence(options, path.centre_line);
  options.repetitive_texture = false;
  const si::SyntheticScene without_fence(options, path.centre_line);
  options.repetitive_texture = true;
  const SyntheticWorld world = MakeWorld(options);
  const StereoRig& rig = world.rig();
  const int frame = 100;  // stopped beside the start of the fence.
  const StereoFrame images = world.RenderFrame(frame);
  const si::RenderedView fenced =
      with_fence.Render(path.world_from_cam[frame], rig, si::Camera::kLeft);
  const si::RenderedView plain =
      without_fence.Render(path.world_from_cam[frame], rig, si::Camera::kLeft);
  int fence_pixels = 0, ambiguous = 0;
  for (int v = 150; v < 240; v += 6) {
    for (int u = 640; u < 1200; u += 9) {
      // On the fence: nearer than what is there without it, and a solid
      // surface around (u, v).
      if (!(fenced.depth.at<float>(v, u) > 0.0f) ||
          fenced.depth.at<float>(v, u) > plain.depth.at<float>(v, u) - 0.5f ||
          fenced.surface_id.at<int>(v, u) == plain.surface_id.at<int>(v, u)) {
        continue;
      }
      const double z = fenced.depth.at<float>(v, u);
      const double d = rig.fx * rig.baseline_m / z;
      if (z > 30.0 || u - d < 30) continue;
      std::vector<double> left;
      for (int dy = -3; dy <= 3; ++dy) {
        for (int dx = -3; dx <= 3; ++dx) left.push_back(images.left.at<uchar>(v + dy, u + dx));
      }
      auto ncc = [&](double disparity) {
        std::vector<double> right;
        for (int dy = -3; dy <= 3; ++dy) {
          for (int dx = -3; dx <= 3; ++dx) {
            right.push_back(SampleBilinear(images.right, u + dx - disparity, v + dy));
          }
        }
        return Ncc(left, right);
      };
      // Inside one wide bar there is nothing to match at all.
      double mean = 0.0, var = 0.0;
      for (double x : left) mean += x / left.size();
      for (double x : left) var += (x - mean) * (x - mean) / left.size();
      if (var < 16.0) continue;
      ++fence_pixels;
      double best_elsewhere = -1.0;
      for (double off = 2.0; off <= 60.0 && u - d - off > 5; off += 0.25) {
        best_elsewhere = std::max({best_elsewhere, ncc(d + off), ncc(d - off)});
      }
      if (ncc(d) > 0.8 && best_elsewhere > 0.8) ++ambiguous;
    }
  }
  ASSERT_GE(fence_pixels, 20);
  EXPECT_GE(ambiguous, 0.7 * fence_pixels);
}

TEST(SyntheticWorld, ImagesAreRichInCornersEverywhere) {
  const SyntheticWorld world = MakeWorld(SyntheticSequenceOptions());
  for (const int frame : {0, 40, 65, 100, 130, 170, 199}) {
    const StereoFrame images = world.RenderFrame(frame);
    for (const cv::Mat* image : {&images.left, &images.right}) {
      std::vector<cv::KeyPoint> corners;
      cv::FAST(*image, corners, 20, true);
      EXPECT_GT(corners.size(), 1000u) << "frame " << frame;
      std::vector<int> cells(8 * 4, 0);
      for (const cv::KeyPoint& k : corners) {
        const int cx = std::min(7, static_cast<int>(k.pt.x * 8 / image->cols));
        const int cy = std::min(3, static_cast<int>(k.pt.y * 4 / image->rows));
        ++cells[cy * 8 + cx];
      }
      const int covered =
          static_cast<int>(std::count_if(cells.begin(), cells.end(), [](int n) { return n >= 5; }));
      EXPECT_GT(covered, 0.6 * 32) << "frame " << frame;
    }
  }
}

// ---------------------------------------------------------------------------
// KITTI output.

std::vector<std::string> ReadLines(const std::string& path) {
  std::ifstream file(path);
  std::vector<std::string> lines;
  for (std::string line; std::getline(file, line);) lines.push_back(line);
  return lines;
}

std::vector<double> Numbers(const std::string& text) {
  std::istringstream in(text);
  std::vector<double> values;
  for (double x; in >> x;) values.push_back(x);
  return values;
}

TEST(WriteSyntheticSequence, WritesKittiLayout) {
  SyntheticSequenceOptions options;
  options.num_frames = 4;
  options.image_size = {320, 120};
  options.trajectory = SyntheticTrajectory::kTurns;
  const std::string dir = testing::MakeTempDir("synthetic_kitti") + "/seq/00";
  ASSERT_TRUE(WriteSyntheticSequence(dir, options).ok());
  const SyntheticWorld world = MakeWorld(options);

  namespace fs = std::filesystem;
  for (const char* sub : {"image_0", "image_1"}) {
    int count = 0;
    for (const auto& entry : fs::directory_iterator(fs::path(dir) / sub)) {
      ++count;
      EXPECT_EQ(entry.path().extension(), ".png");
    }
    EXPECT_EQ(count, 4) << sub;
    for (int i = 0; i < 4; ++i) {
      char name[16];
      std::snprintf(name, sizeof(name), "%06d.png", i);
      const cv::Mat image = cv::imread((fs::path(dir) / sub / name).string(), cv::IMREAD_UNCHANGED);
      ASSERT_FALSE(image.empty()) << name;
      EXPECT_EQ(image.type(), CV_8UC1);
      EXPECT_EQ(image.size(), cv::Size(320, 120));
      const StereoFrame frame = world.RenderFrame(i);
      EXPECT_TRUE(SameImage(image, std::string(sub) == "image_0" ? frame.left : frame.right));
    }
  }

  const std::vector<std::string> calib = ReadLines(dir + "/calib.txt");
  ASSERT_EQ(calib.size(), 2u);
  ASSERT_EQ(calib[0].rfind("P0: ", 0), 0u);
  ASSERT_EQ(calib[1].rfind("P1: ", 0), 0u);
  const std::vector<double> p0 = Numbers(calib[0].substr(4));
  const std::vector<double> p1 = Numbers(calib[1].substr(4));
  ASSERT_EQ(p0.size(), 12u);
  ASSERT_EQ(p1.size(), 12u);
  const StereoRig& rig = world.rig();
  EXPECT_DOUBLE_EQ(p0[0], rig.fx);
  EXPECT_DOUBLE_EQ(p0[2], rig.cx);
  EXPECT_DOUBLE_EQ(p0[5], rig.fy);
  EXPECT_DOUBLE_EQ(p0[6], rig.cy);
  EXPECT_DOUBLE_EQ(p0[10], 1.0);
  EXPECT_EQ(p0[3], 0.0);
  EXPECT_NEAR(p1[3], -rig.fx * rig.baseline_m, 1e-9);
  EXPECT_NEAR(-p1[3] / p1[0], options.baseline_m, 1e-12);

  const std::vector<std::string> times = ReadLines(dir + "/times.txt");
  ASSERT_EQ(times.size(), 4u);
  EXPECT_EQ(times[0], "0.000000e+00");
  EXPECT_EQ(times[3], "3.000000e-01");

  const std::vector<std::string> poses = ReadLines(dir + "/poses.txt");
  ASSERT_EQ(poses.size(), 4u);
  for (int i = 0; i < 4; ++i) {
    const std::vector<double> row = Numbers(poses[i]);
    ASSERT_EQ(row.size(), 12u);
    Eigen::Matrix<double, 3, 4> m;
    for (int k = 0; k < 12; ++k) m(k / 4, k % 4) = row[k];
    EXPECT_THAT(Rigid3d::FromMatrix3x4(m),
                testing::Rigid3dNear(world.world_from_cam()[i], 1e-6, 1e-8));
  }
  EXPECT_EQ(poses[0],
            "1.000000000e+00 0.000000000e+00 0.000000000e+00 0.000000000e+00 "
            "0.000000000e+00 1.000000000e+00 0.000000000e+00 0.000000000e+00 "
            "0.000000000e+00 0.000000000e+00 1.000000000e+00 0.000000000e+00");
}

TEST(WriteSyntheticSequence, ReportsBadOptionsAndIoErrors) {
  const std::string root = testing::MakeTempDir("synthetic_kitti_errors");
  SyntheticSequenceOptions options;
  options.num_frames = 0;
  const absl::Status bad = WriteSyntheticSequence(root + "/never", options);
  EXPECT_EQ(bad.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_FALSE(std::filesystem::exists(root + "/never"));

  // A regular file where the sequence folder should go.
  { std::ofstream(root + "/file") << "x"; }
  options.num_frames = 1;
  options.image_size = {64, 64};
  const absl::Status io = WriteSyntheticSequence(root + "/file", options);
  EXPECT_EQ(io.code(), absl::StatusCode::kInternal);
  EXPECT_THAT(std::string(io.message()), HasSubstr("file"));
}

}  // namespace
}  // namespace vo
