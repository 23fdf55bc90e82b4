// The synthetic drive: speed and heading profiles, the camera poses they
// integrate to, the road centre-line, and the traffic on it.

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <vector>

#include "synthetic_math.h"
#include "synthetic_scene_internal.h"

namespace vo::synthetic_internal {
namespace {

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

}  // namespace vo::synthetic_internal
