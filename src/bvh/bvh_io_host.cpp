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
  tree_file::Writer w;
  w.u64(t.num_triangles);
  w.f32(t.options.traversal_cost);
  w.f32(t.options.intersection_cost);
  w.u32(t.options.bins);
  w.u32(t.options.max_leaf_size);
  w.stats(t.stats);
  w.u64(t.nodes.size());
  w.u32_array(reinterpret_cast<const uint32_t*>(t.nodes.data()), 8 * t.nodes.size());
  w.u64(t.prim_indices.size());
  w.u32_array(t.prim_indices.data(), t.prim_indices.size());
  w.finish(path, tree_file::kBvhName);
}

Bvh load_bvh(const std::string& path) {
  tree_file::Reader r(path);
  r.header(tree_file::kBvhName);
  Bvh t;
  t.num_triangles = r.u64("num_triangles");
  t.options.traversal_cost = r.f32("traversal_cost");
  t.options.intersection_cost = r.f32("intersection_cost");
  t.options.bins = r.u32("bins");
  t.options.max_leaf_size = r.u32("max_leaf_size");
  t.stats = r.stats();
  uint64_t nn = r.u64("node count");
  if (nn > r.left() / 32) throw Error(path + ": truncated or corrupt (node count " + std::to_string(nn) + ")");
  std::vector<uint32_t> words;
  r.u32_array(words, 8 * nn, "nodes");
  t.nodes.resize(nn);
  if (nn) std::memcpy(t.nodes.data(), words.data(), 32 * nn);
  uint64_t np = r.u64("primitive count");
  r.u32_array(t.prim_indices, np, "primitive ids");
  r.expect_end();
  for (uint64_t i = 0; i < nn; ++i) {
    const BvhNode& n = t.nodes[i];
    if (n.is_leaf()) {
      if (uint64_t(n.first) + n.count > np)
        throw Error(path + ": corrupt (leaf " + std::to_string(i) + " refers past the primitive ids)");
    } else if (uint64_t(n.first) + 1 >= nn || n.first <= i) {
      throw Error(path + ": corrupt (node " + std::to_string(i) + " has child " + std::to_string(n.first) + ")");
    }
  }
  for (uint64_t k = 0; k < np; ++k)
    if (t.prim_indices[k] >= t.num_triangles)
      throw Error(path + ": corrupt (primitive id " + std::to_string(t.prim_indices[k]) + " out of range)");
  return t;
}

}  // namespace boundtree
