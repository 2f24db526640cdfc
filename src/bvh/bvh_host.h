// Host-side BVH helpers: tree statistics and the invariant checker.
#pragma once

#include <string>
#include <vector>

#include "boundtree/bvh.h"
#include "boundtree/mesh.h"

namespace boundtree {

struct BvhMeasureSums;

// The tree's stats from its measures: nodes, leaves, empty_leaves, degenerate, references,
// depth (levels; a single leaf = 1), sah_cost.
void bvh_set_tree_stats(Stats& st, const BvhMeasureSums& m, uint64_t nodes, uint32_t depth, uint64_t degenerate,
                        const BvhOptions& o);
// The same from the host arrays, by a walk on all host cores (the reference builder's trees).
void bvh_fill_tree_stats(Bvh& tree);

struct BvhCheckReport {
  bool ok = true;
  std::vector<std::string> errors;  // the first few problems found
  uint64_t nodes = 0, leaves = 0, depth = 0, reachable_prims = 0, expected_prims = 0, max_leaf = 0;
  uint64_t reached_nodes = 0;
};

// Children lie in their parent, leaf boxes contain their triangles, every non-degenerate
// triangle is reachable exactly once, no degenerate one is, every node is reached once.
BvhCheckReport check_bvh(const Bvh& tree, const MeshView& mesh);

}  // namespace boundtree
