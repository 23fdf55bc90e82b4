#include "vo/core/synthetic_sequence.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <mutex>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <string>
#include <unordered_map>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "synthetic_scene_internal.h"

namespace vo {
namespace synthetic_internal {
namespace {

// ---------------------------------------------------------------------------
// Hashing. Everything random in the world is a pure function of (seed, a few
// integers), never of the order in which things are generated, so a frame or
// a texel can be computed alone and in any thread.

inline uint64_t Mix64(uint64_t z) {  // SplitMix64 finaliser.
  z += 0x9e3779b97f4a7c15ULL;
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}
inline uint64_t Hash(uint64_t a, uint64_t b) { return Mix64(a ^ Mix64(b)); }
inline uint64_t Hash(uint64_t a, uint64_t b, uint64_t c) { return Mix64(a ^ Mix64(b ^ Mix64(c))); }
// A cheaper 32-bit hash for the texture lattices, which evaluate millions of
// them when the tiles are baked (murmur3's finaliser on a mixed key).
inline uint32_t Hash32(uint32_t x, uint32_t y, uint32_t salt) {
  uint32_t h = (x * 0x9e3779b1u) ^ (y * 0x85ebca77u) ^ (salt * 0xc2b2ae3du);
  h ^= h >> 16;
  h *= 0x85ebca6bu;
  h ^= h >> 13;
  h *= 0xc2b2ae35u;
  h ^= h >> 16;
  return h;
}
inline float UnitFloat32(uint32_t h) { return static_cast<float>(h >> 8) * (1.0f / 16777216.0f); }

// A stream of random numbers from one hash (a texture cell, a road segment).
class Rng {
 public:
  explicit Rng(uint64_t seed) : state_(Mix64(seed)) {}
  double Uniform() {
    state_ = Mix64(state_);
    return static_cast<double>(state_ >> 11) * (1.0 / 9007199254740992.0);
  }
  double Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform(); }
  float UniformF() { return static_cast<float>(Uniform()); }
  float UniformF(float lo, float hi) { return lo + (hi - lo) * UniformF(); }

 private:
  uint64_t state_;
};

// Four-lane vectors (GCC/Clang vector extensions: SSE2 on x86-64, NEON on
// ARM), for the three axes of a ray-box slab test and for the anisotropic
// texture taps, the two inner loops of the renderer. Lane arithmetic is plain
// IEEE float, so results do not depend on the instruction set.
using F4 = float __attribute__((vector_size(16)));
using I4 = int __attribute__((vector_size(16)));

inline int FloorToInt(float x) {
  const int i = static_cast<int>(x);
  return i - (x < static_cast<float>(i) ? 1 : 0);
}
inline int WrapIndex(int i, int period) {
  const int r = i % period;
  return r < 0 ? r + period : r;
}
inline float Lerp(float a, float b, float t) { return a + (b - a) * t; }
inline float Clamp01(float x) { return std::min(1.0f, std::max(0.0f, x)); }

// Piecewise-linear log2 (exact at powers of two): continuous and monotonic,
// which is all mip level selection needs, and much cheaper than std::log2.
inline float FastLog2(float x) {
  uint32_t bits;
  std::memcpy(&bits, &x, sizeof(bits));
  const float exponent = static_cast<float>(static_cast<int>((bits >> 23) & 255) - 127);
  bits = (bits & 0x7fffffu) | 0x3f800000u;
  float mantissa;
  std::memcpy(&mantissa, &bits, sizeof(mantissa));
  return exponent + (mantissa - 1.0f);
}

// ---------------------------------------------------------------------------
// Trajectory: a speed profile and a heading profile, piecewise by phase.
// Within a phase the speed blends from the previous phase's end speed with a
// smoothstep (zero acceleration at both ends) and the yaw rate is a raised
// cosine (zero at both ends), so speed, acceleration, heading and curvature
// are continuous everywhere: no jerks that a real car could not make.

struct Phase {
  double duration_s;
  double end_speed_mps;
  double yaw_change_deg;  // > 0 turns right (towards +x), < 0 left.
};

struct TrajectorySpec {
  double start_speed_mps = 10.0;
  std::vector<Phase> prefix;  // once.
  std::vector<Phase> cycle;   // then repeated for as long as needed.
};

TrajectorySpec SpecOf(SyntheticTrajectory trajectory) {
  TrajectorySpec spec;
  switch (trajectory) {
    case SyntheticTrajectory::kMixed:
      // 20 s per cycle, so the default 200 frames at 10 Hz show every part:
      // ~30 m straight, a 90 deg left turn, braking, a 2 s (20 frame) stop,
      // acceleration to 13 m/s and a 90 deg right turn.
      spec.start_speed_mps = 10.0;
      spec.cycle = {{3.0, 10.0, 0.0}, {4.0, 7.0, -90.0}, {2.5, 0.0, 0.0},
                    {2.0, 0.0, 0.0},  {4.0, 13.0, 0.0},  {4.5, 10.0, 90.0}};
      break;
    case SyntheticTrajectory::kStraight:
      spec.start_speed_mps = 10.0;
      spec.cycle = {{10.0, 10.0, 0.0}};
      break;
    case SyntheticTrajectory::kTurns:
      spec.start_speed_mps = 9.0;
      spec.cycle = {{2.0, 9.0, 0.0},  {4.0, 8.0, -90.0}, {1.5, 9.0, 0.0},   {4.0, 8.0, 90.0},
                    {2.0, 10.0, 0.0}, {3.0, 10.0, 45.0}, {3.0, 10.0, -45.0}};
      break;
    case SyntheticTrajectory::kStop:
      spec.start_speed_mps = 10.0;
      spec.cycle = {{3.0, 10.0, 0.0}, {3.0, 0.0, 0.0}, {3.0, 0.0, 0.0}, {4.0, 10.0, 0.0}};
      break;
    case SyntheticTrajectory::kAccelerate:
      spec.start_speed_mps = 0.0;
      spec.prefix = {{1.0, 0.0, 0.0}, {10.0, 15.0, 0.0}};
      spec.cycle = {{10.0, 15.0, 0.0}};
      break;
  }
  // Not reachable through Validate(); keeps a bad enum value from looping.
  if (spec.cycle.empty()) spec.cycle = {{10.0, 10.0, 0.0}};
  return spec;
}

class MotionProfile {
 public:
  struct Motion {
    double speed_mps;
    double accel_mps2;
    double heading_rad;
    double yaw_rate_radps;
  };

  MotionProfile(const TrajectorySpec& spec, double end_time_s) {
    double t = 0.0;
    double v = spec.start_speed_mps;
    double heading = 0.0;
    auto add = [&](const Phase& p) {
      const double dpsi = p.yaw_change_deg * M_PI / 180.0;
      phases_.push_back({t, p.duration_s, v, p.end_speed_mps, heading, dpsi});
      t += p.duration_s;
      v = p.end_speed_mps;
      heading += dpsi;
    };
    for (const Phase& p : spec.prefix) add(p);
    while (t <= end_time_s + 1.0) {
      for (const Phase& p : spec.cycle) add(p);
    }
  }

  Motion At(double t) const {
    // Last phase starting at or before t.
    auto it = std::upper_bound(phases_.begin(), phases_.end(), t,
                               [](double time, const Expanded& p) { return time < p.t0; });
    const Expanded& p = it == phases_.begin() ? phases_.front() : *(it - 1);
    const double tau = std::min(1.0, std::max(0.0, (t - p.t0) / p.duration));
    const double smooth = tau * tau * (3.0 - 2.0 * tau);
    Motion m;
    m.speed_mps = p.v0 + (p.v1 - p.v0) * smooth;
    m.accel_mps2 = (p.v1 - p.v0) * 6.0 * tau * (1.0 - tau) / p.duration;
    const double w = 2.0 * M_PI * tau;
    m.heading_rad = p.psi0 + p.dpsi * (tau - std::sin(w) / (2.0 * M_PI));
    m.yaw_rate_radps = p.dpsi / p.duration * (1.0 - std::cos(w));
    return m;
  }

 private:
  struct Expanded {
    double t0, duration, v0, v1, psi0, dpsi;
  };
  std::vector<Expanded> phases_;
};

// World from camera for a car on the plane y = 0 at (x, z) with `heading`,
// plus small deterministic pitch, roll and bounce: the road-induced parts are
// functions of the distance driven (so a stopped car is perfectly still), the
// dynamic parts follow acceleration (nose dips when braking) and lateral
// acceleration (body roll in turns). All are zero on the first frame.
Rigid3d CameraPose(double x, double z, double s, const MotionProfile::Motion& m) {
  constexpr double kDeg = M_PI / 180.0;
  const double pitch = (0.25 * std::sin(2.0 * M_PI * s / 23.0) +
                        0.10 * std::sin(2.0 * M_PI * s / 7.3) + 0.30 * m.accel_mps2) *
                       kDeg;
  const double roll =
      (0.15 * std::sin(2.0 * M_PI * s / 17.0) + 0.20 * m.speed_mps * m.yaw_rate_radps) * kDeg;
  const double bounce_m = 0.01 * std::sin(2.0 * M_PI * s / 11.0);
  const Eigen::Quaterniond q = Eigen::AngleAxisd(m.heading_rad, Eigen::Vector3d::UnitY()) *
                               Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitX()) *
                               Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitZ());
  return Rigid3d(q, Eigen::Vector3d(x, bounce_m, z));
}

// How far the scene reaches behind the first and beyond the last camera: the
// first frames look back at nothing, the last ones see buildings up to the
// largest draw distance.
constexpr double kPathBackM = 60.0;
constexpr double kPathAheadM = 320.0;

}  // namespace

SyntheticPath GenerateSyntheticPath(const SyntheticSequenceOptions& options) {
  const int n = std::max(1, options.num_frames);
  const double rate = options.frame_rate_hz;
  const MotionProfile profile(SpecOf(options.trajectory), (n - 1) / rate);
  // Simpson integration with 16 steps per frame: smooth enough that the
  // integration error (the poses are exact by definition anyway) is far
  // below anything visible, cheap enough for 100k frames.
  constexpr int kSubsteps = 16;
  const double dt = 1.0 / (rate * kSubsteps);

  SyntheticPath path;
  path.world_from_cam.reserve(n);
  path.speed_mps.reserve(n);
  std::vector<PathPoint> driven = {{0.0, 0.0, 0.0, 0.0}};
  double x = 0.0, z = 0.0, s = 0.0;
  for (int i = 0; i < n; ++i) {
    const MotionProfile::Motion m = profile.At(i * kSubsteps * dt);
    path.world_from_cam.push_back(i == 0 ? Rigid3d() : CameraPose(x, z, s, m));
    path.speed_mps.push_back(m.speed_mps);
    path.arc_length_m.push_back(s);
    if (i == n - 1) break;
    for (int k = 0; k < kSubsteps; ++k) {
      const double ta = (static_cast<double>(i) * kSubsteps + k) * dt;
      const MotionProfile::Motion a = profile.At(ta);
      const MotionProfile::Motion b = profile.At(ta + 0.5 * dt);
      const MotionProfile::Motion c = profile.At(ta + dt);
      auto vx = [](const MotionProfile::Motion& q) {
        return q.speed_mps * std::sin(q.heading_rad);
      };
      auto vz = [](const MotionProfile::Motion& q) {
        return q.speed_mps * std::cos(q.heading_rad);
      };
      x += dt / 6.0 * (vx(a) + 4.0 * vx(b) + vx(c));
      z += dt / 6.0 * (vz(a) + 4.0 * vz(b) + vz(c));
      s += dt / 6.0 * (a.speed_mps + 4.0 * b.speed_mps + c.speed_mps);
      if (s > driven.back().s_m + 1e-6) driven.push_back({s, x, z, c.heading_rad});
    }
  }

  // Resample uniformly in arc length, with straight extensions at both ends.
  const PathPoint last = driven.back();
  const int num_samples =
      static_cast<int>(std::floor((kPathBackM + last.s_m + kPathAheadM) / kCentreLineStepM)) + 1;
  path.centre_line.reserve(num_samples);
  size_t j = 0;
  for (int i = 0; i < num_samples; ++i) {
    const double si = -kPathBackM + i * kCentreLineStepM;
    PathPoint p;
    p.s_m = si;
    if (si <= 0.0) {
      p.x_m = 0.0;
      p.z_m = si;
      p.heading_rad = 0.0;
    } else if (si >= last.s_m) {
      const double ds = si - last.s_m;
      p.x_m = last.x_m + ds * std::sin(last.heading_rad);
      p.z_m = last.z_m + ds * std::cos(last.heading_rad);
      p.heading_rad = last.heading_rad;
    } else {
      while (j + 1 < driven.size() && driven[j + 1].s_m < si) ++j;
      const PathPoint& a = driven[j];
      const PathPoint& b = driven[j + 1];
      const double f = (si - a.s_m) / (b.s_m - a.s_m);
      p.x_m = a.x_m + f * (b.x_m - a.x_m);
      p.z_m = a.z_m + f * (b.z_m - a.z_m);
      p.heading_rad = a.heading_rad + f * (b.heading_rad - a.heading_rad);
    }
    path.centre_line.push_back(p);
  }
  return path;
}

