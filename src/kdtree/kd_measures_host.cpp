// The finished kd-tree's SAH cost, depth and leaf counts for its stats: every node with its
// cell, on all host cores (core/parallel_tree_walk.h). On one core this walk took 1.3 s of a
// 51 s CPU-backend build of 8M triangles (45M nodes), and it follows every GPU build too.
#include "kdtree/kd_measures.h"

#include <algorithm>

#include "core/parallel_tree_walk.h"

namespace boundtree {

namespace {

struct KdWalkItem {
  uint32_t node, depth;
  Aabb cell;
};

struct KdPartial {
  double inner_area = 0, leaf_area = 0;
  uint32_t depth = 0;
  uint64_t leaves = 0, empty = 0;
};

}  // namespace

KdMeasures kd_tree_measures(const KdTree& t) {
  KdMeasures m;
  if (t.nodes.empty()) return m;
  auto children = [&t](const KdWalkItem& it, std::vector<KdWalkItem>& out) {
    const KdNode& n = t.nodes[it.node];
    if (n.is_leaf()) return false;
    Aabb l = it.cell, r = it.cell;
    l.hi[n.axis()] = n.split();
    r.lo[n.axis()] = n.split();
    out.push_back({n.left(), it.depth + 1, l});
    out.push_back({n.left() + 1, it.depth + 1, r});
    return true;
  };
  auto visit = [&t](KdPartial& p, const KdWalkItem& it) {
    const KdNode& n = t.nodes[it.node];
    p.depth = std::max(p.depth, it.depth);
    const double a = half_area_double(it.cell);
    if (!n.is_leaf()) {
      p.inner_area += a;
      return;
    }
    ++p.leaves;
    if (n.count() == 0) ++p.empty;
    p.leaf_area += double(n.count()) * a;
  };
  auto add = [](KdPartial& total, const KdPartial& o) {
    total.inner_area += o.inner_area;
    total.leaf_area += o.leaf_area;
    total.depth = std::max(total.depth, o.depth);
    total.leaves += o.leaves;
    total.empty += o.empty;
  };
  const KdPartial all = walk_tree_on_host_cores<KdPartial>(KdWalkItem{0u, 0u, t.bounds}, children, visit, add);
  const double root = half_area_double(t.bounds);
  const double cost =
      double(t.options.traversal_cost) * all.inner_area + double(t.options.intersection_cost) * all.leaf_area;
  m.sah = root > 0 ? cost / root : 0.0;
  m.depth = all.depth;
  m.leaves = all.leaves;
  m.empty_leaves = all.empty;
  return m;
}

}  // namespace boundtree
