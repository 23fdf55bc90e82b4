#include "vo/core/stereo_odometry.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <functional>
#include <limits>
#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>
#include <optional>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "descriptor_tracker.h"
#include "image_shift.h"
#include "stereo_matcher.h"
#include "stereo_odometry_impl.h"
#include "warped_tracker.h"

namespace vo {
namespace {

// Adds one frame's evidence to a self-calibrated value kept as the
// information-weighted mean of a prior and every frame's own minimum,
// clamped to +-max_abs. The frame's own minimum is value - gradient /
// information; weighting it by the information avoids the division, which a
// frame with almost no evidence (standing still) would blow up.
void AddEvidence(const internal::ScalarEvidence& e, double prior_information, double prior_value,
                 double max_abs, double* information, double* weighted_sum, double* value) {
  const double weighted = e.information * *value - e.gradient;
  if (!(e.information > 0.0) || !std::isfinite(weighted)) return;
  *information += e.information;
  *weighted_sum += weighted;
  const double estimate =
      (prior_information * prior_value + *weighted_sum) / (prior_information + *information);
  if (std::isfinite(estimate)) *value = std::clamp(estimate, -max_abs, max_abs);
}

using internal::ThreadPool;

// Above this speed a measured motion is treated as a failure, not as motion:
// 250 km/h is beyond any platform this engine is meant for.
constexpr double kMaxSpeedMps = 70.0;
// Points nearer than this (metres) are mostly stereo-matching noise on the car's hood.
constexpr double kMinFeatureDepthM = 0.5;
// Half size of the stereo refinement window: 11x11 is large enough to average
// noise and small enough to stay on one surface at depth edges.
constexpr int kStereoRefineRadiusPx = 5;
// After tracking failed from both the constant-velocity and the no-motion
// prediction, KLT is re-seeded from up to twice this many rotations found by
// phase correlation (TurnGuesses; each try costs about one KLT pass);
// rotations that move the image less than kMinTurnShiftPx are within the
// pyramid's reach of the no-motion try.
constexpr int kTurnGuesses = 3;
constexpr double kMinTurnShiftPx = 12.0;
// Descriptor matching with a velocity: a reference point's match is looked
// for within this many pixels of where the constant-velocity prediction puts
// it (both images).
constexpr float kDescriptorWindowPx = 40.f;
// Warped re-tracking (temporal.warped_templates) runs when KLT kept fewer
// than this share of the reference's features: at speed (KITTI at 3x keeps
// 46-57 %), rarely at 10 Hz and city speed (78-82 %), where running it on
// every frame measured 3 % worse on the perturbed KITTI clips.
constexpr double kWarpBelowKltShare = 0.7;
// Then a patch is re-tracked when the motion stretches or shears it by more
// than this (at 0.9 m per frame: points nearer than about 15 m), or when KLT
// lost it. Below it KLT's undeformed patch is as good.
constexpr double kWarpMinDeformation = 0.06;
// A point low enough to be on the road (temporal.road_below_camera_m) is
// warped as the road only when its patch deforms by more than this as a wall
// would: at 1x speed the two models differ little, and the road model is wrong
// for the foot of a wall or a wheel. 0.15 is 1-2x speed on KITTI for the
// nearest road; at 0 the synthetic drives at 1-2x scored 25-45 % worse.
constexpr double kRoadMinDeformation = 0.15;
// The start is the motion's prediction: a track that moves further from it
// found something else.
constexpr float kWarpMaxShiftPx = 6.f;
// A motion with fewer inliers than this many times min_inliers that also
// explains less than this share of the temporal matches is weak: the other
// predictions are tried as well, and the one with the most inliers is kept.
constexpr int kWeakInlierFactor = 3;
constexpr double kWeakInlierShare = 0.3;
// Predictions closer than this (metres, radians: under 2 px for a point 2 m
// away) start KLT from the same place, so only one of them is tried.
constexpr double kSamePredictionM = 0.005;
constexpr double kSamePredictionRad = 0.05 * M_PI / 180.0;
// PreferPredictedMotion: the prediction's own error, a fixed part (metres)
// and one growing with the time predicted over (m/s); observations agree
// with the prediction within this many RANSAC inlier thresholds.
constexpr double kPredictionSlackM = 0.05;
constexpr double kVelocityErrorMps = 0.3;
constexpr double kAgreeWithPredictionGain = 3.0;

// Auto-exposure changes the brightness of whole frames, and Lucas-Kanade has
// no gain term: a 30 % jump biases every track. The pyramids KLT sees are
// therefore scaled so that their median grey level follows the reference's,
// within these bounds (beyond them the frame is too different to trust a
// global gain). Below kMinGainChange nothing is scaled, so steady exposure
// costs nothing and gives the same tracks as before.
constexpr double kMaxGainCorrection = 1.6;
constexpr double kMinGainChange = 0.03;

// Median grey level of an 8-bit image from a subsampled histogram (every 4th
// pixel of every 4th row: plenty for a global statistic, ~0.05 ms).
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

// later_ns - earlier_ns in seconds, for later_ns >= earlier_ns (ValidateFrame
// makes timestamps increase). Timestamps come from the wire, and the
// difference of two int64 can overflow int64 (undefined behaviour, e.g.
// -9.2e18 then 9.2e18; reproduced with tests/fuzz/fuzz_frame), so subtract as
// uint64, where wrap-around is defined and gives the exact distance.
double SecondsBetween(int64_t earlier_ns, int64_t later_ns) {
  return 1e-9 *
         static_cast<double>(static_cast<uint64_t>(later_ns) - static_cast<uint64_t>(earlier_ns));
}

double MsSince(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start)
      .count();
}

// Scales a motion by `s` on the manifold (s = dt_now / dt_then), for the
// constant-velocity prediction when frames are dropped.
// Whether a motion estimated again from another association replaces the
// current one: it must succeed, and beat a current success (a weak one) on
// inliers.
bool RetryWins(const internal::MotionEstimate& retry, const internal::MotionEstimate& current) {
  return retry.success &&
         (!current.success || retry.inlier_indices.size() > current.inlier_indices.size());
}

Rigid3d ScaleMotion(const Rigid3d& m, double s) {
  const Eigen::AngleAxisd aa(m.rotation);
  return Rigid3d(Eigen::Quaterniond(Eigen::AngleAxisd(aa.angle() * s, aa.axis())),
                 m.translation * s);
}

}  // namespace

