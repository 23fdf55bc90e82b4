#ifndef VO_SIM_SRC_SYNTHETIC_MATH_H_
#define VO_SIM_SRC_SYNTHETIC_MATH_H_

// Hashing, random streams, four-lane float vectors and small float helpers
// shared by the synthetic world's path, texture, layout, renderer and sensor
// files.

#include <cstdint>
#include <cstring>

namespace vo::synthetic_internal {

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

}  // namespace vo::synthetic_internal

#endif  // VO_SIM_SRC_SYNTHETIC_MATH_H_
