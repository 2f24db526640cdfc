// `soup`: independent random triangles of mixed sizes (log-uniform edge lengths from 0.01 to
// 20) in the box [0, 100]^3; 3 own vertices per triangle, exactly the requested count.
#include "scene/gen_common.h"

namespace boundtree {
namespace scene_detail {

Mesh make_soup(uint64_t triangles, uint64_t seed) {
  Rng rng(seed, 2);
  Mesh m;
  m.vertices.resize(triangles * 9);
  m.indices.resize(triangles * 3);
  float* V = m.vertices.data();
  uint32_t* I = m.indices.data();
#pragma omp parallel for schedule(static)
  for (int64_t tt = 0; tt < int64_t(triangles); ++tt) {
    uint64_t t = uint64_t(tt);
    D3 c{rng.range(t, 0, 0, 100), rng.range(t, 1, 0, 100), rng.range(t, 2, 0, 100)};
    double size = rng.log_uniform(t, 3, 0.01, 20.0);
    for (int k = 0; k < 3; ++k) {
      D3 p = c + unit_vector(rng.u(t, 4 + 2 * k), rng.u(t, 5 + 2 * k)) * (0.5 * size);
      V[9 * t + 3 * k + 0] = float(p.x);
      V[9 * t + 3 * k + 1] = float(p.y);
      V[9 * t + 3 * k + 2] = float(p.z);
      I[3 * t + k] = uint32_t(3 * t + uint64_t(k));
    }
  }
  return m;
}

}  // namespace scene_detail
}  // namespace boundtree
