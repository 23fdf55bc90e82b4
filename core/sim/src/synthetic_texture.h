#ifndef VO_SIM_SRC_SYNTHETIC_TEXTURE_H_
#define VO_SIM_SRC_SYNTHETIC_TEXTURE_H_

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <vector>

#include "synthetic_math.h"

namespace vo::synthetic_internal {

// Textures. Four tileable procedural textures (asphalt, brick facade with
// windows, panel facade with ribbon windows, painted objects) are baked once
// per process into 1024^2 tiles at 1 cm per texel (a 10.24 m period) with a
// full mip pyramid. The renderer samples them with trilinear, anisotropic
// filtering sized by each pixel's footprint on the surface, which is what
// keeps the images free of aliasing with one ray per pixel: subpixel stereo
// and KLT need band-limited images. Periods never show along an epipolar
// line: every box starts at its own random texture offset and the road mixes
// two layers at incommensurate scales and orientations.

inline constexpr int kTileLog2 = 10;
inline constexpr int kTileSize = 1 << kTileLog2;
inline constexpr float kTexelM = 0.01f;
inline constexpr double kTilePeriodM = kTileSize * static_cast<double>(kTexelM);
inline constexpr int kMaxAnisotropy = 4;

class TextureTile {
 public:
  // Bakes texel(x, y) (texel coordinates of the 1024^2 tile) and its mip
  // pyramid. Defined (and instantiated) in synthetic_texture.cc only.
  template <typename TexelFn>
  explicit TextureTile(TexelFn texel);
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
  TextureBank();
  std::array<TextureTile, kNumTiles> tiles;
};

// Baked on first use (~0.7 s of CPU, split over the cores) and shared by
// every world in the process: the textures do not depend on the seed (the
// layout and the texture offsets do).
const TextureBank& Textures();

}  // namespace vo::synthetic_internal

#endif  // VO_SIM_SRC_SYNTHETIC_TEXTURE_H_