std::vector<MovingBox> TrafficAt(const SyntheticSequenceOptions& options, const SyntheticPath& path,
                                 int index) {
  std::vector<MovingBox> movers;
  const int num_frames = static_cast<int>(path.arc_length_m.size());
  if (index < 0 || index >= num_frames || path.centre_line.size() < 2) return movers;
  // Centre of the lane left of the path: clear of the parked cars, which
  // stay off the left side when there is traffic.
  constexpr double kLaneOffsetM = -3.3;
  const std::vector<PathPoint>& line = path.centre_line;
  for (int k = 0; k < options.num_vehicles; ++k) {
    const int entry = static_cast<int>(std::lround((1.0 + 3.25 * k) * options.frame_rate_hz));
    if (entry >= num_frames) break;
    if (index < entry) continue;
    const double dt = (index - entry) / options.frame_rate_hz;
    const bool truck = k % 2 == 0;
    // Relative to the camera a truck gains 5 m/s, whatever the camera does;
    // a car keeps its own speed towards it.
    const double s = truck ? path.arc_length_m[index] - 12.0 + 5.0 * dt
                           : path.arc_length_m[entry] + 100.0 - 12.0 * dt;
    const double f = (s - line.front().s_m) / kCentreLineStepM;
    if (!(f >= 0.0) || f >= static_cast<double>(line.size() - 1)) continue;
    const size_t i = static_cast<size_t>(f);
    const double w = f - static_cast<double>(i);
    const PathPoint& a = line[i];
    const PathPoint& b = line[i + 1];
    const double heading = a.heading_rad + w * (b.heading_rad - a.heading_rad);
    MovingBox m;
    m.half_m = truck ? Eigen::Vector3d(1.2, 1.6, 5.0) : Eigen::Vector3d(0.9, 0.75, 2.3);
    const Eigen::Quaterniond rotation(Eigen::AngleAxisd(heading, Eigen::Vector3d::UnitY()));
    const Eigen::Vector3d on_line(a.x_m + w * (b.x_m - a.x_m), 0.0, a.z_m + w * (b.z_m - a.z_m));
    m.world_from_box = Rigid3d(
        rotation, on_line + rotation * Eigen::Vector3d(kLaneOffsetM,
                                                       kCameraHeightM - m.half_m.y() - 0.02, 0.0));
    Rng rng(Hash(options.seed, static_cast<uint64_t>(k), 0x7a11c));
    m.gain = rng.UniformF(0.6f, 1.0f);
    m.bias = rng.UniformF(0.0f, 0.08f);
    m.tex_offset_s = rng.UniformF(0.0f, 10.0f);
    m.tex_offset_t = rng.UniformF(0.0f, 10.0f);
    movers.push_back(m);
  }
  return movers;
}

namespace {

// ---------------------------------------------------------------------------
// Textures. Four tileable procedural textures (asphalt, brick facade with
// windows, panel facade with ribbon windows, painted objects) are baked once
// per process into 1024^2 tiles at 1 cm per texel (a 10.24 m period) with a
// full mip pyramid. The renderer samples them with trilinear, anisotropic
// filtering sized by each pixel's footprint on the surface, which is what
// keeps the images free of aliasing with one ray per pixel: subpixel stereo
// and KLT need band-limited images. Periods never show along an epipolar
// line: every box starts at its own random texture offset and the road mixes
// two layers at incommensurate scales and orientations.

constexpr int kTileLog2 = 10;
constexpr int kTileSize = 1 << kTileLog2;
constexpr float kTexelM = 0.01f;
constexpr double kTilePeriodM = kTileSize * static_cast<double>(kTexelM);
constexpr int kMaxAnisotropy = 4;

// Edge coverage of a shape whose signed distance (texels, < 0 inside) is sd:
// the box filter of a straight edge over one texel, so the baked tiles are
// themselves anti-aliased.
inline float Coverage(float sd) { return Clamp01(0.5f - sd); }

inline float Fade(float t) { return t * t * t * (t * (t * 6.0f - 15.0f) + 10.0f); }

// Value noise in [-1, 1] on a lattice of `cell` texels, periodic in the tile.
float LatticeNoise(float x, float y, int cell, uint64_t salt) {
  const int period = kTileSize / cell;
  const float gx = x / cell;
  const float gy = y / cell;
  const int ix = FloorToInt(gx);
  const int iy = FloorToInt(gy);
  const float fx = Fade(gx - ix);
  const float fy = Fade(gy - iy);
  auto value = [&](int i, int j) {
    return 2.0f * UnitFloat32(Hash32(WrapIndex(i, period), WrapIndex(j, period),
                                     static_cast<uint32_t>(salt))) -
           1.0f;
  };
  const float top = Lerp(value(ix, iy), value(ix + 1, iy), fx);
  const float bottom = Lerp(value(ix, iy + 1), value(ix + 1, iy + 1), fx);
  return Lerp(top, bottom, fy);
}

// Signed distance to the axis-aligned rectangle [x0, x1] x [y0, y1].
inline float RectSd(float px, float py, float x0, float y0, float x1, float y1) {
  const float dx = std::max(x0 - px, px - x1);
  const float dy = std::max(y0 - py, py - y1);
  const float ox = std::max(dx, 0.0f);
  const float oy = std::max(dy, 0.0f);
  const float outside = std::sqrt(ox * ox + oy * oy);
  return outside + std::min(std::max(dx, dy), 0.0f);
}

// At most one shape per square cell of `cell` texels: a disc, an axis-aligned
// rectangle (clean corners for FAST) or a rotated one. The shape stays inside
// its cell, so only that cell has to be evaluated. Returns the anti-aliased
// coverage; *tone is the shape's random tone in [0, 1).
float CellShape(float x, float y, int cell, float probability, float min_fill, float max_fill,
                uint64_t salt, float* tone) {
  const int period = kTileSize / cell;
  const int ix = FloorToInt(x / cell);
  const int iy = FloorToInt(y / cell);
  const uint32_t cell_hash =
      Hash32(WrapIndex(ix, period), WrapIndex(iy, period), static_cast<uint32_t>(salt));
  // Most cells are empty: decide that from the cell hash alone.
  if (UnitFloat32(cell_hash) >= probability) return 0.0f;
  Rng r(cell_hash);
  *tone = r.UniformF();
  const float half = 0.5f * cell;
  const float radius = half * Lerp(min_fill, max_fill, r.UniformF());
  const float cx = radius + (cell - 2.0f * radius) * r.UniformF();
  const float cy = radius + (cell - 2.0f * radius) * r.UniformF();
  const float px = x - static_cast<float>(ix) * cell - cx;
  const float py = y - static_cast<float>(iy) * cell - cy;
  const float kind = r.UniformF();
  float sd;
  if (kind < 0.3f) {
    sd = std::sqrt(px * px + py * py) - radius;
  } else {
    const float aspect = Lerp(0.25f, 1.0f, r.UniformF());
    const float hx = radius / std::sqrt(1.0f + aspect * aspect);
    const float hy = hx * aspect;
    if (kind < 0.65f) {
      sd = RectSd(px, py, -hx, -hy, hx, hy);
    } else {
      const float angle = r.UniformF() * static_cast<float>(M_PI);
      const float c = std::cos(angle);
      const float s = std::sin(angle);
      sd = RectSd(c * px + s * py, -s * px + c * py, -hx, -hy, hx, hy);
    }
  }
  return Coverage(sd);
}

// Texel generators, (x, y) in texels of the 1024^2 tile.

float AsphaltTexel(float x, float y) {
  float v = 0.46f + 0.10f * LatticeNoise(x, y, 256, 1) + 0.07f * LatticeNoise(x, y, 64, 2) +
            0.05f * LatticeNoise(x, y, 16, 3);
  float tone = 0.0f;
  // Repaired patches, metres across.
  float c = CellShape(x, y, 256, 0.45f, 0.5f, 0.95f, 11, &tone);
  if (c > 0.0f) v = Lerp(v, 0.28f + 0.3f * tone + 0.04f * LatticeNoise(x, y, 32, 12), c);
  // Paint marks.
  c = CellShape(x, y, 512, 0.4f, 0.2f, 0.5f, 13, &tone);
  if (c > 0.0f) v = Lerp(v, 0.86f, c);
  // Stains and gravel, 10-30 cm.
  c = CellShape(x, y, 32, 0.4f, 0.3f, 0.9f, 14, &tone);
  if (c > 0.0f) v = Lerp(v, 0.15f + 0.65f * tone, 0.85f * c);
  // Stones, 2-7 cm.
  c = CellShape(x, y, 8, 0.45f, 0.4f, 0.9f, 15, &tone);
  if (c > 0.0f) v = Lerp(v, 0.1f + 0.8f * tone, c);
  v += 0.06f * LatticeNoise(x, y, 4, 16) + 0.05f * LatticeNoise(x, y, 2, 17);
  return std::min(0.98f, std::max(0.02f, v));
}

float BrickTexel(float x, float y) {
  // Bricks 32 x 8 cm in running bond; each brick has its own tone.
  constexpr int kBrickW = 32;
  constexpr int kBrickH = 8;
  const int row = FloorToInt(y / kBrickH);
  const float shift = (row & 1) ? 0.5f * kBrickW : 0.0f;
  const int col = FloorToInt((x + shift) / kBrickW);
  const float bu = x + shift - static_cast<float>(col) * kBrickW;
  const float bv = y - static_cast<float>(row) * kBrickH;
  const float to_mortar = std::min(std::min(bu, kBrickW - bu), std::min(bv, kBrickH - bv));
  const float brick = 0.28f +
                      0.25f * UnitFloat32(Hash32(WrapIndex(col, kTileSize / kBrickW),
                                                 WrapIndex(row, kTileSize / kBrickH), 22)) +
                      0.04f * LatticeNoise(x, y, 4, 23) + 0.03f * LatticeNoise(x, y, 2, 24);
  float v = Lerp(brick, 0.70f + 0.03f * LatticeNoise(x, y, 2, 29), Coverage(to_mortar - 0.8f));
  v *= 0.82f + 0.09f * (1.0f + LatticeNoise(x, y, 128, 25));

  // One window per 2.56 m bay and floor, each with its own size, glass,
  // blinds and mullions so that neighbouring windows do not match under NCC.
  constexpr int kBay = 256;
  const int bx = FloorToInt(x / kBay);
  const int by = FloorToInt(y / kBay);
  const float lx = x - static_cast<float>(bx) * kBay;
  const float ly = y - static_cast<float>(by) * kBay;
  Rng r(Hash(WrapIndex(bx, kTileSize / kBay), WrapIndex(by, kTileSize / kBay), 21));
  if (r.UniformF() < 0.85f) {
    const float w = r.UniformF(100.0f, 160.0f);
    const float h = r.UniformF(120.0f, 170.0f);
    const float left = 0.5f * (kBay - w) + r.UniformF(-15.0f, 15.0f);
    const float top = r.UniformF(35.0f, 70.0f);
    const float frame = r.UniformF(5.0f, 9.0f);
    const float frame_tone = r.UniformF(0.65f, 0.92f);
    const float glass_tone = r.UniformF(0.05f, 0.3f);
    const bool mullions = r.UniformF() < 0.6f;
    const float blinds = r.UniformF() < 0.4f ? r.UniformF(0.2f, 0.7f) : 0.0f;
    v = Lerp(v, 0.88f,
             Coverage(RectSd(lx, ly, left - 8.0f, top + h, left + w + 8.0f, top + h + 7.0f)));
    v = Lerp(v, frame_tone, Coverage(RectSd(lx, ly, left, top, left + w, top + h)));
    const float glass_sd =
        RectSd(lx, ly, left + frame, top + frame, left + w - frame, top + h - frame);
    float glass =
        glass_tone + 0.07f * LatticeNoise(x, y, 64, 26) + 0.05f * LatticeNoise(x, y, 16, 27);
    if (blinds > 0.0f) {
      const float blind_bottom = top + frame + blinds * (h - 2.0f * frame);
      const float slats = 0.5f + 0.5f * std::sin(2.0f * static_cast<float>(M_PI) * ly / 5.0f);
      glass = Lerp(glass, 0.6f + 0.1f * slats, Coverage(ly - blind_bottom));
    }
    v = Lerp(v, glass, Coverage(glass_sd));
    if (mullions) {
      const float vertical = std::abs(lx - (left + 0.5f * w)) - 2.5f;
      const float horizontal = std::abs(ly - (top + frame + 0.35f * (h - 2.0f * frame))) - 2.5f;
      v = Lerp(v, frame_tone, Coverage(std::max(std::min(vertical, horizontal), glass_sd)));
    }
  }
  float tone = 0.0f;
  const float c = CellShape(x, y, 128, 0.08f, 0.4f, 0.8f, 28, &tone);
  if (c > 0.0f) v = Lerp(v, 0.15f + 0.75f * tone, c);
  return std::min(0.98f, std::max(0.02f, v));
}

float PanelTexel(float x, float y) {
  float v = 0.56f + 0.08f * LatticeNoise(x, y, 256, 31) + 0.05f * LatticeNoise(x, y, 32, 32) +
            0.03f * LatticeNoise(x, y, 4, 33) + 0.025f * LatticeNoise(x, y, 2, 34);
  // Panel seams every 1.28 m x 2.56 m.
  const float sx = std::abs(x - 128.0f * FloorToInt(x / 128.0f + 0.5f));
  const float sy = std::abs(y - 256.0f * FloorToInt(y / 256.0f + 0.5f));
  v = Lerp(v, 0.3f, Coverage(std::min(sx, sy) - 1.0f));
  // A ribbon of windows per floor, one pane per 1.28 m, each pane its own.
  const int floor_index = FloorToInt(y / 256.0f);
  const int bay = FloorToInt(x / 128.0f);
  const float ly = y - static_cast<float>(floor_index) * 256.0f;
  const float lx = x - static_cast<float>(bay) * 128.0f;
  Rng r(Hash(WrapIndex(bay, kTileSize / 128), WrapIndex(floor_index, kTileSize / 256), 35));
  float glass = r.UniformF(0.06f, 0.32f) + 0.08f * LatticeNoise(x, y, 64, 36);
  if (r.UniformF() < 0.25f) glass *= 0.6f;  // an open pane.
  const float top = 70.0f + r.UniformF(-4.0f, 4.0f);
  const float band_sd = std::max(top - ly, ly - 190.0f);
  v = Lerp(v, 0.85f, Coverage(band_sd - 5.0f));
  v = Lerp(v, glass, Coverage(std::max(band_sd, 3.0f - std::min(lx, 128.0f - lx))));
  float tone = 0.0f;
  float c = CellShape(x, y, 128, 0.18f, 0.3f, 0.9f, 37, &tone);
  if (c > 0.0f) v = Lerp(v, 0.1f + 0.8f * tone, c);
  c = CellShape(x, y, 16, 0.15f, 0.3f, 0.9f, 38, &tone);
  if (c > 0.0f) v = Lerp(v, 0.3f + 0.4f * tone, 0.6f * c);
  return std::min(0.98f, std::max(0.02f, v));
}

float ObjectTexel(float x, float y) {
  // Painted 64 cm panels with seams, stripes and stickers.
  const int px = FloorToInt(x / 64.0f);
  const int py = FloorToInt(y / 64.0f);
  const float lx = x - static_cast<float>(px) * 64.0f;
  const float ly = y - static_cast<float>(py) * 64.0f;
  Rng r(Hash(WrapIndex(px, kTileSize / 64), WrapIndex(py, kTileSize / 64), 41));
  float v = 0.3f + 0.45f * r.UniformF() + 0.05f * LatticeNoise(x, y, 16, 45) +
            0.03f * LatticeNoise(x, y, 2, 46);
  v = Lerp(v, 0.2f, Coverage(std::min(std::min(lx, 64.0f - lx), std::min(ly, 64.0f - ly)) - 0.8f));
  float tone = 0.0f;
  float c = CellShape(x, y, 256, 0.5f, 0.4f, 0.95f, 42, &tone);
  if (c > 0.0f) v = Lerp(v, tone > 0.5f ? 0.88f : 0.1f, c);
  c = CellShape(x, y, 24, 0.35f, 0.4f, 0.9f, 43, &tone);
  if (c > 0.0f) v = Lerp(v, 0.1f + 0.8f * tone, c);
  v *= 0.85f + 0.075f * (1.0f + LatticeNoise(x, y, 128, 44));
  return std::min(0.98f, std::max(0.02f, v));
}

class TextureTile {
 public:
  template <typename TexelFn>
  explicit TextureTile(TexelFn texel) {
    std::array<int, kTileLog2 + 1> offset{};
    std::array<int, kTileLog2 + 2> level_offset{};
    int total = 0;
    for (int l = 0; l <= kTileLog2; ++l) {
      offset[l] = total;
      total += (kTileSize >> l) * (kTileSize >> l);
    }
    std::vector<float> baked(total);
    float* base = baked.data();
    cv::parallel_for_(cv::Range(0, kTileSize), [&](const cv::Range& rows) {
      for (int y = rows.start; y < rows.end; ++y) {
        for (int x = 0; x < kTileSize; ++x) {
          base[y * kTileSize + x] = texel(x + 0.5f, y + 0.5f);
        }
      }
    });
    // Box-filtered pyramid: exact for a power-of-two periodic tile.
    for (int l = 1; l <= kTileLog2; ++l) {
      const int size = kTileSize >> l;
      const float* src = base + offset[l - 1];
      float* dst = base + offset[l];
      for (int y = 0; y < size; ++y) {
        for (int x = 0; x < size; ++x) {
          const float* a = src + (2 * y) * (2 * size) + 2 * x;
          const float* b = a + 2 * size;
          dst[y * size + x] = 0.25f * (a[0] + a[1] + b[0] + b[1]);
        }
      }
    }
    for (int l = 0; l <= kTileLog2 + 1; ++l) {
      const int level = std::min(l, kTileLog2);
      const int size = kTileSize >> level;
      levels_[l] = {nullptr, kTileLog2 - level, size - 1, 1.0f / static_cast<float>(1 << level)};
      level_offset[l] = offset[level];
    }
    mean_ = base[offset[kTileLog2]];
    // Stored as 16-bit: half the memory and cache footprint of float, and
    // 1/65535 steps are far below a grey level.
    texels_.resize(total);
    for (int i = 0; i < total; ++i) {
      texels_[i] = static_cast<uint16_t>(std::lround(Clamp01(base[i]) * 65535.0f));
    }
    for (int l = 0; l <= kTileLog2 + 1; ++l) levels_[l].texels = texels_.data() + level_offset[l];
  }
  // levels_ points into texels_: moving keeps the buffer, copying would not.
  TextureTile(const TextureTile&) = delete;
  TextureTile& operator=(const TextureTile&) = delete;
  TextureTile(TextureTile&&) = default;

