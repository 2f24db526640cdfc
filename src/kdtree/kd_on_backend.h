// A KdTree made traversable on the backend: nodes and leaf indices uploaded once (CUDA) or
// used in place (CPU), with the POD view kernels take by value.
#pragma once

#include "boundtree/kdtree.h"
#include "exec/exec.h"

namespace boundtree {
namespace BT_BACKEND {

class KdTreeOnBackend {
 public:
  KdTreeOnBackend(Context& c, const KdTree& tree) {
    view_.bounds = tree.bounds;
    view_.num_nodes = uint32_t(tree.nodes.size());
#if defined(BOUNDTREE_CUDA_BACKEND)
    nodes_ = UnpooledArray<KdNode>(c, tree.nodes.data(), tree.nodes.size());
    indices_ = UnpooledArray<uint32_t>(c, tree.leaf_indices.data(), tree.leaf_indices.size());
    view_.nodes = nodes_.data();
    view_.leaf_indices = indices_.data();
#else
    (void)c;
    view_.nodes = tree.nodes.data();
    view_.leaf_indices = tree.leaf_indices.data();
#endif
  }
  KdTreeOnBackend(const KdTreeOnBackend&) = delete;
  KdTreeOnBackend& operator=(const KdTreeOnBackend&) = delete;
  const KdTreeView& view() const { return view_; }
  // Backend bytes this upload holds (0 on the CPU, where the host arrays are used in place).
  uint64_t bytes() const { return nodes_.size() * sizeof(KdNode) + indices_.size() * sizeof(uint32_t); }

 private:
  UnpooledArray<KdNode> nodes_;
  UnpooledArray<uint32_t> indices_;
  KdTreeView view_{};
};

}  // namespace BT_BACKEND
}  // namespace boundtree
