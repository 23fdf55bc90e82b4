#ifndef VO_SIM_SRC_SYNTHETIC_SCENE_INTERNAL_H_
#define VO_SIM_SRC_SYNTHETIC_SCENE_INTERNAL_H_

// Private pieces of the synthetic sequence renderer, exposed for its tests:
// the trajectory generator, the scene (with a brute-force ray caster that is
// independent of the renderer's acceleration structure), and the sensor model.

#include <Eigen/Core>
#include <cstdint>
#include <memory>
#include <opencv2/core.hpp>
#include <optional>
#include <vector>

#include "vo/core/rigid3.h"
#include "vo/core/stereo_rig.h"
#include "vo/sim/synthetic_sequence.h"

namespace vo::synthetic_internal {

// Height of the (left) camera above the road. The world frame is the first
// left camera (y down), so the road is the plane y = +kCameraHeightM.
inline constexpr double kCameraHeightM = 1.65;
// Spacing of the road centre-line samples, metres of arc length.
inline constexpr double kCentreLineStepM = 0.5;

// One sample of the road centre-line: the driven path on the plane y = 0 of
// the world (camera height), extended straight before the first frame and
// after the last one so the scene reaches past both ends.
struct PathPoint {
  double s_m = 0.0;          // arc length from the first camera (< 0 behind it).
  double x_m = 0.0;          // world x.
  double z_m = 0.0;          // world z.
  double heading_rad = 0.0;  // yaw about y: forward = (sin, 0, cos).
};

struct SyntheticPath {
  // Left camera, one per frame; the first one is the identity.
  std::vector<Rigid3d> world_from_cam;
  std::vector<double> speed_mps;     // per frame.
  std::vector<double> arc_length_m;  // per frame: distance driven.
  // Uniform in arc length (kCentreLineStepM), increasing s.
  std::vector<PathPoint> centre_line;
};

// Deterministic: depends on trajectory, num_frames and frame_rate_hz only.
SyntheticPath GenerateSyntheticPath(const SyntheticSequenceOptions& options);

enum class Camera { kLeft = 0, kRight = 1 };

// A box moving through the static scene (traffic), placed for one frame. Its
// axes are x right, y down, z forward; the pose is that of its centre.
struct MovingBox {
  Rigid3d world_from_box;
  Eigen::Vector3d half_m = Eigen::Vector3d::Ones();
  float gain = 0.9f;  // value = shade * (gain * texture + bias), as static objects.
  float bias = 0.04f;
  float tex_offset_s = 0.0f;  // where its texture starts, metres.
  float tex_offset_t = 0.0f;
};

// The traffic of SyntheticSequenceOptions::num_vehicles at frame `index`:
// vehicles in the lane left of the path, alternately a truck overtaking at
// 5 m/s more than the camera's speed (also while it stands still) and an
// oncoming car at 12 m/s. Vehicle k enters at 1 + 3.25 k s: a truck 12 m
// behind the camera, a car 100 m ahead. Those not on the road's extent are
// left out.
std::vector<MovingBox> TrafficAt(const SyntheticSequenceOptions& options, const SyntheticPath& path,
                                 int index);

// What a pixel centre sees. Surface ids: 0 sky, 1 road, 2 + 8 * box + face
// for a box face (face = 2 * axis + (0 for the -axis side, 1 for +axis)).
inline constexpr int kSkyId = 0;
inline constexpr int kRoadId = 1;

struct RayHit {
  double depth_m = 0.0;  // z of the hit point in the camera that cast the ray.
  int surface_id = kSkyId;
};

// Output of one camera before the sensor effects.
struct RenderedView {
  cv::Mat radiance;    // CV_32FC1 grey levels, about 0..255.
  cv::Mat depth;       // CV_32FC1 metres at each pixel centre, 0 for sky.
  cv::Mat surface_id;  // CV_32SC1, see RayHit.
};

// The static world: a textured road plane plus axis-aligned boxes (facades,
// shop fronts, parked cars, poles, crates, a periodic fence) laid out in
// segments that follow the centre-line. Immutable after construction, so
// Render and CastRay may be called from several threads at once.
class SyntheticScene {
 public:
  SyntheticScene(const SyntheticSequenceOptions& options,
                 const std::vector<PathPoint>& centre_line);
  ~SyntheticScene();
  SyntheticScene(const SyntheticScene&) = delete;
  SyntheticScene& operator=(const SyntheticScene&) = delete;

  // Renders `camera` of the rig whose left camera is at world_from_left.
  // Which far objects are drawn is decided from the left camera, so both
  // images of a pair show the same geometry. Pixel (u, v) integer is the
  // centre of a pixel; rays go through K^-1 (u, v, 1). Uses cv::parallel_for_
  // over rows; the result does not depend on the number of threads.
  // `movers` (traffic) are drawn with the static boxes; their surface ids
  // follow those of the static boxes, in order.
  RenderedView Render(const Rigid3d& world_from_left, const StereoRig& rig, Camera camera,
                      const std::vector<MovingBox>& movers = {}) const;

  // Render(...) followed by ApplySensorEffects(...), the way
  // SyntheticWorld::RenderFrame does it: same pixels, less memory traffic.
  cv::Mat RenderImage(const Rigid3d& world_from_left, const StereoRig& rig, Camera camera,
                      double blur_sigma, double noise_sigma, uint64_t noise_seed,
                      const std::vector<MovingBox>& movers = {}) const;

  // Ground truth for tests: the nearest surface through pixel (u, v) of
  // `camera`, found by testing every box in double precision (no culling
  // beyond the per-object draw distance, no screen tiles). nullopt for sky.
  // Static boxes only.
  std::optional<RayHit> CastRay(const Rigid3d& world_from_left, const StereoRig& rig, Camera camera,
                                double u, double v) const;

  int num_boxes() const;

  struct Impl;

 private:
  std::unique_ptr<const Impl> impl_;
};

// world_from_cam of `camera` given the left camera (right = left shifted by
// +baseline along the camera x axis).
Rigid3d WorldFromCamera(const Rigid3d& world_from_left, const StereoRig& rig, Camera camera);

// Seed of the sensor noise of one image, from the sequence seed, the frame
// index and the camera, so any frame can be rendered alone.
uint64_t NoiseSeed(uint64_t sequence_seed, int frame_index, Camera camera);

// Gaussian blur (sigma px, none for 0), then additive Gaussian noise (sigma
// grey levels, none for 0) drawn from `noise_seed`, rounded to CV_8UC1. Row
// parallel and deterministic for any thread count.
cv::Mat ApplySensorEffects(const cv::Mat& radiance, double blur_sigma, double noise_sigma,
                           uint64_t noise_seed);

}  // namespace vo::synthetic_internal

#endif  // VO_SIM_SRC_SYNTHETIC_SCENE_INTERNAL_H_
