// Warped re-tracking (temporal.warped_templates): at speed, near patches
// grow and shear faster than KLT's undeformed window follows. Each reference
// patch is warped by a motion to how it should look now (a surface facing
// the camera, or the level road) and tracked from there.
#include <algorithm>
#include <cmath>

#include "stereo_odometry_impl.h"
#include "warped_tracker.h"

namespace vo {
namespace {

// A patch is re-tracked when the motion stretches or shears it by more than
// this (at 0.9 m per frame: points nearer than about 15 m), or when KLT lost
// it. Below it KLT's undeformed patch is as good.
constexpr double kWarpMinDeformation = 0.06;
// A point low enough to be on the road (temporal.road_below_camera_m) is
// warped as the road only when its patch deforms by more than this as a wall
// would: at 1x speed the two models differ little, and the road model is wrong
// for the foot of a wall or a wheel.
constexpr double kRoadMinDeformation = 0.15;
// The start is the motion's prediction: a track that moves further from it
// found something else.
constexpr float kWarpMaxShiftPx = 6.f;

// How a reference point's patch looks from the current cameras at
// curr_from_ref: where it lands and the 2x2 image warps of both patches.
class PatchWarp {
 public:
  PatchWarp(const StereoRig& rig, const Rigid3d& curr_from_ref)
      : rig_(rig), curr_from_ref_(curr_from_ref) {}

  // Ideal-pinhole pixel of a reference-camera point seen from the current
  // left (shift 0) or right (shift = baseline) camera.
  Eigen::Vector2d Project(const Eigen::Vector3d& p_ref, double shift) const {
    const Eigen::Vector3d p = curr_from_ref_ * p_ref;
    return Eigen::Vector2d(rig_.fx * (p.x() - shift) / p.z() + rig_.cx,
                           rig_.fy * p.y() / p.z() + rig_.cy);
  }

  // The image motion of the 3D steps that one pixel along u and v make on
  // the surface through p (step_v: the v step); fills the two warps and
  // returns their largest stretch or shear.
  double Deform(const Eigen::Vector3d& p, const Eigen::Vector3d& step_v, Eigen::Matrix2d* left,
                Eigen::Matrix2d* right) const {
    const Eigen::Vector3d step_u(p.z() / rig_.fx, 0.0, 0.0);
    const Eigen::Vector2d l0 = Project(p, 0.0), r0 = Project(p, rig_.baseline_m);
    *left << Project(p + step_u, 0.0) - l0, Project(p + step_v, 0.0) - l0;
    *right << Project(p + step_u, rig_.baseline_m) - r0, Project(p + step_v, rig_.baseline_m) - r0;
    return std::max((*left - Eigen::Matrix2d::Identity()).cwiseAbs().maxCoeff(),
                    (*right - Eigen::Matrix2d::Identity()).cwiseAbs().maxCoeff());
  }

  // A surface facing the camera at p's depth or, for a point at least
  // `road_below_m` below the camera (0: never) that deforms enough, the
  // level road through it.
  double SurfaceWarps(const Eigen::Vector3d& p, double road_below_m, Eigen::Matrix2d* left,
                      Eigen::Matrix2d* right) const {
    const double deformation = Deform(p, Eigen::Vector3d(0.0, p.z() / rig_.fy, 0.0), left, right);
    if (!(road_below_m > 0.0 && p.y() >= road_below_m && deformation > kRoadMinDeformation)) {
      return deformation;
    }
    // One pixel down on a level road is nearer along the ray.
    const double dz = -p.z() * p.z() / (rig_.fy * p.y());
    return Deform(p, Eigen::Vector3d(p.x() * dz / p.z(), 0.0, dz), left, right);
  }

 private:
  const StereoRig& rig_;
  const Rigid3d& curr_from_ref_;
};

}  // namespace

internal::Association StereoOdometry::Impl::AssociateWarped(const CurrentFrame& cur,
                                                            const Association* klt,
                                                            const Rigid3d& curr_from_ref,
                                                            TrackResult* result) {
  const auto start = std::chrono::steady_clock::now();
  const auto& ref = reference_;
  const int n = static_cast<int>(ref.features.size());
  std::vector<int> klt_observation(n, -1);
  if (klt != nullptr) {
    for (size_t k = 0; k < klt->sources.size(); ++k) klt_observation[klt->sources[k]] = k;
  }
  const float w = static_cast<float>(rig_.image_size.width);
  const float h = static_cast<float>(rig_.image_size.height);
  const float margin = static_cast<float>(options_.stereo.patch_radius_px + 1);
  auto inside = [&](cv::Point2f p) {
    return p.x >= margin && p.y >= margin && p.x < w - 1 - margin && p.y < h - 1 - margin;
  };
  const auto to_image = [&](const Eigen::Vector2d& p) {
    return calibration_.Distort(cv::Point2f(static_cast<float>(p.x()), static_cast<float>(p.y())));
  };
  const PatchWarp warp(rig_, curr_from_ref);
  const int radius = options_.temporal.klt_window_px / 2;
  std::vector<uint8_t> ok(n, 0);
  std::vector<cv::Point2f> left(n), right(n);
  pool_.ParallelFor(n, [&](int begin, int end) {
    for (int i = begin; i < end; ++i) {
      const Feature& f = ref.features[i];
      const Eigen::Vector3d& p = f.point_in_cam;
      if (!((curr_from_ref * p).z() > internal::kMinFeatureDepthM)) continue;
      cv::Point2f l = to_image(warp.Project(p, 0.0));
      cv::Point2f r = to_image(warp.Project(p, rig_.baseline_m));
      if (!inside(l) || !inside(r)) continue;
      Eigen::Matrix2d warp_left, warp_right;
      const double deformation =
          warp.SurfaceWarps(p, options_.temporal.road_below_camera_m, &warp_left, &warp_right);
      if (klt_observation[i] >= 0 && !(deformation > kWarpMinDeformation)) continue;
      if (!internal::TrackWarpedPatch(ref.left_pyramid[0], cur.left_pyramid[0], f.left, warp_left,
                                      radius, kWarpMaxShiftPx, &l) ||
          !internal::TrackWarpedPatch(ref.right_pyramid[0], cur.right_pyramid[0], f.right,
                                      warp_right, radius, kWarpMaxShiftPx, &r)) {
        continue;
      }
      // The same checks as KLT's tracks.
      if (!inside(l) || !inside(r) || !ClosesLoop(*cur.frame, l, r) || !(l.x - r.x > 0.f)) continue;
      left[i] = l;
      right[i] = r;
      ok[i] = 1;
    }
  });

  // Merged: the warped track where there is one, else KLT's.
  Association merged;
  merged.curr_from_ref_guess = curr_from_ref;
  for (int i = 0; i < n; ++i) {
    if (ok[i]) {
      merged.obs.push_back(Observe(ref.features[i].point_in_cam, left[i], right[i]));
      Feature f = ref.features[i];
      f.left = left[i];
      f.right = right[i];
      merged.tracked.push_back(f);
    } else if (klt_observation[i] >= 0) {
      merged.obs.push_back(klt->obs[klt_observation[i]]);
      merged.tracked.push_back(klt->tracked[klt_observation[i]]);
    } else {
      continue;
    }
    merged.sources.push_back(i);
  }
  result->timings.temporal_ms += internal::MsSince(start);
  return merged;
}

}  // namespace vo
