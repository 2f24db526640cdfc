// Every node of a binary tree visited on all host cores, for the builds' stats (kd-tree and
// BVH): the top of the tree is expanded breadth-first into a few thousand subtrees, each
// subtree walked depth-first on its own, and the per-subtree partials added in subtree order,
// so the result does not depend on the number of threads. Host code (OpenMP).
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

namespace boundtree {

// Item: what the walk carries per node (its id, and what the visit needs: depth, cell).
// children(item, out) appends an inner node's two children to `out` and returns true, or
// returns false for a leaf; visit(partial, item) accounts one node; add(total, partial)
// merges a subtree's partial into the total.
template <class Partial, class Item, class Children, class Visit, class Add>
Partial walk_tree_on_host_cores(const Item& root, Children children, Visit visit, Add add) {
  constexpr size_t kSubtrees = 4096;
  Partial total{};
  std::vector<Item> front{root}, next;
  while (front.size() < kSubtrees) {
    next.clear();
    bool expanded = false;
    for (const Item& it : front) {
      if (children(it, next)) {
        visit(total, it);
        expanded = true;
      } else {
        next.push_back(it);  // a leaf: a subtree of its own
      }
    }
    front.swap(next);
    if (!expanded) break;
  }
  std::vector<Partial> part(front.size());
  const int64_t count = int64_t(front.size());
#pragma omp parallel for schedule(dynamic, 8)
  for (int64_t i = 0; i < count; ++i) {
    Partial p{};
    std::vector<Item> stack{front[size_t(i)]};
    while (!stack.empty()) {
      const Item it = stack.back();
      stack.pop_back();
      visit(p, it);
      children(it, stack);
    }
    part[size_t(i)] = p;
  }
  for (const Partial& p : part) add(total, p);
  return total;
}

}  // namespace boundtree
