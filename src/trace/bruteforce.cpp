// The oracle: every ray against every triangle, watertight test, deterministic ties.
#include <chrono>

#include "api/backend_api.h"
#include "trace/ray_arrays.h"

namespace boundtree {
namespace BT_BACKEND {

Hits trace_bruteforce(const MeshView& mesh, const RayBatch& rays) {
  auto t0 = std::chrono::steady_clock::now();
  Context c;
  RayArrays io(c, rays);
  SceneArrays scene(c, mesh.vertices, mesh.num_vertices, mesh.indices, mesh.num_triangles);
  TriangleArrays tris{scene.vertices(), scene.indices(), mesh.num_triangles};
  const float* org = io.origins;
  const float* dir = io.directions;
  float* out_t = io.t.data();
  int32_t* out_prim = io.prim.data();
  float tmin = rays.tmin, tmax = rays.tmax;
  bool any_hit = rays.any_hit;
  parallel_for(c, "bruteforce", io.n, [=] BT_HD(uint64_t i) {
    Ray r = load_ray(org, dir, i, tmin, tmax);
    float t;
    int32_t prim;
    intersect_all_triangles(tris, r, any_hit, t, prim);
    out_t[i] = t;
    out_prim[i] = prim;
  });
  c.synchronize();
  Hits h = io.download(c);
  h.stats.backend = backend_label();
  h.stats.set("rays", double(rays.count));
  h.stats.set("ms", std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
  return h;
}

bool device_present() {
#if defined(BOUNDTREE_CUDA_BACKEND)
  int n = 0;
  if (cudaGetDeviceCount(&n) != cudaSuccess) { cudaGetLastError(); return false; }
  return n > 0;
#else
  return true;
#endif
}

}  // namespace BT_BACKEND
}  // namespace boundtree
