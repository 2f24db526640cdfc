// Trees stay on the GPU between traces. The first trace (or render) of a tree on CUDA uploads
// its nodes and ids once and keeps that copy in the tree (KdTree/Bvh::traversal_cache) for as
// long as the tree lives; later calls on the same device reuse it, so a trace of a GPU mesh
// with GPU rays moves no data at all. The copy lives outside any build pool (a trace is not a
// build) and is freed with the tree. An in-core BVH built on CUDA starts with its copy: the
// build's own output (adopt_resident_copy). The CPU backend traverses the host arrays in place.
#pragma once

#include <memory>

#include "boundtree/trace.h"
#include "exec/exec.h"
#include "trace/device_room.h"

namespace boundtree {
namespace BT_BACKEND {

#if defined(BOUNDTREE_CUDA_BACKEND)
struct ResidentCopy {
  int device = -1;
  std::shared_ptr<const void> copy;  // the OnBackend object of the tree's type
};
#endif

// OnBackend: KdTreeOnBackend or BvhOnBackend. `uploaded` gets the bytes this call copied
// (0 when the resident copy was reused); `what` names the tree in a does-not-fit error.
template <class OnBackend, class Tree>
std::shared_ptr<const OnBackend> resident_on_backend(Context& c, const Tree& tree, uint64_t tree_bytes,
                                                     const char* what, uint64_t& uploaded) {
  uploaded = 0;
#if defined(BOUNDTREE_CUDA_BACKEND)
  int device = 0;
  BT_CUDA_CHECK(cudaGetDevice(&device));
  auto cached = std::static_pointer_cast<const ResidentCopy>(tree.traversal_cache.load());
  if (cached && cached->device == device) return std::static_pointer_cast<const OnBackend>(cached->copy);
  require_device_room(what, tree_bytes);
  auto fresh = std::make_shared<const OnBackend>(c, tree);
  c.synchronize();  // the upload is complete before another thread may pick the copy up
  uploaded = fresh->bytes();
  auto entry = std::make_shared<ResidentCopy>();
  entry->device = device;
  entry->copy = fresh;
  tree.traversal_cache.store(std::move(entry));
  return fresh;
#else
  (void)tree_bytes;
  (void)what;
  return std::make_shared<const OnBackend>(c, tree);
#endif
}

// A tree's GPU copy as TreeDeviceArrays (boundtree/trace.h), for the caller's kernels.
template <class OnBackend>
TreeDeviceArrays tree_device_arrays(std::shared_ptr<const OnBackend> copy, const void* nodes, uint64_t num_nodes,
                                    uint64_t node_bytes, const uint32_t* indices, uint64_t num_indices) {
  TreeDeviceArrays a;
#if defined(BOUNDTREE_CUDA_BACKEND)
  BT_CUDA_CHECK(cudaGetDevice(&a.device));
#endif
  a.nodes = nodes;
  a.num_nodes = num_nodes;
  a.node_bytes = node_bytes;
  a.indices = indices;
  a.num_indices = num_indices;
  a.keep = std::move(copy);
  return a;
}

// A build that leaves its tree on the GPU: `copy` becomes the tree's traversal copy on the
// current device, as if its first trace had uploaded it.
template <class OnBackend, class Tree>
void adopt_resident_copy(const Tree& tree, std::shared_ptr<const OnBackend> copy) {
#if defined(BOUNDTREE_CUDA_BACKEND)
  auto entry = std::make_shared<ResidentCopy>();
  BT_CUDA_CHECK(cudaGetDevice(&entry->device));
  entry->copy = std::move(copy);
  tree.traversal_cache.store(std::move(entry));
#else
  (void)tree;
  (void)copy;
#endif
}

}  // namespace BT_BACKEND
}  // namespace boundtree
