// Rays through a BVH on the backend.
#include <chrono>
#include <string>

#include "api/backend_api.h"
#include "boundtree/errors.h"
#include "bvh/bvh_on_backend.h"
#include "bvh/bvh_traverse.h"
#include "trace/resident_tree.h"
#include "trace/ray_arrays.h"

namespace boundtree {
namespace BT_BACKEND {

uint32_t bvh_require_traceable_depth(const Bvh& t) {
  if (t.built_depth()) {
    // A builder's own tree (not loaded, not edited): its depth is what the builder counted, so
    // no walk of the host tree (which a tree still only on the GPU does not have).
    if (t.built_depth() > uint32_t(kBvhStackSize))
      throw Error("BVH deeper than the traversal stack (" + std::to_string(kBvhStackSize) + " levels)");
    return t.built_depth();
  }
  const HostVector<BvhNode>& nodes = t.nodes();
  if (nodes.empty()) return 0;
  uint32_t depth = 0;
  uint64_t visits = 0;  // a tree visits each node once; more means shared children (a damaged file)
  std::vector<std::pair<uint32_t, uint32_t>> st{{0u, 1u}};
  while (!st.empty()) {
    auto [id, d] = st.back();
    st.pop_back();
    if (id >= nodes.size()) throw Error("BVH node " + std::to_string(id) + " out of range");
    if (++visits > nodes.size()) throw Error("BVH nodes are shared between parents: not a tree");
    if (d > uint32_t(kBvhStackSize))
      throw Error("BVH deeper than the traversal stack (" + std::to_string(kBvhStackSize) + " levels)");
    depth = d > depth ? d : depth;
    if (!nodes[id].is_leaf()) { st.push_back({nodes[id].first, d + 1}); st.push_back({nodes[id].first + 1, d + 1}); }
  }
  return depth;
}

// Named (not in an anonymous namespace): it is a template argument of a kernel launch.
template <int StackSize>
struct BvhTraceIsect {
  BvhView view;
  BT_INLINE void operator()(const TriangleArrays& tris, const Ray& r, bool any_hit, float& t, int32_t& prim) const {
    bvh_intersect<StackSize>(view, tris, r, any_hit, t, prim);
  }
};

Hits trace_bvh(const Bvh& tree, const MeshView& mesh, const RayBatch& rays) {
  auto t0 = std::chrono::steady_clock::now();
  uint32_t depth = bvh_require_traceable_depth(tree);
  Context c;
  Hits h;
  uint64_t tree_bytes = tree.bytes();
  uint64_t tree_uploaded = 0;
  auto bvh = resident_on_backend<BvhOnBackend>(c, tree, tree_bytes, "the BVH", tree_uploaded);
  RayArrays io(c, rays);
  SceneArrays scene(c, mesh);
  const TriangleArrays tris = trace_triangles(scene, mesh);
  h = with_bvh_stack_size(depth, [&](auto stack) {
    return trace_rays(c, "bvh_trace", tris, io, rays, BvhTraceIsect<decltype(stack)::value>{bvh->view()});
  });
  h.stats.set("ms", std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
  h.stats.set("tree_bytes", double(tree_bytes));
  h.stats.set("tree_upload_bytes", double(tree_uploaded));
  h.stats.set("scene_upload_bytes", double(scene.uploaded_bytes()));
  h.stats.set("depth", double(depth));
  return h;
}

TreeDeviceArrays bvh_device_arrays(const Bvh& tree) {
#if defined(BOUNDTREE_CUDA_BACKEND)
  Context c;
  uint64_t uploaded = 0;
  auto copy = resident_on_backend<BvhOnBackend>(c, tree, tree.bytes(), "the BVH", uploaded);
  const BvhView& v = copy->view();
  return tree_device_arrays(copy, v.nodes, v.num_nodes, sizeof(BvhNode), v.prim_indices, tree.num_prim_indices());
#else
  (void)tree;
  throw Error("a tree's GPU arrays need the CUDA backend");
#endif
}

}  // namespace BT_BACKEND
}  // namespace boundtree
