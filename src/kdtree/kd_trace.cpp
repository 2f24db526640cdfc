// Ray casting through a kd-tree on the backend (one thread per ray, kd_intersect).
#include <chrono>

#include "api/backend_api.h"
#include "kdtree/kd_on_backend.h"
#include "kdtree/kd_traverse.h"
#include "trace/ray_arrays.h"

namespace boundtree {
namespace BT_BACKEND {

// Named (not in an anonymous namespace): it is a template argument of a kernel launch.
struct KdTraceIsect {
  KdTreeView view;
  BT_INLINE void operator()(const TriangleArrays& tris, const Ray& r, bool any_hit, float& t, int32_t& prim) const {
    kd_intersect(view, tris, r, any_hit, t, prim);
  }
};

Hits trace_kdtree(const KdTree& tree, const MeshView& mesh, const RayBatch& rays) {
  auto t0 = std::chrono::steady_clock::now();
  Context c;
  RayArrays io(c, rays);
  SceneArrays scene(c, mesh.vertices, mesh.num_vertices, mesh.indices, mesh.num_triangles);
  KdTreeOnBackend dtree(c, tree);
  TriangleArrays tris{scene.vertices(), scene.indices(), mesh.num_triangles};
  Hits h = trace_rays(c, "kd_trace", tris, io, rays, KdTraceIsect{dtree.view()});
  h.stats.set("ms", std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
  return h;
}

}  // namespace BT_BACKEND
}  // namespace boundtree
