#ifndef VO_SIM_SRC_SYNTHETIC_SCENE_IMPL_H_
#define VO_SIM_SRC_SYNTHETIC_SCENE_IMPL_H_

// The static world's data (boxes in road segments) shared by its layout
// (synthetic_layout.cc), its renderer (synthetic_renderer.cc) and the sensor
// model (synthetic_sensor.cc).

#include <Eigen/Core>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <mutex>
#include <opencv2/core.hpp>
#include <vector>

#include "synthetic_scene_internal.h"
#include "synthetic_texture.h"

namespace vo::synthetic_internal {

// What a box face is painted with.
enum class Material : uint8_t { kBrick, kPanel, kObject, kFence };

// Sun direction (towards the sun) in the world frame, y down: high, a little
// to the right and ahead. Faces are Lambert-shaded with it, so neighbouring
// faces of a box differ in brightness and box edges show.
inline const Eigen::Vector3d kSunDirection = Eigen::Vector3d(0.25, -0.9, 0.35).normalized();
inline constexpr float kAmbient = 0.6f;
inline constexpr float kDiffuse = 0.4f;

struct Box {
  // The box frame has the axes of its road segment (x lateral to the right,
  // y down, z along the path) and its origin at the box centre.
  Eigen::Matrix3d world_from_box_rotation;
  Eigen::Vector3d centre_world;
  Eigen::Vector3d half_m;
  Material material = Material::kObject;
  float gain = 1.0f;  // value = shade * (gain * texture + bias).
  float bias = 0.0f;
  float tex_offset_s = 0.0f;
  float tex_offset_t = 0.0f;
  double fence_phase_m = 0.0;  // arc length of the box start (fence stripes).
  std::array<float, 6> face_shade{};
  // Not drawn when its footprint is further than this from the left camera:
  // thin far objects would be sub-pixel and flicker.
  double max_range_m = 200.0;
  double footprint_radius_m = 0.0;
};

struct Segment {
  Eigen::Vector2d centre_xz;
  double radius_m = 0.0;
  int first_box = 0;
  int end_box = 0;
};

inline constexpr double kSegmentLengthM = 10.0;
inline constexpr double kGroundY = kCameraHeightM;  // the road plane in every segment frame.
inline constexpr double kMaxDrawRangeM = 260.0;
// The periodic fence: on the right side from this arc length for this long,
// repeated every kFenceRepeatM.
inline constexpr double kFenceStartM = 70.0;
inline constexpr double kFenceLengthM = 50.0;
inline constexpr double kFenceRepeatM = 500.0;
// 0.5 m: a few pixels per period out to ~30 m, where a row search meets it
// within its disparity range.
inline constexpr double kFenceStripePeriodM = 0.5;
inline constexpr double kNearM = 0.05;

// Lambertian shade of the six faces (2 * axis + side) of a box with this
// rotation under the sun.
std::array<float, 6> FaceShades(const Eigen::Matrix3d& world_from_box);

// The traffic of one frame as boxes the renderer draws like static ones.
std::vector<Box> BoxesOf(const std::vector<MovingBox>& movers);

struct SyntheticScene::Impl {
  std::vector<Box> boxes;
  std::vector<Segment> segments;
  const TextureBank* textures = nullptr;

  // Scratch images reused between renders (bounded, so memory stays flat).
  static constexpr size_t kMaxPooledImages = 12;
  mutable std::mutex pool_mutex;
  mutable std::vector<cv::Mat> pool;
  cv::Mat TakeScratch() const;
  void ReturnScratch(cv::Mat m) const;

  bool InRange(const Box& box, const Eigen::Vector3d& left_centre) const {
    const double d =
        std::hypot(box.centre_world.x() - left_centre.x(), box.centre_world.z() - left_centre.z());
    return d - box.footprint_radius_m <= box.max_range_m;
  }
};

// Fills scene->boxes and scene->segments along the centre-line.
void LayoutScene(const SyntheticSequenceOptions& options, const std::vector<PathPoint>& line,
                 SyntheticScene::Impl* scene);

// Rows per parallel task: small enough to balance two cores, large enough to
// keep the scheduling cost negligible.
inline constexpr int kRowsPerStripe = 8;

inline int NumStripes(int rows) { return std::max(1, rows / kRowsPerStripe); }

// Blur, noise and rounding to 8 bits (see ApplySensorEffects), into `out`;
// `scratch` holds the horizontal blur pass. Both reuse their memory.
void SensorEffectsInto(const cv::Mat& radiance, double blur_sigma, double noise_sigma,
                       uint64_t noise_seed, cv::Mat* scratch, cv::Mat* out);

}  // namespace vo::synthetic_internal

#endif  // VO_SIM_SRC_SYNTHETIC_SCENE_IMPL_H_
