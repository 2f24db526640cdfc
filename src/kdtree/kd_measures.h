// The kd-tree's measures for its stats, summed while the stages emit its nodes: each large
// iteration and each level of a small node stage reduces the nodes it finished (every node is
// finished exactly once, with its cell at hand), so no walk of the tree is needed afterwards.
// A rolled-back small node stage takes its sums back with its nodes (kd_pbfs.cpp).
#pragma once

#include <cstdint>

#include "boundtree/math.h"
#include "core/exact_sum.h"

namespace boundtree {

struct KdMeasureSums {
  ExactSum inner_area, leaf_area;  // sum of cell half areas / the root's; leaves' times their refs
  uint64_t leaves = 0, empty_leaves = 0;
  uint32_t depth = 0;  // deepest node, the root at 0

  // One node: an inner node, or a leaf of `refs` references; inv_root = 1 / the root's half area
  // (0 for a flat root: every cell's area is 0 then).
  static BT_HD KdMeasureSums node(const Aabb& cell, uint32_t depth, bool leaf, uint32_t refs, double inv_root) {
    KdMeasureSums m;
    const double a = half_area_double(cell) * inv_root;
    if (leaf) {
      m.leaf_area = ExactSum::of(a * double(refs));
      m.leaves = 1;
      m.empty_leaves = refs == 0 ? 1u : 0u;
    } else {
      m.inner_area = ExactSum::of(a);
    }
    m.depth = depth;
    return m;
  }
  BT_HD KdMeasureSums operator+(const KdMeasureSums& o) const {
    KdMeasureSums r;
    r.inner_area = inner_area + o.inner_area;
    r.leaf_area = leaf_area + o.leaf_area;
    r.leaves = leaves + o.leaves;
    r.empty_leaves = empty_leaves + o.empty_leaves;
    r.depth = depth > o.depth ? depth : o.depth;
    return r;
  }
  // SAH = (C_t sum_inner A + C_i sum_leaves |refs| A) / A_root, as KdTree::sah_cost().
  double sah(float traversal_cost, float intersection_cost) const {
    return double(traversal_cost) * inner_area.value() + double(intersection_cost) * leaf_area.value();
  }
};

}  // namespace boundtree
