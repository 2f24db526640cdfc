// Entry points each backend provides (compiled once into boundtree::cpu and, with CUDA,
// once more into boundtree::cuda). The public functions in api.cpp and
// trace/render_api_host.cpp dispatch to them.
#pragma once

#include "boundtree/bvh.h"
#include "boundtree/kdtree.h"
#include "boundtree/trace.h"
#include "trace/render_job.h"

namespace boundtree {

#define BOUNDTREE_BACKEND_ENTRY_POINTS                                                               \
  KdTree build_kdtree(const MeshView& mesh, const KdTreeOptions& options);                           \
  Bvh build_bvh(const MeshView& mesh, const BvhOptions& options);                                    \
  Hits trace_bruteforce(const MeshView& mesh, const RayBatch& rays);                                 \
  Hits trace_kdtree(const KdTree& tree, const MeshView& mesh, const RayBatch& rays);                 \
  Hits trace_bvh(const Bvh& tree, const MeshView& mesh, const RayBatch& rays);                       \
  Image render_bruteforce_job(const MeshView& mesh, const RenderJob& job);                           \
  Image render_kdtree_job(const KdTree& tree, const MeshView& mesh, const RenderJob& job);           \
  Image render_bvh_job(const Bvh& tree, const MeshView& mesh, const RenderJob& job);                 \
  MeshReport validate_mesh_on_backend(const MeshView& mesh);                                         \
  TreeDeviceArrays kdtree_device_arrays(const KdTree& tree);                                         \
  TreeDeviceArrays bvh_device_arrays(const Bvh& tree);                                               \
  int device_count(); /* CUDA: the visible GPUs (0 when none or no driver); CPU: 1 */           \
  inline bool device_present() { return device_count() > 0; }

namespace cpu {
BOUNDTREE_BACKEND_ENTRY_POINTS
}
namespace cuda {
BOUNDTREE_BACKEND_ENTRY_POINTS
}
// Tests only: the backend sources compiled once more with the GPU's warp code run by host
// threads (tests/cpp/warp_emulation.h), to compare whole builds with the CPU backend's.
namespace warp_emulation {
BOUNDTREE_BACKEND_ENTRY_POINTS
}

// Host-side dispatch to a resolved device (host library only: BOUNDTREE_HAS_CUDA is defined
// for the `boundtree` target when the CUDA backend is built, never for the backends).
#if defined(BOUNDTREE_HAS_CUDA)
#define BT_DISPATCH(dev, call) ((dev) == Device::CUDA ? cuda::call : cpu::call)
#else
#define BT_DISPATCH(dev, call) cpu::call
#endif

// Throws Error unless `mesh` has the `tree_triangles` triangles a tree was built over.
void check_tree_matches_mesh(uint64_t tree_triangles, const MeshView& mesh);

// Host-only builders (method="reference").
KdTree build_kdtree_reference(const MeshView& mesh, const KdTreeOptions& options);
Bvh build_bvh_reference(const MeshView& mesh, const BvhOptions& options);

}  // namespace boundtree