  // Filtered value at (s, t) metres for a pixel footprint spanned by the
  // surface-coordinate derivatives (ds/du, dt/du) and (ds/dv, dt/dv), metres
  // per pixel. Up to kMaxAnisotropy trilinear taps along the long axis of the
  // footprint (like GPU anisotropic filtering), the mip level from the long
  // axis divided by the tap count, so the short axis keeps its detail.
  float Sample(float s_m, float t_m, float ds_du, float dt_du, float ds_dv, float dt_dv) const {
    constexpr float kInv = 1.0f / kTexelM;
    const float x = s_m * kInv + kCoordBias;
    const float y = t_m * kInv + kCoordBias;
    const float la2 = (ds_du * ds_du + dt_du * dt_du) * (kInv * kInv);
    const float lb2 = (ds_dv * ds_dv + dt_dv * dt_dv) * (kInv * kInv);
    float major2, minor2, mx, my;
    if (la2 >= lb2) {
      major2 = la2;
      minor2 = lb2;
      mx = ds_du * kInv;
      my = dt_du * kInv;
    } else {
      major2 = lb2;
      minor2 = la2;
      mx = ds_dv * kInv;
      my = dt_dv * kInv;
    }
    int taps = 1;
    if (major2 > 2.25f * minor2) {
      const float ratio = std::sqrt(major2 / std::max(minor2, 1e-12f));
      taps = ratio >= kMaxAnisotropy ? kMaxAnisotropy : static_cast<int>(ratio + 0.999f);
    }
    const float footprint = std::sqrt(major2) / taps;
    const float lod = footprint > 1.0f ? FastLog2(footprint) : 0.0f;
    if (lod >= kTileLog2) return mean_;
    const int l = static_cast<int>(lod);
    const float f = lod - static_cast<float>(l);
    const Level& fine = levels_[l];
    const Level& coarse = levels_[l + 1];
    if (taps == 1) return Trilinear(fine, coarse, f, x, y);
    // All taps at once; lanes beyond `taps` sample the centre with weight 0.
    const F4 lane = {0.0f, 1.0f, 2.0f, 3.0f};
    const float step = 1.0f / taps;
    const I4 used = lane < static_cast<float>(taps);
    const F4 offset = used ? (lane + 0.5f) * step - 0.5f : F4{0.0f, 0.0f, 0.0f, 0.0f};
    const F4 weight = used ? F4{step, step, step, step} : F4{0.0f, 0.0f, 0.0f, 0.0f};
    const F4 v = Trilinear4(fine, coarse, f, x + offset * mx, y + offset * my) * weight;
    return (v[0] + v[1]) + (v[2] + v[3]);
  }

  // One trilinear tap for a round footprint of `footprint_m` metres.
  float SampleIsotropic(float s_m, float t_m, float footprint_m) const {
    constexpr float kInv = 1.0f / kTexelM;
    const float footprint = footprint_m * kInv;
    const float lod = footprint > 1.0f ? FastLog2(footprint) : 0.0f;
    if (lod >= kTileLog2) return mean_;
    const int l = static_cast<int>(lod);
    return Trilinear(levels_[l], levels_[l + 1], lod - static_cast<float>(l),
                     s_m * kInv + kCoordBias, t_m * kInv + kCoordBias);
  }

 private:
  // Added to texel coordinates (a whole number of periods, so the value is
  // unchanged) to keep every tap positive: truncation is then floor, which
  // saves a compare per coordinate. Callers pass coordinates >= 0 (box faces,
  // and the road reduced modulo the period); the taps reach less than
  // 2 * kTileSize texels below them before the lookup is the tile mean.
  static constexpr float kCoordBias = 4.0f * kTileSize;

  struct Level {
    const uint16_t* texels;
    int log2_size;
    int mask;
    float scale;  // level texels per level-0 texel.
  };

  // x, y in texels of level 0.
  static float Bilinear(const Level& level, float x, float y) {
    const float fx = x * level.scale - 0.5f;
    const float fy = y * level.scale - 0.5f;
    const int ix = static_cast<int>(fx);  // fx > 0: see kCoordBias.
    const int iy = static_cast<int>(fy);
    const float wx = fx - static_cast<float>(ix);
    const float wy = fy - static_cast<float>(iy);
    const int x0 = ix & level.mask;
    const int x1 = (ix + 1) & level.mask;
    const uint16_t* r0 = level.texels + ((iy & level.mask) << level.log2_size);
    const uint16_t* r1 = level.texels + (((iy + 1) & level.mask) << level.log2_size);
    const float a = r0[x0], b = r0[x1], c = r1[x0], d = r1[x1];
    const float top = a + wx * (b - a);
    const float bottom = c + wx * (d - c);
    return (top + wy * (bottom - top)) * (1.0f / 65535.0f);
  }

