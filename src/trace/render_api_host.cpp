// The renderer's host side (compiled once): option checks, the camera basis and light
// placement (computed here once, so every backend starts from the same floats), and dispatch
// to the backend kernels of trace/render.cpp.
#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "api/backend_api.h"
#include "boundtree/errors.h"
#include "boundtree/render.h"
#include "trace/render_job.h"

namespace boundtree {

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

float render_scene_diagonal(const Aabb& b) {
  float d = length(b.extent());
  return d > 0.f && std::isfinite(d) ? d : 1.0f;
}

// What auto-framing and auto lights place things by: the box (a unit cube for an empty
// scene), its up axis, horizontal axes (h1, h2) spanning the plane normal to up
// (right-handed with it), centre and half diagonal.
struct RenderFrame {
  Aabb box;
  int up_axis;
  Vec3 upv, h1, h2, center;
  float radius;
  RenderFrame(const Aabb& bounds, int forced_up) {
    box = bounds.is_empty() ? Aabb{{-1, -1, -1}, {1, 1, 1}} : bounds;
    up_axis = render_up_axis(box, forced_up);
    upv = render_axis_vec(up_axis);
    h1 = render_axis_vec((up_axis + 1) % 3);
    h2 = render_axis_vec((up_axis + 2) % 3);
    center = box.center();
    radius = 0.5f * render_scene_diagonal(box);
  }
};

RenderJob render_make_job(const Aabb& bounds_in, const RenderOptions& o) {
  if (o.width == 0 || o.height == 0 || o.width > kRenderMaxImageSide || o.height > kRenderMaxImageSide)
    throw Error("image size must be 1.." + std::to_string(kRenderMaxImageSide) + " on each side, got " +
                std::to_string(o.width) + " x " + std::to_string(o.height));
  if (!(o.camera.fov_deg > 0.f && o.camera.fov_deg < 180.f) && !o.auto_camera)
    throw Error("camera fov_deg must be in (0, 180), got " + std::to_string(o.camera.fov_deg));
  if (o.ambient_occlusion_samples > 1024) throw Error("ambient_occlusion_samples must be at most 1024");
  if (o.lights > 64 || o.light_positions.size() > 64) throw Error("at most 64 lights");
  if (o.up_axis < -1 || o.up_axis > 2) throw Error("up_axis must be -1 (auto), 0, 1 or 2");
  const RenderFrame frame(bounds_in, o.up_axis);  // an empty mesh: a unit cube's frame, background only
  const Aabb& bounds = frame.box;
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
  p.lo = bounds.lo;
  p.up_axis = frame.upv;
  float h = bounds.extent()[frame.up_axis];
  p.height_inv = h > 0.f ? 1.0f / h : 0.0f;
  float diag = render_scene_diagonal(bounds);
  p.eps = o.shadow_offset * diag;
  p.ao_length = o.ao_radius * diag;
  p.ao_samples = o.ambient_occlusion_samples;
  p.ambient = o.ambient;
  p.background = o.background;
  p.color_mode = int(o.color_mode);
  job.lights = o.light_positions.empty() ? auto_lights(bounds, o.lights, o.up_axis) : o.light_positions;
  p.headlight = job.lights.empty();
  return job;
}

Aabb render_checked_bounds(const MeshView& mesh) { return validate_mesh(mesh).bounds; }

}  // namespace

Camera auto_camera(const Aabb& bounds, uint32_t width, uint32_t height, int up_axis) {
  const RenderFrame f(bounds, up_axis);
  const Aabb& b = f.box;
  const Vec3 upv = f.upv, h1 = f.h1, h2 = f.h2, c = f.center;
  const float radius = f.radius;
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
  const RenderFrame f(bounds, up_axis);
  const Aabb& b = f.box;
  const int ua = f.up_axis;
  const Vec3 upv = f.upv, h1 = f.h1, h2 = f.h2, c = f.center;
  const float radius = f.radius;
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
  Device dev = resolve_device(options.device);
  return BT_DISPATCH(dev, render_bruteforce_job(mesh, job));
}

Image render_kdtree(const KdTree& tree, const MeshView& mesh, const RenderOptions& options) {
  check_tree_matches_mesh(tree.num_triangles, mesh);
  RenderJob job = render_make_job(render_checked_bounds(mesh), options);
  Device dev = resolve_device(options.device);
  return BT_DISPATCH(dev, render_kdtree_job(tree, mesh, job));
}

Image render_bvh(const Bvh& tree, const MeshView& mesh, const RenderOptions& options) {
  check_tree_matches_mesh(tree.num_triangles, mesh);
  RenderJob job = render_make_job(render_checked_bounds(mesh), options);
  Device dev = resolve_device(options.device);
  return BT_DISPATCH(dev, render_bvh_job(tree, mesh, job));
}

}  // namespace boundtree
