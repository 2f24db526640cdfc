// The finished kd-tree's SAH cost, depth and leaf counts, on all host cores: a build's stats
// walk every node with its cell, which on one core cost more than half of a GPU build of 8M
// triangles (about 45M nodes). The top of the tree is expanded breadth-first into a few
// thousand subtrees, each subtree walked depth-first on its own, and the partial sums added in
// subtree order, so the figures do not depend on the number of threads.
#include "kdtree/kd_measures.h"

#include <algorithm>
#include <vector>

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
  void visit(const KdNode& n, const KdWalkItem& it) {
    depth = std::max(depth, it.depth);
    const double a = half_area_double(it.cell);
    if (!n.is_leaf()) {
      inner_area += a;
      return;
    }
    ++leaves;
    if (n.count() == 0) ++empty;
    leaf_area += double(n.count()) * a;
  }
  void add(const KdPartial& o) {
    inner_area += o.inner_area;
    leaf_area += o.leaf_area;
    depth = std::max(depth, o.depth);
    leaves += o.leaves;
    empty += o.empty;
  }
};

void kd_push_children(const KdNode& n, const KdWalkItem& it, std::vector<KdWalkItem>& out) {
  Aabb l = it.cell, r = it.cell;
  l.hi[n.axis()] = n.split();
  r.lo[n.axis()] = n.split();
  out.push_back({n.left(), it.depth + 1, l});
  out.push_back({n.left() + 1, it.depth + 1, r});
}

}  // namespace

KdMeasures kd_tree_measures(const KdTree& t) {
  KdMeasures m;
  if (t.nodes.empty()) return m;
  constexpr size_t kSubtrees = 4096;
  KdPartial top;
  std::vector<KdWalkItem> front{{0u, 0u, t.bounds}}, next;
  while (front.size() < kSubtrees) {
    next.clear();
    bool expanded = false;
    for (const KdWalkItem& it : front) {
      const KdNode& n = t.nodes[it.node];
      if (n.is_leaf()) {
        next.push_back(it);  // a subtree of its own
        continue;
      }
      top.visit(n, it);
      kd_push_children(n, it, next);
      expanded = true;
    }
    front.swap(next);
    if (!expanded) break;
  }
  std::vector<KdPartial> part(front.size());
  const int64_t count = int64_t(front.size());
#pragma omp parallel for schedule(dynamic, 8)
  for (int64_t i = 0; i < count; ++i) {
    KdPartial p;
    std::vector<KdWalkItem> stack{front[size_t(i)]};
    while (!stack.empty()) {
      const KdWalkItem it = stack.back();
      stack.pop_back();
      const KdNode& n = t.nodes[it.node];
      p.visit(n, it);
      if (!n.is_leaf()) kd_push_children(n, it, stack);
    }
    part[size_t(i)] = p;
  }
  for (const KdPartial& p : part) top.add(p);
  const double root = half_area_double(t.bounds);
  const double cost =
      double(t.options.traversal_cost) * top.inner_area + double(t.options.intersection_cost) * top.leaf_area;
  m.sah = root > 0 ? cost / root : 0.0;
  m.depth = top.depth;
  m.leaves = top.leaves;
  m.empty_leaves = top.empty;
  return m;
}

}  // namespace boundtree
