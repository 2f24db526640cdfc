// `soup`: independent random triangles of mixed sizes (log-uniform edge lengths from 0.01 to
// 20) in the box [0, 100]^3; 3 own vertices per triangle, exactly the requested count.
#include "scene/gen_common.h"

namespace boundtree {
namespace scene_detail {

Mesh make_soup(uint64_t triangles, uint64_t seed) {
  return make_separate_triangles(triangles, Rng(seed, 2), [](const Rng& rng, uint64_t t, D3* p) {
    D3 c{rng.range(t, 0, 0, 100), rng.range(t, 1, 0, 100), rng.range(t, 2, 0, 100)};
    double size = rng.log_uniform(t, 3, 0.01, 20.0);
    for (int k = 0; k < 3; ++k)
      p[k] = c + unit_vector(rng.u(t, 4 + 2 * k), rng.u(t, 5 + 2 * k)) * (0.5 * size);
  });
}

}  // namespace scene_detail
}  // namespace boundtree
