// What a render kernel needs to know, as one POD computed once on the host (so that both
// backends start from the very same floats), and the pinhole camera's primary rays.
#pragma once

#include <cstdint>

#include "boundtree/math.h"
#include "core/triangle.h"

namespace boundtree {

struct RenderPlan {
  uint32_t width, height;
  // Primary ray of pixel (x, y): eye + t * (forward + u * right + v * up), u, v in [-1, 1].
  // right and up are pre-scaled by tan(fov / 2) (and the aspect ratio), so no trigonometry
  // runs in kernels.
  Vec3 eye, forward, right, up;
  Vec3 lo;           // scene bounds: colouring by height
  Vec3 up_axis;      // unit vector along which height is measured
  float height_inv;  // 1 / extent along up_axis
  float eps;         // shadow/AO ray offset along the normal (world units)
  float ao_length;   // AO ray length (world units)
  uint32_t ao_samples;
  float ambient;
  Vec3 background;
  int color_mode;    // ColorMode as int
  bool headlight;    // lights == 0: a light at the eye, no shadow rays
};

BT_INLINE Ray primary_ray(const RenderPlan& p, uint64_t i) {
  uint32_t x = uint32_t(i % p.width), y = uint32_t(i / p.width);
  float u = (float(x) + 0.5f) * 2.0f / float(p.width) - 1.0f;
  float v = 1.0f - (float(y) + 0.5f) * 2.0f / float(p.height);
  Ray r;
  r.org = p.eye;
  r.dir = p.forward + p.right * u + p.up * v;
  r.tmin = 0.0f;
  r.tmax = INFINITY;
  return r;
}

}  // namespace boundtree
