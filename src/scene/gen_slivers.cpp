// `slivers`: long thin triangles crossing much of the box [0, 100]^3 (widths 0.001 to 0.5,
// lengths mostly 50 to 170); a fifth are parallel to an axis, which stresses kd-tree
// clipping and split planes on the same coordinate. Exactly the requested count.
#include "scene/gen_common.h"

namespace boundtree {
namespace scene_detail {

Mesh make_slivers(uint64_t triangles, uint64_t seed) {
  Rng rng(seed, 3);
  Mesh m;
  m.vertices.resize(triangles * 9);
  m.indices.resize(triangles * 3);
  float* V = m.vertices.data();
  uint32_t* I = m.indices.data();
#pragma omp parallel for schedule(static)
  for (int64_t tt = 0; tt < int64_t(triangles); ++tt) {
    uint64_t t = uint64_t(tt);
    D3 a{rng.range(t, 0, 0, 100), rng.range(t, 1, 0, 100), rng.range(t, 2, 0, 100)};
    D3 b;
    uint64_t kind = rng.bits(t, 3) % 5;
    if (kind == 0) {
      // Along one axis, from near one side of the box to near the other.
      int axis = int(rng.bits(t, 4) % 3);
      b = a;
      double lo = rng.range(t, 5, 0, 10), hi = rng.range(t, 6, 90, 100);
      (axis == 0 ? a.x : axis == 1 ? a.y : a.z) = lo;
      (axis == 0 ? b.x : axis == 1 ? b.y : b.z) = hi;
    } else {
      // Through (near) the middle: the mirror image of a, jittered.
      b = D3{100 - a.x, 100 - a.y, 100 - a.z} +
          D3{rng.range(t, 5, -10, 10), rng.range(t, 6, -10, 10), rng.range(t, 7, -10, 10)};
    }
    D3 d = b - a;
    D3 side = normalized(cross(d, unit_vector(rng.u(t, 8), rng.u(t, 9))));
    double w = rng.log_uniform(t, 10, 0.001, 0.5);
    D3 c = a + d * rng.range(t, 11, 0.2, 0.8) + side * w;
    const D3 p[3] = {a, b, c};
    for (int k = 0; k < 3; ++k) {
      V[9 * t + 3 * k + 0] = float(p[k].x);
      V[9 * t + 3 * k + 1] = float(p[k].y);
      V[9 * t + 3 * k + 2] = float(p[k].z);
      I[3 * t + k] = uint32_t(3 * t + uint64_t(k));
    }
  }
  return m;
}

}  // namespace scene_detail
}  // namespace boundtree
