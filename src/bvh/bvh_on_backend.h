// A Bvh made traversable on the backend: nodes and primitive ids uploaded once (CUDA, outside
// any build pool), adopted from the in-core build's output (CUDA) or used in place (CPU), with
// the POD view kernels take by value.
#pragma once

#include "boundtree/bvh.h"
#include "exec/exec.h"

namespace boundtree {
namespace BT_BACKEND {

// The tree's depth. Throws Error where a node is out of range or the tree is deeper than the
// traversal stack, which kernels (trace and render alike) would otherwise overrun.
uint32_t bvh_require_traceable_depth(const Bvh& tree);

class BvhOnBackend {
 public:
  BvhOnBackend(Context& c, const Bvh& tree) {
    const HostVector<BvhNode>& nodes = tree.nodes();
    const HostVector<uint32_t>& ids = tree.prim_indices();
    view_.num_nodes = uint32_t(nodes.size());
#if defined(BOUNDTREE_CUDA_BACKEND)
    nodes_ = UnpooledArray<BvhNode>(c, nodes.data(), nodes.size());
    prims_ = UnpooledArray<uint32_t>(c, ids.data(), ids.size());
    view_.nodes = nodes_.data();
    view_.prim_indices = prims_.data();
#else
    (void)c;
    view_.nodes = nodes.data();
    view_.prim_indices = ids.data();
#endif
  }
  // Adopts a build's output on the backend (nodes[0, num_nodes), ids[0, num_prims)).
  BvhOnBackend(UnpooledArray<BvhNode>&& nodes, UnpooledArray<uint32_t>&& ids, uint64_t num_nodes)
      : nodes_(std::move(nodes)), prims_(std::move(ids)) {
    view_.num_nodes = uint32_t(num_nodes);
    view_.nodes = nodes_.data();
    view_.prim_indices = prims_.data();
  }
  BvhOnBackend(const BvhOnBackend&) = delete;
  BvhOnBackend& operator=(const BvhOnBackend&) = delete;
  const BvhView& view() const { return view_; }
  // Backend bytes this upload holds (0 on the CPU, where the host arrays are used in place).
  uint64_t bytes() const { return nodes_.size() * sizeof(BvhNode) + prims_.size() * sizeof(uint32_t); }

 private:
  UnpooledArray<BvhNode> nodes_;
  UnpooledArray<uint32_t> prims_;
  BvhView view_{};
};

}  // namespace BT_BACKEND
}  // namespace boundtree
