// The oracle: every ray against every triangle, watertight test, deterministic ties.
#include <chrono>

#include "api/backend_api.h"
#include "trace/ray_arrays.h"

namespace boundtree {
namespace BT_BACKEND {

// Named (not in an anonymous namespace): it is a template argument of a kernel launch.
struct BruteForceIsect {
  BT_INLINE void operator()(const TriangleArrays& tris, const Ray& r, bool any_hit, float& t, int32_t& prim) const {
    intersect_all_triangles(tris, r, any_hit, t, prim);
  }
};

Hits trace_bruteforce(const MeshView& mesh, const RayBatch& rays) {
  auto t0 = std::chrono::steady_clock::now();
  Context c;
  RayArrays io(c, rays);
  SceneArrays scene(c, mesh);
  const TriangleArrays tris = trace_triangles(scene, mesh);
  Hits h = trace_rays(c, "bruteforce", tris, io, rays, BruteForceIsect{});
  h.stats.set("ms", std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
  return h;
}

}  // namespace BT_BACKEND
}  // namespace boundtree
