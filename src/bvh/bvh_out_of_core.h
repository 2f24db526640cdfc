// Out-of-core BVH build (paper Sec. 4): what phase 1 hands to phase 2, and memory sizes.
#pragma once

#include <cstdint>
#include <functional>
#include <vector>

#include "boundtree/bvh.h"
#include "boundtree/config.h"
#include "bvh/bvh_common.h"
#include "bvh/bvh_measures.h"
#include "memory/pool.h"

namespace boundtree {

struct Timings;  // src/exec/exec.h

// Phase 1 result, in host memory: the top of the tree, primitives sorted to match the node
// ranges, and the splitting nodes phase 2 builds, in primitive order: node ids split_ids,
// ranges [split_begin, split_begin + split_count). Nodes listed in lbvh_inner (parents before
// children) are LBVH splits whose boxes are filled from their children once phase 2 is done.
struct BvhPhase1 {
  HostVector<BvhNode> nodes;
  HostVector<Aabb> aabb;
  HostVector<uint32_t> ids;
  uint64_t n = 0;
  std::vector<uint32_t> split_ids, split_begin, split_count;
  std::vector<uint32_t> lbvh_inner;
  Aabb root_box = Aabb::empty();    // every primitive's: the SAH stats' unit area
  std::vector<uint32_t> split_depth;  // of each splitting node (the root at 1), bvh_phase1_depths
  uint32_t top_leaf_depth = 0;        // the deepest leaf phase 1 made itself
  uint32_t phase1_chunks = 0;      // chunks of the chunked phase 1 (0: the primitives at once)
  uint64_t host_scratch_bytes = 0;  // host memory of the SAH levels phase 1 ran on the host
  double bytes_to_host = 0;
  double scene_upload_bytes = 0;  // what phase 1 copied of the mesh to its backend
};

// The LBVH nodes' boxes, from their children's, once every other node is built.
inline void bvh_fill_lbvh_boxes(const BvhPhase1& ph, HostVector<BvhNode>& nodes) {
  for (size_t i = ph.lbvh_inner.size(); i-- > 0;) {
    BvhNode& nd = nodes[ph.lbvh_inner[i]];
    nd.box = merge(nodes[nd.first].box, nodes[nd.first + 1].box);
  }
}

// The phase 1 top's depths, by a walk of its nodes that stops at the splitting nodes:
// ph.split_depth and ph.top_leaf_depth (src/bvh/bvh_out_of_core_host.cpp).
void bvh_phase1_depths(BvhPhase1& ph);
// The stats' measures of the `top_nodes` phase 1 nodes that are not splitting nodes (their
// boxes filled), in the finished tree `nodes` (ids as phase 1 gave them), with the top's
// deepest leaf.
BvhTreeMeasures bvh_phase1_measures(const BvhPhase1& ph, uint64_t top_nodes, const HostVector<BvhNode>& nodes,
                                    double inv_root);

// Host halves of the chunked phase 1 (src/bvh/bvh_out_of_core_host.cpp), parallel over the host's
// cores: merges runs [run_begin[k], run_begin[k+1]) each sorted by (code, id) into one sorted
// array, in place; boxes[i] = tri_boxes[ids[i]].
void bvh_merge_sorted_runs(HostVector<uint64_t>& codes, HostVector<uint32_t>& ids,
                           const std::vector<uint64_t>& run_begin);
void bvh_gather_boxes(const HostVector<Aabb>& tri_boxes, const HostVector<uint32_t>& ids, HostVector<Aabb>& boxes);

// One finished phase 2 batch: `size` nodes with local ids (0..k-1: splitting nodes j0..j0+k-1
// of the phase 1 list), leaves relative to primitive `rb`.
struct BvhBatchNodes {
  const BvhNode* nodes;
  uint64_t size, j0, k, rb;
};
// Appends the batches' nodes to the phase 1 nodes in batch order (src/bvh/bvh_out_of_core_host.cpp),
// renumbering their links, over the host's cores.
void bvh_assemble_batches(HostVector<BvhNode>& tree, const std::vector<uint32_t>& split_ids,
                          const std::vector<BvhBatchNodes>& parts);

// The LBVH splits of one level's nodes: for each primitive range [begin[i], end[i]) of the
// sorted primitives, bvh_morton_split of their Morton codes (0: all codes equal), wherever the
// codes are (the host's, or the backend's: no download of them).
using BvhMortonSplitter = std::function<std::vector<uint32_t>(const std::vector<uint32_t>& begin,
                                                               const std::vector<uint32_t>& end)>;

// The whole out-of-core build (src/bvh/bvh_out_of_core.cpp) and its phase 1
// (src/bvh/bvh_phase1.cpp) on this file's backend.
namespace BT_BACKEND {
// `timings` (with o.profile) collects phase 1's per-pass times.
Bvh bvh_build_out_of_core(const MeshView& mesh, const BvhParams& p, MemoryPool& pool, const BvhOptions& o,
                          Timings* timings, Stats& st);
BvhPhase1 bvh_phase1(const MeshView& mesh, const BvhParams& p, MemoryPool& pool, uint64_t splitting_nodes,
                     uint64_t max_node_prims, Timings* timings);
// Phase 1 a chunk of `chunk` triangles at a time (src/bvh/bvh_phase1_chunked.cpp), for scenes
// whose primitives do not fit the bound at once; bvh_phase1_chunk_tris(bound, mesh) is the
// largest chunk a bound holds. Same result as bvh_phase1.
uint64_t bvh_phase1_chunk_tris(uint64_t bound, const MeshView& mesh);
BvhPhase1 bvh_phase1_chunked(const MeshView& mesh, const BvhParams& p, MemoryPool& pool, uint64_t chunk,
                             uint64_t splitting_nodes, uint64_t max_node_prims, Timings* timings,
                             const ProgressFn& progress);
}

namespace cpu {
uint64_t unbounded_bytes();  // src/exec/backend_memory.cpp
// Phase 1 on the CPU backend; the CUDA backend calls it with a host pool when not even a
// chunk of kBvhPhase1MinChunk triangles fits the device bound (same code, so the same tree).
BvhPhase1 bvh_phase1(const MeshView& mesh, const BvhParams& p, MemoryPool& pool, uint64_t splitting_nodes,
                     uint64_t max_node_prims, Timings* timings);
// The splitter over Morton codes in host memory.
BvhMortonSplitter bvh_host_morton_splitter(const uint64_t* codes);
// The top of the tree from the sorted primitives in `r`, on the host, the LBVH levels split by
// `morton_splits` (null without LBVH levels); every backend's phase 1 ends with it.
void bvh_phase1_top(BvhPhase1& r, const BvhMortonSplitter& morton_splits, const BvhParams& p,
                    uint64_t splitting_nodes, uint64_t max_node_prims, Timings* timings);
}

}  // namespace boundtree
