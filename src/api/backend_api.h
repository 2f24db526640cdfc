// Entry points each backend provides (compiled once into boundtree::cpu and, with CUDA,
// once more into boundtree::cuda). The public functions in api.cpp dispatch to them.
#pragma once

#include "boundtree/bvh.h"
#include "boundtree/kdtree.h"
#include "boundtree/trace.h"

namespace boundtree {

#define BOUNDTREE_BACKEND_ENTRY_POINTS                                                               \
  KdTree build_kdtree(const MeshView& mesh, const KdTreeOptions& options);                           \
  Bvh build_bvh(const MeshView& mesh, const BvhOptions& options);                                    \
  Hits trace_bruteforce(const MeshView& mesh, const RayBatch& rays);                                 \
  Hits trace_kdtree(const KdTree& tree, const MeshView& mesh, const RayBatch& rays);                 \
  Hits trace_bvh(const Bvh& tree, const MeshView& mesh, const RayBatch& rays);                       \
  bool device_present();

namespace cpu {
BOUNDTREE_BACKEND_ENTRY_POINTS
}
namespace cuda {
BOUNDTREE_BACKEND_ENTRY_POINTS
}

// Host-only builders (method="reference").
KdTree build_kdtree_reference(const MeshView& mesh, const KdTreeOptions& options);
Bvh build_bvh_reference(const MeshView& mesh, const BvhOptions& options);

}  // namespace boundtree
