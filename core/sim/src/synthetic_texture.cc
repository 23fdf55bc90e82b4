// The procedural texture generators and the baking of their tiles.

#include "synthetic_texture.h"

#include <algorithm>
#include <cmath>
#include <opencv2/core.hpp>

namespace vo::synthetic_internal {
namespace {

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

}  // namespace

template <typename TexelFn>
TextureTile::TextureTile(TexelFn texel) {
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

TextureBank::TextureBank()
    : tiles{TextureTile(AsphaltTexel), TextureTile(BrickTexel), TextureTile(PanelTexel),
            TextureTile(ObjectTexel)} {}

const TextureBank& Textures() {
  static const TextureBank bank;
  return bank;
}

}  // namespace vo::synthetic_internal
