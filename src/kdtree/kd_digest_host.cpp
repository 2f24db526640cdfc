// KdTree::digest() and KdTree::sah_cost(): both walk the tree in pre-order from the root, so
// they depend on the tree, not on the order its nodes were constructed in.
//
// Digest: 64-bit FNV-1a over the little-endian bytes of
//   "kd1", num_triangles (u64), root bounds (6 x f32 bits),
//   then per node in pre-order (left subtree before right):
//     inner: u8 0, u8 axis, u32 split bits
//     leaf:  u8 1, u32 count, the leaf's triangle ids sorted ascending (u32 each)
// printed as 16 hex digits.
#include <algorithm>
#include <cstdio>
#include <vector>

#include "boundtree/errors.h"
#include "boundtree/kdtree.h"

namespace boundtree {
namespace {

struct Fnv64 {
  uint64_t h = 1469598103934665603ull;
  void byte(uint8_t b) { h ^= b; h *= 1099511628211ull; }
  void u32(uint32_t v) { for (int i = 0; i < 4; ++i) byte(uint8_t(v >> (8 * i))); }
  void u64(uint64_t v) { for (int i = 0; i < 8; ++i) byte(uint8_t(v >> (8 * i))); }
};

struct PreorderItem {
  uint32_t node;
  Aabb cell;
};

// Calls f(node_index, node, cell) in pre-order; throws Error on malformed structure.
template <class F>
void walk_preorder(const KdTree& t, F f) {
  if (t.nodes.empty()) return;
  std::vector<PreorderItem> stack;
  stack.push_back({0, t.bounds});
  uint64_t visits = 0, n = t.nodes.size();
  while (!stack.empty()) {
    PreorderItem it = stack.back();
    stack.pop_back();
    if (++visits > n) throw Error("kd-tree is malformed: a node is reached twice (cycle or shared child)");
    const KdNode& node = t.nodes[it.node];
    // Checked before f sees the node: f may read the leaf's indices.
    if (node.is_leaf() && uint64_t(node.first()) + node.count() > t.leaf_indices.size())
      throw Error("kd-tree is malformed: leaf " + std::to_string(it.node) + " indexes past leaf_indices");
    f(it.node, node, it.cell);
    if (node.is_leaf()) continue;
    uint64_t left = node.left();
    if (left + 1 >= n || left == 0)
      throw Error("kd-tree is malformed: node " + std::to_string(it.node) + " has child index " + std::to_string(left) +
                  " out of range");
    int a = node.axis();
    Aabb lc = it.cell, rc = it.cell;
    lc.hi[a] = node.split();
    rc.lo[a] = node.split();
    stack.push_back({uint32_t(left + 1), rc});
    stack.push_back({uint32_t(left), lc});
  }
}

}  // namespace

std::string KdTree::digest() const {
  Fnv64 h;
  h.byte('k'); h.byte('d'); h.byte('1');
  h.u64(num_triangles);
  for (int a = 0; a < 3; ++a) h.u32(float_as_bits(bounds.lo[a]));
  for (int a = 0; a < 3; ++a) h.u32(float_as_bits(bounds.hi[a]));
  std::vector<uint32_t> ids;
  walk_preorder(*this, [&](uint32_t, const KdNode& n, const Aabb&) {
    if (n.is_leaf()) {
      h.byte(1);
      h.u32(n.count());
      ids.assign(leaf_indices.begin() + n.first(), leaf_indices.begin() + n.first() + n.count());
      std::sort(ids.begin(), ids.end());
      for (uint32_t id : ids) h.u32(id);
    } else {
      h.byte(0);
      h.byte(uint8_t(n.axis()));
      h.u32(n.word1);
    }
  });
  char buf[17];
  std::snprintf(buf, sizeof buf, "%016llx", (unsigned long long)h.h);
  return std::string(buf);
}

double KdTree::sah_cost() const {
  double inner_area = 0.0, leaf_area = 0.0;
  walk_preorder(*this, [&](uint32_t, const KdNode& n, const Aabb& cell) {
    double a = half_area_double(cell);
    if (n.is_leaf()) leaf_area += double(n.count()) * a;
    else inner_area += a;
  });
  double root = half_area_double(bounds);
  double cost = double(options.traversal_cost) * inner_area + double(options.intersection_cost) * leaf_area;
  return root > 0 ? cost / root : 0.0;
}

}  // namespace boundtree
