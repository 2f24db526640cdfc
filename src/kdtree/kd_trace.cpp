// Ray casting through a kd-tree on the backend (one thread per ray, kd_intersect).
#include <chrono>

#include "api/backend_api.h"
#include "kdtree/kd_on_backend.h"
#include "kdtree/kd_traverse.h"
#include "trace/ray_arrays.h"

namespace boundtree {
namespace BT_BACKEND {

Hits trace_kdtree(const KdTree& tree, const MeshView& mesh, const RayBatch& rays) {
  auto t0 = std::chrono::steady_clock::now();
  Context c;
  RayArrays io(c, rays);
  SceneArrays scene(c, mesh.vertices, mesh.num_vertices, mesh.indices, mesh.num_triangles);
  KdTreeOnBackend dtree(c, tree);
  TriangleArrays tris{scene.vertices(), scene.indices(), mesh.num_triangles};
  KdTreeView view = dtree.view();
  const float* org = io.origins;
  const float* dir = io.directions;
  float* out_t = io.t.data();
  int32_t* out_prim = io.prim.data();
  float tmin = rays.tmin, tmax = rays.tmax;
  bool any_hit = rays.any_hit;
  auto t1 = std::chrono::steady_clock::now();
  parallel_for(c, "kd_trace", io.n, [=] BT_HD(uint64_t i) {
    Ray r = load_ray(org, dir, i, tmin, tmax);
    float t;
    int32_t prim;
    kd_intersect(view, tris, r, any_hit, t, prim);
    out_t[i] = t;
    out_prim[i] = prim;
  });
  c.synchronize();
  auto t2 = std::chrono::steady_clock::now();
  Hits h = io.download(c);
  double trace_ms = std::chrono::duration<double, std::milli>(t2 - t1).count();
  h.stats.backend = backend_label();
  h.stats.set("rays", double(rays.count));
  h.stats.set("ms", std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
  h.stats.set("trace_ms", trace_ms);
  h.stats.set("mrays_per_s", trace_ms > 0 ? double(rays.count) / (trace_ms * 1e3) : 0.0);
  return h;
}

}  // namespace BT_BACKEND
}  // namespace boundtree
