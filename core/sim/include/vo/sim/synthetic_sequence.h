#ifndef VO_SIM_SYNTHETIC_SEQUENCE_H_
#define VO_SIM_SYNTHETIC_SEQUENCE_H_

#include <cstdint>
#include <memory>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "vo/core/rigid3.h"
#include "vo/core/stereo_odometry.h"
#include "vo/core/stereo_rig.h"

namespace vo {

enum class SyntheticTrajectory {
  kMixed,       // straight, left turn, stop, acceleration, right turn.
  kStraight,    // constant speed straight ahead.
  kTurns,       // alternating left and right turns.
  kStop,        // drive, stop for a while, drive on.
  kAccelerate,  // from standstill to highway speed.
};
absl::StatusOr<SyntheticTrajectory> ParseSyntheticTrajectory(absl::string_view name);
absl::string_view ToString(SyntheticTrajectory t);
// "mixed, straight, turns, stop, accelerate".
std::string SyntheticTrajectoryNames();

struct SyntheticSequenceOptions {
  int num_frames = 200;
  uint64_t seed = 1;
  SyntheticTrajectory trajectory = SyntheticTrajectory::kMixed;
  // Camera: KITTI-like by default.
  cv::Size image_size{1241, 376};
  double fx = 718.856;
  double baseline_m = 0.537;
  double frame_rate_hz = 10.0;
  // Sensor effects.
  double noise_sigma = 2.0;  // grey levels, Gaussian.
  double blur_sigma = 0.6;   // pixels, Gaussian (0 for none).
  // A stretch of the road side with periodic texture (stereo-ambiguous).
  bool repetitive_texture = true;
  // Traffic in the lane left of the path (0..1000): alternately a truck
  // that overtakes the camera and an oncoming car, one entering every
  // 3.25 s from 1 s on. Independently moving objects that a visual odometry
  // must not follow. With traffic no cars park on the left.
  int num_vehicles = 0;

  // InvalidArgument naming the bad field; also when num_frames /
  // frame_rate_hz exceeds 10^4 s (the world is laid out up front).
  absl::Status Validate() const;
};

// A textured 3D world (road, facades, boxes and poles, procedural texture)
// rendered by ray casting. Deterministic for the options (the world along
// the path depends on seed, trajectory, num_frames and frame_rate_hz, and
// its left-side parked cars on whether there is traffic; the noise on seed
// and frame index).
//
// Frames: the world is the first left camera (x right, y down, z forward);
// the road is the plane y = +1.65 m. The rig has fx = fy = options.fx and
// its principal point at the image centre ((w - 1) / 2, (h - 1) / 2, pixel
// centres at integer coordinates); the right camera sits baseline_m along +x.
//
// Immutable after Create(); copies share the scene. RenderFrame may be
// called from several threads at once, and uses cv::parallel_for_ inside;
// the images do not depend on the number of threads.
class SyntheticWorld {
 public:
  static absl::StatusOr<SyntheticWorld> Create(const SyntheticSequenceOptions& options);

  const StereoRig& rig() const { return rig_; }
  // Exact ground truth: world_from_cam of the left camera for every frame.
  const std::vector<Rigid3d>& world_from_cam() const { return poses_; }
  // Renders frame `index` (left and right, noise and blur applied with a
  // per-frame seed so any frame can be rendered alone). timestamp_ns is
  // index / frame_rate_hz. For an index outside [0, num_frames) the images
  // are empty.
  StereoFrame RenderFrame(int index) const;

 private:
  SyntheticSequenceOptions options_;
  StereoRig rig_;
  std::vector<Rigid3d> poses_;
  struct Scene;
  std::shared_ptr<const Scene> scene_;
};

// Writes a KITTI-layout sequence (image_0, image_1, calib.txt, times.txt,
// poses.txt) to `dir`, creating it. Frames are rendered one at a time.
// calib.txt has the P0 and P1 rows (P1[3] = -fx * baseline_m); poses.txt is
// world_from_cam of the left camera, one "%.9e" [R | t] row per frame.
// InvalidArgument for bad options, Internal (naming the path) when a folder
// or file cannot be written.
absl::Status WriteSyntheticSequence(const std::string& dir,
                                    const SyntheticSequenceOptions& options);

}  // namespace vo

#endif  // VO_SIM_SYNTHETIC_SEQUENCE_H_