absl::Status StereoOdometry::Impl::ValidateFrame(const StereoFrame& frame) const {
  auto check_image = [&](const cv::Mat& image, const char* name) -> absl::Status {
    if (image.empty()) return absl::InvalidArgumentError(absl::StrCat(name, " image is empty"));
    if (image.type() != CV_8UC1) {
      return absl::InvalidArgumentError(absl::StrCat(name, " image has OpenCV type ", image.type(),
                                                     ", expected 8-bit grey (CV_8UC1)"));
    }
    if (image.size() != rig_.image_size) {
      return absl::InvalidArgumentError(
          absl::StrFormat("%s image is %dx%d, calibration expects %dx%d", name, image.cols,
                          image.rows, rig_.image_size.width, rig_.image_size.height));
    }
    return absl::OkStatus();
  };
  if (auto s = check_image(frame.left, "left"); !s.ok()) return s;
  if (auto s = check_image(frame.right, "right"); !s.ok()) return s;
  if (!frame.disparity.empty()) {
    if (frame.disparity.type() != CV_32FC1 || frame.disparity.size() != rig_.image_size) {
      return absl::InvalidArgumentError(
          absl::StrFormat("disparity map is %dx%d of OpenCV type %d, expected %dx%d CV_32FC1",
                          frame.disparity.cols, frame.disparity.rows, frame.disparity.type(),
                          rig_.image_size.width, rig_.image_size.height));
    }
  }
  if (num_frames_ > 0 && frame.timestamp_ns <= last_timestamp_ns_) {
    return absl::FailedPreconditionError(absl::StrCat("timestamp ", frame.timestamp_ns,
                                                      " ns does not increase (last was ",
                                                      last_timestamp_ns_, " ns)"));
  }
  return absl::OkStatus();
}

internal::StereoObservation StereoOdometry::Impl::Observe(const Eigen::Vector3d& point_in_ref,
                                                          cv::Point2f left,
                                                          cv::Point2f right) const {
  left = Undistort(left);
  right = Undistort(right);
  internal::StereoObservation o;
  o.point_in_ref = point_in_ref;
  o.left_px = Eigen::Vector2d(left.x, left.y);
  o.right_px = Eigen::Vector2d(right.x - disparity_offset_px_, right.y);
  return o;
}

bool StereoOdometry::Impl::Triangulate(cv::Point2f left, cv::Point2f right,
                                       Eigen::Vector3d* point) const {
  left = Undistort(left);
  right = Undistort(right);
  const double disparity = left.x - right.x + disparity_offset_px_;
  if (!(disparity > 0.0)) return false;
  const double z = rig_.fx * rig_.baseline_m / disparity;
  if (z < kMinFeatureDepthM || z > options_.max_depth_baselines * rig_.baseline_m) return false;
  // Average the two rows: rectification leaves them equal up to noise.
  const double v = 0.5 * (left.y + right.y);
  *point = Eigen::Vector3d((left.x - rig_.cx) * z / rig_.fx, (v - rig_.cy) * z / rig_.fy, z);
  return true;
}

std::vector<Rigid3d> StereoOdometry::Impl::TurnGuesses(const CurrentFrame& cur,
                                                       const Rigid3d& curr_from_ref_guess) const {
  // A restored state may hold no reference images (they are optional).
  if (reference_.left_pyramid.empty() || reference_.right_pyramid.empty() ||
      cur.left_pyramid.empty() || cur.right_pyramid.empty()) {
    return {};
  }
  const cv::Mat& from = reference_.left_pyramid[0];
  const cv::Mat& to = cur.left_pyramid[0];
  // Two views of the same turn, alternated: on a cylinder a yaw is exact for
  // far points; the plain image's shift is what near points (which move more
  // than the rotation alone explains) vote for. On the synthetic drives at 5x
  // speed each view alone re-finds some turns the other misses.
  const std::vector<internal::RotationCandidate> on_cylinder =
      internal::RotationCandidates(from, to, rig_.fx, rig_.fy, rig_.cx, rig_.cy, kTurnGuesses);
  std::vector<internal::RotationCandidate> on_image;
  for (const cv::Point2d& shift : internal::ImageShiftCandidates(from, to, kTurnGuesses)) {
    // A point far ahead moves right by fx tan(yaw) and down by -fy tan(pitch).
    on_image.push_back({std::atan2(shift.x, rig_.fx), -std::atan2(shift.y, rig_.fy)});
  }
  std::vector<internal::RotationCandidate> candidates;
  for (int i = 0; i < kTurnGuesses; ++i) {
    if (i < static_cast<int>(on_cylinder.size())) candidates.push_back(on_cylinder[i]);
    if (i < static_cast<int>(on_image.size())) candidates.push_back(on_image[i]);
  }

  std::vector<Rigid3d> guesses;
  std::vector<internal::RotationCandidate> tried;
  const auto px = [&](double yaw, double pitch) { return std::hypot(yaw, pitch) * rig_.fx; };
  for (const internal::RotationCandidate& r : candidates) {
    // Within the pyramid's reach of "no rotation" (the still guess covered
    // it) or of a guess already made.
    if (px(r.yaw_rad, r.pitch_rad) < kMinTurnShiftPx) continue;
    if (std::any_of(tried.begin(), tried.end(), [&](const internal::RotationCandidate& t) {
          return px(r.yaw_rad - t.yaw_rad, r.pitch_rad - t.pitch_rad) < kMinTurnShiftPx;
        })) {
      continue;
    }
    tried.push_back(r);
    guesses.emplace_back(
        Eigen::Quaterniond(Eigen::AngleAxisd(r.yaw_rad, Eigen::Vector3d::UnitY())) *
            Eigen::Quaterniond(Eigen::AngleAxisd(r.pitch_rad, Eigen::Vector3d::UnitX())),
        curr_from_ref_guess.translation);
  }
  return guesses;
}

