// SAH kd-tree: options, node layout, owner.
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "boundtree/device.h"
#include "boundtree/host_vector.h"
#include "boundtree/math.h"
#include "boundtree/mesh.h"
#include "boundtree/stats.h"
#include "boundtree/traversal_cache.h"

namespace boundtree {

// Progress of long work: phase name and fraction done in [0, 1].
using ProgressFn = std::function<void(const char* phase, double fraction)>;

struct KdTreeOptions {
  Device device = Device::Auto;
  uint64_t memory_limit = 0;   // bytes; 0 = unbounded (all the backend can give)
  std::string method = "gpu";  // "gpu": Zhou et al. two-stage + PBFS; "reference": CPU sweep SAH
  // SAH(x) = C_ts + C_i (C_L A_L + C_R A_R) / A, leaf cost C_i * n. C_ts = 1, C_i = 1.5 means
  // "one triangle test costs 1.5 traversal steps" as measured for this traversal; the ratio
  // matters, not the scale.
  float traversal_cost = 1.0f;
  float intersection_cost = 1.5f;
  uint32_t large_node_threshold = 64;  // at most 64: small nodes keep their sets as 64-bit masks
  float empty_space_ratio = 0.25f;     // Zhou et al.: cut off empty space beyond 25% of the extent
  // Large nodes that keep no empty space: 0 = the spatial median (Zhou et al.); B in 2..64 =
  // the best of B - 1 equally spaced planes per axis by SAH (binned counts of ref box ends).
  uint32_t large_node_sah_bins = 0;
  // The small node stage splits refs by their boxes (Zhou et al.); true: every small node then
  // keeps only the refs whose triangle touches its cell (exact test), so its SAH, its children
  // and its leaf refs count only those; false: every ref whose box does.
  bool exact_leaf_references = true;
  uint32_t max_depth = 0;              // 0 = round(8 + 1.3 log2(n)), n non-degenerate; at most 60
  double clipped_slot_factor = 1.5;    // static clipped-triangle buffer = factor * n slots
  // Estimator: bytes per small root beyond its exact precomputed data. 0 = default start.
  double small_root_overhead_bytes = 0;
  bool freeze_estimator = false;       // keep the starting factor (tests: forced underestimate)
  // Small node stage workers: each stage's batch of small roots is cut into `workers`
  // contiguous shares, one per worker (GPU); each share must fit the bound on its own. On one
  // device the workers run one after another. The tree does not depend on it.
  uint32_t workers = 1;
  int64_t fail_allocation = -1;        // fault injection: the k-th pool allocation fails
  bool profile = false;                // synchronised per-kernel timings in stats
  ProgressFn progress;
};

// 8 bytes. Inner: word0 = left_child << 2 | axis (0..2), right child = left + 1,
// word1 = split position (float bits). Leaf: word0 = count << 2 | 3, word1 = first index into
// KdTree::leaf_indices.
// Hence the format's limits: node ids and a leaf's count below 2^30, leaf index offsets below
// 2^32 (builds beyond them are refused with an Error rather than wrapped).
constexpr uint64_t kKdMaxNodes = 1ull << 30;
constexpr uint64_t kKdMaxLeafRefs = 1ull << 30;
constexpr uint64_t kKdMaxLeafIndices = 1ull << 32;
struct KdNode {
  uint32_t word0, word1;
  BT_INLINE bool is_leaf() const { return (word0 & 3u) == 3u; }
  BT_INLINE int axis() const { return int(word0 & 3u); }
  BT_INLINE uint32_t left() const { return word0 >> 2; }
  BT_INLINE uint32_t count() const { return word0 >> 2; }
  BT_INLINE uint32_t first() const { return word1; }
  BT_INLINE float split() const { return bits_as_float(word1); }
  BT_INLINE static KdNode inner(int axis, float split, uint32_t left) {
    KdNode n; n.word0 = (left << 2) | uint32_t(axis); n.word1 = float_as_bits(split); return n;
  }
  BT_INLINE static KdNode leaf(uint32_t first, uint32_t count) {
    KdNode n; n.word0 = (count << 2) | 3u; n.word1 = first; return n;
  }
};

// POD view that traversal kernels take by value.
struct KdTreeView {
  const KdNode* nodes;
  const uint32_t* leaf_indices;
  Aabb bounds;
  uint32_t num_nodes;
};

struct KdTree {
  HostVector<KdNode> nodes;          // construction order, root at 0
  HostVector<uint32_t> leaf_indices; // triangle ids, per leaf a contiguous range
  Aabb bounds = Aabb::empty();        // root cell
  uint64_t num_triangles = 0;
  KdTreeOptions options;
  Stats stats;
  // The CUDA copy the first trace made, reused by later traces while the tree lives
  // (src/trace/resident_tree.h); empty on the CPU, for trees not traced on a GPU and for
  // copies. Edit nodes only in a copy (or reset() this) once a tree was traced on a GPU.
  TraversalCache traversal_cache;
  KdTreeView host_view() const {
    return {nodes.data(), leaf_indices.data(), bounds, uint32_t(nodes.size())};
  }
  // Bytes of its arrays (what a GPU copy takes).
  uint64_t bytes() const { return nodes.size() * sizeof(KdNode) + leaf_indices.size() * sizeof(uint32_t); }
  // Hash of a canonical (pre-order) serialisation: equal for equal trees whatever the
  // construction order.
  std::string digest() const;
  // SAH cost recomputed from the finished tree with the options' costs, normalised by the
  // root cell's area.
  double sah_cost() const;
};

KdTree build_kdtree(const MeshView& mesh, const KdTreeOptions& options);

}  // namespace boundtree
