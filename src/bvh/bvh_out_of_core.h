// Out-of-core BVH build (paper Sec. 4): what phase 1 hands to phase 2, and memory sizes.
#pragma once

#include <cstdint>
#include <vector>

#include "boundtree/bvh.h"
#include "boundtree/config.h"
#include "bvh/bvh_common.h"
#include "memory/pool.h"

namespace boundtree {

// Phase 1 result, in host memory: the top of the tree (BFS ids), primitives sorted to match
// the node ranges, and the splitting nodes: ids [split_first, split_first + split_begin.size()).
struct BvhPhase1 {
  std::vector<BvhNode> nodes;
  std::vector<Aabb> aabb;
  std::vector<uint32_t> ids;
  uint64_t n = 0;
  uint64_t split_first = 0;
  std::vector<uint32_t> split_begin, split_count;
  uint32_t depth = 0;   // depth of the splitting nodes
  uint32_t levels = 0;  // levels finished in phase 1
  double bytes_to_host = 0;
  double scene_upload_bytes = 0;  // what phase 1 copied of the mesh to its backend
};

// The whole out-of-core build (src/bvh/bvh_out_of_core.cpp) on this file's backend.
namespace BT_BACKEND {
Bvh bvh_build_out_of_core(const MeshView& mesh, const BvhParams& p, MemoryPool& pool, const BvhOptions& o,
                          Stats& st);
}

namespace cpu {
uint64_t unbounded_bytes();  // src/exec/backend_memory.cpp
// Phase 1 on the CPU backend; the CUDA backend calls it with a host pool when the scene's
// primitives do not fit the device bound (same code, so the same tree).
BvhPhase1 bvh_phase1(const MeshView& mesh, const BvhParams& p, MemoryPool& pool, uint64_t splitting_nodes,
                     uint64_t max_node_prims);
}
namespace cuda {
BvhPhase1 bvh_phase1(const MeshView& mesh, const BvhParams& p, MemoryPool& pool, uint64_t splitting_nodes,
                     uint64_t max_node_prims);
}

}  // namespace boundtree