void StereoOdometry::Impl::PreferPredictedMotion(
    const std::vector<internal::StereoObservation>& obs, const Rigid3d& curr_from_ref_guess,
    double dt_s, internal::MotionEstimate* motion, TrackResult* result) const {
  const double a = options_.max_acceleration_mps2;
  if (!(a > 0.0) || !(dt_s > 0.0)) return;
  // Where the camera is, seen from the reference frame.
  const auto deviation = [&](const Rigid3d& curr_from_ref) {
    return (curr_from_ref.Inverse().translation - curr_from_ref_guess.Inverse().translation).norm();
  };
  // Half a t^2, plus what the velocity's own error (about 1-2 cm per frame
  // at 10 Hz) adds over dt.
  const double allowed = 0.5 * a * dt_s * dt_s + kPredictionSlackM + kVelocityErrorMps * dt_s;
  const double measured = deviation(motion->curr_from_ref);
  if (measured <= allowed) return;

  // The observations the prediction explains, and their own motion.
  std::vector<internal::StereoObservation> agreeing;
  std::vector<int> source;
  const double gate2 = std::pow(kAgreeWithPredictionGain * options_.ransac.inlier_threshold_px, 2);
  Eigen::Vector4d residual;
  for (int i = 0; i < static_cast<int>(obs.size()); ++i) {
    internal::StereoReprojectionResidual(obs[i], rig_, curr_from_ref_guess, &residual, nullptr);
    if (residual.head<2>().squaredNorm() <= gate2 && residual.tail<2>().squaredNorm() <= gate2) {
      agreeing.push_back(obs[i]);
      source.push_back(i);
    }
  }
  const int best_inliers = static_cast<int>(motion->inlier_indices.size());
  if (static_cast<int>(agreeing.size()) < options_.min_inliers) {
    result->message = absl::StrFormat(
        "motion %.2f m from the prediction (more than %.2f m: %.0f m/s^2 allows), but only %d "
        "observations agree with the prediction: kept",
        measured, allowed, a, static_cast<int>(agreeing.size()));
    return;
  }
  internal::MotionEstimate alternative = EstimateOrExplain(agreeing, curr_from_ref_guess);
  if (!alternative.success || !alternative.curr_from_ref.IsFinite() ||
      deviation(alternative.curr_from_ref) > allowed) {
    result->message = absl::StrFormat(
        "motion %.2f m from the prediction (more than %.2f m: %.0f m/s^2 allows); the %d "
        "observations that agree with the prediction give no motion within it: kept",
        measured, allowed, a, static_cast<int>(agreeing.size()));
    return;
  }
  for (int& i : alternative.inlier_indices) i = source[i];
  result->message = absl::StrFormat(
      "kept the motion of the %d inliers that agree with the prediction; RANSAC's best (%d "
      "inliers, %.2f m from the prediction, more than %.0f m/s^2 allows) is taken for a "
      "moving object",
      static_cast<int>(alternative.inlier_indices.size()), best_inliers, measured, a);
  *motion = std::move(alternative);
}

