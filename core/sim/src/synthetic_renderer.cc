// The ray tracer: per-camera box views binned into screen tiles, shading of
// road, facades, objects and fence with filtered textures, and edge
// anti-aliasing; plus the SyntheticScene members built on it.

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <mutex>
#include <opencv2/core.hpp>
#include <optional>
#include <utility>
#include <vector>

#include "synthetic_math.h"
#include "synthetic_scene_impl.h"

namespace vo::synthetic_internal {
namespace {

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

}  // namespace vo::synthetic_internal
