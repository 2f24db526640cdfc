// The renderer (paper Figs. 1, 7, 9): primary rays, shadow rays to point lights, optional
// ambient occlusion, Lambertian shading; one kernel per pass, so the passes time separately.
//   pass 1  primary rays   -> closest hit (t, prim) per pixel
//   pass 2  shadow rays    -> one any-hit kernel per light, adding n.l of visible lights
//           (+ AO rays)    -> unoccluded fraction per pixel
//   pass 3  shading        -> RGB8, the only array that comes back to the host
// The same kernels run over any intersector: brute force (the oracle), kd-tree or BVH.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <string>

#include <thrust/count.h>
#include <thrust/functional.h>
#include <thrust/reduce.h>

#include "boundtree/errors.h"
#include "boundtree/render.h"
#include "trace/camera.h"
#include "trace/ray_arrays.h"
#include "trace/shading.h"

#if __has_include("kdtree/kd_traverse.h") && __has_include("kdtree/kd_on_backend.h")
#define BT_RENDER_HAS_KD 1
#include "kdtree/kd_on_backend.h"
#include "kdtree/kd_traverse.h"
#endif
#if __has_include("bvh/bvh_traverse.h") && __has_include("bvh/bvh_on_backend.h")
#define BT_RENDER_HAS_BVH 1
#include "bvh/bvh_on_backend.h"
#include "bvh/bvh_traverse.h"
#endif