void StereoOdometry::Impl::Prepare(const StereoFrame& frame, CurrentFrame* cur,
                                   TrackResult* result) {
  cur->frame = &frame;
  const auto start = std::chrono::steady_clock::now();
  std::vector<std::function<void()>> tasks;
  if (!UsesDescriptors()) {
    tasks.push_back([&] {
      cur->left_klt_median =
          BuildKltPyramid(frame.left, reference_.left_klt_median, &cur->left_pyramid);
    });
    tasks.push_back([&] {
      cur->right_klt_median =
          BuildKltPyramid(frame.right, reference_.right_klt_median, &cur->right_pyramid);
    });
  }
  if (!frame.disparity.empty()) {
    cur->disparity = frame.disparity;
  } else if (options_.depth != DepthSource::kSparse) {
    tasks.push_back([&] {
      cur->disparity =
          internal::ComputeDenseDisparity(frame.left, frame.right, options_.depth, options_.dense);
    });
  }
  pool_.Run(tasks);
  result->timings.pyramid_ms = MsSince(start);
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

StereoOdometry::Impl::DeepPyramids StereoOdometry::Impl::BuildDeepPyramids(const CurrentFrame& cur,
                                                                           int levels) {
  DeepPyramids deep;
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

internal::Reference StereoOdometry::Impl::MakeReference(const CurrentFrame& cur,
                                                        std::vector<Feature> kept,
                                                        const Rigid3d& world_from_cam,
                                                        TrackResult* result) {
  const StereoFrame& frame = *cur.frame;
  Reference ref;
  ref.timestamp_ns = frame.timestamp_ns;
  ref.world_from_cam = world_from_cam;
  ref.left_pyramid = cur.left_pyramid;
  ref.right_pyramid = cur.right_pyramid;
  ref.left_klt_median = cur.left_klt_median;
  ref.right_klt_median = cur.right_klt_median;

  if (UsesDescriptors()) {
    auto start = std::chrono::steady_clock::now();
    ref.descriptors = internal::DetectAndMatchStereo(frame.left, frame.right, options_, &pool_);
    result->timings.detect_ms += MsSince(start);
    for (size_t i = 0; i < ref.descriptors.left_points.size(); ++i) {
      Feature f;
      f.left = ref.descriptors.left_points[i];
      f.right = ref.descriptors.right_points[i];
      if (!Triangulate(f.left, f.right, &f.point_in_cam)) f.point_in_cam.setConstant(NAN);
      ref.features.push_back(f);
    }
    result->num_features = static_cast<int>(ref.descriptors.num_left_keypoints);
    result->num_stereo_matches = static_cast<int>(ref.features.size());
    return ref;
  }

  // Older tracks first: they have survived many checks (SOFT's track-age prior).
  {
    std::vector<cv::Point2f> pts;
    std::vector<float> rank;
    for (const Feature& f : kept) {
      pts.push_back(f.left);
      rank.push_back(-static_cast<float>(f.age));
    }
    std::vector<Feature> selected;
    for (int i : internal::BucketSelect(pts, rank, rig_.image_size, options_.features)) {
      selected.push_back(kept[i]);
    }
    kept.swap(selected);
  }

  auto start = std::chrono::steady_clock::now();
  std::vector<cv::Point2f> existing;
  existing.reserve(kept.size());
  for (const Feature& f : kept) existing.push_back(f.left);
  // Only a new reference needs corners, so a frame that keeps the old one
  // detects none. FAST runs in bands on both cores (DetectCorners).
  const std::vector<cv::Point2f> corners = internal::SelectBucketedCorners(
      internal::DetectCorners(frame.left, options_.features, &pool_), rig_.image_size,
      options_.features, existing);
  result->timings.detect_ms += MsSince(start);

  start = std::chrono::steady_clock::now();
  std::vector<Feature> fresh;
  if (!cur.disparity.empty()) {
    for (const cv::Point2f& c : corners) {
      const float d = internal::SampleDisparity(cur.disparity, c);
      if (!std::isfinite(d)) continue;
      Feature f;
      f.left = c;
      f.right = cv::Point2f(c.x - d, c.y);
      if (Triangulate(f.left, f.right, &f.point_in_cam)) fresh.push_back(f);
    }
  } else {
    std::vector<float> right_u;
    internal::MatchAlongRows(frame.left, frame.right, corners, options_.stereo, &pool_, &right_u);
    // Tracked features are re-matched too: their right position came from a
    // KLT chain of its own, and letting the left and right chains drift apart
    // would turn disparity noise into a random walk (and, through z = fb/d,
    // into a depth bias that inflates the translation).
    std::vector<cv::Point2f> left_pts, right_pts;
    std::vector<int> source;  // >= 0: index into kept; -1: fresh corner
    for (size_t i = 0; i < kept.size(); ++i) {
      left_pts.push_back(kept[i].left);
      right_pts.push_back(kept[i].right);
      source.push_back(static_cast<int>(i));
    }
    for (size_t i = 0; i < corners.size(); ++i) {
      if (!std::isfinite(right_u[i])) continue;
      left_pts.push_back(corners[i]);
      right_pts.push_back(cv::Point2f(right_u[i], corners[i].y));
      source.push_back(-1);
    }
    const std::vector<cv::Point2f> refined = RefineStereo(cur, left_pts, right_pts);
    std::vector<Feature> rematched;
    for (size_t i = 0; i < left_pts.size(); ++i) {
      if (!std::isfinite(refined[i].x)) continue;
      Feature f = source[i] >= 0 ? kept[source[i]] : Feature();
      f.left = left_pts[i];
      f.right = refined[i];
      if (!Triangulate(f.left, f.right, &f.point_in_cam)) continue;
      (source[i] >= 0 ? rematched : fresh).push_back(f);
    }
    kept.swap(rematched);
  }
  result->timings.stereo_ms += MsSince(start);

  result->num_features = static_cast<int>(kept.size() + corners.size());
  result->num_stereo_matches = static_cast<int>(kept.size() + fresh.size());
  ref.features = std::move(kept);
  ref.features.insert(ref.features.end(), fresh.begin(), fresh.end());
  return ref;
}

std::vector<cv::Point2f> StereoOdometry::Impl::RefineStereo(
    const CurrentFrame& cur, const std::vector<cv::Point2f>& left,
    const std::vector<cv::Point2f>& right_guess) {
  const int n = static_cast<int>(left.size());
  std::vector<cv::Point2f> refined(n);
  const float nan = std::numeric_limits<float>::quiet_NaN();
  pool_.ParallelFor(n, [&](int begin, int end) {
    for (int i = begin; i < end; ++i) {
      const float u = internal::RefineAlongRow(cur.frame->left, cur.frame->right, left[i],
                                               right_guess[i].x, kStereoRefineRadiusPx, 1.5f);
      refined[i] = std::isfinite(u) ? cv::Point2f(u, left[i].y) : cv::Point2f(nan, nan);
    }
  });
  return refined;
}

void StereoOdometry::Impl::AssociateKlt(const CurrentFrame& cur, const Rigid3d& curr_from_ref_guess,
                                        const DeepPyramids* deep,
                                        std::vector<internal::StereoObservation>* obs,
                                        std::vector<Feature>* tracked, TrackResult* result,
                                        std::vector<int>* sources) {
  const StereoFrame& frame = *cur.frame;
  const auto& ref = reference_;
  const int n = static_cast<int>(ref.features.size());
  const bool dense = !cur.disparity.empty();
  const float w = static_cast<float>(rig_.image_size.width);
  const float h = static_cast<float>(rig_.image_size.height);
  auto inside = [&](cv::Point2f p, float margin) {
    return p.x >= margin && p.y >= margin && p.x < w - 1 - margin && p.y < h - 1 - margin;
  };

  // Predict every feature's position from the constant-velocity motion: with a
  // good start KLT converges for the large flow of fast driving and turns.
  // A feature predicted off the image starts where it was.
  std::vector<cv::Point2f> ref_left(n), ref_right(n), guess_left, guess_right;
  PredictReference(curr_from_ref_guess, &guess_left, &guess_right);
  for (int i = 0; i < n; ++i) {
    const Feature& f = ref.features[i];
    ref_left[i] = f.left;
    ref_right[i] = f.right;
    // (NaN fails the test too.)
    if (inside(guess_left[i], 0) && inside(guess_right[i], 0)) {
      guess_left[i] = Distort(guess_left[i]);
      guess_right[i] = Distort(guess_right[i]);
    } else {
      guess_left[i] = f.left;
      guess_right[i] = f.right;
    }
  }

  const auto start = std::chrono::steady_clock::now();
  const cv::Size win(options_.temporal.klt_window_px, options_.temporal.klt_window_px);
  const cv::TermCriteria criteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS,
                                  options_.temporal.klt_max_iterations, 0.01);
  std::vector<uint8_t> status_left(n, 0), status_right(n, dense ? 1 : 0);
  std::vector<float> err_left, err_right;
  // Left and right tracks are independent: one task each, so both cores work
  // and the result is the same with one thread.
  std::vector<std::function<void()>> tasks;
  const int levels = deep ? deep->levels : options_.temporal.klt_pyramid_levels;
  tasks.push_back([&] {
    cv::calcOpticalFlowPyrLK(deep ? deep->ref_left : ref.left_pyramid,
                             deep ? deep->cur_left : cur.left_pyramid, ref_left, guess_left,
                             status_left, err_left, win, levels, criteria,
                             cv::OPTFLOW_USE_INITIAL_FLOW);
  });
  if (!dense) {
    tasks.push_back([&] {
      cv::calcOpticalFlowPyrLK(deep ? deep->ref_right : ref.right_pyramid,
                               deep ? deep->cur_right : cur.right_pyramid, ref_right, guess_right,
                               status_right, err_right, win, levels, criteria,
                               cv::OPTFLOW_USE_INITIAL_FLOW);
    });
  }
  if (n > 0) pool_.Run(tasks);
  result->timings.temporal_ms = MsSince(start);

  // Circular check: left(ref) -> left(t) by KLT, left(t) -> right(t) by a row
  // search, which must land where right(ref) -> right(t) by KLT landed; the
  // loop back to left(ref) is the reference's own stereo match.
  std::vector<uint8_t> ok(n, 0);
  const float margin = static_cast<float>(options_.stereo.patch_radius_px + 1);
  pool_.ParallelFor(n, [&](int begin, int end) {
    for (int i = begin; i < end; ++i) {
      if (!status_left[i] || !status_right[i]) continue;
      cv::Point2f& l = guess_left[i];
      cv::Point2f& r = guess_right[i];
      if (!inside(l, margin)) continue;
      if (dense) {
        const float d = internal::SampleDisparity(cur.disparity, l);
        if (!std::isfinite(d)) continue;
        r = cv::Point2f(l.x - d, l.y);
      } else {
        if (!inside(r, margin) || !ClosesLoop(frame, l, r)) continue;
      }
      if (!(l.x - r.x > 0.f)) continue;
      ok[i] = 1;
    }
  });

  for (int i = 0; i < n; ++i) {
    if (!ok[i]) continue;
    if (sources) sources->push_back(i);
    obs->push_back(Observe(ref.features[i].point_in_cam, guess_left[i], guess_right[i]));
    Feature f = ref.features[i];
    f.left = guess_left[i];
    f.right = guess_right[i];
    tracked->push_back(f);
  }
  result->num_temporal_matches = static_cast<int>(obs->size());
}

bool StereoOdometry::Impl::ClosesLoop(const StereoFrame& frame, cv::Point2f left,
                                      cv::Point2f right) const {
  if (std::abs(left.y - right.y) > options_.temporal.max_row_error_px) return false;
  const float closed =
      internal::MatchNearGuess(frame.left, frame.right, left, right.x, 3, options_.stereo);
  return std::isfinite(closed) &&
         std::abs(closed - right.x) <= options_.temporal.max_circular_error_px;
}

void StereoOdometry::Impl::RetrackWarped(const CurrentFrame& cur,
                                         const std::vector<int>& klt_sources,
                                         const Rigid3d& curr_from_ref,
                                         internal::MotionEstimate* motion,
                                         std::vector<internal::StereoObservation>* obs,
                                         std::vector<Feature>* tracked, TrackResult* result) {
  const auto start = std::chrono::steady_clock::now();
  const StereoFrame& frame = *cur.frame;
  const auto& ref = reference_;
  const int n = static_cast<int>(ref.features.size());
  std::vector<int> klt_observation(n, -1);
  for (size_t k = 0; k < klt_sources.size(); ++k) klt_observation[klt_sources[k]] = k;

  const float w = static_cast<float>(rig_.image_size.width);
  const float h = static_cast<float>(rig_.image_size.height);
  const float margin = static_cast<float>(options_.stereo.patch_radius_px + 1);
  auto inside = [&](cv::Point2f p) {
    return p.x >= margin && p.y >= margin && p.x < w - 1 - margin && p.y < h - 1 - margin;
  };
  // Ideal-pinhole pixel of a reference-camera point seen from the current
  // left (shift 0) or right (shift = baseline) camera.
  auto project = [&](const Eigen::Vector3d& p_ref, double shift) {
    const Eigen::Vector3d p = curr_from_ref * p_ref;
    return Eigen::Vector2d(rig_.fx * (p.x() - shift) / p.z() + rig_.cx,
                           rig_.fy * p.y() / p.z() + rig_.cy);
  };
  const int radius = options_.temporal.klt_window_px / 2;
  std::vector<uint8_t> ok(n, 0);
  std::vector<cv::Point2f> left(n), right(n);
  pool_.ParallelFor(n, [&](int begin, int end) {
    for (int i = begin; i < end; ++i) {
      const Feature& f = ref.features[i];
      const Eigen::Vector3d& p = f.point_in_cam;
      if (!((curr_from_ref * p).z() > kMinFeatureDepthM)) continue;
      const Eigen::Vector2d l0 = project(p, 0.0), r0 = project(p, rig_.baseline_m);
      const cv::Point2f l_start =
          Distort(cv::Point2f(static_cast<float>(l0.x()), static_cast<float>(l0.y())));
      const cv::Point2f r_start =
          Distort(cv::Point2f(static_cast<float>(r0.x()), static_cast<float>(r0.y())));
      if (!inside(l_start) || !inside(r_start)) continue;
      // How the patch deforms, as the image motion of the 3D steps that one
      // pixel along u and v make on the surface through p; returns the
      // largest stretch or shear of the two images.
      const Eigen::Vector3d step_u(p.z() / rig_.fx, 0.0, 0.0);
      Eigen::Matrix2d warp_left, warp_right;
      auto deform = [&](const Eigen::Vector3d& step_v) {
        warp_left << project(p + step_u, 0.0) - l0, project(p + step_v, 0.0) - l0;
        warp_right << project(p + step_u, rig_.baseline_m) - r0,
            project(p + step_v, rig_.baseline_m) - r0;
        return std::max((warp_left - Eigen::Matrix2d::Identity()).cwiseAbs().maxCoeff(),
                        (warp_right - Eigen::Matrix2d::Identity()).cwiseAbs().maxCoeff());
      };
      // A surface facing the camera at the point's depth.
      double deformation = deform(Eigen::Vector3d(0.0, p.z() / rig_.fy, 0.0));
      const double road = options_.temporal.road_below_camera_m;
      if (road > 0.0 && p.y() >= road && deformation > kRoadMinDeformation) {
        // A level road through p: one pixel down is nearer along the ray.
        const double dz = -p.z() * p.z() / (rig_.fy * p.y());
        deformation = deform(Eigen::Vector3d(p.x() * dz / p.z(), 0.0, dz));
      }
      if (klt_observation[i] >= 0 && !(deformation > kWarpMinDeformation)) continue;
      cv::Point2f l = l_start, r = r_start;
      if (!internal::TrackWarpedPatch(ref.left_pyramid[0], cur.left_pyramid[0], f.left, warp_left,
                                      radius, kWarpMaxShiftPx, &l) ||
          !internal::TrackWarpedPatch(ref.right_pyramid[0], cur.right_pyramid[0], f.right,
                                      warp_right, radius, kWarpMaxShiftPx, &r)) {
        continue;
      }
      // The same checks as KLT's tracks.
      if (!inside(l) || !inside(r) || !ClosesLoop(frame, l, r) || !(l.x - r.x > 0.f)) continue;
      left[i] = l;
      right[i] = r;
      ok[i] = 1;
    }
  });

  // Merged: the warped track where there is one, else KLT's.
  std::vector<internal::StereoObservation> merged;
  std::vector<Feature> merged_tracked;
  for (int i = 0; i < n; ++i) {
    if (ok[i]) {
      merged.push_back(Observe(ref.features[i].point_in_cam, left[i], right[i]));
      Feature f = ref.features[i];
      f.left = left[i];
      f.right = right[i];
      merged_tracked.push_back(f);
    } else if (klt_observation[i] >= 0) {
      merged.push_back((*obs)[klt_observation[i]]);
      merged_tracked.push_back((*tracked)[klt_observation[i]]);
    }
  }
  result->timings.temporal_ms += MsSince(start);

  const auto motion_start = std::chrono::steady_clock::now();
  internal::MotionEstimate retracked = EstimateOrExplain(merged, curr_from_ref);
  result->timings.motion_ms += MsSince(motion_start);
  if (!retracked.success ||
      (motion->success && retracked.inlier_indices.size() <= motion->inlier_indices.size())) {
    return;
  }
  *motion = std::move(retracked);
  obs->swap(merged);
  tracked->swap(merged_tracked);
  result->num_temporal_matches = static_cast<int>(obs->size());
}

void StereoOdometry::Impl::PredictReference(const Rigid3d& curr_from_ref,
                                            std::vector<cv::Point2f>* left,
                                            std::vector<cv::Point2f>* right) const {
  constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();
  left->assign(reference_.features.size(), cv::Point2f(kNaN, kNaN));
  right->assign(reference_.features.size(), cv::Point2f(kNaN, kNaN));
  for (size_t i = 0; i < reference_.features.size(); ++i) {
    const Eigen::Vector3d p = curr_from_ref * reference_.features[i].point_in_cam;
    if (!(p.z() > kMinFeatureDepthM)) continue;
    const cv::Point2f gl(static_cast<float>(rig_.fx * p.x() / p.z() + rig_.cx),
                         static_cast<float>(rig_.fy * p.y() / p.z() + rig_.cy));
    const cv::Point2f gr(static_cast<float>(rig_.fx * (p.x() - rig_.baseline_m) / p.z() + rig_.cx),
                         gl.y);
    (*left)[i] = gl;
    (*right)[i] = gr;
  }
}

void StereoOdometry::Impl::AssociateDescriptors(const internal::DescriptorFrame& current,
                                                const internal::TemporalPrediction* prediction,
                                                std::vector<internal::StereoObservation>* obs,
                                                TrackResult* result) const {
  const auto start = std::chrono::steady_clock::now();
  obs->clear();
  for (const auto& [ri, ci] :
       internal::MatchTemporalCircular(reference_.descriptors, current, options_, prediction)) {
    const Feature& f = reference_.features[ri];
    if (!f.point_in_cam.allFinite()) continue;
    obs->push_back(Observe(f.point_in_cam, current.left_points[ci], current.right_points[ci]));
  }
  result->num_temporal_matches = static_cast<int>(obs->size());
  result->timings.temporal_ms += MsSince(start);
}

void StereoOdometry::Impl::RetryDescriptorsAnywhere(const internal::DescriptorFrame& current,
                                                    const Rigid3d& curr_from_ref_guess,
                                                    internal::MotionEstimate* motion,
                                                    std::vector<internal::StereoObservation>* obs,
                                                    TrackResult* result) const {
  std::vector<internal::StereoObservation> anywhere;
  TrackResult retry_result = *result;
  AssociateDescriptors(current, nullptr, &anywhere, &retry_result);
  const auto start = std::chrono::steady_clock::now();
  internal::MotionEstimate retry = EstimateOrExplain(anywhere, curr_from_ref_guess);
  retry_result.timings.motion_ms += MsSince(start);
  if (!RetryWins(retry, *motion)) {
    result->timings = retry_result.timings;  // the try still cost its time
    return;
  }
  *motion = std::move(retry);
  *obs = std::move(anywhere);
  *result = retry_result;
  result->message = "matched without the constant-velocity window";
}

bool StereoOdometry::Impl::IsWeak(const internal::MotionEstimate& motion, int num_matches) const {
  const int inliers = static_cast<int>(motion.inlier_indices.size());
  return inliers < kWeakInlierFactor * options_.min_inliers &&
         inliers < kWeakInlierShare * num_matches;
}

void StereoOdometry::Impl::RetryOtherPredictions(
    const CurrentFrame& cur, const Rigid3d& still_guess, const Rigid3d& curr_from_ref_guess,
    internal::MotionEstimate* motion, std::vector<internal::StereoObservation>* obs,
    std::vector<Feature>* tracked, TrackResult* result) {
  // Tracks again from `guess`; takes the new association if it tracks and
  // (when the current motion succeeded, weakly) has more inliers.
  const auto retry = [&](const Rigid3d& guess, const DeepPyramids* deep) {
    std::vector<internal::StereoObservation> retry_obs;
    std::vector<Feature> retry_tracked;
    TrackResult retry_result = *result;
    AssociateKlt(cur, guess, deep, &retry_obs, &retry_tracked, &retry_result);
    const auto start = std::chrono::steady_clock::now();
    internal::MotionEstimate retry_motion = EstimateOrExplain(retry_obs, guess);
    retry_result.timings.motion_ms += MsSince(start);
    retry_result.timings.temporal_ms += result->timings.temporal_ms;
    if (!RetryWins(retry_motion, *motion)) {
      result->timings = retry_result.timings;  // the try still cost its time
      return false;
    }
    *motion = std::move(retry_motion);
    *obs = std::move(retry_obs);
    *tracked = std::move(retry_tracked);
    *result = retry_result;
    return true;
  };
  const auto good = [&] {
    return motion->success && !IsWeak(*motion, result->num_temporal_matches);
  };
  const bool was_weak = motion->success;  // not failed, so here because it is weak
  const std::string why =
      was_weak ? absl::StrFormat("the constant-velocity one gave only %d inliers of %d matches",
                                 static_cast<int>(motion->inlier_indices.size()),
                                 result->num_temporal_matches)
               : std::string("the constant-velocity one failed");
  // A sudden change of motion (braking hard, a kerb, a dropped frame the
  // timestamps do not show): from "no motion since the last frame". A sharp
  // turn (or a turn at high frame stride) moves every far point further than
  // the pyramid reaches: from the rotation that best aligns the two images.
  // Standing still, the two predictions are the same one and KLT would only
  // repeat the pass it just made.
  const Rigid3d between = curr_from_ref_guess * still_guess.Inverse();
  const bool try_still = has_velocity_ && (between.translation.norm() >= kSamePredictionM ||
                                           between.AngleRad() >= kSamePredictionRad);
  if (try_still && retry(still_guess, nullptr)) {
    result->message = absl::StrCat("tracked from the no-motion prediction (", why, ")");
  }
  std::vector<Rigid3d> turns;
  if (!good()) turns = TurnGuesses(cur, curr_from_ref_guess);
  if (!turns.empty()) {
    // One level more: a turn guess is rougher than a velocity guess.
    const DeepPyramids deep = BuildDeepPyramids(cur, options_.temporal.klt_pyramid_levels + 1);
    for (size_t k = 0; k < turns.size() && !good(); ++k) {
      if (retry(turns[k], &deep)) {
        result->message = absl::StrFormat("tracked from turn guess %d of %d (%.1f deg; %s)", k + 1,
                                          turns.size(), turns[k].AngleRad() * 180.0 / M_PI, why);
      }
    }
  }
  if (was_weak && result->message.empty()) {
    result->message =
        absl::StrCat("kept a weak motion: ", why, ", and no other prediction tracked more");
  }
  if (!motion->success && (try_still || !turns.empty())) {
    absl::StrAppend(&motion->message, " (also tried",
                    try_still ? " the no-motion prediction and" : "", " ", turns.size(),
                    " turn guesses)");
  }
}

void StereoOdometry::Impl::UpdateSelfCalibration(
    const std::vector<internal::StereoObservation>& obs, const internal::MotionEstimate& motion) {
  const SelfCalibrationOptions& sc = options_.self_calibration;
  // k1 first: its evidence is computed with the offset the observations
  // were built with.
  if (sc.estimate_radial_distortion) {
    AddEvidence(
        internal::EstimateRadialK1Evidence(obs, motion.inlier_indices, rig_, motion.curr_from_ref,
                                           options_.refinement.huber_px, disparity_offset_px_),
        internal::kRadialPriorInformation, 0.0, internal::kMaxRadialK1, &k1_information_,
        &k1_weighted_sum_, &radial_k1_);
  }
  if (sc.estimate_disparity_offset) {
    AddEvidence(
        internal::EstimateDisparityOffsetEvidence(
            obs, motion.inlier_indices, rig_, motion.curr_from_ref, options_.refinement.huber_px),
        sc.prior_information, sc.initial_disparity_offset_px, sc.max_disparity_offset_px,
        &offset_information_, &offset_weighted_sum_, &disparity_offset_px_);
  }
}

absl::StatusOr<TrackResult> StereoOdometry::Impl::Track(const StereoFrame& frame) {
  if (absl::Status s = ValidateFrame(frame); !s.ok()) return s;
  const auto start = std::chrono::steady_clock::now();
  TrackResult result;
  result.timestamp_ns = frame.timestamp_ns;
  result.disparity_offset_px = disparity_offset_px_;
  result.radial_k1 = radial_k1_;

  try {
    CurrentFrame cur;
    Prepare(frame, &cur, &result);

    if (!has_reference_) {
      reference_ = MakeReference(cur, {}, world_from_cam_, &result);
      has_reference_ = true;
      result.state = TrackingState::kInitializing;
      result.is_keyframe = true;
      result.world_from_cam = world_from_cam_;
      result.num_temporal_matches = 0;
    } else {
      const double dt_s = SecondsBetween(last_timestamp_ns_, frame.timestamp_ns);
      const Rigid3d world_from_prev = world_from_cam_;
      // Constant velocity, scaled when frames were dropped.
      Rigid3d predicted_prev_from_curr;
      if (has_velocity_) {
        const double s = std::clamp(dt_s / std::max(1e-6, velocity_dt_s_), 0.0, 5.0);
        predicted_prev_from_curr = ScaleMotion(velocity_prev_from_curr_, s);
      }
      const Rigid3d world_from_curr_guess = world_from_prev * predicted_prev_from_curr;
      const Rigid3d curr_from_ref_guess =
          world_from_curr_guess.Inverse() * reference_.world_from_cam;

      std::vector<internal::StereoObservation> obs;
      std::vector<Feature> tracked;
      std::vector<int> klt_sources;  // reference index of each KLT observation
      internal::DescriptorFrame current;
      std::optional<internal::TemporalPrediction> predicted;
      if (UsesDescriptors()) {
        const auto t0 = std::chrono::steady_clock::now();
        current = internal::DetectAndMatchStereo(frame.left, frame.right, options_, &pool_);
        result.timings.detect_ms += MsSince(t0);
        // With a velocity, each point is searched for near where it should be.
        if (has_velocity_) {
          predicted.emplace();
          predicted->radius_px = kDescriptorWindowPx;
          PredictReference(curr_from_ref_guess, &predicted->left, &predicted->right);
        }
        AssociateDescriptors(current, predicted ? &*predicted : nullptr, &obs, &result);
      } else {
        AssociateKlt(cur, curr_from_ref_guess, nullptr, &obs, &tracked, &result, &klt_sources);
      }

      const auto motion_start = std::chrono::steady_clock::now();
      internal::MotionEstimate motion = EstimateOrExplain(obs, curr_from_ref_guess);
      result.timings.motion_ms = MsSince(motion_start);
      // Warped re-tracking needs KLT's sparse tracks (not dense depth).
      const bool can_warp =
          !UsesDescriptors() && options_.temporal.warped_templates && cur.disparity.empty();
      if (can_warp && motion.success &&
          static_cast<double>(klt_sources.size()) <
              kWarpBelowKltShare * static_cast<double>(reference_.features.size())) {
        RetrackWarped(cur, klt_sources, motion.curr_from_ref, &motion, &obs, &tracked, &result);
      }
      // A reference with fewer points than a motion needs (a covered lens, a
      // blank wall) fails from any prediction: retrying would only spend
      // phase correlations and KLT passes (14 ms a frame on flat frames).
      const bool can_retry = static_cast<int>(reference_.features.size()) >= options_.min_inliers;
      if (!can_retry && !motion.success) {
        absl::StrAppend(&motion.message, "; the reference frame has only ",
                        reference_.features.size(), " features, so no other prediction was tried");
      }
      if (predicted && can_retry &&
          (!motion.success || IsWeak(motion, result.num_temporal_matches))) {
        RetryDescriptorsAnywhere(current, curr_from_ref_guess, &motion, &obs, &result);
      }
      if (!UsesDescriptors() && can_retry &&
          (!motion.success || IsWeak(motion, result.num_temporal_matches))) {
        const Rigid3d still_guess = world_from_prev.Inverse() * reference_.world_from_cam;
        RetryOtherPredictions(cur, still_guess, curr_from_ref_guess, &motion, &obs, &tracked,
                              &result);
      }
      // Last resort: every reference patch warped by the constant-velocity
      // prediction. At speed near patches grow faster than KLT follows.
      if (can_warp && can_retry && has_velocity_ &&
          (!motion.success || IsWeak(motion, result.num_temporal_matches))) {
        RetrackWarped(cur, {}, curr_from_ref_guess, &motion, &obs, &tracked, &result);
      }

      const double ref_dt_s = SecondsBetween(reference_.timestamp_ns, frame.timestamp_ns);
      if (motion.success && motion.curr_from_ref.IsFinite() &&
          motion.curr_from_ref.translation.norm() > kMaxSpeedMps * std::max(ref_dt_s, 0.01)) {
        motion.success = false;
        motion.message = absl::StrFormat("implausible motion of %.2f m in %.3f s",
                                         motion.curr_from_ref.translation.norm(), ref_dt_s);
      }
      if (motion.success && !motion.curr_from_ref.IsFinite()) {
        motion.success = false;
        motion.message = "motion estimate is not finite";
      }
      if (motion.success && has_velocity_) {
        PreferPredictedMotion(obs, curr_from_ref_guess,
                              SecondsBetween(last_tracked_timestamp_ns_, frame.timestamp_ns),
                              &motion, &result);
      }

      if (motion.success) {
        UpdateSelfCalibration(obs, motion);
        result.state = TrackingState::kTracking;
        result.num_inliers = static_cast<int>(motion.inlier_indices.size());
        result.reprojection_rmse_px = motion.rmse_px;
        world_from_cam_ = reference_.world_from_cam * motion.curr_from_ref.Inverse();
        const bool moved =
            motion.curr_from_ref.translation.norm() >= options_.keyframe.min_translation_m ||
            motion.curr_from_ref.AngleRad() * 180.0 / M_PI >= options_.keyframe.min_rotation_deg;
        // Keep the reference while standing still, unless its features are
        // running out (then a fresh reference costs nothing in accuracy).
        const bool weak = result.num_inliers < 3 * options_.min_inliers;
        if (moved || weak || UsesDescriptors()) {
          std::vector<Feature> kept;
          if (!UsesDescriptors()) {
            for (int idx : motion.inlier_indices) {
              Feature f = tracked[idx];
              if (!Triangulate(f.left, f.right, &f.point_in_cam)) continue;
              ++f.age;
              kept.push_back(f);
            }
          }
          const int num_temporal = result.num_temporal_matches;
          reference_ = MakeReference(cur, std::move(kept), world_from_cam_, &result);
          result.num_temporal_matches = num_temporal;
          result.is_keyframe = true;
        } else {
          result.num_features = static_cast<int>(reference_.features.size());
          result.num_stereo_matches = result.num_temporal_matches;
        }
      } else {
        // Lost: follow the prediction and start afresh from this frame so the
        // next good frame recovers.
        result.state = TrackingState::kLost;
        result.message = motion.message;
        world_from_cam_ = world_from_curr_guess;
        const int num_temporal = result.num_temporal_matches;
        reference_ = MakeReference(cur, {}, world_from_cam_, &result);
        result.num_temporal_matches = num_temporal;
        result.is_keyframe = true;
      }
      result.world_from_cam = world_from_cam_;
      result.prev_from_curr = world_from_prev.Inverse() * world_from_cam_;
      if (result.state == TrackingState::kTracking) last_tracked_timestamp_ns_ = frame.timestamp_ns;
      if (result.state == TrackingState::kTracking && dt_s > 0) {
        velocity_prev_from_curr_ = result.prev_from_curr;
        velocity_dt_s_ = dt_s;
        has_velocity_ = true;
      }
    }
  } catch (const cv::Exception& e) {
    return absl::InternalError(absl::StrCat("OpenCV failed while tracking: ", e.what()));
  }

  last_timestamp_ns_ = frame.timestamp_ns;
  ++num_frames_;
  result.timings.total_ms = MsSince(start);
  return result;
}

StereoOdometry::StereoOdometry(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
StereoOdometry::~StereoOdometry() = default;

absl::StatusOr<std::unique_ptr<StereoOdometry>> StereoOdometry::Create(
    const StereoRig& rig, const StereoOdometryOptions& options, const Rigid3d& world_from_cam0) {
  if (absl::Status s = rig.Validate(); !s.ok()) return s;
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  // OpenCV's StereoBM refuses a window larger than the image (every frame
  // would fail inside OpenCV; found by tests/fuzz/fuzz_session_config).
  if (options.depth == DepthSource::kStereoBm &&
      (options.dense.block_size > rig.image_size.width ||
       options.dense.block_size > rig.image_size.height)) {
    return absl::InvalidArgumentError(absl::StrCat("dense.block_size ", options.dense.block_size,
                                                   " is larger than the ", rig.image_size.width,
                                                   "x", rig.image_size.height, " image"));
  }
  if (!world_from_cam0.IsFinite()) {
    return absl::InvalidArgumentError("initial pose world_from_cam0 is not finite");
  }
  // Rigid3d normalises its quaternion, but normalising one whose squared norm
  // overflows (a component of 1e200) gives zero, not a rotation (found by
  // tests/fuzz/fuzz_session_config through the server's Rigid3FromProto).
  if (std::abs(world_from_cam0.rotation.norm() - 1.0) > 1e-6) {
    return absl::InvalidArgumentError(
        absl::StrCat("initial pose world_from_cam0 has a rotation of norm ",
                     world_from_cam0.rotation.norm(), ", expected a unit quaternion"));
  }
  return std::unique_ptr<StereoOdometry>(
      new StereoOdometry(std::make_unique<Impl>(rig, options, world_from_cam0)));
}

absl::StatusOr<TrackResult> StereoOdometry::Track(const StereoFrame& frame) {
  return impl_->Track(frame);
}
const Rigid3d& StereoOdometry::world_from_cam() const { return impl_->world_from_cam(); }
std::string StereoOdometry::SaveState() const {
  std::string out;
  impl_->SaveState(&out);
  return out;
}
void StereoOdometry::SaveState(std::string* out) const { impl_->SaveState(out); }
absl::Status StereoOdometry::RestoreState(absl::string_view state) {
  return impl_->RestoreState(state);
}
const StereoRig& StereoOdometry::rig() const { return impl_->rig(); }
const StereoOdometryOptions& StereoOdometry::options() const { return impl_->options(); }
int64_t StereoOdometry::num_frames() const { return impl_->num_frames(); }

}  // namespace vo