  static F4 Bilinear4(const Level& level, F4 x, F4 y) {
    const F4 fx = x * level.scale - 0.5f;
    const F4 fy = y * level.scale - 0.5f;
    const I4 ix = __builtin_convertvector(fx, I4);  // fx > 0: see kCoordBias.
    const I4 iy = __builtin_convertvector(fy, I4);
    const F4 wx = fx - __builtin_convertvector(ix, F4);
    const F4 wy = fy - __builtin_convertvector(iy, F4);
    const I4 x0 = ix & level.mask;
    const I4 x1 = (ix + 1) & level.mask;
    const I4 r0 = (iy & level.mask) << level.log2_size;
    const I4 r1 = ((iy + 1) & level.mask) << level.log2_size;
    // SSE2 has no gather: the indices go out through memory, the texels come
    // back assembled in registers (four scalar stores read back as one
    // vector would stall store-to-load forwarding).
    alignas(16) int index[4][4];
    const I4 i00 = r0 + x0, i01 = r0 + x1, i10 = r1 + x0, i11 = r1 + x1;
    std::memcpy(index[0], &i00, sizeof(I4));
    std::memcpy(index[1], &i01, sizeof(I4));
    std::memcpy(index[2], &i10, sizeof(I4));
    std::memcpy(index[3], &i11, sizeof(I4));
    const uint16_t* t = level.texels;
    auto gather = [&](const int* i) { return I4{t[i[0]], t[i[1]], t[i[2]], t[i[3]]}; };
    const F4 a = __builtin_convertvector(gather(index[0]), F4);
    const F4 b = __builtin_convertvector(gather(index[1]), F4);
    const F4 c = __builtin_convertvector(gather(index[2]), F4);
    const F4 d = __builtin_convertvector(gather(index[3]), F4);
    const F4 top = a + wx * (b - a);
    const F4 bottom = c + wx * (d - c);
    return (top + wy * (bottom - top)) * (1.0f / 65535.0f);
  }

  static F4 Trilinear4(const Level& fine, const Level& coarse, float f, F4 x, F4 y) {
    const float w = Clamp01((f - 0.3f) * 2.5f);
    if (w <= 0.0f) return Bilinear4(fine, x, y);
    if (w >= 1.0f) return Bilinear4(coarse, x, y);
    const F4 a = Bilinear4(fine, x, y);
    return a + w * (Bilinear4(coarse, x, y) - a);
  }

  // Blend of two adjacent levels, "brilinear": only the middle 40% of each
  // octave of footprint sizes blends both levels, the rest reads one. That
  // saves ~40% of the texel reads (texture sampling dominates the frame) while
  // staying continuous in the footprint, so a surface does not jump in
  // sharpness as the camera approaches it; the levels used are at most
  // 2^0.3 = 1.23x too sharp or too soft.
  static float Trilinear(const Level& fine, const Level& coarse, float f, float x, float y) {
    const float w = Clamp01((f - 0.3f) * 2.5f);
    if (w <= 0.0f) return Bilinear(fine, x, y);
    if (w >= 1.0f) return Bilinear(coarse, x, y);
    const float a = Bilinear(fine, x, y);
    return a + w * (Bilinear(coarse, x, y) - a);
  }

  std::vector<uint16_t> texels_;
  // levels_[kTileLog2 + 1] repeats the 1x1 level so that a fine level always
  // has a coarse neighbour.
  std::array<Level, kTileLog2 + 2> levels_{};
  float mean_ = 0.5f;
};

enum TileId { kAsphaltTile = 0, kBrickTile, kPanelTile, kObjectTile, kNumTiles };

struct TextureBank {
  TextureBank()
      : tiles{TextureTile(AsphaltTexel), TextureTile(BrickTexel), TextureTile(PanelTexel),
              TextureTile(ObjectTexel)} {}
  std::array<TextureTile, kNumTiles> tiles;
};

// Baked on first use (~0.7 s of CPU, split over the cores) and shared by
// every world in the process: the textures do not depend on the seed (the
// layout and the texture offsets do).
const TextureBank& Textures() {
  static const TextureBank bank;
  return bank;
}

// ---------------------------------------------------------------------------
// Scene layout.

enum class Material : uint8_t { kBrick, kPanel, kObject, kFence };

// Sun direction (towards the sun) in the world frame, y down: high, a little
// to the right and ahead. Faces are Lambert-shaded with it, so neighbouring
// faces of a box differ in brightness and box edges show.
const Eigen::Vector3d kSunDirection = Eigen::Vector3d(0.25, -0.9, 0.35).normalized();
constexpr float kAmbient = 0.6f;
constexpr float kDiffuse = 0.4f;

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

constexpr double kSegmentLengthM = 10.0;
constexpr double kGroundY = kCameraHeightM;  // the road plane in every segment frame.
constexpr double kMaxDrawRangeM = 260.0;
// The periodic fence: on the right side from this arc length for this long,
// repeated every kFenceRepeatM.
constexpr double kFenceStartM = 70.0;
constexpr double kFenceLengthM = 50.0;
constexpr double kFenceRepeatM = 500.0;
// 0.5 m: a few pixels per period out to ~30 m, where a row search meets it
// within its disparity range.
constexpr double kFenceStripePeriodM = 0.5;
constexpr double kNearM = 0.05;

// Centre-line points hashed on a coarse grid, to keep boxes off the road
// everywhere the path goes (also where it comes back near itself).
class PathGrid {
 public:
  explicit PathGrid(const std::vector<PathPoint>& points) : points_(points) {
    for (int i = 0; i < static_cast<int>(points.size()); ++i) {
      cells_[Key(Cell(points[i].x_m), Cell(points[i].z_m))].push_back(i);
    }
  }

  // Smallest distance in the ground plane between the path and the footprint
  // of a box (half extents hx, hz in a frame rotated by `heading`).
  double DistanceToFootprint(const Eigen::Vector2d& centre_xz, double heading, double hx,
                             double hz) const {
    const double reach = std::hypot(hx, hz) + 12.0;
    const int x0 = Cell(centre_xz.x() - reach), x1 = Cell(centre_xz.x() + reach);
    const int z0 = Cell(centre_xz.y() - reach), z1 = Cell(centre_xz.y() + reach);
    const double c = std::cos(heading), s = std::sin(heading);
    double best = std::numeric_limits<double>::infinity();
    for (int cx = x0; cx <= x1; ++cx) {
      for (int cz = z0; cz <= z1; ++cz) {
        auto it = cells_.find(Key(cx, cz));
        if (it == cells_.end()) continue;
        for (int i : it->second) {
          const double wx = points_[i].x_m - centre_xz.x();
          const double wz = points_[i].z_m - centre_xz.y();
          const double lx = c * wx - s * wz;  // box frame, see SegmentRotation.
          const double lz = s * wx + c * wz;
          const double dx = std::max(0.0, std::abs(lx) - hx);
          const double dz = std::max(0.0, std::abs(lz) - hz);
          best = std::min(best, std::hypot(dx, dz));
        }
      }
    }
    return best;
  }

 private:
  static constexpr double kCellM = 8.0;
  static int Cell(double v) { return static_cast<int>(std::floor(v / kCellM)); }
  // Shifted as unsigned: left-shifting a negative int64 is undefined in C++17
  // (UBSan under scripts/test.sh --sanitize=address); the bits are the same.
  static int64_t Key(int a, int b) {
    return static_cast<int64_t>((uint64_t{static_cast<uint32_t>(a)} << 32) |
                                static_cast<uint32_t>(b));
  }
  const std::vector<PathPoint>& points_;
  std::unordered_map<int64_t, std::vector<int>> cells_;
};

// Rotation of a segment frame (x right, y down, z forward) with `heading`.
Eigen::Matrix3d SegmentRotation(double heading) {
  return Eigen::AngleAxisd(heading, Eigen::Vector3d::UnitY()).toRotationMatrix();
}

// Lambertian shade of the six faces (2 * axis + side) of a box with this
// rotation under the sun.
std::array<float, 6> FaceShades(const Eigen::Matrix3d& world_from_box) {
  std::array<float, 6> shades;
  for (int f = 0; f < 6; ++f) {
    const Eigen::Vector3d n = world_from_box.col(f / 2) * (f % 2 == 0 ? -1.0 : 1.0);
    shades[f] = kAmbient + kDiffuse * static_cast<float>(std::max(0.0, n.dot(kSunDirection)));
  }
  return shades;
}

std::vector<Box> BoxesOf(const std::vector<MovingBox>& movers) {
  std::vector<Box> boxes;
  boxes.reserve(movers.size());
  for (const MovingBox& m : movers) {
    Box box;
    box.world_from_box_rotation = m.world_from_box.rotation.toRotationMatrix();
    box.centre_world = m.world_from_box.translation;
    box.half_m = m.half_m;
    box.material = Material::kObject;
    box.gain = m.gain;
    box.bias = m.bias;
    box.tex_offset_s = m.tex_offset_s;
    box.tex_offset_t = m.tex_offset_t;
    box.face_shade = FaceShades(box.world_from_box_rotation);
    box.max_range_m = kMaxDrawRangeM;
    box.footprint_radius_m = std::hypot(m.half_m.x(), m.half_m.z());
    boxes.push_back(box);
  }
  return boxes;
}

// A box proposed in segment coordinates, before the clearance check.
struct Proposal {
  Eigen::Vector3d centre;  // segment frame.
  Eigen::Vector3d half;
  Material material;
  float gain, bias;
  double max_range_m;
  double clearance_m;  // minimum ground distance to the driven path.
};

}  // namespace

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

