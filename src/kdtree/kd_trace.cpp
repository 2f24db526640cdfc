// Ray casting through a kd-tree on the backend (one thread per ray, kd_intersect).
#include <chrono>

#include "api/backend_api.h"
#include "boundtree/errors.h"
#include "kdtree/kd_on_backend.h"
#include "kdtree/kd_traverse.h"
#include "trace/resident_tree.h"
#include "trace/ray_arrays.h"

namespace boundtree {
namespace BT_BACKEND {

// Named (not in an anonymous namespace): it is a template argument of a kernel launch.
struct KdTraceIsect {
  KdTreeView view;
  BT_INLINE void operator()(const TriangleArrays& tris, const Ray& r, bool any_hit, float& t, int32_t& prim) const {
    kd_intersect(view, tris, r, any_hit, t, prim);
  }
};

Hits trace_kdtree(const KdTree& tree, const MeshView& mesh, const RayBatch& rays) {
  auto t0 = std::chrono::steady_clock::now();
  const uint64_t tree_bytes = tree.bytes();
  Context c;
  uint64_t tree_uploaded = 0;
  auto dtree = resident_on_backend<KdTreeOnBackend>(c, tree, tree_bytes, "the kd-tree", tree_uploaded);
  RayArrays io(c, rays);
  SceneArrays scene(c, mesh);
  const TriangleArrays tris = trace_triangles(scene, mesh);
  Hits h = trace_rays(c, "kd_trace", tris, io, rays, KdTraceIsect{dtree->view()});
  h.stats.set("ms", std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
  h.stats.set("tree_bytes", double(tree_bytes));
  h.stats.set("tree_upload_bytes", double(tree_uploaded));
  h.stats.set("scene_upload_bytes", double(scene.uploaded_bytes()));
  return h;
}

TreeDeviceArrays kdtree_device_arrays(const KdTree& tree) {
#if defined(BOUNDTREE_CUDA_BACKEND)
  Context c;
  uint64_t uploaded = 0;
  auto copy = resident_on_backend<KdTreeOnBackend>(c, tree, tree.bytes(), "the kd-tree", uploaded);
  const KdTreeView& v = copy->view();
  return tree_device_arrays(copy, v.nodes, v.num_nodes, sizeof(KdNode), v.leaf_indices, tree.leaf_indices.size());
#else
  (void)tree;
  throw Error("a tree's GPU arrays need the CUDA backend");
#endif
}

}  // namespace BT_BACKEND
}  // namespace boundtree
