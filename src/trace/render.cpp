// The renderer (paper Figs. 1, 7, 9): primary rays, shadow rays to point lights, optional
// ambient occlusion, Lambertian shading; one kernel per pass, so the passes time separately.
//   pass 1  primary rays   -> closest hit (t, prim) per pixel
//   pass 2  shadow rays    -> one any-hit kernel per light, adding n.l of visible lights
//           (+ AO rays)    -> unoccluded fraction per pixel
//   pass 3  shading        -> RGB8, the only array that comes back to the host
// The same kernels run over any intersector: brute force (the oracle), kd-tree or BVH.
// The host side (checks, camera, lights, dispatch) is trace/render_api_host.cpp.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <string>

#include <thrust/count.h>
#include <thrust/functional.h>
#include <thrust/reduce.h>

#include "api/backend_api.h"
#include "bvh/bvh_on_backend.h"
#include "bvh/bvh_traverse.h"
#include "kdtree/kd_on_backend.h"
#include "kdtree/kd_traverse.h"
#include "trace/resident_tree.h"
#include "trace/ray_arrays.h"
#include "trace/render_job.h"
#include "trace/shading.h"

namespace boundtree {

namespace BT_BACKEND {

namespace {

struct RenderBruteIsect {
  TriangleArrays tris;
  BT_INLINE bool operator()(const Ray& r, bool any_hit, float& t, int32_t& prim) const {
    return intersect_all_triangles(tris, r, any_hit, t, prim);
  }
};

struct RenderKdIsect {
  KdTreeView tree;
  TriangleArrays tris;
  BT_INLINE bool operator()(const Ray& r, bool any_hit, float& t, int32_t& prim) const {
    t = INFINITY;
    prim = -1;
    bool hit = kd_intersect(tree, tris, r, any_hit, t, prim);
    if (!hit) { t = INFINITY; prim = -1; }
    return hit;
  }
};

template <int StackSize>  // chosen by with_bvh_stack_size from the tree's depth
struct RenderBvhIsect {
  BvhView tree;
  TriangleArrays tris;
  BT_INLINE bool operator()(const Ray& r, bool any_hit, float& t, int32_t& prim) const {
    t = INFINITY;
    prim = -1;
    bool hit = bvh_intersect<StackSize>(tree, tris, r, any_hit, t, prim);
    if (!hit) { t = INFINITY; prim = -1; }
    return hit;
  }
};

double render_ms_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

// Renders `job` with intersector `isect` over `tris` (both already on the backend).
template <class Isect>
Image render_passes(Context& c, const Isect& isect, const TriangleArrays& tris, const RenderJob& job, Stats& stats) {
  const RenderPlan plan = job.plan;
  const uint64_t npix = uint64_t(plan.width) * plan.height;

  UnpooledArray<float> hit_t(npix), diffuse(npix), ao(npix);
  UnpooledArray<int32_t> hit_prim(npix);
  UnpooledArray<uint32_t> nshadow(npix);
  UnpooledArray<uint8_t> rgb(3 * npix);
  float* t_buf = hit_t.data();
  int32_t* prim_buf = hit_prim.data();
  float* diff_buf = diffuse.data();
  float* ao_buf = ao.data();
  uint32_t* ns_buf = nshadow.data();
  uint8_t* rgb_buf = rgb.data();

  // Pass 1: primary rays.
  c.synchronize();
  auto t0 = std::chrono::steady_clock::now();
  parallel_for(c, "render/primary", npix, [=] BT_HD(uint64_t i) {
    Ray r = primary_ray(plan, i);
    float t;
    int32_t prim;
    isect(r, false, t, prim);
    t_buf[i] = t;
    prim_buf[i] = prim;
    diff_buf[i] = 0.0f;
    ao_buf[i] = 1.0f;
    ns_buf[i] = 0u;
  });
  c.synchronize();
  double primary_ms = render_ms_since(t0);

  // Pass 2: one any-hit kernel per light, in light order (a fixed order of float sums).
  t0 = std::chrono::steady_clock::now();
  for (const PointLight& light : job.lights) {
    const Vec3 lp = light.position;
    const float intensity = light.intensity;
    parallel_for(c, "render/shadow", npix, [=] BT_HD(uint64_t i) {
      int32_t prim = prim_buf[i];
      if (prim < 0) return;
      Ray pr = primary_ray(plan, i);
      Vec3 p = pr.org + pr.dir * t_buf[i];
      Vec3 n = facing_normal(tris, prim, pr.dir);
      Vec3 to_light = lp - p;
      float ndl = dot(n, to_light);
      if (!(ndl > 0.0f)) return;  // light behind the surface: no ray needed
      Ray s;
      s.org = p + n * plan.eps;
      s.dir = lp - s.org;
      s.tmin = 0.0f;
      s.tmax = 0.9999f;  // stop just short of the light
      ns_buf[i] += 1u;
      float t;
      int32_t q;
      if (isect(s, true, t, q)) return;
      diff_buf[i] += intensity * ndl / length(to_light);
    });
  }
  c.synchronize();
  double shadow_ms = render_ms_since(t0);

  double ao_ms = 0.0;
  if (plan.ao_samples > 0) {
    t0 = std::chrono::steady_clock::now();
    parallel_for(c, "render/ao", npix, [=] BT_HD(uint64_t i) {
      int32_t prim = prim_buf[i];
      if (prim < 0) return;
      Ray pr = primary_ray(plan, i);
      Vec3 p = pr.org + pr.dir * t_buf[i];
      Vec3 n = facing_normal(tris, prim, pr.dir);
      uint32_t open = 0;
      for (uint32_t k = 0; k < plan.ao_samples; ++k) {
        Ray s;
        s.org = p + n * plan.eps;
        s.dir = ao_direction(n, i, k) * plan.ao_length;
        s.tmin = 0.0f;
        s.tmax = 1.0f;
        float t;
        int32_t q;
        if (!isect(s, true, t, q)) ++open;
      }
      ao_buf[i] = float(open) / float(plan.ao_samples);
    });
    c.synchronize();
    ao_ms = render_ms_since(t0);
  }

  // Pass 3: shading.
  t0 = std::chrono::steady_clock::now();
  parallel_for(c, "render/shade", npix, [=] BT_HD(uint64_t i) {
    int32_t prim = prim_buf[i];
    Vec3 col = plan.background;
    if (prim >= 0) {
      Ray pr = primary_ray(plan, i);
      Vec3 p = pr.org + pr.dir * t_buf[i];
      Vec3 n = facing_normal(tris, prim, pr.dir);
      float light = plan.ambient * ao_buf[i] + diff_buf[i];
      if (plan.headlight) light += (1.0f - plan.ambient) * fmaxf(0.0f, -dot(n, normalize(pr.dir)));
      col = albedo_at(plan, prim, p) * light;
    }
    rgb_buf[3 * i + 0] = encode_channel(col.x);
    rgb_buf[3 * i + 1] = encode_channel(col.y);
    rgb_buf[3 * i + 2] = encode_channel(col.z);
  });
  c.synchronize();
  double shade_ms = render_ms_since(t0);

  // Exact integer sums: deterministic on any backend. On the CPU the arrays are host memory
  // (a plain loop; thrust::omp would draw scratch from the pool inside a parallel region).
  uint64_t shadow_rays = 0, hits = 0;
#if defined(BOUNDTREE_CUDA_BACKEND)
  if (!job.lights.empty())
    shadow_rays = thrust::reduce(policy(c), ns_buf, ns_buf + npix, uint64_t(0), thrust::plus<uint64_t>());
  if (plan.ao_samples > 0)
    hits = uint64_t(thrust::count_if(policy(c), prim_buf, prim_buf + npix, [] BT_HD(int32_t p) { return p >= 0; }));
#else
  for (uint64_t i = 0; i < npix; ++i) {
    shadow_rays += ns_buf[i];
    hits += prim_buf[i] >= 0 ? 1u : 0u;
  }
#endif

  Image img;
  img.width = plan.width;
  img.height = plan.height;
  img.rgb.resize(3 * npix);
  copy_to_host(c, img.rgb.data(), rgb_buf, 3 * npix);

  stats.set("primary_rays", double(npix));
  stats.set("shadow_rays", double(shadow_rays));
  stats.set("ao_rays", double(hits * plan.ao_samples));
  stats.set("primary_ms", primary_ms);
  stats.set("shadow_ms", shadow_ms);
  stats.set("ao_ms", ao_ms);
  stats.set("shade_ms", shade_ms);
  stats.set("primary_mrays_per_s", primary_ms > 0 ? double(npix) / (primary_ms * 1e3) : 0.0);
  stats.set("shadow_mrays_per_s", shadow_ms > 0 ? double(shadow_rays) / (shadow_ms * 1e3) : 0.0);
  img.stats = stats;
  return img;
}

// The pool and context of one render (the reductions above draw device scratch from it) and
// the scene uploaded to the backend.
struct RenderScene {
  MemoryPool pool;
  Context c;
  SceneArrays scene;
  TriangleArrays tris;
  explicit RenderScene(const MeshView& mesh)
      : pool(reserve_backend_memory(16ull << 20)),
        c{&pool},
        scene(c, mesh),
        tris(trace_triangles(scene, mesh)) {}
};

// Renders with `isect` once scene and tree are on the backend (t0: when the upload began).
template <class Isect>
Image render_uploaded(RenderScene& rs, const Isect& isect, const RenderJob& job,
                      std::chrono::steady_clock::time_point t0) {
  double upload_ms = render_ms_since(t0);
  Stats s;
  Image img = render_passes(rs.c, isect, rs.tris, job, s);
  img.stats.backend = backend_label();
  img.stats.set("width", double(job.plan.width));
  img.stats.set("height", double(job.plan.height));
  img.stats.set("lights", double(job.lights.size()));
  img.stats.set("upload_ms", upload_ms);
  img.stats.set("render_ms", render_ms_since(t0));
  return img;
}

}  // namespace

Image render_bruteforce_job(const MeshView& mesh, const RenderJob& job) {
  auto t0 = std::chrono::steady_clock::now();
  RenderScene rs(mesh);
  return render_uploaded(rs, RenderBruteIsect{rs.tris}, job, t0);
}

Image render_kdtree_job(const KdTree& tree, const MeshView& mesh, const RenderJob& job) {
  auto t0 = std::chrono::steady_clock::now();
  RenderScene rs(mesh);
  uint64_t uploaded = 0;
  auto on = resident_on_backend<KdTreeOnBackend>(rs.c, tree, tree.bytes(), "the kd-tree", uploaded);
  return render_uploaded(rs, RenderKdIsect{on->view(), rs.tris}, job, t0);
}

Image render_bvh_job(const Bvh& tree, const MeshView& mesh, const RenderJob& job) {
  auto t0 = std::chrono::steady_clock::now();
  const uint32_t depth = bvh_require_traceable_depth(tree);
  RenderScene rs(mesh);
  uint64_t uploaded = 0;
  auto on = resident_on_backend<BvhOnBackend>(rs.c, tree, tree.bytes(), "the BVH", uploaded);
  return with_bvh_stack_size(depth, [&](auto stack) {
    return render_uploaded(rs, RenderBvhIsect<decltype(stack)::value>{on->view(), rs.tris}, job, t0);
  });
}

}  // namespace BT_BACKEND
}  // namespace boundtree
