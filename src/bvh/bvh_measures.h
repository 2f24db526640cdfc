// The BVH's measures for its stats, from its node array alone: a BVH node carries its own box,
// so the SAH sums need no walk, only a reduction over the nodes (on the device, before the tree
// is downloaded, in the in-core build; over the host array otherwise). Exact sums
// (core/exact_sum.h): the same at any thread count and in any node order.
#pragma once

#include <cstdint>

#include "boundtree/bvh.h"
#include "core/exact_sum.h"

namespace boundtree {

struct BvhMeasureSums {
  ExactSum inner_area, leaf_area;  // half areas / the root's; leaves' times their primitives
  uint64_t leaves = 0, references = 0;

  // inv_root = 1 / the root's half area (0 for a flat root).
  static BT_HD BvhMeasureSums node(const BvhNode& n, double inv_root) {
    BvhMeasureSums m;
    const double a = double(n.box.half_area()) * inv_root;
    if (n.is_leaf()) {
      m.leaf_area = ExactSum::of(a * double(n.count));
      m.leaves = 1;
      m.references = n.count;
    } else {
      m.inner_area = ExactSum::of(a);
    }
    return m;
  }
  BT_HD BvhMeasureSums operator+(const BvhMeasureSums& o) const {
    BvhMeasureSums r;
    r.inner_area = inner_area + o.inner_area;
    r.leaf_area = leaf_area + o.leaf_area;
    r.leaves = leaves + o.leaves;
    r.references = references + o.references;
    return r;
  }
};

// The sums and the depth (the deepest node's, the root at 1): what the stats need of a tree.
struct BvhTreeMeasures {
  BvhMeasureSums sums;
  uint32_t depth = 0;
  BT_HD BvhTreeMeasures operator+(const BvhTreeMeasures& o) const {
    BvhTreeMeasures r;
    r.sums = sums + o.sums;
    r.depth = depth > o.depth ? depth : o.depth;
    return r;
  }
};

// 1 / the half area of a root box, 0 when it is flat (as Bvh::sah_cost(), which is 0 then).
inline double bvh_inv_root_area(const Aabb& root) {
  const double a = double(root.half_area());
  return a > 0.0 ? 1.0 / a : 0.0;
}

}  // namespace boundtree