namespace {

void LayoutScene(const SyntheticSequenceOptions& options, const std::vector<PathPoint>& line,
                 SyntheticScene::Impl* scene) {
  const PathGrid grid(line);
  const int per_segment = static_cast<int>(std::lround(kSegmentLengthM / kCentreLineStepM));
  const int num_segments = (static_cast<int>(line.size()) - 1) / per_segment;
  const double g = kGroundY;
  for (int k = 0; k < num_segments; ++k) {
    const PathPoint& a = line[k * per_segment];
    const PathPoint& b = line[(k + 1) * per_segment];
    const double heading = std::atan2(b.x_m - a.x_m, b.z_m - a.z_m);
    const double length = std::hypot(b.x_m - a.x_m, b.z_m - a.z_m);
    const Eigen::Matrix3d rotation = SegmentRotation(heading);
    const Eigen::Vector3d origin(a.x_m, 0.0, a.z_m);
    // Each segment's content is seeded by its own index, so a longer
    // sequence shows the same world along the path the two share (up to
    // where the shorter one's straight extension departs from it).
    Rng rng(Hash(options.seed, static_cast<uint64_t>(k), 0x5ce7e));
    const bool fence_here = options.repetitive_texture && a.s_m >= kFenceStartM &&
                            std::fmod(a.s_m - kFenceStartM, kFenceRepeatM) < kFenceLengthM;

    Segment segment;
    segment.first_box = static_cast<int>(scene->boxes.size());
    auto accept = [&](const std::vector<Proposal>& group, double fence_phase, bool wanted = true) {
      // Drawn whether or not the group is kept, so that a rejection (which
      // depends on where the path goes later) changes nothing else.
      std::vector<std::pair<float, float>> offsets;
      for (size_t i = 0; i < group.size(); ++i) {
        const float s = rng.UniformF(0.0f, static_cast<float>(kTilePeriodM));
        offsets.push_back({s, rng.UniformF(0.0f, static_cast<float>(kTilePeriodM))});
      }
      if (!wanted) return;
      for (const Proposal& p : group) {
        const Eigen::Vector3d c = origin + rotation * p.centre;
        if (grid.DistanceToFootprint({c.x(), c.z()}, heading, p.half.x(), p.half.z()) <
            p.clearance_m) {
          return;
        }
      }
      for (size_t i = 0; i < group.size(); ++i) {
        const Proposal& p = group[i];
        Box box;
        box.world_from_box_rotation = rotation;
        box.centre_world = origin + rotation * p.centre;
        box.half_m = p.half;
        box.material = p.material;
        box.gain = p.gain;
        box.bias = p.bias;
        box.tex_offset_s = offsets[i].first;
        box.tex_offset_t = offsets[i].second;
        box.fence_phase_m = fence_phase;
        box.face_shade = FaceShades(rotation);
        box.max_range_m = p.max_range_m;
        box.footprint_radius_m = std::hypot(p.half.x(), p.half.z());
        scene->boxes.push_back(box);
      }
    };

    for (const int side : {-1, 1}) {
      const bool fence_side = fence_here && side > 0;
      // A facade, usually; sometimes a gap or a short building.
      if (rng.Uniform() < 0.85) {
        double z0 = rng.Uniform(0.0, 1.0);
        double z1 = length - rng.Uniform(0.0, 1.0);
        if (rng.Uniform() < 0.2) {
          const double keep = (z1 - z0) * rng.Uniform(0.4, 0.7);
          z0 += (z1 - z0 - keep) * rng.Uniform();
          z1 = z0 + keep;
        }
        const double setback = rng.Uniform(6.0, 12.0);
        const double depth = rng.Uniform(5.0, 12.0);
        const double height = 5.0 + 17.0 * std::pow(rng.Uniform(), 1.5);
        const Material material = rng.Uniform() < 0.5 ? Material::kBrick : Material::kPanel;
        const float gain = rng.UniformF(0.75f, 1.05f);
        const float bias = rng.UniformF(0.0f, 0.08f);
        const double xc = side * (setback + 0.5 * depth);
        accept({{{xc, g - 0.5 * height, 0.5 * (z0 + z1)},
                 {0.5 * depth, 0.5 * height, 0.5 * (z1 - z0)},
                 material,
                 gain,
                 bias,
                 kMaxDrawRangeM,
                 4.5}},
               0.0);
        // A shop front or a balcony sticking out of it: depth edges.
        if (rng.Uniform() < 0.5) {
          const double len = std::min(z1 - z0, rng.Uniform(1.5, 4.0));
          const double zc = z0 + 0.5 * len + (z1 - z0 - len) * rng.Uniform();
          const bool shop = rng.Uniform() < 0.5 || height < 7.0;
          const double out = shop ? rng.Uniform(0.4, 1.2) : rng.Uniform(0.8, 1.5);
          const double y_top =
              shop ? g - rng.Uniform(2.6, 3.6) : g - rng.Uniform(3.5, height - 2.0);
          const double y_bottom = shop ? g : y_top + rng.Uniform(0.25, 1.1);
          accept({{{side * (setback - 0.5 * out), 0.5 * (y_top + y_bottom), zc},
                   {0.5 * out, 0.5 * (y_bottom - y_top), 0.5 * len},
                   Material::kObject,
                   rng.UniformF(0.6f, 1.05f),
                   rng.UniformF(0.0f, 0.08f),
                   200.0,
                   4.0}},
                 0.0);
        }
        // A roof unit: corners against the sky.
        if (rng.Uniform() < 0.35) {
          const double hx = rng.Uniform(0.5, 1.5), hz = rng.Uniform(0.5, 1.5);
          const double hy = rng.Uniform(0.4, 1.2);
          const double x = side * (setback + hx + (depth - 2 * hx) * rng.Uniform());
          const double z = z0 + hz + std::max(0.0, z1 - z0 - 2 * hz) * rng.Uniform();
          accept({{{x, g - height - hy, z},
                   {hx, hy, hz},
                   Material::kObject,
                   rng.UniformF(0.6f, 1.0f),
                   rng.UniformF(0.0f, 0.1f),
                   200.0,
                   4.5}},
                 0.0);
        }
      }
      if (fence_side) {
        accept({{{4.675, g - 1.1, 0.5 * length},
                 {0.075, 1.1, 0.5 * length},
                 Material::kFence,
                 1.0f,
                 0.0f,
                 150.0,
                 3.5}},
               a.s_m);
        continue;  // keep the fence in plain view.
      }
      // A parked car: body, cabin and two axle blocks, with road visible
      // under the body.
      // With traffic the left lane is kept clear (the draws are kept, so the
      // rest of the world does not change).
      if (rng.Uniform() < 0.4) {
        const bool lane_clear = side < 0 && options.num_vehicles > 0;
        const double x = side * rng.Uniform(3.2, 3.8);
        const double z = rng.Uniform(2.5, std::max(2.6, length - 2.5));
        const float gain = rng.UniformF(0.5f, 1.05f);
        const float bias = rng.UniformF(0.0f, 0.08f);
        const double cabin_z = z + rng.Uniform(-0.4, 0.2);
        accept({{{x, g - 0.65, z}, {0.9, 0.35, 2.1}, Material::kObject, gain, bias, 150.0, 2.2},
                {{x, g - 1.225, cabin_z},
                 {0.8, 0.225, 1.2},
                 Material::kObject,
                 0.7f * gain,
                 bias,
                 150.0,
                 2.2},
                {{x, g - 0.15, z - 1.35},
                 {0.85, 0.15, 0.33},
                 Material::kObject,
                 0.3f,
                 0.02f,
                 150.0,
                 2.2},
                {{x, g - 0.15, z + 1.35},
                 {0.85, 0.15, 0.33},
                 Material::kObject,
                 0.3f,
                 0.02f,
                 150.0,
                 2.2}},
               0.0, !lane_clear);
      }
      // A pole, sometimes with a sign facing the traffic.
      if (rng.Uniform() < 0.45) {
        const double x = side * rng.Uniform(4.6, 5.4);
        const double z = rng.Uniform(0.5, std::max(0.6, length - 0.5));
        const double h = rng.Uniform(3.0, 7.0);
        std::vector<Proposal> pole = {{{x, g - 0.5 * h, z},
                                       {0.11, 0.5 * h, 0.11},
                                       Material::kObject,
                                       rng.UniformF(0.5f, 1.0f),
                                       rng.UniformF(0.0f, 0.1f),
                                       90.0,
                                       3.5}};
        if (rng.Uniform() < 0.4) {
          pole.push_back({{x - side * 0.3, g - h + 0.4, z - 0.15},
                          {0.35, 0.3, 0.04},
                          Material::kObject,
                          rng.UniformF(0.7f, 1.05f),
                          rng.UniformF(0.0f, 0.1f),
                          90.0,
                          3.0});
        }
        accept(pole, 0.0);
      }
      // A crate or a bin.
      if (rng.Uniform() < 0.35) {
        const double x = side * rng.Uniform(4.2, 5.6);
        const double z = rng.Uniform(1.0, std::max(1.1, length - 1.0));
        const double hx = rng.Uniform(0.25, 0.65), hz = rng.Uniform(0.25, 0.65);
        const double hy = rng.Uniform(0.25, 0.75);
        accept({{{x, g - hy, z},
                 {hx, hy, hz},
                 Material::kObject,
                 rng.UniformF(0.5f, 1.05f),
                 rng.UniformF(0.0f, 0.1f),
                 120.0,
                 3.0}},
               0.0);
      }
    }
    segment.end_box = static_cast<int>(scene->boxes.size());
    const Eigen::Vector3d mid = origin + rotation * Eigen::Vector3d(0.0, 0.0, 0.5 * length);
    segment.centre_xz = {mid.x(), mid.z()};
    for (int i = segment.first_box; i < segment.end_box; ++i) {
      const Box& box = scene->boxes[i];
      segment.radius_m = std::max(segment.radius_m, std::hypot(box.centre_world.x() - mid.x(),
                                                               box.centre_world.z() - mid.z()) +
                                                        box.footprint_radius_m);
    }
    scene->segments.push_back(segment);
  }
}

// ---------------------------------------------------------------------------
// Rendering.
//
// Per camera: the boxes in draw range are transformed into the camera,
// clipped against the near plane and projected; their screen rectangles are
// binned into 16x16 pixel tiles, each tile listing its boxes in increasing
// order of their nearest possible depth. A pixel's ray is then tested only
// against its tile's boxes, and stops as soon as the next box cannot be
// nearer than the current hit. Ray directions are scaled so that their camera
// z is 1: the ray parameter is the depth.

constexpr int kTileShift = 4;
constexpr int kTilePx = 1 << kTileShift;

// The sample pattern for pixels on a geometric edge (where a neighbour sees
// another surface): a 16-point rank-1 lattice, one sample per column and per
// row of a 16x16 grid, so near-vertical and near-horizontal edges get their
// coverage in 1/16 steps.
constexpr int kEdgeSamples = 16;

struct BoxView {
  // Lanes 0-2 are the box axes; lane 3 is padding that never limits a slab
  // test (direction 1, slab [-1e30, 1e30]).
  F4 o;   // camera centre in the box frame.
  F4 d0;  // ray direction in the box frame = d0 + u * du + v * dv.
  F4 du;
  F4 dv;
  F4 half;
  F4 lo;  // -half - o and half - o: the slabs relative to the camera.
  F4 hi;
  float z_min;  // no point of the box in view is nearer (camera z).
  // Its projection lies in [u_min, u_max] x [v_min, v_max]: a cheap test
  // that rejects most boxes of a tile before the slab test.
  float u_min, u_max, v_min, v_max;
  int box;
};

struct Frame {
  int width = 0, height = 0;
  int tiles_x = 0, tiles_y = 0;
  Eigen::Vector3d origin_world;
  float origin_y = 0.0f;
  // World ray direction = a0 + u * au + v * av.
  float a0[3], au[3], av[3];
  std::vector<BoxView> views;
  std::vector<int> tile_begin;  // CSR over tiles, into tile_items.
  std::vector<int> tile_items;
};

// A surface seen by a ray: sky, road, or one face of one box view.
struct Hit {
  int kind = kSkyId;  // kSkyId, kRoadId, or 2 for a box.
  int view = -1;      // index into Frame::views for a box.
  int face = 0;       // 2 * axis + (0: the -axis side, 1: the +axis side).
  float t = 0.0f;     // depth (ray parameter, camera z).
};

struct Shaded {
  float value = 0.0f;
  float depth = 0.0f;
  int id = kSkyId;
};

class Tracer {
 public:
  Tracer(const SyntheticScene::Impl& scene, const std::vector<Box>& movers, const Frame& frame)
      : scene_(scene), movers_(movers), frame_(frame), textures_(*scene.textures) {}

  // Nearest surface along the ray through (u, v), tested against the boxes
  // of `tile` only.
  Hit Intersect(float u, float v, int tile) const {
    const Frame& f = frame_;
    Hit hit = RoadOrSky(u, v);
    const int* items = f.tile_items.data() + f.tile_begin[tile];
    const int num_items = f.tile_begin[tile + 1] - f.tile_begin[tile];
    for (int i = 0; i < num_items; ++i) {
      const BoxView& b = f.views[items[i]];
      if (b.z_min >= hit.t) break;
      if (u < b.u_min || u > b.u_max || v < b.v_min || v > b.v_max) continue;
      TestBox(items[i], u, v, &hit);
    }
    return hit;
  }

  // Like Intersect, against the given box views only (and the road).
  Hit IntersectAmong(float u, float v, const int* views, int num_views) const {
    Hit hit = RoadOrSky(u, v);
    for (int i = 0; i < num_views; ++i) TestBox(views[i], u, v, &hit);
    return hit;
  }

  // An id that tells surfaces apart within this frame: kSkyId, kRoadId, or
  // 2 + 8 * view + face.
  static int LocalId(const Hit& hit) {
    return hit.kind == 2 ? 2 + 8 * hit.view + hit.face : hit.kind;
  }

  // The scene-wide id (see RayHit) of a LocalId.
  int GlobalId(int local_id) const {
    if (local_id < 2) return local_id;
    return 2 + 8 * frame_.views[(local_id - 2) >> 3].box + ((local_id - 2) & 7);
  }

