// Ray casting: brute force (the oracle) and through either tree.
#pragma once

#include <cstdint>
#include <vector>

#include "boundtree/bvh.h"
#include "boundtree/device.h"
#include "boundtree/kdtree.h"
#include "boundtree/mesh.h"
#include "boundtree/stats.h"

namespace boundtree {

// Rays as structure-of-arrays: origins and directions are n x 3 float32 (host memory).
struct RayBatch {
  const float* origins = nullptr;
  const float* directions = nullptr;
  uint64_t count = 0;
  float tmin = 0.0f;
  float tmax = INFINITY;
  bool any_hit = false;
};

// t = distance along the (unnormalised) direction, prim = triangle id or -1 on a miss
// (t = +inf then). For any-hit, prim is some hit triangle and t its distance.
struct Hits {
  std::vector<float> t;
  std::vector<int32_t> prim;
  Stats stats;  // backend, rays, ms
};

Hits trace_bruteforce(const MeshView& mesh, const RayBatch& rays, Device device);
Hits trace_kdtree(const KdTree& tree, const MeshView& mesh, const RayBatch& rays, Device device);
Hits trace_bvh(const Bvh& tree, const MeshView& mesh, const RayBatch& rays, Device device);

}  // namespace boundtree
