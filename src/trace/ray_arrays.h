// Rays and hits on the backend: host arrays are uploaded and the hits downloaded; device
// arrays (RayBatch::on_device) are used in place.
#pragma once

#include <chrono>

#include "boundtree/trace.h"
#include "core/triangle.h"
#include "exec/exec.h"

namespace boundtree {
namespace BT_BACKEND {

struct RayArrays {
  UnpooledArray<float> org, dir, t;
  UnpooledArray<int32_t> prim;
  uint64_t n = 0;
  const float* origins = nullptr;
  const float* directions = nullptr;
  float* out_t = nullptr;
  int32_t* out_prim = nullptr;
  bool on_device = false;
  RayArrays(Context& c, const RayBatch& rays) : n(rays.count), on_device(rays.on_device) {
    if (on_device) {
#if defined(BOUNDTREE_CUDA_BACKEND)
      if (n && (!rays.out_t || !rays.out_prim)) throw Error("device rays need device arrays for the hits");
      check_backend_pointer(rays.origins, "the ray origins");
      check_backend_pointer(rays.directions, "the ray directions");
      check_backend_pointer(rays.out_t, "the hit distances");
      check_backend_pointer(rays.out_prim, "the hit triangles");
      origins = rays.origins;
      directions = rays.directions;
      out_t = rays.out_t;
      out_prim = rays.out_prim;
      return;
#else
      throw Error("the rays are in GPU memory, which the CPU backend cannot read (use device='cuda')");
#endif
    }
#if defined(BOUNDTREE_CUDA_BACKEND)
    org = UnpooledArray<float>(c, rays.origins, 3 * n);
    dir = UnpooledArray<float>(c, rays.directions, 3 * n);
#else
    (void)c;
#endif
    t = UnpooledArray<float>(n);
    prim = UnpooledArray<int32_t>(n);
    origins = org.data() ? org.data() : rays.origins;
    directions = dir.data() ? dir.data() : rays.directions;
    out_t = t.data();
    out_prim = prim.data();
  }
  // Host rays: the hits copied back. Device rays: nothing to copy (they are in out_t/out_prim).
  Hits download(Context& c) {
    Hits h;
    if (on_device) return h;
    h.t.resize(n);
    h.prim.resize(n);
    copy_to_host(c, h.t.data(), t.data(), n * sizeof(float));
    copy_to_host(c, h.prim.data(), prim.data(), n * sizeof(int32_t));
    return h;
  }
};

// Throws InvalidMeshError naming the first triangle with a vertex index >= num_vertices
// (src/mesh/validate_on_backend.cpp); `indices` in backend memory.
void check_trace_indices(const uint32_t* indices, uint64_t num_triangles, uint64_t num_vertices);

// The triangles a trace reads from `scene` (mesh as the backend sees it). Their indices are
// checked first, in one pass on the backend: a trace's mesh need not be the one its tree was
// built from, and a mesh read in place may have changed since its validation; an index past
// the vertices would be read out of bounds.
inline TriangleArrays trace_triangles(const SceneArrays& scene, const MeshView& mesh) {
  check_trace_indices(scene.indices(), mesh.num_triangles, mesh.num_vertices);
  return {scene.vertices(), scene.indices(), mesh.num_triangles};
}

BT_INLINE Ray load_ray(const float* o, const float* d, uint64_t i, float tmin, float tmax) {
  Ray r;
  r.org = {o[3 * i], o[3 * i + 1], o[3 * i + 2]};
  r.dir = {d[3 * i], d[3 * i + 1], d[3 * i + 2]};
  r.tmin = tmin;
  r.tmax = tmax;
  return r;
}

// One thread per ray through `isect(tris, ray, any_hit, t, prim)`, a BT_HD functor holding
// what it traverses (a tree's device view, or nothing for the oracle). Shared by the oracle
// and both trees' trace entry points; sets backend, rays, trace_ms and mrays_per_s.
template <class Isect>
Hits trace_rays(Context& c, const char* label, const TriangleArrays& tris, RayArrays& io, const RayBatch& rays,
                Isect isect) {
  const float* org = io.origins;
  const float* dir = io.directions;
  float* out_t = io.out_t;
  int32_t* out_prim = io.out_prim;
  float tmin = rays.tmin, tmax = rays.tmax;
  bool any_hit = rays.any_hit;
  auto t1 = std::chrono::steady_clock::now();
  parallel_for(c, label, io.n, [=] BT_HD(uint64_t i) {
    Ray r = load_ray(org, dir, i, tmin, tmax);
    float t;
    int32_t prim;
    isect(tris, r, any_hit, t, prim);
    out_t[i] = t;
    out_prim[i] = prim;
  });
  c.synchronize();
  double trace_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t1).count();
  Hits h = io.download(c);
  h.stats.backend = backend_label();
  h.stats.set("rays", double(rays.count));
  h.stats.set("trace_ms", trace_ms);
  h.stats.set("mrays_per_s", trace_ms > 0 ? double(rays.count) / (trace_ms * 1e3) : 0.0);
  return h;
}

}  // namespace BT_BACKEND
}  // namespace boundtree
