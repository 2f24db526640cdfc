// The renderer: primary rays plus shadow rays to point lights, as in the paper's figures
// (Figs. 1, 7, 9: 1024 x 1024, point lights, shadows). Rays are generated, traced and shaded
// on the chosen backend; only the RGB8 image comes back.
//
// Shading, per pixel whose primary ray hits triangle `prim` at distance t:
//   n      = geometric normal of `prim`, flipped to face the camera (two-sided)
//   albedo = from color_mode (height gradient along `up`, flat gray, or a hash of prim)
//   color  = albedo * (ambient * ao + sum_l intensity_l * visible_l * max(0, n . l_dir))
// where visible_l comes from an any-hit shadow ray from p + eps * n towards light l
// (eps = shadow_offset * scene diagonal), and ao (ambient occlusion, 1 when
// ambient_occlusion_samples == 0) is the unoccluded fraction of that many cosine-distributed
// any-hit rays of length ao_radius * scene diagonal, drawn from a hash RNG of
// (pixel index, sample index): images are deterministic. Output is gamma 2 (sqrt) encoded.
//
// lights == 0 (and no explicit positions): ambient plus a headlight at the camera,
// max(0, n . v), without shadow rays (shadow_rays = 0 in the stats).
// A camera inside the geometry is allowed: it sees the inside faces (two-sided shading);
// nothing is clipped. Misses get the background colour.
//
// Bit-for-bit equal images on the CPU and CUDA backends: the camera basis and light
// positions are computed once on the host, kernels use only IEEE-exact operations
// (+ - * / sqrt, no FMA contraction, no transcendental functions), and light contributions
// are summed in light order.
#pragma once

#include <cstdint>
#include <vector>

#include "boundtree/bvh.h"
#include "boundtree/device.h"
#include "boundtree/kdtree.h"
#include "boundtree/math.h"
#include "boundtree/mesh.h"
#include "boundtree/stats.h"

namespace boundtree {

struct Camera {
  Vec3 eye{0.f, 0.f, 0.f};
  Vec3 target{0.f, 0.f, -1.f};
  Vec3 up{0.f, 1.f, 0.f};
  float fov_deg = 45.0f;  // vertical field of view
};

struct PointLight {
  Vec3 position;
  float intensity = 1.0f;
};

enum class ColorMode { Height, Gray, Prim };

struct RenderOptions {
  uint32_t width = 1024, height = 1024;  // 1..16384 each
  bool auto_camera = true;               // frame the scene's bounds (camera is ignored)
  Camera camera;
  // Lights: explicit positions when `light_positions` is not empty, else `lights` lights
  // placed automatically above and around the scene (0: ambient + headlight only).
  uint32_t lights = 1;
  std::vector<PointLight> light_positions;
  uint32_t ambient_occlusion_samples = 0;
  float ao_radius = 0.1f;        // fraction of the scene diagonal
  float ambient = 0.18f;
  float shadow_offset = 1e-4f;   // fraction of the scene diagonal, along the normal
  Vec3 background{0.06f, 0.07f, 0.10f};  // linear RGB in [0, 1]
  ColorMode color_mode = ColorMode::Height;
  // The scene's up axis (0 = x, 1 = y, 2 = z) for auto-framing, auto lights and height
  // colours; -1: the thinnest axis when the scene is clearly flat, else y.
  int up_axis = -1;
  Device device = Device::Auto;
};

// An RGB8 image, rows top to bottom: rgb[3 * (y * width + x) + c].
struct Image {
  uint32_t width = 0, height = 0;
  std::vector<uint8_t> rgb;
  // backend, width, height, lights, primary_rays, shadow_rays, ao_rays, primary_ms, shadow_ms,
  // ao_ms, shade_ms, upload_ms, primary_mrays_per_s, shadow_mrays_per_s, render_ms.
  // Pass timings are taken around synchronised kernels.
  Stats stats;
};

// Throws Error for a size of 0 or above 16384, a tree built over a different number of
// triangles than the mesh has, or an invalid mesh (InvalidMeshError).
Image render_kdtree(const KdTree& tree, const MeshView& mesh, const RenderOptions& options);
Image render_bvh(const Bvh& tree, const MeshView& mesh, const RenderOptions& options);
// The oracle path: every ray against every triangle (small scenes only).
Image render_bruteforce(const MeshView& mesh, const RenderOptions& options);

// The camera auto-framing would pick for a scene with these bounds (what the renderer uses
// when options.auto_camera is set), and the automatic light placement.
Camera auto_camera(const Aabb& bounds, uint32_t width, uint32_t height, int up_axis = -1);
std::vector<PointLight> auto_lights(const Aabb& bounds, uint32_t count, int up_axis = -1);

}  // namespace boundtree
