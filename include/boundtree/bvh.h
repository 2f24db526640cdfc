// BVH: options, node layout, owner.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "boundtree/device.h"
#include "boundtree/host_vector.h"
#include "boundtree/kdtree.h"  // ProgressFn
#include "boundtree/lazy_host.h"
#include "boundtree/math.h"
#include "boundtree/mesh.h"
#include "boundtree/stats.h"
#include "boundtree/traversal_cache.h"

namespace boundtree {

enum class OutOfCore { Auto, On, Off };

struct BvhOptions {
  Device device = Device::Auto;
  uint64_t memory_limit = 0;  // bytes; 0 = unbounded
  OutOfCore out_of_core = OutOfCore::Auto;
  std::string method = "gpu";  // "gpu": hybrid LBVH + binned SAH; "reference": full-sweep SAH (CPU)
  float traversal_cost = 1.0f;
  float intersection_cost = 1.0f;
  uint32_t bins = 32;
  uint32_t max_leaf_size = 8;
  uint32_t morton_levels = 0;     // LBVH bootstrap depth; 0 = automatic
  uint32_t splitting_nodes = 0;    // out of core: host SAH levels until about this many phase 2 subtrees (0: the LBVH's)
  int workers = 1;                 // out-of-core phase 2 workers (GPUs or simulated)
  bool overlap_transfers = true;   // out-of-core phase 2: copies beside building (one worker)
  uint64_t phase2_max_prims = 0;   // testing: phase 2 batch size instead of the estimate's
  uint64_t phase1_chunk_tris = 0;  // testing: first chunk of a chunked phase 1 instead of the estimate's
  int64_t fail_allocation = -1;
  // testing: the k-th allocation of the in-core pool fails as a short estimate would, so
  // out_of_core=Auto falls back to out of core (Off: MemoryLimitError)
  int64_t fail_incore_allocation = -1;
  bool profile = false;
  ProgressFn progress;
};

// 32 bytes. Inner: count == 0, first = left child, right child = left + 1.
// Leaf: count > 0 primitives starting at `first` in Bvh::prim_indices().
struct BvhNode {
  Aabb box;
  uint32_t first;
  uint32_t count;
  BT_INLINE bool is_leaf() const { return count > 0; }
};

struct BvhView {
  const BvhNode* nodes;
  const uint32_t* prim_indices;
  uint32_t num_nodes;
};

// One span of an out-of-core build, in ms since the build started: "phase1"; per batch of the
// overlapped phase 2 "upload", "build", "download nodes", "download ids" (the transfers run
// beside builds: the overlap) or "build (rolled back)"; per batch of the serial phase 2 one
// "upload, build, download".
struct BvhTimelineEvent {
  std::string what;
  int64_t batch = -1;  // -1 for phase 1
  double start_ms = 0, end_ms = 0;
  double bytes = 0;
};

// A BVH's host arrays.
struct BvhArrays {
  HostVector<BvhNode> nodes;          // root at 0
  HostVector<uint32_t> prim_indices;  // triangle ids
};

struct Bvh {
  uint64_t num_triangles = 0;
  BvhOptions options;
  Stats stats;
  std::vector<BvhTimelineEvent> timeline;  // out-of-core builds only
  // The tree's GPU copy: the in-core CUDA build leaves its tree there, and the first CUDA trace
  // of any other tree makes one, reused by later traces while the tree lives
  // (src/trace/resident_tree.h); empty on the CPU and for copies.
  TraversalCache traversal_cache;

  // The host arrays. A tree built on a GPU fetches them from its GPU copy on first use.
  const HostVector<BvhNode>& nodes() const { return host_.get().nodes; }
  const HostVector<uint32_t>& prim_indices() const { return host_.get().prim_indices; }
  // Sizes without fetching anything.
  uint64_t num_nodes() const { return host_.pending() ? pending_nodes_ : host_.get().nodes.size(); }
  uint64_t num_prim_indices() const { return host_.pending() ? pending_prims_ : host_.get().prim_indices.size(); }
  // Bytes of its arrays (what a GPU copy takes), without fetching anything.
  uint64_t bytes() const { return num_nodes() * sizeof(BvhNode) + num_prim_indices() * sizeof(uint32_t); }
  bool host_arrays_pending() const { return host_.pending(); }
  // The host arrays for writing: fetched first, and the GPU copy (stale once edited) dropped.
  BvhArrays& edit() {
    BvhArrays& a = host_.edit();
    traversal_cache.reset();
    built_depth_ = 0;
    return a;
  }
  // The builder on a GPU: the tree stays there (in traversal_cache); `fetch` fills the host
  // arrays on first use.
  void defer_host_arrays(uint64_t num_nodes, uint64_t num_prims, LazyHost<BvhArrays>::Fill fetch) {
    pending_nodes_ = num_nodes;
    pending_prims_ = num_prims;
    host_.defer(std::move(fetch));
  }
  // Frees the GPU copy, the host arrays fetched first where they are still only there.
  void release_device_copy() const {
    host_.get();
    traversal_cache.reset();
  }
  // The depth a builder counted, so traces need not walk the tree to check it (0: unknown).
  uint32_t built_depth() const { return built_depth_; }
  void set_built_depth(uint32_t depth) { built_depth_ = depth; }
  std::string digest() const;
  double sah_cost() const;

 private:
  LazyHost<BvhArrays> host_;
  uint64_t pending_nodes_ = 0, pending_prims_ = 0;
  uint32_t built_depth_ = 0;  // 0: unknown (a loaded or edited tree)
};

Bvh build_bvh(const MeshView& mesh, const BvhOptions& options);

}  // namespace boundtree
