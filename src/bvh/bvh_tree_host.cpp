// Bvh host code: canonical digest, SAH cost, statistics, invariant checker.
#include <algorithm>
#include <cstdio>
#include <cstring>
#include <string>
#include <vector>

#include "boundtree/errors.h"
#include "bvh/bvh_host.h"
#include "bvh/bvh_measures.h"
#include "core/parallel_tree_walk.h"
#include "core/triangle.h"

namespace boundtree {

namespace {

// Two independent 64-bit FNV-1a streams, finished with a splitmix64 mix: a 128-bit digest.
struct BvhHasher {
  uint64_t a = 0xcbf29ce484222325ull, b = 0x84222325cbf29ce4ull;
  void byte(uint8_t v) {
    a = (a ^ v) * 0x100000001b3ull;
    b = (b ^ uint8_t(v + 0x5b)) * 0x100000001b3ull;
  }
  void u32(uint32_t v) { for (int i = 0; i < 4; ++i) byte(uint8_t(v >> (8 * i))); }
  static uint64_t mix(uint64_t z) {
    z += 0x9e3779b97f4a7c15ull;
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    return z ^ (z >> 31);
  }
  std::string hex() const {
    char buf[40];
    std::snprintf(buf, sizeof buf, "%016llx%016llx", (unsigned long long)mix(a), (unsigned long long)mix(b ^ a));
    return buf;
  }
};

void bvh_box_bits(BvhHasher& h, const Aabb& b) {
  for (int i = 0; i < 3; ++i) h.u32(float_as_bits(b.lo[i]));
  for (int i = 0; i < 3; ++i) h.u32(float_as_bits(b.hi[i]));
}

// Pushes inner node `id`'s children (right, then left) for a pre-order walk. Children come
// after their node in every builder, so a child at or before it (a cycle) or past the array
// is a malformed tree.
void bvh_push_children(std::vector<uint32_t>& stack, uint64_t num_nodes, uint32_t id, const BvhNode& n) {
  if (n.first <= id || uint64_t(n.first) + 1 >= num_nodes)
    throw Error("BVH is malformed: node " + std::to_string(id) + " has child index " + std::to_string(n.first));
  stack.push_back(n.first + 1);
  stack.push_back(n.first);
}

}  // namespace

std::string Bvh::digest() const {
  // Pre-order: 'I' box | 'L' box count sorted-ids. Independent of node numbering and of the
  // order of ids inside a leaf.
  const HostVector<BvhNode>& nodes = this->nodes();
  const HostVector<uint32_t>& prim_indices = this->prim_indices();
  BvhHasher h;
  h.u32(uint32_t(nodes.size()));
  if (!nodes.empty()) {
    std::vector<uint32_t> stack{0u};
    std::vector<uint32_t> ids;
    while (!stack.empty()) {
      uint32_t id = stack.back();
      stack.pop_back();
      if (id >= nodes.size()) throw Error("BVH node " + std::to_string(id) + " out of range");
      const BvhNode& n = nodes[id];
      if (n.is_leaf()) {
        h.byte('L');
        bvh_box_bits(h, n.box);
        h.u32(n.count);
        if (uint64_t(n.first) + n.count > prim_indices.size()) throw Error("BVH leaf range out of range");
        ids.assign(prim_indices.begin() + n.first, prim_indices.begin() + n.first + n.count);
        std::sort(ids.begin(), ids.end());
        for (uint32_t v : ids) h.u32(v);
      } else {
        h.byte('I');
        bvh_box_bits(h, n.box);
        bvh_push_children(stack, nodes.size(), id, n);
      }
    }
  }
  return h.hex();
}

double Bvh::sah_cost() const {
  const HostVector<BvhNode>& nodes = this->nodes();
  if (nodes.empty()) return 0.0;
  double root = nodes[0].box.half_area();
  if (!(root > 0.0)) return 0.0;
  double ct = options.traversal_cost, ci = options.intersection_cost;
  double inner = 0.0, leaf = 0.0;
  std::vector<uint32_t> stack{0u};
  while (!stack.empty()) {
    uint32_t id = stack.back();
    stack.pop_back();
    const BvhNode& n = nodes[id];
    double a = n.box.half_area();
    if (n.is_leaf()) {
      leaf += double(n.count) * a;
    } else {
      inner += a;
      bvh_push_children(stack, nodes.size(), id, n);
    }
  }
  return (ct * inner + ci * leaf) / root;
}

void bvh_set_tree_stats(Stats& st, const BvhMeasureSums& m, uint64_t nodes, uint32_t depth, uint64_t degenerate,
                        const BvhOptions& o) {
  st.set("nodes", double(nodes));
  st.set("leaves", double(m.leaves));
  // A BVH node with count 0 is an inner node (BvhNode::is_leaf), so a leaf is never empty:
  // 0 by construction, kept for parity with the kd-tree's stats.
  st.set("empty_leaves", 0.0);
  // Both builders (bvh_prepare.h, bvh_reference_host.cpp) leave out exactly the zero-area
  // triangles (triangle_is_degenerate) and hold every other one once; check_bvh verifies that
  // against the mesh.
  st.set("degenerate", double(degenerate));
  st.set("references", double(m.references));  // == triangles - degenerate
  st.set("depth", double(depth));
  st.set("sah_cost", double(o.traversal_cost) * m.inner_area.value() +
                         double(o.intersection_cost) * m.leaf_area.value());  // as Bvh::sah_cost()
}

namespace {
struct BvhPartial {
  BvhMeasureSums sums;
  uint32_t depth = 0;
};
}  // namespace

// On all host cores (core/parallel_tree_walk.h): one walk for the sums, the depth and the
// triangles some leaf holds (those no leaf holds are the degenerate ones).
void bvh_fill_tree_stats(Bvh& t) {
  const HostVector<BvhNode>& nodes = t.nodes();
  const HostVector<uint32_t>& prim_indices = t.prim_indices();
  std::vector<uint8_t> held(t.num_triangles, 0);
  uint8_t* hp = held.data();
  const uint64_t nheld = held.size(), nprims = prim_indices.size();
  const double inv_root = nodes.empty() ? 0.0 : bvh_inv_root_area(nodes[0].box);
  using Item = std::pair<uint32_t, uint32_t>;  // (node, depth), the root at depth 1
  auto children = [&nodes](const Item& it, std::vector<Item>& out) {
    const BvhNode& n = nodes[it.first];
    if (n.is_leaf()) return false;
    out.push_back({n.first + 1, it.second + 1});
    out.push_back({n.first, it.second + 1});
    return true;
  };
  auto visit = [&](BvhPartial& p, const Item& it) {
    const BvhNode& n = nodes[it.first];
    p.depth = std::max(p.depth, it.second);
    p.sums = p.sums + BvhMeasureSums::node(n, inv_root);
    if (!n.is_leaf()) return;
    for (uint64_t k = n.first; k < uint64_t(n.first) + n.count && k < nprims; ++k) {
      const uint32_t tri = prim_indices[k];
      if (tri < nheld) __atomic_store_n(hp + tri, uint8_t(1), __ATOMIC_RELAXED);  // threads share held
    }
  };
  auto add = [](BvhPartial& total, const BvhPartial& o) {
    total.sums = total.sums + o.sums;
    total.depth = std::max(total.depth, o.depth);
  };
  const BvhPartial all =
      nodes.empty() ? BvhPartial{} : walk_tree_on_host_cores<BvhPartial>(Item{0u, 1u}, children, visit, add);
  uint64_t distinct = 0;
  const int64_t nh = int64_t(nheld);
#pragma omp parallel for reduction(+ : distinct)
  for (int64_t k = 0; k < nh; ++k) distinct += hp[k];
  bvh_set_tree_stats(t.stats, all.sums, nodes.size(), all.depth, t.num_triangles - distinct, t.options);
}

namespace {
bool bvh_box_contains(const Aabb& outer, const Aabb& inner) {
  return outer.lo.x <= inner.lo.x && outer.lo.y <= inner.lo.y && outer.lo.z <= inner.lo.z &&
         outer.hi.x >= inner.hi.x && outer.hi.y >= inner.hi.y && outer.hi.z >= inner.hi.z;
}
}  // namespace

BvhCheckReport check_bvh(const Bvh& t, const MeshView& mesh) {
  BvhCheckReport r;
  auto fail = [&](const std::string& m) {
    r.ok = false;
    if (r.errors.size() < 20) r.errors.push_back(m);
  };
  require_host_mesh(mesh, "the BVH invariant check");
  TriangleArrays tris{mesh.vertices, mesh.indices, mesh.num_triangles};
  std::vector<uint8_t> degenerate(mesh.num_triangles, 0);
  for (uint64_t i = 0; i < mesh.num_triangles; ++i) {
    Vec3 a, b, c;
    tris.get(i, a, b, c);
    degenerate[i] = triangle_is_degenerate(a, b, c);
    if (!degenerate[i]) ++r.expected_prims;
  }
  const HostVector<BvhNode>& nodes = t.nodes();
  const HostVector<uint32_t>& prim_indices = t.prim_indices();
  r.nodes = nodes.size();
  if (nodes.empty()) {
    if (r.expected_prims) fail("empty tree but " + std::to_string(r.expected_prims) + " non-degenerate triangles");
    return r;
  }
  std::vector<uint32_t> seen_tri(mesh.num_triangles, 0);
  std::vector<uint8_t> seen_node(nodes.size(), 0);
  std::vector<uint8_t> seen_slot(prim_indices.size(), 0);
  std::vector<std::pair<uint32_t, uint32_t>> stack{{0u, 1u}};
  while (!stack.empty()) {
    auto [id, d] = stack.back();
    stack.pop_back();
    if (id >= nodes.size()) { fail("node id " + std::to_string(id) + " out of range"); continue; }
    if (seen_node[id]++) { fail("node " + std::to_string(id) + " reached twice"); continue; }
    ++r.reached_nodes;
    r.depth = std::max<uint64_t>(r.depth, d);
    const BvhNode& n = nodes[id];
    if (n.is_leaf()) {
      ++r.leaves;
      r.max_leaf = std::max<uint64_t>(r.max_leaf, n.count);
      if (uint64_t(n.first) + n.count > prim_indices.size()) { fail("leaf " + std::to_string(id) + " range out of range"); continue; }
      for (uint32_t k = n.first; k < n.first + n.count; ++k) {
        if (seen_slot[k]++) fail("prim slot " + std::to_string(k) + " used by two leaves");
        uint32_t tri = prim_indices[k];
        if (tri >= mesh.num_triangles) { fail("leaf " + std::to_string(id) + " has triangle id out of range"); continue; }
        if (degenerate[tri]) fail("degenerate triangle " + std::to_string(tri) + " in leaf " + std::to_string(id));
        if (seen_tri[tri]++) fail("triangle " + std::to_string(tri) + " reachable more than once");
        ++r.reachable_prims;
        if (!bvh_box_contains(n.box, tris.bounds(tri)))
          fail("leaf " + std::to_string(id) + " box does not contain triangle " + std::to_string(tri));
      }
    } else {
      for (uint64_t ch = n.first; ch <= uint64_t(n.first) + 1; ++ch) {  // 64-bit: first + 1 may wrap
        if (ch >= nodes.size()) { fail("child of node " + std::to_string(id) + " out of range"); continue; }
        if (ch <= id) fail("child " + std::to_string(ch) + " of node " + std::to_string(id) + " precedes it");
        if (!bvh_box_contains(n.box, nodes[ch].box))
          fail("child " + std::to_string(ch) + " box not inside parent " + std::to_string(id));
        stack.push_back({uint32_t(ch), d + 1});
      }
    }
  }
  if (r.reached_nodes != nodes.size())
    fail(std::to_string(nodes.size() - r.reached_nodes) + " nodes are unreachable");
  if (r.reachable_prims != r.expected_prims)
    fail(std::to_string(r.reachable_prims) + " triangles reachable, expected " + std::to_string(r.expected_prims));
  return r;
}

}  // namespace boundtree
