// Where the static world's boxes stand: facades, shop fronts, parked cars,
// poles, crates and the periodic fence, segment by segment along the path.

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <limits>
#include <unordered_map>
#include <utility>
#include <vector>

#include "synthetic_math.h"
#include "synthetic_scene_impl.h"

namespace vo::synthetic_internal {
namespace {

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

}  // namespace vo::synthetic_internal
