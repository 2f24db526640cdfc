// make_animation_frame: objects fall from above onto a ground plane and pile up. The objects
// of all frames form one fixed sequence (shape, scale, rotation, resting place), so a landed
// object stays put; frame f shows the objects spawned so far, which grow linearly in
// triangles from 8% to 100% of max_triangles (the paper's animation goes 0.56M -> 7.1M).
// Resting heights come from a height map filled in spawn order, so objects stack.
#include <algorithm>

#include "boundtree/errors.h"
#include "boundtree/scene.h"
#include "scene/gen_common.h"

namespace boundtree {

Mesh make_animation_frame(uint64_t frame, uint64_t frames, uint64_t max_triangles, uint64_t seed) {
  using namespace scene_detail;
  if (frames < 1) throw Error("make_animation_frame: frames must be at least 1");
  if (frame >= frames)
    throw Error("make_animation_frame: frame " + std::to_string(frame) + " is out of range (frames = " +
                std::to_string(frames) + ")");
  if (max_triangles < 3) throw Error("make_animation_frame: max_triangles must be at least 3");
  if (max_triangles > 1000000000ull) throw Error("make_animation_frame: at most 1,000,000,000 triangles are supported");
  const auto& shapes = builtin_shapes();
  const uint64_t ground = 2;
  const uint64_t budget = max_triangles - ground;  // object triangles at the last frame
  auto cap = [&](uint64_t f) {
    double frac = frames == 1 ? 1.0 : 0.08 + 0.92 * double(f) / double(frames - 1);
    return std::max<uint64_t>(1, std::min(budget, uint64_t(std::llround(frac * double(budget)))));
  };

  Rng rng(seed, 10);
  std::vector<uint64_t> start;  // first triangle (among objects) of each object
  std::vector<uint32_t> shape;
  for (uint64_t sum = 0; sum < budget;) {
    uint32_t s = uint32_t(rng.bits(shape.size(), 0) % shapes.size());
    start.push_back(sum);
    shape.push_back(s);
    sum += shapes[s].triangles();
  }
  const uint64_t n = shape.size();
  const double base = std::min(12.0, std::cbrt(0.8e5 / (4.19 * double(n))));
  const uint64_t fall = std::max<uint64_t>(1, frames / 10);  // frames an object takes to fall
  const double drop = 60.0;  // falling objects start this far above their resting place

  // Resting places, in spawn order, on a height map of the pile.
  const int G = 256;
  const double cell = 100.0 / G;
  std::vector<double> height(size_t(G) * G, 0.0);
  std::vector<Instance> rest(n);
  for (uint64_t k = 0; k < n; ++k) {
    double scale = base * rng.range(k, 1, 0.7, 1.3);
    // A heap around the centre: Gaussian (Box-Muller) spread, kept inside the ground.
    double r = 20.0 * std::sqrt(-2.0 * std::log(1.0 - rng.u(k, 2))), phi = 2 * M_PI * rng.u(k, 3);
    double x = std::clamp(50 + r * std::cos(phi), 2.0, 98.0), y = std::clamp(50 + r * std::sin(phi), 2.0, 98.0);
    // Rests on the highest point under its core (half its radius), and raises the map over
    // most of its footprint: a loose heap, not towers.
    auto cells = [&](double radius, auto&& f) {
      int i0 = std::max(0, int((x - radius) / cell)), i1 = std::min(G - 1, int((x + radius) / cell));
      int j0 = std::max(0, int((y - radius) / cell)), j1 = std::min(G - 1, int((y + radius) / cell));
      for (int j = j0; j <= j1; ++j)
        for (int i = i0; i <= i1; ++i) {
          double dx = (i + 0.5) * cell - x, dy = (j + 0.5) * cell - y;
          if (dx * dx + dy * dy <= radius * radius) f(height[size_t(j) * G + i]);
        }
    };
    double top = 0;
    cells(0.5 * scale, [&](double& h) { top = std::max(top, h); });
    // Shapes have bounding radius 1: full radius above the ground, some nesting on the pile.
    double z = std::max(scale, top + 0.6 * scale);
    cells(0.8 * scale, [&](double& h) { h = std::max(h, z + 0.4 * scale); });
    rest[k] = {shape[k], random_rotation(rng.u(k, 4), rng.u(k, 5), rng.u(k, 6)), scale, {x, y, z}};
  }

  // Objects present now, and where each is.
  const uint64_t now_cap = cap(frame);
  uint64_t present = 0;
  while (present < n && start[present] < now_cap) ++present;
  const uint64_t initial_cap = cap(0);
  std::vector<Instance> inst(rest.begin(), rest.begin() + int64_t(present));
#pragma omp parallel for schedule(static)
  for (int64_t kk = 0; kk < int64_t(present); ++kk) {
    uint64_t k = uint64_t(kk);
    // Spawn time: the first frame whose cap includes the object; objects of frame 0 get
    // staggered times before it, so the first frame already shows a small pile.
    double spawn;
    if (start[k] < initial_cap) {
      spawn = -double(fall) * 2.0 * (1.0 - double(start[k]) / double(initial_cap));
    } else {
      uint64_t lo = 0, hi = frames - 1;  // smallest f with cap(f) > start[k]
      while (lo < hi) {
        uint64_t mid = (lo + hi) / 2;
        if (cap(mid) > start[k]) hi = mid; else lo = mid + 1;
      }
      spawn = double(lo);
    }
    double tau = (double(frame) - spawn) / double(fall);
    if (tau < 1.0) {
      double left = 1.0 - std::max(0.0, tau);
      inst[k].pos.z += drop * (1.0 - std::max(0.0, tau) * std::max(0.0, tau));
      D3 axis = unit_vector(rng.u(k, 7), rng.u(k, 8));
      inst[k].rot = axis_rotation(axis, 3.0 * left) * inst[k].rot;  // tumbling, settles on landing
    }
  }

  Mesh m;
  m.vertices = {-20, -20, 0, 120, -20, 0, 120, 120, 0, -20, 120, 0};
  m.indices = {0, 1, 2, 0, 2, 3};
  emit_instances(m, inst, now_cap);
  return m;
}

}  // namespace boundtree
