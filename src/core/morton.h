// 63-bit Morton codes (21 bits per axis) of points quantised in a box.
//
// Why 63 bits: with 30-bit codes (10 per axis) a scene of millions of triangles puts
// thousands of centroids into the same cell, the LBVH bootstrap cannot separate them and the
// top levels degenerate into "split in the middle" chains. 21 bits per axis (2M cells per
// axis) keeps distinct centroids distinct for any scene that fits in memory, and a uint64
// key still sorts with one radix sort.
#pragma once

#include <cstdint>

#include "boundtree/math.h"

namespace boundtree {

constexpr int kMortonBitsPerAxis = 21;
constexpr int kMortonBits = 3 * kMortonBitsPerAxis;  // 63

// Spreads the low 21 bits of v so that bit i moves to bit 3i.
BT_INLINE uint64_t morton_spread21(uint64_t v) {
  v &= 0x1fffffull;
  v = (v | (v << 32)) & 0x1f00000000ffffull;
  v = (v | (v << 16)) & 0x1f0000ff0000ffull;
  v = (v | (v << 8)) & 0x100f00f00f00f00full;
  v = (v | (v << 4)) & 0x10c30c30c30c30c3ull;
  v = (v | (v << 2)) & 0x1249249249249249ull;
  return v;
}

// Quantises p inside box (lo, scale = cells / extent per axis; 0 for a flat axis).
BT_INLINE uint32_t morton_quantize(float p, float lo, float scale) {
  float q = (p - lo) * scale;
  const float top = float((1u << kMortonBitsPerAxis) - 1);
  if (!(q > 0.f)) return 0u;  // also NaN-safe
  if (q >= top) return (1u << kMortonBitsPerAxis) - 1;
  return uint32_t(q);
}

struct MortonFrame {
  Vec3 lo, scale;
  BT_INLINE static MortonFrame make(const Aabb& box) {
    MortonFrame f;
    f.lo = box.lo;
    const float cells = float(1u << kMortonBitsPerAxis);
    Vec3 e = box.extent();
    f.scale = {e.x > 0.f ? cells / e.x : 0.f, e.y > 0.f ? cells / e.y : 0.f, e.z > 0.f ? cells / e.z : 0.f};
    return f;
  }
  BT_INLINE uint64_t code(Vec3 p) const {
    uint64_t x = morton_quantize(p.x, lo.x, scale.x);
    uint64_t y = morton_quantize(p.y, lo.y, scale.y);
    uint64_t z = morton_quantize(p.z, lo.z, scale.z);
    return (morton_spread21(x) << 2) | (morton_spread21(y) << 1) | morton_spread21(z);
  }
};

// Number of leading zero bits of a 64-bit value (64 for 0), on host and device.
BT_INLINE int morton_clz64(uint64_t v) {
#if defined(__CUDA_ARCH__)
  return __clzll((long long)v);
#else
  return v ? __builtin_clzll(v) : 64;
#endif
}

}  // namespace boundtree
