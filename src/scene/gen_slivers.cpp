// `slivers`: long thin triangles crossing much of the box [0, 100]^3 (widths 0.001 to 0.5,
// lengths mostly 50 to 170); a fifth are parallel to an axis, which stresses kd-tree
// clipping and split planes on the same coordinate. Exactly the requested count.
#include "scene/gen_common.h"

namespace boundtree {
namespace scene_detail {

Mesh make_slivers(uint64_t triangles, uint64_t seed) {
  return make_separate_triangles(triangles, Rng(seed, 3), [](const Rng& rng, uint64_t t, D3* p) {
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
    p[0] = a;
    p[1] = b;
    p[2] = a + d * rng.range(t, 11, 0.2, 0.8) + side * w;
  });
}

}  // namespace scene_detail
}  // namespace boundtree
