// KLT association: reference features tracked into the current pair from
// where a predicted motion puts them, checked by closing the stereo loop;
// and the turn guesses that re-seed it after a sharp turn.
#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>
#include <opencv2/video/tracking.hpp>

#include "image_shift.h"
#include "stereo_matcher.h"
#include "stereo_odometry_impl.h"

namespace vo {
namespace {

// Turn guesses: up to twice this many rotations found by phase correlation
// (each try costs about one KLT pass); rotations that move the image less
// than kMinTurnShiftPx are within the pyramid's reach of the no-motion try.
constexpr int kTurnGuesses = 3;
constexpr double kMinTurnShiftPx = 12.0;

// Whether p lies at least `margin` pixels inside an image of `size`.
bool Inside(cv::Point2f p, const cv::Size& size, float margin) {
  return p.x >= margin && p.y >= margin && p.x < static_cast<float>(size.width) - 1 - margin &&
         p.y < static_cast<float>(size.height) - 1 - margin;
}

}  // namespace

void StereoOdometry::Impl::PredictReference(const Rigid3d& curr_from_ref,
                                            std::vector<cv::Point2f>* left,
                                            std::vector<cv::Point2f>* right) const {
  constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();
  left->assign(reference_.features.size(), cv::Point2f(kNaN, kNaN));
  right->assign(reference_.features.size(), cv::Point2f(kNaN, kNaN));
  for (size_t i = 0; i < reference_.features.size(); ++i) {
    const Eigen::Vector3d p = curr_from_ref * reference_.features[i].point_in_cam;
    if (!(p.z() > internal::kMinFeatureDepthM)) continue;
    const cv::Point2f gl(static_cast<float>(rig_.fx * p.x() / p.z() + rig_.cx),
                         static_cast<float>(rig_.fy * p.y() / p.z() + rig_.cy));
    const cv::Point2f gr(static_cast<float>(rig_.fx * (p.x() - rig_.baseline_m) / p.z() + rig_.cx),
                         gl.y);
    (*left)[i] = gl;
    (*right)[i] = gr;
  }
}

internal::Association StereoOdometry::Impl::AssociateKlt(const CurrentFrame& cur,
                                                         const Rigid3d& curr_from_ref_guess,
                                                         const internal::DeepPyramids* deep,
                                                         TrackResult* result) {
  const auto start = std::chrono::steady_clock::now();
  const auto& ref = reference_;
  const int n = static_cast<int>(ref.features.size());
  const bool dense = !cur.disparity.empty();

  // Every feature starts where the guess puts it: with a good start KLT
  // converges for the large flow of fast driving and turns. A feature
  // predicted off the image starts where it was.
  std::vector<cv::Point2f> ref_left(n), ref_right(n), left, right;
  PredictReference(curr_from_ref_guess, &left, &right);
  for (int i = 0; i < n; ++i) {
    const Feature& f = ref.features[i];
    ref_left[i] = f.left;
    ref_right[i] = f.right;
    // (NaN fails the test too.)
    if (Inside(left[i], rig_.image_size, 0) && Inside(right[i], rig_.image_size, 0)) {
      left[i] = calibration_.Distort(left[i]);
      right[i] = calibration_.Distort(right[i]);
    } else {
      left[i] = f.left;
      right[i] = f.right;
    }
  }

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
                             deep ? deep->cur_left : cur.left_pyramid, ref_left, left, status_left,
                             err_left, win, levels, criteria, cv::OPTFLOW_USE_INITIAL_FLOW);
  });
  if (!dense) {
    tasks.push_back([&] {
      cv::calcOpticalFlowPyrLK(deep ? deep->ref_right : ref.right_pyramid,
                               deep ? deep->cur_right : cur.right_pyramid, ref_right, right,
                               status_right, err_right, win, levels, criteria,
                               cv::OPTFLOW_USE_INITIAL_FLOW);
    });
  }
  if (n > 0) pool_.Run(tasks);

  for (int i = 0; i < n; ++i) status_left[i] = status_left[i] && status_right[i];
  const std::vector<uint8_t> ok = CheckTracks(cur, status_left, &left, &right);

  Association a;
  a.curr_from_ref_guess = curr_from_ref_guess;
  for (int i = 0; i < n; ++i) {
    if (!ok[i]) continue;
    a.sources.push_back(i);
    a.obs.push_back(Observe(ref.features[i].point_in_cam, left[i], right[i]));
    Feature f = ref.features[i];
    f.left = left[i];
    f.right = right[i];
    a.tracked.push_back(f);
  }
  result->timings.temporal_ms += internal::MsSince(start);
  return a;
}

std::vector<uint8_t> StereoOdometry::Impl::CheckTracks(const CurrentFrame& cur,
                                                       const std::vector<uint8_t>& tracked,
                                                       std::vector<cv::Point2f>* left,
                                                       std::vector<cv::Point2f>* right) {
  // Circular check: left(ref) -> left(t) by KLT, left(t) -> right(t) by a row
  // search, which must land where right(ref) -> right(t) by KLT landed; the
  // loop back to left(ref) is the reference's own stereo match. With dense
  // depth the right end is read from the disparity instead.
  const int n = static_cast<int>(tracked.size());
  const bool dense = !cur.disparity.empty();
  std::vector<uint8_t> ok(n, 0);
  const float margin = static_cast<float>(options_.stereo.patch_radius_px + 1);
  pool_.ParallelFor(n, [&](int begin, int end) {
    for (int i = begin; i < end; ++i) {
      cv::Point2f& l = (*left)[i];
      cv::Point2f& r = (*right)[i];
      if (!tracked[i] || !Inside(l, rig_.image_size, margin)) continue;
      if (dense) {
        const float d = internal::SampleDisparity(cur.disparity, l);
        if (!std::isfinite(d)) continue;
        r = cv::Point2f(l.x - d, l.y);
      } else if (!Inside(r, rig_.image_size, margin) || !ClosesLoop(*cur.frame, l, r)) {
        continue;
      }
      ok[i] = l.x - r.x > 0.f;
    }
  });
  return ok;
}

bool StereoOdometry::Impl::ClosesLoop(const StereoFrame& frame, cv::Point2f left,
                                      cv::Point2f right) const {
  if (std::abs(left.y - right.y) > options_.temporal.max_row_error_px) return false;
  const float closed =
      internal::MatchNearGuess(frame.left, frame.right, left, right.x, 3, options_.stereo);
  return std::isfinite(closed) &&
         std::abs(closed - right.x) <= options_.temporal.max_circular_error_px;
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
  // than the rotation alone explains) vote for. Each view alone re-finds
  // some turns the other misses.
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

}  // namespace vo