  // Radiance of the surface of `hit` seen through (u, v). The depth is
  // recomputed from the surface's plane, so an edge pixel can shade each of
  // its surfaces at the centroid of the samples that saw it.
  Shaded Shade(const Hit& hit, float u, float v) const {
    const Frame& f = frame_;
    const float dx = f.a0[0] + u * f.au[0] + v * f.av[0];
    const float dy = f.a0[1] + u * f.au[1] + v * f.av[1];
    const float dz = f.a0[2] + u * f.au[2] + v * f.av[2];
    Shaded out;
    if (hit.kind == kRoadId && dy > 0.0f) {
      ShadeRoad((static_cast<float>(kGroundY) - f.origin_y) / dy, dx, dy, dz, &out);
    } else if (hit.kind == 2) {
      ShadeBox(f.views[hit.view], hit.face, u, v, &out);
    } else {
      // Sky: a plain vertical gradient; it should give no corners.
      const float elevation = -dy / std::sqrt(dx * dx + dy * dy + dz * dz);
      out.value = 255.0f * (0.80f + 0.12f * Clamp01(elevation));
    }
    return out;
  }

 private:
  Hit RoadOrSky(float u, float v) const {
    const Frame& f = frame_;
    const float dy = f.a0[1] + u * f.au[1] + v * f.av[1];
    Hit hit;
    hit.t = std::numeric_limits<float>::infinity();
    if (dy > 0.0f) {
      hit.t = (static_cast<float>(kGroundY) - f.origin_y) / dy;
      hit.kind = kRoadId;
    }
    return hit;
  }

  // Slab test of the ray through (u, v) against box view `view`; replaces
  // *hit when the box is hit nearer.
  void TestBox(int view, float u, float v, Hit* hit) const {
    const BoxView& b = frame_.views[view];
    const F4 d = b.d0 + u * b.du + v * b.dv;
    const F4 inv = 1.0f / d;
    const F4 ta = b.lo * inv;
    const F4 tb = b.hi * inv;
    const F4 t0 = ta < tb ? ta : tb;
    const F4 t1 = ta < tb ? tb : ta;
    const float t_near = std::max(std::max(t0[0], t0[1]), t0[2]);
    const float t_far = std::min(std::min(t1[0], t1[1]), t1[2]);
    if (t_near <= t_far && t_near > static_cast<float>(kNearM) && t_near < hit->t) {
      // The ray enters through the slab that starts last.
      const int axis = t0[0] == t_near ? 0 : (t0[1] == t_near ? 1 : 2);
      hit->kind = 2;
      hit->view = view;
      hit->face = 2 * axis + (d[axis] > 0.0f ? 0 : 1);
      hit->t = t_near;
    }
  }

  void ShadeRoad(float t, float dx, float dy, float dz, Shaded* out) const {
    const Frame& f = frame_;
    // Texture coordinates in double and reduced modulo the tile period:
    // world coordinates grow to kilometres, and the texture must agree
    // between frames and cameras far below a texel.
    const double px = f.origin_world.x() + static_cast<double>(t) * dx;
    const double pz = f.origin_world.z() + static_cast<double>(t) * dz;
    // Footprint of one pixel on the plane: the ray moves by au (av) per
    // pixel and the hit slides along the ray to stay on the plane.
    const float ax = t * (f.au[0] - dx * (f.au[1] / dy));
    const float az = t * (f.au[2] - dz * (f.au[1] / dy));
    const float bx = t * (f.av[0] - dx * (f.av[1] / dy));
    const float bz = t * (f.av[2] - dz * (f.av[1] / dy));
    const TextureTile& tile = textures_.tiles[kAsphaltTile];
    const float fine = tile.Sample(Reduce(px), Reduce(pz), ax, az, bx, bz);
    // A second, coarser layer (2.7x larger, rotated by 0.6 rad) breaks the
    // 10.24 m period of the first. It carries little fine detail, so one
    // isotropic tap (sized by the long axis of the footprint) is enough.
    constexpr double kScale = 0.37, kCos = 0.8253356149, kSin = 0.5646424734;
    const double qx = kScale * (kCos * px - kSin * pz) + 3.1;
    const double qz = kScale * (kSin * px + kCos * pz) + 7.7;
    const float footprint =
        static_cast<float>(kScale) * std::sqrt(std::max(ax * ax + az * az, bx * bx + bz * bz));
    const float coarse = tile.SampleIsotropic(Reduce(qx), Reduce(qz), footprint);
    out->value = 255.0f * road_shade_ * (0.95f * (0.72f * fine + 0.28f * coarse) + 0.03f);
    out->depth = t;
    out->id = kRoadId;
  }

  void ShadeBox(const BoxView& b, int face, float u, float v, Shaded* out) const {
    const Box& box = BoxAt(b.box);
    const int axis = face >> 1;
    float d[3];
    for (int k = 0; k < 3; ++k) d[k] = b.d0[k] + u * b.du[k] + v * b.dv[k];
    const float plane = (face & 1) ? b.half[axis] : -b.half[axis];
    const float t = (plane - b.o[axis]) / d[axis];
    // Texture axes: along the path and down for faces looking sideways,
    // lateral and down for faces looking along the path, x and z on top.
    int i_s, i_t;
    if (axis == 0) {
      i_s = 2, i_t = 1;
    } else if (axis == 2) {
      i_s = 0, i_t = 1;
    } else {
      i_s = 0, i_t = 2;
    }
    const float ru = b.du[axis] / d[axis];
    const float rv = b.dv[axis] / d[axis];
    const float as = t * (b.du[i_s] - d[i_s] * ru);
    const float at = t * (b.du[i_t] - d[i_t] * ru);
    const float bs = t * (b.dv[i_s] - d[i_s] * rv);
    const float bt = t * (b.dv[i_t] - d[i_t] * rv);
    const float s = b.o[i_s] + t * d[i_s] + b.half[i_s];
    const float tt = b.o[i_t] + t * d[i_t] + b.half[i_t];
    float tex;
    switch (box.material) {
      case Material::kBrick:
        tex = textures_.tiles[kBrickTile].Sample(s + box.tex_offset_s, tt + box.tex_offset_t, as,
                                                 at, bs, bt);
        break;
      case Material::kPanel:
        tex = textures_.tiles[kPanelTile].Sample(s + box.tex_offset_s, tt + box.tex_offset_t, as,
                                                 at, bs, bt);
        break;
      case Material::kFence:
        tex = axis == 0 ? FenceTexture(box.fence_phase_m + s, tt, std::abs(as) + std::abs(bs),
                                       std::abs(at) + std::abs(bt), 2.0f * b.half[1])
                        : 0.5f;
        break;
      case Material::kObject:
      default:
        tex = textures_.tiles[kObjectTile].Sample(s + box.tex_offset_s, tt + box.tex_offset_t, as,
                                                  at, bs, bt);
        break;
    }
    out->value = 255.0f * box.face_shade[face] * (box.gain * tex + box.bias);
    out->depth = t;
    out->id = 2 + 8 * b.box + face;
  }

  // Vertical bars (period kFenceStripePeriodM, half dark) between a top and a
  // bottom rail: identical all along the stretch, the stereo trap.
  // Box-filtered exactly over the footprint (ws, wt metres).
  static float FenceTexture(double s, float t, float ws, float wt, float height) {
    constexpr double kP = kFenceStripePeriodM;
    const double w = std::max(1e-4, static_cast<double>(ws));
    // Fraction of [s - w/2, s + w/2] on a bar: integral of the square wave,
    // relative to a nearby period start so that nothing cancels badly.
    const double base = std::floor((s - 0.5 * w) / kP) * kP;
    auto integral = [&](double x) {
      const double r = x - base;
      const double cycles = std::floor(r / kP);
      return cycles * 0.5 * kP + std::min(r - cycles * kP, 0.5 * kP);
    };
    const float bar = static_cast<float>((integral(s + 0.5 * w) - integral(s - 0.5 * w)) / w);
    const float stripes = 0.15f + 0.7f * bar;
    // Rails: the top 12 cm and the bottom 10 cm are solid.
    const float wt_safe = std::max(1e-4f, wt);
    const float rail =
        Clamp01((0.12f - t) / wt_safe + 0.5f) + Clamp01((t - (height - 0.10f)) / wt_safe + 0.5f);
    return Lerp(stripes, 0.55f, Clamp01(rail));
  }

  // x modulo the tile period, without a libm call.
  static float Reduce(double x) {
    const double q = x * (1.0 / kTilePeriodM);
    int64_t i = static_cast<int64_t>(q);
    if (q < static_cast<double>(i)) --i;
    return static_cast<float>(x - static_cast<double>(i) * kTilePeriodM);
  }

  // Static boxes first, then the frame's moving ones.
  const Box& BoxAt(int index) const {
    const int num_static = static_cast<int>(scene_.boxes.size());
    return index < num_static ? scene_.boxes[index] : movers_[index - num_static];
  }

