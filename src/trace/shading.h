// Shading helpers of the renderer: geometric normals, albedo, the AO sampler, encoding.
// Only IEEE-exact operations (+ - * / sqrt, integer hashes): CPU and CUDA images agree bit
// for bit.
#pragma once

#include <cstdint>

#include "core/triangle.h"
#include "trace/camera.h"

namespace boundtree {

// Unit geometric normal of `prim`, flipped to face against `dir` (two-sided shading).
BT_INLINE Vec3 facing_normal(const TriangleArrays& tris, int32_t prim, Vec3 dir) {
  Vec3 a, b, c;
  tris.get(uint64_t(prim), a, b, c);
  Vec3 n = normalize(cross(b - a, c - a));
  if (dot(n, dir) > 0.f) n = n * -1.0f;
  return n;
}

// A 32-bit integer hash (lowbias32 by C. Wellons): the renderer's deterministic RNG.
BT_INLINE uint32_t render_hash(uint32_t x) {
  x ^= x >> 16;
  x *= 0x7feb352du;
  x ^= x >> 15;
  x *= 0x846ca68bu;
  x ^= x >> 16;
  return x;
}
BT_INLINE float hash_unit(uint32_t h) { return float(h >> 8) * (1.0f / 16777216.0f); }  // [0, 1)

// A direction in the hemisphere around n, roughly cosine distributed: n plus a point of the
// unit ball (rejection sampling from the cube, no trigonometry), normalised.
BT_INLINE Vec3 ao_direction(Vec3 n, uint64_t pixel, uint32_t sample) {
  uint32_t h = render_hash(uint32_t(pixel) ^ render_hash(uint32_t(pixel >> 32) + 0x9e3779b9u * (sample + 1u)));
  for (int attempt = 0; attempt < 16; ++attempt) {
    uint32_t h1 = render_hash(h + 1u), h2 = render_hash(h + 2u), h3 = render_hash(h + 3u);
    h = render_hash(h3 ^ 0x68bc21ebu);
    Vec3 b{hash_unit(h1) * 2.0f - 1.0f, hash_unit(h2) * 2.0f - 1.0f, hash_unit(h3) * 2.0f - 1.0f};
    if (dot(b, b) > 1.0f) continue;
    Vec3 d = n + b;
    float l2 = dot(d, d);
    if (l2 < 1e-6f) continue;
    return d * (1.0f / sqrtf(l2));
  }
  return n;
}

// Linear RGB albedo at hit point `p` of triangle `prim`.
BT_INLINE Vec3 albedo_at(const RenderPlan& plan, int32_t prim, Vec3 p) {
  if (plan.color_mode == 1) return {0.75f, 0.75f, 0.75f};
  if (plan.color_mode == 2) {
    uint32_t h = render_hash(uint32_t(prim) * 0x9e3779b9u + 0x1234567u);
    return {0.35f + 0.6f * hash_unit(render_hash(h + 1u)), 0.35f + 0.6f * hash_unit(render_hash(h + 2u)),
            0.35f + 0.6f * hash_unit(render_hash(h + 3u))};
  }
  // Height gradient: blue-grey lowlands, green, ochre, near-white tops.
  float s = dot(p - plan.lo, plan.up_axis) * plan.height_inv;
  s = fminf(fmaxf(s, 0.0f), 1.0f);
  const Vec3 k0{0.30f, 0.42f, 0.55f}, k1{0.36f, 0.60f, 0.32f}, k2{0.78f, 0.62f, 0.36f}, k3{0.92f, 0.90f, 0.86f};
  if (s < 0.3333333f) return k0 + (k1 - k0) * (s * 3.0f);
  if (s < 0.6666667f) return k1 + (k2 - k1) * ((s - 0.3333333f) * 3.0f);
  return k2 + (k3 - k2) * ((s - 0.6666667f) * 3.0f);
}

// Linear [0, 1] -> 8-bit, gamma 2 (sqrt is exact on both backends, powf is not).
BT_INLINE uint8_t encode_channel(float c) {
  c = fminf(fmaxf(c, 0.0f), 1.0f);
  return uint8_t(sqrtf(c) * 255.0f + 0.5f);
}

}  // namespace boundtree
