// Public entry points: validate, pick a backend, dispatch.
#include <cmath>

#include "api/backend_api.h"
#include "boundtree/errors.h"

namespace boundtree {

bool cuda_backend_compiled() {
#if defined(BOUNDTREE_HAS_CUDA)
  return true;
#else
  return false;
#endif
}

bool cuda_device_available() {
#if defined(BOUNDTREE_HAS_CUDA)
  static int present = -1;
  if (present < 0) present = cuda::device_present() ? 1 : 0;
  return present == 1;
#else
  return false;
#endif
}

Device parse_device(const std::string& name) {
  if (name == "auto" || name.empty()) return Device::Auto;
  if (name == "cpu") return Device::CPU;
  if (name == "cuda" || name == "gpu" || name == "cuda:0") return Device::CUDA;
  throw Error("unknown device '" + name + "' (use auto, cpu or cuda)");
}

Device resolve_device(Device d) {
  if (d == Device::Auto) return cuda_device_available() ? Device::CUDA : Device::CPU;
  if (d == Device::CUDA) {
    if (!cuda_backend_compiled())
      throw BackendError("device 'cuda' asked for, but this build of boundtree has no CUDA backend "
                         "(rebuild with nvcc on PATH, or use device='cpu')");
    if (!cuda_device_available())
      throw BackendError("device 'cuda' asked for, but no CUDA device is present (use device='cpu')");
  }
  return d;
}

const char* device_name(Device d) {
  switch (d) {
    case Device::CPU: return "cpu";
    case Device::CUDA: return "cuda";
    default: return "auto";
  }
}

#if defined(BOUNDTREE_HAS_CUDA)
#define BT_DISPATCH(dev, call) ((dev) == Device::CUDA ? cuda::call : cpu::call)
#else
#define BT_DISPATCH(dev, call) cpu::call
#endif

KdTree build_kdtree(const MeshView& mesh, const KdTreeOptions& options) {
  validate_mesh(mesh);
  if (options.method == "reference") return build_kdtree_reference(mesh, options);
  if (options.method != "gpu")
    throw Error("unknown kd-tree method '" + options.method + "' (use 'gpu' or 'reference')");
  if (options.large_node_threshold < 1 || options.large_node_threshold > 64)
    throw Error("large_node_threshold must be in 1..64 (small nodes keep 64-bit masks), got " +
                std::to_string(options.large_node_threshold));
  if (!(options.traversal_cost >= 0) || !(options.intersection_cost > 0))
    throw Error("traversal_cost must be >= 0 and intersection_cost > 0");
  Device dev = resolve_device(options.device);
  return BT_DISPATCH(dev, build_kdtree(mesh, options));
}

Bvh build_bvh(const MeshView& mesh, const BvhOptions& options) {
  validate_mesh(mesh);
  if (options.method == "reference") return build_bvh_reference(mesh, options);
  if (options.method != "gpu")
    throw Error("unknown BVH method '" + options.method + "' (use 'gpu' or 'reference')");
  if (options.bins < 2 || options.bins > 64) throw Error("bins must be in 2..64, got " + std::to_string(options.bins));
  if (options.max_leaf_size < 1 || options.max_leaf_size > 1024) throw Error("max_leaf_size must be in 1..1024");
  Device dev = resolve_device(options.device);
  return BT_DISPATCH(dev, build_bvh(mesh, options));
}

namespace {
void check_rays(const RayBatch& rays) {
  if (rays.count && (!rays.origins || !rays.directions)) throw Error("ray arrays are missing");
  if (std::isnan(rays.tmin) || std::isnan(rays.tmax)) throw Error("tmin/tmax must not be NaN");
}
}  // namespace

Hits trace_bruteforce(const MeshView& mesh, const RayBatch& rays, Device device) {
  check_rays(rays);
  Device dev = resolve_device(device);
  return BT_DISPATCH(dev, trace_bruteforce(mesh, rays));
}

Hits trace_kdtree(const KdTree& tree, const MeshView& mesh, const RayBatch& rays, Device device) {
  check_rays(rays);
  if (mesh.num_triangles != tree.num_triangles)
    throw Error("mesh has " + std::to_string(mesh.num_triangles) + " triangles but the tree was built over " +
                std::to_string(tree.num_triangles));
  Device dev = resolve_device(device);
  return BT_DISPATCH(dev, trace_kdtree(tree, mesh, rays));
}

Hits trace_bvh(const Bvh& tree, const MeshView& mesh, const RayBatch& rays, Device device) {
  check_rays(rays);
  if (mesh.num_triangles != tree.num_triangles)
    throw Error("mesh has " + std::to_string(mesh.num_triangles) + " triangles but the tree was built over " +
                std::to_string(tree.num_triangles));
  Device dev = resolve_device(device);
  return BT_DISPATCH(dev, trace_bvh(tree, mesh, rays));
}

}  // namespace boundtree