  const SyntheticScene::Impl& scene_;
  const std::vector<Box>& movers_;
  const Frame& frame_;
  const TextureBank& textures_;
  const float road_shade_ =
      kAmbient + kDiffuse * static_cast<float>(std::max(0.0, -kSunDirection.y()));
};

// Builds the per-camera view of the scene: box transforms, near-plane
// clipping, projection and tile binning.
Frame PrepareFrame(const SyntheticScene::Impl& scene, const std::vector<Box>& movers,
                   const Rigid3d& world_from_cam, const Eigen::Vector3d& left_centre,
                   const StereoRig& rig) {
  Frame f;
  f.width = rig.image_size.width;
  f.height = rig.image_size.height;
  f.tiles_x = (f.width + kTilePx - 1) >> kTileShift;
  f.tiles_y = (f.height + kTilePx - 1) >> kTileShift;
  const Eigen::Matrix3d world_from_cam_r = world_from_cam.rotation.toRotationMatrix();
  const Eigen::Matrix3d cam_from_world_r = world_from_cam_r.transpose();
  const Eigen::Vector3d origin = world_from_cam.translation;
  f.origin_world = origin;
  f.origin_y = static_cast<float>(origin.y());
  const Eigen::Vector3d au = world_from_cam_r.col(0) / rig.fx;
  const Eigen::Vector3d av = world_from_cam_r.col(1) / rig.fy;
  const Eigen::Vector3d a0 = world_from_cam_r.col(2) - rig.cx * au - rig.cy * av;
  for (int k = 0; k < 3; ++k) {
    f.a0[k] = static_cast<float>(a0[k]);
    f.au[k] = static_cast<float>(au[k]);
    f.av[k] = static_cast<float>(av[k]);
  }

  const Eigen::Vector2d cam_xz(left_centre.x(), left_centre.z());
  std::vector<std::array<int, 4>> ranges;  // tile range of each view.
  auto add_view = [&](const Box& box, int bi) {
    if (!scene.InRange(box, left_centre)) return;
    const Eigen::Matrix3d cam_from_box = cam_from_world_r * box.world_from_box_rotation;
    const Eigen::Vector3d box_in_cam = cam_from_world_r * (box.centre_world - origin);
    std::array<Eigen::Vector3d, 8> corners;
    for (int c = 0; c < 8; ++c) {
      const Eigen::Vector3d local((c & 1) ? box.half_m.x() : -box.half_m.x(),
                                  (c & 2) ? box.half_m.y() : -box.half_m.y(),
                                  (c & 4) ? box.half_m.z() : -box.half_m.z());
      corners[c] = cam_from_box * local + box_in_cam;
    }
    // Vertices of (box ∩ {z >= near}): the corners in front and the points
    // where edges cross the near plane. Its projection bounds the box.
    double u_min = std::numeric_limits<double>::infinity(), u_max = -u_min;
    double v_min = u_min, v_max = -u_min, z_min = u_min;
    auto add = [&](const Eigen::Vector3d& p) {
      const double z = std::max(p.z(), kNearM);
      const double u = rig.fx * p.x() / z + rig.cx;
      const double v = rig.fy * p.y() / z + rig.cy;
      u_min = std::min(u_min, u), u_max = std::max(u_max, u);
      v_min = std::min(v_min, v), v_max = std::max(v_max, v);
      z_min = std::min(z_min, z);
    };
    for (int c = 0; c < 8; ++c) {
      if (corners[c].z() >= kNearM) add(corners[c]);
      for (int bit = 1; bit < 8; bit <<= 1) {
        const int e = c | bit;
        if (e == c) continue;
        const Eigen::Vector3d& p = corners[c];
        const Eigen::Vector3d& q = corners[e];
        if ((p.z() < kNearM) != (q.z() < kNearM)) {
          const double w = (kNearM - p.z()) / (q.z() - p.z());
          add(p + w * (q - p));
        }
      }
    }
    if (!(z_min < std::numeric_limits<double>::infinity())) return;
    // 1.5 px margin: the edge samples reach half a pixel beyond a centre.
    const int tx0 = std::max(0, static_cast<int>(std::floor((u_min - 1.5) / kTilePx)));
    const int tx1 = std::min(f.tiles_x - 1, static_cast<int>(std::floor((u_max + 1.5) / kTilePx)));
    const int ty0 = std::max(0, static_cast<int>(std::floor((v_min - 1.5) / kTilePx)));
    const int ty1 = std::min(f.tiles_y - 1, static_cast<int>(std::floor((v_max + 1.5) / kTilePx)));
    if (u_max < -1.5 || v_max < -1.5 || u_min > f.width + 0.5 || v_min > f.height + 0.5 ||
        tx0 > tx1 || ty0 > ty1) {
      return;
    }
    BoxView view;
    const Eigen::Matrix3d box_from_world = box.world_from_box_rotation.transpose();
    const Eigen::Vector3d o = box_from_world * (origin - box.centre_world);
    const Eigen::Vector3d d0 = box_from_world * a0;
    const Eigen::Vector3d du = box_from_world * au;
    const Eigen::Vector3d dv = box_from_world * av;
    for (int k = 0; k < 3; ++k) {
      view.o[k] = static_cast<float>(o[k]);
      view.d0[k] = static_cast<float>(d0[k]);
      view.du[k] = static_cast<float>(du[k]);
      view.dv[k] = static_cast<float>(dv[k]);
      view.half[k] = static_cast<float>(box.half_m[k]);
    }
    view.o[3] = 0.0f;
    view.d0[3] = 1.0f;
    view.du[3] = view.dv[3] = 0.0f;
    view.half[3] = 1e30f;
    view.lo = -view.half - view.o;
    view.hi = view.half - view.o;
    // Slightly lowered so that float rounding in the ray test can never
    // make the early exit skip the true nearest box.
    view.z_min = static_cast<float>(z_min * (1.0 - 1e-5));
    view.u_min = static_cast<float>(u_min - 0.01);
    view.u_max = static_cast<float>(u_max + 0.01);
    view.v_min = static_cast<float>(v_min - 0.01);
    view.v_max = static_cast<float>(v_max + 0.01);
    view.box = bi;
    f.views.push_back(view);
    ranges.push_back({tx0, tx1, ty0, ty1});
  };
  for (const Segment& segment : scene.segments) {
    if ((segment.centre_xz - cam_xz).norm() > segment.radius_m + kMaxDrawRangeM) continue;
    for (int bi = segment.first_box; bi < segment.end_box; ++bi) add_view(scene.boxes[bi], bi);
  }
  const int num_static = static_cast<int>(scene.boxes.size());
  for (size_t i = 0; i < movers.size(); ++i) {
    add_view(movers[i], num_static + static_cast<int>(i));
  }

  // Sort by nearest depth (ties by box index, for determinism), then bin.
  std::vector<int> order(f.views.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = static_cast<int>(i);
  std::sort(order.begin(), order.end(), [&](int a, int b) {
    if (f.views[a].z_min != f.views[b].z_min) return f.views[a].z_min < f.views[b].z_min;
    return f.views[a].box < f.views[b].box;
  });
  std::vector<BoxView> sorted;
  sorted.reserve(order.size());
  const int num_tiles = f.tiles_x * f.tiles_y;
  std::vector<int> count(num_tiles + 1, 0);
  for (int idx : order) {
    const std::array<int, 4>& r = ranges[idx];
    for (int ty = r[2]; ty <= r[3]; ++ty) {
      for (int tx = r[0]; tx <= r[1]; ++tx) ++count[ty * f.tiles_x + tx + 1];
    }
  }
  for (int t = 0; t < num_tiles; ++t) count[t + 1] += count[t];
  f.tile_begin = count;
  f.tile_items.assign(count[num_tiles], 0);
  std::vector<int> fill(count.begin(), count.end() - 1);
  for (int idx : order) {
    const int sorted_index = static_cast<int>(sorted.size());
    sorted.push_back(f.views[idx]);
    const std::array<int, 4>& r = ranges[idx];
    for (int ty = r[2]; ty <= r[3]; ++ty) {
      for (int tx = r[0]; tx <= r[1]; ++tx) {
        f.tile_items[fill[ty * f.tiles_x + tx]++] = sorted_index;
      }
    }
  }
  f.views = std::move(sorted);
  return f;
}

// Rows per parallel task: small enough to balance two cores, large enough to
// keep the scheduling cost negligible.
constexpr int kRowsPerStripe = 8;

int NumStripes(int rows) { return std::max(1, rows / kRowsPerStripe); }

// Renders the radiance and surface ids (and depth, when `depth` is not null)
// of one camera into the given images, reusing their memory when they have
// the right size already. Surface ids are frame-local (Tracer::LocalId)
// unless `global_ids`.
void RenderInto(const SyntheticScene::Impl& scene, const std::vector<Box>& movers,
                const Rigid3d& world_from_left, const StereoRig& rig, Camera camera,
                cv::Mat* radiance, cv::Mat* surface_id, cv::Mat* depth, bool global_ids) {
  const Frame frame = PrepareFrame(scene, movers, WorldFromCamera(world_from_left, rig, camera),
                                   world_from_left.translation, rig);
  const Tracer tracer(scene, movers, frame);
  const int width = frame.width;
  const int height = frame.height;
  radiance->create(height, width, CV_32FC1);
  surface_id->create(height, width, CV_32SC1);
  if (depth != nullptr) depth->create(height, width, CV_32FC1);

  cv::parallel_for_(
      cv::Range(0, height),
      [&](const cv::Range& rows) {
        for (int v = rows.start; v < rows.end; ++v) {
          float* value = radiance->ptr<float>(v);
          int* id = surface_id->ptr<int>(v);
          float* z = depth != nullptr ? depth->ptr<float>(v) : nullptr;
          const int tile_row = (v >> kTileShift) * frame.tiles_x;
          const float fv = static_cast<float>(v);
          for (int u = 0; u < width; ++u) {
            const float fu = static_cast<float>(u);
            const Hit hit = tracer.Intersect(fu, fv, tile_row + (u >> kTileShift));
            const Shaded s = tracer.Shade(hit, fu, fv);
            value[u] = s.value;
            id[u] = Tracer::LocalId(hit);
            if (z != nullptr) z[u] = s.depth;
          }
        }
      },
      NumStripes(height));

  // Geometric edges: with one ray per pixel every silhouette would snap to
  // the pixel grid and subpixel stereo on it would be wrong. Pixels whose
  // 8-neighbourhood sees another surface get 16 coverage samples; like
  // MSAA, each distinct surface among them is shaded once (texture filtered
  // over the pixel footprint) at the centroid of its samples and weighted by
  // its share of the samples: exact coverage at a fraction of the cost of
  // shading every sample. The samples are tested only against the boxes that
  // the 3x3 neighbourhood sees (and the road): whatever covers part of this
  // pixel is seen at one of those centres unless it is thinner than a pixel.
  cv::parallel_for_(
      cv::Range(0, height),
      [&](const cv::Range& rows) {
        for (int v = rows.start; v < rows.end; ++v) {
          float* value = radiance->ptr<float>(v);
          const int* id_rows[3] = {surface_id->ptr<int>(std::max(0, v - 1)),
                                   surface_id->ptr<int>(v),
                                   surface_id->ptr<int>(std::min(height - 1, v + 1))};
          for (int u = 0; u < width; ++u) {
            const int cols[3] = {std::max(0, u - 1), u, std::min(width - 1, u + 1)};
            const int c = id_rows[1][u];
            bool edge = false;
            for (const int* row : id_rows) {
              edge |= (row[cols[0]] != c) | (row[cols[1]] != c) | (row[cols[2]] != c);
            }
            if (!edge) continue;
            std::array<int, 9> views;
            int num_views = 0;
            for (const int* row : id_rows) {
              for (const int col : cols) {
                const int id = row[col];
                if (id < 2) continue;
                const int view = (id - 2) >> 3;
                int k = 0;
                while (k < num_views && views[k] != view) ++k;
                if (k == num_views) views[num_views++] = view;
              }
            }
            struct Group {
              int id;
              int count;
              float sum_x, sum_y;
              Hit hit;
            };
            std::array<Group, kEdgeSamples> groups;
            int num_groups = 0;
            for (int k = 0; k < kEdgeSamples; ++k) {
              const float ox = (k + 0.5f) / kEdgeSamples - 0.5f;
              const float oy = ((k * 7) % kEdgeSamples + 0.5f) / kEdgeSamples - 0.5f;
              const Hit hit = tracer.IntersectAmong(u + ox, v + oy, views.data(), num_views);
              const int id = Tracer::LocalId(hit);
              int g = 0;
              while (g < num_groups && groups[g].id != id) ++g;
              if (g == num_groups) groups[num_groups++] = {id, 0, 0.0f, 0.0f, hit};
              ++groups[g].count;
              groups[g].sum_x += ox;
              groups[g].sum_y += oy;
            }
            float sum = 0.0f;
            for (int g = 0; g < num_groups; ++g) {
              const float n = static_cast<float>(groups[g].count);
              sum +=
                  n * tracer.Shade(groups[g].hit, u + groups[g].sum_x / n, v + groups[g].sum_y / n)
                          .value;
            }
            value[u] = sum / kEdgeSamples;
          }
        }
      },
      NumStripes(height));

  if (global_ids) {
    cv::parallel_for_(
        cv::Range(0, height),
        [&](const cv::Range& rows) {
          for (int v = rows.start; v < rows.end; ++v) {
            int* id = surface_id->ptr<int>(v);
            for (int u = 0; u < width; ++u) id[u] = tracer.GlobalId(id[u]);
          }
        },
        NumStripes(height));
  }
}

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

}  // namespace

cv::Mat SyntheticScene::Impl::TakeScratch() const {
  std::lock_guard<std::mutex> lock(pool_mutex);
  if (pool.empty()) return cv::Mat();
  cv::Mat m = std::move(pool.back());
  pool.pop_back();
  return m;
}

void SyntheticScene::Impl::ReturnScratch(cv::Mat m) const {
  std::lock_guard<std::mutex> lock(pool_mutex);
  if (pool.size() < kMaxPooledImages) pool.push_back(std::move(m));
}

SyntheticScene::SyntheticScene(const SyntheticSequenceOptions& options,
                               const std::vector<PathPoint>& centre_line) {
  auto impl = std::make_unique<Impl>();
  impl->textures = &Textures();
  LayoutScene(options, centre_line, impl.get());
  impl_ = std::move(impl);
}

SyntheticScene::~SyntheticScene() = default;

int SyntheticScene::num_boxes() const { return static_cast<int>(impl_->boxes.size()); }

Rigid3d WorldFromCamera(const Rigid3d& world_from_left, const StereoRig& rig, Camera camera) {
  if (camera == Camera::kLeft) return world_from_left;
  return world_from_left *
         Rigid3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(rig.baseline_m, 0.0, 0.0));
}

RenderedView SyntheticScene::Render(const Rigid3d& world_from_left, const StereoRig& rig,
                                    Camera camera, const std::vector<MovingBox>& movers) const {
  RenderedView out;
  RenderInto(*impl_, BoxesOf(movers), world_from_left, rig, camera, &out.radiance, &out.surface_id,
             &out.depth, /*global_ids=*/true);
  return out;
}

