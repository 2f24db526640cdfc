// Saved BVHs: the shared header of src/api/tree_file.h ("boundtree-bvh"), then the body:
//   u64 num_triangles, f32 traversal_cost, f32 intersection_cost, u32 bins, u32 max_leaf_size,
//   stats block, u64 node count, nodes (8 u32 each: box lo.xyz hi.xyz float bits, first,
//   count), u64 primitive count, primitive ids (u32).
#include <string>
#include <vector>

#include "api/tree_file.h"
#include "boundtree/errors.h"
#include "boundtree/tree_io.h"

namespace boundtree {

static_assert(sizeof(BvhNode) == 32, "BvhNode must be 32 bytes");

void save_bvh(const Bvh& t, const std::string& path) {
  auto fields = [&](tree_file::Writer& w) {
    w.f32(t.options.traversal_cost);
    w.f32(t.options.intersection_cost);
    w.u32(t.options.bins);
    w.u32(t.options.max_leaf_size);
  };
  tree_file::save_tree(path, tree_file::kBvhName, t.num_triangles, t.stats, t.nodes(), t.prim_indices(), fields);
}

Bvh load_bvh(const std::string& path) {
  Bvh t;
  const tree_file::ArrayNames names{"node count", "primitive count", "primitive ids", "node count ", ""};
  auto fields = [&](tree_file::Reader& r) {
    t.options.traversal_cost = r.f32("traversal_cost");
    t.options.intersection_cost = r.f32("intersection_cost");
    t.options.bins = r.u32("bins");
    t.options.max_leaf_size = r.u32("max_leaf_size");
  };
  BvhArrays& a = t.edit();
  tree_file::load_tree(path, tree_file::kBvhName, names, t.num_triangles, t.stats, a.nodes, a.prim_indices, fields);
  const uint64_t nn = a.nodes.size(), np = a.prim_indices.size();
  for (uint64_t i = 0; i < nn; ++i) {
    const BvhNode& n = a.nodes[i];
    if (n.is_leaf()) {
      if (uint64_t(n.first) + n.count > np)
        throw Error(path + ": corrupt (leaf " + std::to_string(i) + " refers past the primitive ids)");
    } else if (uint64_t(n.first) + 1 >= nn || n.first <= i) {
      throw Error(path + ": corrupt (node " + std::to_string(i) + " has child " + std::to_string(n.first) + ")");
    }
  }
  for (uint64_t k = 0; k < np; ++k)
    if (a.prim_indices[k] >= t.num_triangles)
      throw Error(path + ": corrupt (primitive id " + std::to_string(a.prim_indices[k]) + " out of range)");
  return t;
}

}  // namespace boundtree
