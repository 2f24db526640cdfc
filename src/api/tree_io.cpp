// Saving and loading kd-trees, and telling the kind of a saved tree.
//
// File = the shared header of src/api/tree_file.h (magic "boundtree-tree\0\0", format name
// "boundtree-kdtree", u32 version, u64 body length), then the kd-tree body (version 1,
// little endian):
//   u64 num_triangles
//   f32 x 6  bounds lo.xyz, hi.xyz
//   options: str method, f32 traversal_cost, f32 intersection_cost, u32 large_node_threshold,
//            f32 empty_space_ratio, u32 max_depth, f64 clipped_slot_factor, u64 memory_limit
//   stats:   str backend, u32 count, count x (str name, f64 value)
//   u64 num_nodes, num_nodes x (u32 word0, u32 word1)     (KdNode as in kdtree.h)
//   u64 num_leaf_indices, num_leaf_indices x u32
// Loading checks the header, every length against the bytes left, and the structure (child
// and leaf ranges, children after their node, depth within the traversal stack, triangle
// ids), so a damaged file is an Error, never a tree that crashes or hangs a trace.
#include "api/tree_file.h"
#include "boundtree/errors.h"
#include "boundtree/tree_io.h"
#include "kdtree/kd_traverse.h"

#include <algorithm>
#include <vector>

namespace boundtree {

void save_kdtree(const KdTree& tree, const std::string& path) {
  static_assert(sizeof(KdNode) == 8, "KdNode is two u32 words");
  auto fields = [&](tree_file::Writer& w) {
    for (int a = 0; a < 3; ++a) w.f32(tree.bounds.lo[a]);
    for (int a = 0; a < 3; ++a) w.f32(tree.bounds.hi[a]);
    const KdTreeOptions& o = tree.options;
    w.str(o.method);
    w.f32(o.traversal_cost);
    w.f32(o.intersection_cost);
    w.u32(o.large_node_threshold);
    w.f32(o.empty_space_ratio);
    w.u32(o.max_depth);
    w.f64(o.clipped_slot_factor);
    w.u64(o.memory_limit);
  };
  tree_file::save_tree(path, tree_file::kKdTreeName, tree.num_triangles, tree.stats, tree.nodes,
                       tree.leaf_indices, fields);
}

KdTree load_kdtree(const std::string& path) {
  KdTree t;
  const tree_file::ArrayNames names{"num_nodes", "num_leaf_indices", "leaf_indices", "", " nodes"};
  auto fields = [&](tree_file::Reader& r) {
    for (int a = 0; a < 3; ++a) t.bounds.lo[a] = r.f32("bounds");
    for (int a = 0; a < 3; ++a) t.bounds.hi[a] = r.f32("bounds");
    KdTreeOptions& o = t.options;
    o.method = r.str("options.method");
    o.traversal_cost = r.f32("options.traversal_cost");
    o.intersection_cost = r.f32("options.intersection_cost");
    o.large_node_threshold = r.u32("options.large_node_threshold");
    o.empty_space_ratio = r.f32("options.empty_space_ratio");
    o.max_depth = r.u32("options.max_depth");
    o.clipped_slot_factor = r.f64("options.clipped_slot_factor");
    o.memory_limit = r.u64("options.memory_limit");
  };
  tree_file::load_tree(path, tree_file::kKdTreeName, names, t.num_triangles, t.stats, t.nodes, t.leaf_indices,
                       fields);
  // Options added after version 1 of the body are recorded in the stats; files written before
  // them hold trees built without them (box leaf references, median large splits).
  t.options.large_node_sah_bins = uint32_t(t.stats.get("large_node_sah_bins", 0.0));
  t.options.exact_leaf_references = t.stats.get("exact_leaf_references", 0.0) != 0.0;
  // Every builder places a node's children after it, so a child index at or before its node
  // (a cycle, which traversal would follow forever) is corruption; depths then follow in one
  // forward pass, and a tree deeper than the traversal stack would drop subtrees silently.
  const uint64_t nn = t.nodes.size(), ni = t.leaf_indices.size();
  std::vector<uint8_t> depth(nn, 0);
  for (uint64_t i = 0; i < nn; ++i) {
    const KdNode& n = t.nodes[i];
    bool bad = n.is_leaf() ? uint64_t(n.first()) + n.count() > ni : (n.left() <= i || uint64_t(n.left()) + 1 >= nn);
    if (bad) throw Error(path + ": corrupt kd-tree (node " + std::to_string(i) + " points out of range)");
    if (n.is_leaf()) continue;
    const unsigned d = depth[i] + 1u;
    if (d > unsigned(kKdStackSize))
      throw Error(path + ": kd-tree deeper than the traversal stack (" + std::to_string(kKdStackSize) + " levels)");
    for (uint64_t c : {uint64_t(n.left()), uint64_t(n.left()) + 1}) depth[c] = uint8_t(std::max<unsigned>(depth[c], d));
  }
  for (uint64_t i = 0; i < ni; ++i)
    if (t.leaf_indices[i] >= t.num_triangles)
      throw Error(path + ": corrupt kd-tree (leaf index " + std::to_string(t.leaf_indices[i]) + " >= " +
                  std::to_string(t.num_triangles) + " triangles)");
  return t;
}

std::string saved_tree_kind(const std::string& path) {
  tree_file::Reader r(path);
  tree_file::Header h = r.header();
  return h.name == tree_file::kKdTreeName ? "kdtree" : "bvh";
}

}  // namespace boundtree
