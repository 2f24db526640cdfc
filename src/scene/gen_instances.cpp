// `instances`: many scattered, randomly rotated and scaled copies of the built-in shapes,
// denser toward the ground like a pile of fallen objects (cf. the paper's "falling
// objects"). Exactly the requested number of triangles (the last copy may be cut short).
#include <algorithm>

#include "scene/gen_common.h"

namespace boundtree {
namespace scene_detail {

Mesh make_instances(uint64_t triangles, uint64_t seed) {
  const auto& shapes = builtin_shapes();
  Rng rng(seed, 1);
  std::vector<Instance> inst;
  uint64_t sum = 0;
  while (sum < triangles) {
    uint32_t s = uint32_t(rng.bits(inst.size(), 0) % shapes.size());
    inst.push_back({s, {}, 0, {}});
    sum += shapes[s].triangles();
  }
  const double n = double(inst.size());
  const double base = std::min(10.0, 30.0 / std::cbrt(n));  // keeps the filled volume similar
#pragma omp parallel for schedule(static)
  for (int64_t ii = 0; ii < int64_t(inst.size()); ++ii) {
    uint64_t i = uint64_t(ii);
    Instance& in = inst[i];
    in.rot = random_rotation(rng.u(i, 1), rng.u(i, 2), rng.u(i, 3));
    in.scale = base * rng.log_uniform(i, 4, 0.5, 2.0);
    double zu = rng.u(i, 7);
    in.pos = {rng.range(i, 5, 0, 100), rng.range(i, 6, 0, 100), 100 * zu * zu};
  }
  Mesh m;
  emit_instances(m, inst, triangles);
  return m;
}

}  // namespace scene_detail
}  // namespace boundtree