namespace boundtree {

// The host computes the plan; each backend renders it.
struct RenderJob {
  RenderPlan plan;
  std::vector<PointLight> lights;
};

#define BOUNDTREE_RENDER_ENTRY_POINTS                                                \
  Image render_kdtree_job(const KdTree& tree, const MeshView& mesh, const RenderJob& job); \
  Image render_bvh_job(const Bvh& tree, const MeshView& mesh, const RenderJob& job);       \
  Image render_bruteforce_job(const MeshView& mesh, const RenderJob& job);

namespace cpu {
BOUNDTREE_RENDER_ENTRY_POINTS
}
namespace cuda {
BOUNDTREE_RENDER_ENTRY_POINTS
}

// Until the backend entry points of api/backend_api.h carry the renderer, the CUDA unit
// registers its entry points here at load time (the CPU compile owns the table).
namespace render_registry {
struct Table {
  Image (*kd)(const KdTree&, const MeshView&, const RenderJob&) = nullptr;
  Image (*bvh)(const Bvh&, const MeshView&, const RenderJob&) = nullptr;
  Image (*brute)(const MeshView&, const RenderJob&) = nullptr;
};
Table& cuda_table();
}  // namespace render_registry

namespace BT_BACKEND {


struct RenderBruteIsect {
  TriangleArrays tris;
  BT_INLINE bool operator()(const Ray& r, bool any_hit, float& t_out, int32_t& prim_out) const {
    RayShear s = RayShear::make(r.dir);
    float best_t = INFINITY;
    int32_t best = -1;
    for (uint64_t k = 0; k < tris.count; ++k) {
      Vec3 a, b, c;
      tris.get(k, a, b, c);
      if (triangle_is_degenerate(a, b, c)) continue;
      float t;
      if (intersect_triangle(r, s, a, b, c, t) && better_hit(t, int32_t(k), best_t, best)) {
        best_t = t;
        best = int32_t(k);
        if (any_hit) break;
      }
    }
    t_out = best_t;
    prim_out = best;
    return best >= 0;
  }
};

#if defined(BT_RENDER_HAS_KD)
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
#endif

#if defined(BT_RENDER_HAS_BVH)
struct RenderBvhIsect {
  BvhView tree;
  TriangleArrays tris;
  BT_INLINE bool operator()(const Ray& r, bool any_hit, float& t, int32_t& prim) const {
    t = INFINITY;
    prim = -1;
    bool hit = bvh_intersect(tree, tris, r, any_hit, t, prim);
    if (!hit) { t = INFINITY; prim = -1; }
    return hit;
  }
};
#endif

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

// Host memory / device scratch the reductions above draw from.
struct RenderScratch {
  MemoryPool pool;
  Context c;
  RenderScratch() : pool(reserve_backend_memory(16ull << 20)) { c.pool = &pool; }
};

void render_finish_stats(Image& img, const RenderJob& job, std::chrono::steady_clock::time_point t0, double upload_ms) {
  img.stats.backend = backend_label();
  img.stats.set("width", double(job.plan.width));
  img.stats.set("height", double(job.plan.height));
  img.stats.set("lights", double(job.lights.size()));
  img.stats.set("upload_ms", upload_ms);
  img.stats.set("render_ms", render_ms_since(t0));
}

Image render_bruteforce_job(const MeshView& mesh, const RenderJob& job) {
  auto t0 = std::chrono::steady_clock::now();
  RenderScratch rc;
  SceneArrays scene(rc.c, mesh.vertices, mesh.num_vertices, mesh.indices, mesh.num_triangles);
  TriangleArrays tris{scene.vertices(), scene.indices(), mesh.num_triangles};
  double upload_ms = render_ms_since(t0);
  Stats s;
  Image img = render_passes(rc.c, RenderBruteIsect{tris}, tris, job, s);
  render_finish_stats(img, job, t0, upload_ms);
  return img;
}

Image render_kdtree_job(const KdTree& tree, const MeshView& mesh, const RenderJob& job) {
#if defined(BT_RENDER_HAS_KD)
  auto t0 = std::chrono::steady_clock::now();
  RenderScratch rc;
  SceneArrays scene(rc.c, mesh.vertices, mesh.num_vertices, mesh.indices, mesh.num_triangles);
  TriangleArrays tris{scene.vertices(), scene.indices(), mesh.num_triangles};
  KdTreeOnBackend on(rc.c, tree);
  double upload_ms = render_ms_since(t0);
  Stats s;
  Image img = render_passes(rc.c, RenderKdIsect{on.view(), tris}, tris, job, s);
  render_finish_stats(img, job, t0, upload_ms);
  return img;
#else
  (void)tree; (void)mesh; (void)job;
  throw Error("render_kdtree: the kd-tree traversal is not part of this build yet");
#endif
}

Image render_bvh_job(const Bvh& tree, const MeshView& mesh, const RenderJob& job) {
#if defined(BT_RENDER_HAS_BVH)
  auto t0 = std::chrono::steady_clock::now();
  RenderScratch rc;
  SceneArrays scene(rc.c, mesh.vertices, mesh.num_vertices, mesh.indices, mesh.num_triangles);
  TriangleArrays tris{scene.vertices(), scene.indices(), mesh.num_triangles};
  BvhOnBackend on(rc.c, tree);
  double upload_ms = render_ms_since(t0);
  Stats s;
  Image img = render_passes(rc.c, RenderBvhIsect{on.view(), tris}, tris, job, s);
  render_finish_stats(img, job, t0, upload_ms);
  return img;
#else
  (void)tree; (void)mesh; (void)job;
  throw Error("render_bvh: the BVH traversal is not part of this build yet");
#endif
}

}  // namespace BT_BACKEND

#if defined(BOUNDTREE_CUDA_BACKEND)
namespace {
struct RegisterCudaRenderer {
  RegisterCudaRenderer() {
    render_registry::Table& t = render_registry::cuda_table();
    t.kd = &cuda::render_kdtree_job;
    t.bvh = &cuda::render_bvh_job;
    t.brute = &cuda::render_bruteforce_job;
  }
} register_cuda_renderer;
}  // namespace
#else
// ---- Host side (compiled once, with the CPU backend): checks, camera, lights, dispatch. ----

namespace render_registry {
Table& cuda_table() {
  static Table t;
  return t;
}
}  // namespace render_registry

namespace {

constexpr uint32_t kRenderMaxImageSide = 16384;
constexpr double kRenderPi = 3.14159265358979323846;

// The axis a scene stands on: the thinnest one when the scene is clearly flat (terrains,
// piles on a floor), else y.
int render_up_axis(const Aabb& b, int forced) {
  if (forced >= 0 && forced <= 2) return forced;
  Vec3 e = b.extent();
  int thin = (e.x <= e.y && e.x <= e.z) ? 0 : (e.y <= e.z ? 1 : 2);
  float widest = fmaxf(e.x, fmaxf(e.y, e.z));
  return e[thin] < 0.6f * widest ? thin : 1;
}

Vec3 render_axis_vec(int a) { return a == 0 ? Vec3{1, 0, 0} : (a == 1 ? Vec3{0, 1, 0} : Vec3{0, 0, 1}); }

// Horizontal axes (h1, h2) spanning the plane normal to `up`, right-handed with up.
void render_horizontal_axes(int up, Vec3& h1, Vec3& h2) {
  h1 = render_axis_vec((up + 1) % 3);
  h2 = render_axis_vec((up + 2) % 3);
}

float render_scene_diagonal(const Aabb& b) {
  float d = length(b.extent());
  return d > 0.f && std::isfinite(d) ? d : 1.0f;
}

RenderJob render_make_job(const Aabb& bounds_in, const RenderOptions& o) {
  if (o.width == 0 || o.height == 0 || o.width > kRenderMaxImageSide || o.height > kRenderMaxImageSide)
    throw Error("image size must be 1.." + std::to_string(kRenderMaxImageSide) + " on each side, got " +
                std::to_string(o.width) + " x " + std::to_string(o.height));
  if (!(o.camera.fov_deg > 0.f && o.camera.fov_deg < 180.f) && !o.auto_camera)
    throw Error("camera fov_deg must be in (0, 180), got " + std::to_string(o.camera.fov_deg));
  if (o.ambient_occlusion_samples > 1024) throw Error("ambient_occlusion_samples must be at most 1024");
  if (o.lights > 64 || o.light_positions.size() > 64) throw Error("at most 64 lights");
  if (o.up_axis < -1 || o.up_axis > 2) throw Error("up_axis must be -1 (auto), 0, 1 or 2");
  Aabb bounds = bounds_in;
  if (bounds.is_empty()) bounds = {{-1, -1, -1}, {1, 1, 1}};  // empty mesh: background only
  Camera cam = o.auto_camera ? auto_camera(bounds, o.width, o.height, o.up_axis) : o.camera;
  Vec3 fwd = cam.target - cam.eye;
  if (!(length(fwd) > 0.f)) throw Error("camera eye and target must differ");
  fwd = normalize(fwd);
  Vec3 right = cross(fwd, cam.up);
  if (!(length(right) > 1e-6f * length(cam.up)) || !(length(cam.up) > 0.f))
    throw Error("camera up must not be zero or parallel to the view direction");
  right = normalize(right);
  Vec3 up = cross(right, fwd);
  double tan_half = std::tan(double(cam.fov_deg) * kRenderPi / 360.0);
  float aspect = float(o.width) / float(o.height);

  RenderJob job;
  RenderPlan& p = job.plan;
  p.width = o.width;
  p.height = o.height;
  p.eye = cam.eye;
  p.forward = fwd;
  p.right = right * float(tan_half * aspect);
  p.up = up * float(tan_half);
  int ua = render_up_axis(bounds, o.up_axis);
  p.lo = bounds.lo;
  p.up_axis = render_axis_vec(ua);
  float h = bounds.extent()[ua];
  p.height_inv = h > 0.f ? 1.0f / h : 0.0f;
  float diag = render_scene_diagonal(bounds);
  p.eps = o.shadow_offset * diag;
  p.ao_length = o.ao_radius * diag;
  p.ao_samples = o.ambient_occlusion_samples;
  p.ambient = o.ambient;
  p.background = o.background;
  p.color_mode = int(o.color_mode);
  job.lights = o.light_positions.empty() ? auto_lights(bounds, o.lights, o.up_axis) : o.light_positions;
  p.num_lights = uint32_t(job.lights.size());
  p.headlight = job.lights.empty();
  return job;
}

Device render_pick_device(const RenderOptions& o) {
  Device dev = resolve_device(o.device);
  if (dev == Device::CUDA && !render_registry::cuda_table().brute)
    throw BackendError("the CUDA renderer is not linked into this build");
  return dev;
}

Aabb render_checked_bounds(const MeshView& mesh) { return validate_mesh(mesh).bounds; }

void render_check_tree_size(uint64_t tree_tris, const MeshView& mesh) {
  if (mesh.num_triangles != tree_tris)
    throw Error("mesh has " + std::to_string(mesh.num_triangles) + " triangles but the tree was built over " +
                std::to_string(tree_tris));
}

}  // namespace

Camera auto_camera(const Aabb& bounds, uint32_t width, uint32_t height, int up_axis) {
  Aabb b = bounds.is_empty() ? Aabb{{-1, -1, -1}, {1, 1, 1}} : bounds;
  int ua = render_up_axis(b, up_axis);
  Vec3 upv = render_axis_vec(ua), h1, h2;
  render_horizontal_axes(ua, h1, h2);
  Vec3 c = b.center();
  float radius = 0.5f * render_scene_diagonal(b);
  Camera cam;
  cam.fov_deg = 40.0f;
  cam.up = upv;
  // Three-quarter view from above, as in the paper's figures.
  Vec3 dir = normalize(h1 * 0.45f + h2 * 0.85f + upv * 0.6f);
  // Distance at which all eight corners of the box fall inside the view.
  double tan_y = std::tan(double(cam.fov_deg) * kRenderPi / 360.0);
  double tan_x = tan_y * double(width ? width : 1) / double(height ? height : 1);
  Vec3 fwd = dir * -1.0f;
  Vec3 right = normalize(cross(fwd, upv));
  Vec3 up = cross(right, fwd);
  double dist = 0.0;
  for (int k = 0; k < 8; ++k) {
    Vec3 p{(k & 1) ? b.hi.x : b.lo.x, (k & 2) ? b.hi.y : b.lo.y, (k & 4) ? b.hi.z : b.lo.z};
    Vec3 q = p - c;
    double z = dot(q, fwd);
    dist = std::max(dist, std::fabs(dot(q, right)) / tan_x - z);
    dist = std::max(dist, std::fabs(dot(q, up)) / tan_y - z);
  }
  dist = std::max(dist * 1.06, 0.05 * double(radius));
  cam.eye = c + dir * float(dist);
  cam.target = c;
  return cam;
}

std::vector<PointLight> auto_lights(const Aabb& bounds, uint32_t count, int up_axis) {
  std::vector<PointLight> out;
  if (count == 0) return out;
  Aabb b = bounds.is_empty() ? Aabb{{-1, -1, -1}, {1, 1, 1}} : bounds;
  int ua = render_up_axis(b, up_axis);
  Vec3 upv = render_axis_vec(ua), h1, h2;
  render_horizontal_axes(ua, h1, h2);
  Vec3 c = b.center();
  float radius = 0.5f * render_scene_diagonal(b);
  float top = b.hi[ua] - c[ua];
  // The first light high up and to the side (long, readable shadows), the others on a ring.
  for (uint32_t k = 0; k < count; ++k) {
    double a = 0.9 + 2.0 * kRenderPi * double(k) / double(count);
    Vec3 off = h1 * float(std::cos(a) * 1.1 * radius) + h2 * float(std::sin(a) * 1.1 * radius);
    PointLight l;
    l.position = c + off + upv * (top + 0.7f * radius);
    l.intensity = (1.0f - 0.18f) / float(count) * 1.1f;
    out.push_back(l);
  }
  return out;
}

Image render_bruteforce(const MeshView& mesh, const RenderOptions& options) {
  RenderJob job = render_make_job(render_checked_bounds(mesh), options);
  Device dev = render_pick_device(options);
  if (dev == Device::CUDA) return render_registry::cuda_table().brute(mesh, job);
  return cpu::render_bruteforce_job(mesh, job);
}

Image render_kdtree(const KdTree& tree, const MeshView& mesh, const RenderOptions& options) {
  render_check_tree_size(tree.num_triangles, mesh);
  RenderJob job = render_make_job(render_checked_bounds(mesh), options);
  Device dev = render_pick_device(options);
  if (dev == Device::CUDA) return render_registry::cuda_table().kd(tree, mesh, job);
  return cpu::render_kdtree_job(tree, mesh, job);
}

Image render_bvh(const Bvh& tree, const MeshView& mesh, const RenderOptions& options) {
  render_check_tree_size(tree.num_triangles, mesh);
  RenderJob job = render_make_job(render_checked_bounds(mesh), options);
  Device dev = render_pick_device(options);
  if (dev == Device::CUDA) return render_registry::cuda_table().bvh(tree, mesh, job);
  return cpu::render_bvh_job(tree, mesh, job);
}
#endif

}  // namespace boundtree
