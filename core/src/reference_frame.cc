// A new reference frame: the features kept from the last one plus fresh
// corners, each matched across the stereo pair and triangulated.
#include <cmath>
#include <limits>

#include "feature_detector.h"
#include "stereo_matcher.h"
#include "stereo_odometry_impl.h"

namespace vo {
namespace {

// Half size of the stereo refinement window: 11x11 is large enough to average
// noise and small enough to stay on one surface at depth edges.
constexpr int kStereoRefineRadiusPx = 5;

}  // namespace

internal::StereoObservation StereoOdometry::Impl::Observe(const Eigen::Vector3d& point_in_ref,
                                                          cv::Point2f left,
                                                          cv::Point2f right) const {
  left = calibration_.Undistort(left);
  right = calibration_.Undistort(right);
  internal::StereoObservation o;
  o.point_in_ref = point_in_ref;
  o.left_px = Eigen::Vector2d(left.x, left.y);
  o.right_px = Eigen::Vector2d(right.x - calibration_.disparity_offset_px(), right.y);
  return o;
}

bool StereoOdometry::Impl::Triangulate(cv::Point2f left, cv::Point2f right,
                                       Eigen::Vector3d* point) const {
  left = calibration_.Undistort(left);
  right = calibration_.Undistort(right);
  const double disparity = left.x - right.x + calibration_.disparity_offset_px();
  if (!(disparity > 0.0)) return false;
  const double z = rig_.fx * rig_.baseline_m / disparity;
  if (z < internal::kMinFeatureDepthM || z > options_.max_depth_baselines * rig_.baseline_m) {
    return false;
  }
  // Average the two rows: rectification leaves them equal up to noise.
  const double v = 0.5 * (left.y + right.y);
  *point = Eigen::Vector3d((left.x - rig_.cx) * z / rig_.fx, (v - rig_.cy) * z / rig_.fy, z);
  return true;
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
    // The descriptor front end keeps nothing: the frame's own matches
    // (Prepare found them) are the reference.
    ref.descriptors = cur.descriptors;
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
  result->timings.detect_ms += internal::MsSince(start);

  start = std::chrono::steady_clock::now();
  std::vector<Feature> rematched, fresh;
  if (!cur.disparity.empty()) {
    // Dense depth: kept features keep their tracked right positions.
    rematched = std::move(kept);
    for (const cv::Point2f& c : corners) {
      const float d = internal::SampleDisparity(cur.disparity, c);
      if (!std::isfinite(d)) continue;
      Feature f;
      f.left = c;
      f.right = cv::Point2f(c.x - d, c.y);
      if (Triangulate(f.left, f.right, &f.point_in_cam)) fresh.push_back(f);
    }
  } else {
    MatchSparse(cur, kept, corners, &rematched, &fresh);
  }
  result->timings.stereo_ms += internal::MsSince(start);

  result->num_features = static_cast<int>(rematched.size() + corners.size());
  result->num_stereo_matches = static_cast<int>(rematched.size() + fresh.size());
  ref.features = std::move(rematched);
  ref.features.insert(ref.features.end(), fresh.begin(), fresh.end());
  return ref;
}

void StereoOdometry::Impl::MatchSparse(const CurrentFrame& cur, const std::vector<Feature>& kept,
                                       const std::vector<cv::Point2f>& corners,
                                       std::vector<Feature>* kept_out,
                                       std::vector<Feature>* fresh) {
  const StereoFrame& frame = *cur.frame;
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
  for (size_t i = 0; i < left_pts.size(); ++i) {
    if (!std::isfinite(refined[i].x)) continue;
    Feature f = source[i] >= 0 ? kept[source[i]] : Feature();
    f.left = left_pts[i];
    f.right = refined[i];
    if (!Triangulate(f.left, f.right, &f.point_in_cam)) continue;
    (source[i] >= 0 ? kept_out : fresh)->push_back(f);
  }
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

}  // namespace vo
