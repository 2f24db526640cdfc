// The finished kd-tree's measures for its stats (kd_measures_host.cpp).
#pragma once

#include <cstdint>

#include "boundtree/kdtree.h"

namespace boundtree {

struct KdMeasures {
  double sah = 0;          // as KdTree::sah_cost(), summed in another order (equal to ~1e-12)
  uint32_t depth = 0;      // deepest node, the root at 0
  uint64_t leaves = 0, empty_leaves = 0;
};

// Walks the tree with cells from the root, its subtrees on all host cores.
KdMeasures kd_tree_measures(const KdTree& t);

}  // namespace boundtree
