// Ray casting: brute force (the oracle) and through either tree.
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include "boundtree/bvh.h"
#include "boundtree/device.h"
#include "boundtree/kdtree.h"
#include "boundtree/mesh.h"
#include "boundtree/stats.h"

namespace boundtree {

// Rays as n x 3 float32 origins and directions. In host memory by default; with on_device
// they are CUDA device arrays (zero-copy from CuPy/PyTorch) and the hits go to out_t and
// out_prim, device arrays of `count` the caller owns, instead of Hits::t and Hits::prim.
struct RayBatch {
  const float* origins = nullptr;
  const float* directions = nullptr;
  uint64_t count = 0;
  float tmin = 0.0f;
  float tmax = INFINITY;
  bool any_hit = false;
  bool on_device = false;
  float* out_t = nullptr;
  int32_t* out_prim = nullptr;
};

// t = distance along the (unnormalised) direction, prim = triangle id or -1 on a miss
// (t = +inf then). For any-hit, prim is some hit triangle and t its distance.
struct Hits {
  std::vector<float> t;      // empty when the rays were on the device (see RayBatch)
  std::vector<int32_t> prim;
  Stats stats;  // backend, rays, ms (tree traces add trace_ms, mrays_per_s and the bytes moved: src/trace/ray_arrays.h)
};

// A tree's GPU copy (the one its CUDA traces use), for the caller's own kernels: `num_nodes`
// nodes of `node_bytes` each (KdNode or BvhNode) and `num_indices` triangle ids (the kd-tree's
// leaf_indices, the BVH's prim_indices) on CUDA device `device`. `keep` holds the copy alive
// after the tree is gone. Read-only: traces of the tree read the same memory.
struct TreeDeviceArrays {
  int device = -1;
  const void* nodes = nullptr;
  uint64_t num_nodes = 0, node_bytes = 0;
  const uint32_t* indices = nullptr;
  uint64_t num_indices = 0;
  std::shared_ptr<const void> keep;
};
// Uploads the tree once where it has no GPU copy yet (an in-core BVH built on CUDA has one).
// Throws Error without a CUDA device.
TreeDeviceArrays kdtree_device_arrays(const KdTree& tree);
TreeDeviceArrays bvh_device_arrays(const Bvh& tree);

Hits trace_bruteforce(const MeshView& mesh, const RayBatch& rays, Device device);
Hits trace_kdtree(const KdTree& tree, const MeshView& mesh, const RayBatch& rays, Device device);
Hits trace_bvh(const Bvh& tree, const MeshView& mesh, const RayBatch& rays, Device device);

}  // namespace boundtree