cv::Mat SyntheticScene::RenderImage(const Rigid3d& world_from_left, const StereoRig& rig,
                                    Camera camera, double blur_sigma, double noise_sigma,
                                    uint64_t noise_seed,
                                    const std::vector<MovingBox>& movers) const {
  // Scratch images come from a small pool: fresh multi-megabyte buffers
  // cost a page fault per 4 KB on first touch, ~10% of a frame here.
  cv::Mat radiance = impl_->TakeScratch();
  cv::Mat ids = impl_->TakeScratch();
  cv::Mat blurred = impl_->TakeScratch();
  RenderInto(*impl_, BoxesOf(movers), world_from_left, rig, camera, &radiance, &ids, nullptr,
             /*global_ids=*/false);
  cv::Mat image;
  SensorEffectsInto(radiance, blur_sigma, noise_sigma, noise_seed, &blurred, &image);
  impl_->ReturnScratch(std::move(radiance));
  impl_->ReturnScratch(std::move(ids));
  impl_->ReturnScratch(std::move(blurred));
  return image;
}

std::optional<RayHit> SyntheticScene::CastRay(const Rigid3d& world_from_left, const StereoRig& rig,
                                              Camera camera, double u, double v) const {
  const Rigid3d world_from_cam = WorldFromCamera(world_from_left, rig, camera);
  const Eigen::Matrix3d r = world_from_cam.rotation.toRotationMatrix();
  const Eigen::Vector3d origin = world_from_cam.translation;
  const Eigen::Vector3d dir =
      r * Eigen::Vector3d((u - rig.cx) / rig.fx, (v - rig.cy) / rig.fy, 1.0);
  std::optional<RayHit> best;
  if (dir.y() > 0.0) best = RayHit{(kGroundY - origin.y()) / dir.y(), kRoadId};
  for (int bi = 0; bi < static_cast<int>(impl_->boxes.size()); ++bi) {
    const Box& box = impl_->boxes[bi];
    if (!impl_->InRange(box, world_from_left.translation)) continue;
    const Eigen::Matrix3d box_from_world = box.world_from_box_rotation.transpose();
    const Eigen::Vector3d o = box_from_world * (origin - box.centre_world);
    const Eigen::Vector3d d = box_from_world * dir;
    double t_near = -std::numeric_limits<double>::infinity();
    double t_far = std::numeric_limits<double>::infinity();
    int axis = 0;
    for (int k = 0; k < 3; ++k) {
      double t0 = (-box.half_m[k] - o[k]) / d[k];
      double t1 = (box.half_m[k] - o[k]) / d[k];
      if (t0 > t1) std::swap(t0, t1);
      if (t0 > t_near) t_near = t0, axis = k;
      t_far = std::min(t_far, t1);
    }
    if (t_near <= t_far && t_near > kNearM && (!best || t_near < best->depth_m)) {
      best = RayHit{t_near, 2 + 8 * bi + 2 * axis + (d[axis] > 0.0 ? 0 : 1)};
    }
  }
  return best;
}

// ---------------------------------------------------------------------------
// Sensor model.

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

}  // namespace synthetic_internal

// ---------------------------------------------------------------------------
// Public API.

namespace {

constexpr double kMaxDurationS = 1e4;
constexpr int kMaxVehicles = 1000;

constexpr std::array<std::pair<SyntheticTrajectory, absl::string_view>, 5> kTrajectoryNames = {{
    {SyntheticTrajectory::kMixed, "mixed"},
    {SyntheticTrajectory::kStraight, "straight"},
    {SyntheticTrajectory::kTurns, "turns"},
    {SyntheticTrajectory::kStop, "stop"},
    {SyntheticTrajectory::kAccelerate, "accelerate"},
}};

absl::Status WriteTextFile(const std::filesystem::path& path, const std::string& text) {
  std::ofstream file(path, std::ios::binary | std::ios::trunc);
  if (!file)
    return absl::InternalError(absl::StrCat("cannot open ", path.string(), " for writing"));
  file << text;
  file.close();
  if (!file) return absl::InternalError(absl::StrCat("failed writing ", path.string()));
  return absl::OkStatus();
}

std::string ProjectionRow(const char* name, const StereoRig& rig, double tx) {
  return absl::StrFormat(
      "%s: %.12e %.12e %.12e %.12e %.12e %.12e %.12e %.12e %.12e %.12e %.12e "
      "%.12e\n",
      name, rig.fx, 0.0, rig.cx, tx, 0.0, rig.fy, rig.cy, 0.0, 0.0, 0.0, 1.0, 0.0);
}

}  // namespace

absl::StatusOr<SyntheticTrajectory> ParseSyntheticTrajectory(absl::string_view name) {
  for (const auto& [value, text] : kTrajectoryNames) {
    if (name == text) return value;
  }
  return absl::InvalidArgumentError(absl::StrCat(
      "unknown synthetic trajectory '", name, "'; expected one of: ", SyntheticTrajectoryNames()));
}

absl::string_view ToString(SyntheticTrajectory t) {
  for (const auto& [value, text] : kTrajectoryNames) {
    if (value == t) return text;
  }
  return "unknown";
}

std::string SyntheticTrajectoryNames() {
  std::string names;
  for (const auto& [value, text] : kTrajectoryNames) {
    if (!names.empty()) names += ", ";
    names += std::string(text);
  }
  return names;
}

absl::Status SyntheticSequenceOptions::Validate() const {
  auto bad = [](absl::string_view field, absl::string_view expectation, double value) {
    return absl::InvalidArgumentError(absl::StrCat("SyntheticSequenceOptions.", field, " must be ",
                                                   expectation, ", got ", value));
  };
  if (num_frames < 1) return bad("num_frames", ">= 1", num_frames);
  if (image_size.width < 64 || image_size.height < 64) {
    return absl::InvalidArgumentError(
        absl::StrCat("SyntheticSequenceOptions.image_size must be at least 64x64, got ",
                     image_size.width, "x", image_size.height));
  }
  if (!(fx > 0.0) || !std::isfinite(fx)) return bad("fx", "> 0 and finite", fx);
  if (!(baseline_m > 0.0) || !std::isfinite(baseline_m)) {
    return bad("baseline_m", "> 0 and finite", baseline_m);
  }
  if (!(frame_rate_hz > 0.0) || !std::isfinite(frame_rate_hz)) {
    return bad("frame_rate_hz", "> 0 and finite", frame_rate_hz);
  }
  if (!(noise_sigma >= 0.0) || !std::isfinite(noise_sigma)) {
    return bad("noise_sigma", ">= 0 and finite", noise_sigma);
  }
  if (!(blur_sigma >= 0.0) || !std::isfinite(blur_sigma)) {
    return bad("blur_sigma", ">= 0 and finite", blur_sigma);
  }
  if (num_vehicles < 0 || num_vehicles > kMaxVehicles) {
    return bad("num_vehicles", absl::StrCat("in [0, ", kMaxVehicles, "]"), num_vehicles);
  }
  if (ToString(trajectory) == "unknown") {
    return bad("trajectory", "one of " + SyntheticTrajectoryNames(), static_cast<int>(trajectory));
  }
  // The scene is laid out along the whole drive up front: bound its length
  // (10^4 s is 100k frames at 10 Hz, up to 150 km of road).
  if (num_frames / frame_rate_hz > kMaxDurationS) {
    return absl::InvalidArgumentError(
        absl::StrCat("SyntheticSequenceOptions.num_frames / frame_rate_hz must be at most ",
                     kMaxDurationS, " s, got ", num_frames, " / ", frame_rate_hz));
  }
  return absl::OkStatus();
}

struct SyntheticWorld::Scene {
  Scene(const SyntheticSequenceOptions& options, synthetic_internal::SyntheticPath path_in)
      : scene(options, path_in.centre_line), path(std::move(path_in)) {}
  synthetic_internal::SyntheticScene scene;
  synthetic_internal::SyntheticPath path;  // for the traffic
};

absl::StatusOr<SyntheticWorld> SyntheticWorld::Create(const SyntheticSequenceOptions& options) {
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  SyntheticWorld world;
  world.options_ = options;
  world.rig_.fx = options.fx;
  world.rig_.fy = options.fx;
  // Pixel centres are at integer coordinates, so the centre of the image is
  // at ((w - 1) / 2, (h - 1) / 2).
  world.rig_.cx = 0.5 * (options.image_size.width - 1);
  world.rig_.cy = 0.5 * (options.image_size.height - 1);
  world.rig_.baseline_m = options.baseline_m;
  world.rig_.image_size = options.image_size;
  synthetic_internal::SyntheticPath path = synthetic_internal::GenerateSyntheticPath(options);
  world.poses_ = path.world_from_cam;
  world.scene_ = std::make_shared<const Scene>(options, std::move(path));
  return world;
}

StereoFrame SyntheticWorld::RenderFrame(int index) const {
  StereoFrame frame;
  if (index < 0 || index >= static_cast<int>(poses_.size())) return frame;
  frame.timestamp_ns = std::llround(index * 1e9 / options_.frame_rate_hz);
  using synthetic_internal::Camera;
  const std::vector<synthetic_internal::MovingBox> traffic =
      synthetic_internal::TrafficAt(options_, scene_->path, index);
  for (const Camera camera : {Camera::kLeft, Camera::kRight}) {
    cv::Mat image = scene_->scene.RenderImage(
        poses_[index], rig_, camera, options_.blur_sigma, options_.noise_sigma,
        synthetic_internal::NoiseSeed(options_.seed, index, camera), traffic);
    (camera == Camera::kLeft ? frame.left : frame.right) = std::move(image);
  }
  return frame;
}

absl::Status WriteSyntheticSequence(const std::string& dir,
                                    const SyntheticSequenceOptions& options) {
  absl::StatusOr<SyntheticWorld> world = SyntheticWorld::Create(options);
  if (!world.ok()) return world.status();
  namespace fs = std::filesystem;
  const fs::path root(dir);
  for (const char* sub : {"image_0", "image_1"}) {
    std::error_code ec;
    fs::create_directories(root / sub, ec);
    if (ec) {
      return absl::InternalError(
          absl::StrCat("cannot create folder ", (root / sub).string(), ": ", ec.message()));
    }
  }
  const StereoRig& rig = world->rig();
  if (absl::Status s =
          WriteTextFile(root / "calib.txt", ProjectionRow("P0", rig, 0.0) +
                                                ProjectionRow("P1", rig, -rig.fx * rig.baseline_m));
      !s.ok()) {
    return s;
  }
  std::string times, poses;
  for (int i = 0; i < options.num_frames; ++i) {
    absl::StrAppendFormat(&times, "%.6e\n", i / options.frame_rate_hz);
    const Eigen::Matrix<double, 3, 4> m = world->world_from_cam()[i].ToMatrix3x4();
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 4; ++c) {
        absl::StrAppendFormat(&poses, "%s%.9e", (r == 0 && c == 0) ? "" : " ", m(r, c));
      }
    }
    poses += '\n';
  }
  if (absl::Status s = WriteTextFile(root / "times.txt", times); !s.ok()) return s;
  if (absl::Status s = WriteTextFile(root / "poses.txt", poses); !s.ok()) return s;
  for (int i = 0; i < options.num_frames; ++i) {
    const StereoFrame frame = world->RenderFrame(i);
    const std::string name = absl::StrFormat("%06d.png", i);
    // PNG encoding is single-threaded: encode the two images side by side.
    const std::array<std::string, 2> paths = {(root / "image_0" / name).string(),
                                              (root / "image_1" / name).string()};
    const std::array<const cv::Mat*, 2> images = {&frame.left, &frame.right};
    std::array<std::string, 2> errors;
    cv::parallel_for_(cv::Range(0, 2), [&](const cv::Range& range) {
      for (int k = range.start; k < range.end; ++k) {
        try {
          if (!cv::imwrite(paths[k], *images[k])) errors[k] = "cannot write " + paths[k];
        } catch (const cv::Exception& e) {
          errors[k] = "cannot write " + paths[k] + ": " + e.what();
        }
      }
    });
    for (const std::string& error : errors) {
      if (!error.empty()) return absl::InternalError(error);
    }
  }
  return absl::OkStatus();
}

}  // namespace vo
