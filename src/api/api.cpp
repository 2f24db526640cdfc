// Public entry points: validate, pick a backend, dispatch.
#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#if defined(BOUNDTREE_HAS_CUDA)
#include <cuda_runtime_api.h>
#endif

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
  static const bool present = cuda::device_present();  // thread-safe once (traces run without the GIL)
  return present;
#else
  return false;
#endif
}

int cuda_device_count() {
#if defined(BOUNDTREE_HAS_CUDA)
  return cuda_device_available() ? cuda::device_count() : 0;
#else
  return 0;
#endif
}

uint64_t cuda_thread_stack_bytes() {
#if defined(BOUNDTREE_HAS_CUDA)
  if (!cuda_device_available()) return 0;
  size_t bytes = 0;
  if (cudaDeviceGetLimit(&bytes, cudaLimitStackSize) != cudaSuccess) { cudaGetLastError(); return 0; }
  return bytes;
#else
  return 0;
#endif
}

namespace {

[[noreturn]] void bad_device(const std::string& name, const std::string& why) {
  throw Error("unknown device '" + name + "'" + (why.empty() ? "" : " (" + why + ")") +
              " (use auto, cpu, cuda, cuda:all or a list such as cuda:0,cuda:1)");
}

// Syntax only. Returns false for "auto"/"cpu"; true for a CUDA string, with `all` set for
// "cuda:all" and `ordinals` holding the listed devices otherwise.
bool parse_cuda_spec(const std::string& name, bool& all, std::vector<int>& ordinals) {
  all = false;
  ordinals.clear();
  if (name == "auto" || name.empty() || name == "cpu") return false;
  if (name == "cuda" || name == "gpu") { ordinals.push_back(0); return true; }
  if (name == "cuda:all") { all = true; return true; }
  size_t pos = 0;
  while (true) {
    size_t comma = name.find(',', pos);
    std::string item = name.substr(pos, comma == std::string::npos ? std::string::npos : comma - pos);
    // Spaces around list items are harmless ("cuda:0, cuda:1").
    size_t a = item.find_first_not_of(' '), b = item.find_last_not_of(' ');
    item = a == std::string::npos ? std::string() : item.substr(a, b - a + 1);
    if (item.size() < 6 || item.compare(0, 5, "cuda:") != 0) bad_device(name, item.empty() ? "empty list item" : "");
    std::string num = item.substr(5);
    if (num.size() > 4 || num.find_first_not_of("0123456789") != std::string::npos)
      bad_device(name, "'" + item + "' is not cuda:<ordinal>");
    int k = std::stoi(num);
    if (std::find(ordinals.begin(), ordinals.end(), k) != ordinals.end())
      bad_device(name, "cuda:" + std::to_string(k) + " is listed twice");
    ordinals.push_back(k);
    if (comma == std::string::npos) break;
    pos = comma + 1;
  }
  // Builds take their devices by worker index (worker w on device w): a list must be a
  // permutation of 0..k-1, else it would silently run on other GPUs than it names.
  for (int k : ordinals)
    if (k >= int(ordinals.size()))
      bad_device(name, "device lists must name cuda:0..cuda:" + std::to_string(ordinals.size() - 1) +
                           "; choose other GPUs with CUDA_VISIBLE_DEVICES");
  return true;
}

// The SAH's costs (both trees, every method): finite, so that every cost compares.
void check_costs(float traversal_cost, float intersection_cost) {
  if (!(traversal_cost >= 0.f && std::isfinite(traversal_cost)) ||
      !(intersection_cost > 0.f && std::isfinite(intersection_cost)))
    throw Error("traversal_cost must be finite and >= 0 and intersection_cost finite and > 0, got " +
                std::to_string(traversal_cost) + " and " + std::to_string(intersection_cost));
}

}  // namespace

Device parse_device(const std::string& name) {
  bool all;
  std::vector<int> ord;
  if (name == "cpu") return Device::CPU;
  return parse_cuda_spec(name, all, ord) ? Device::CUDA : Device::Auto;
}

bool is_device_list(const std::string& name) {
  return name == "cuda:all" || name.find(',') != std::string::npos;
}

std::vector<int> parse_device_list(const std::string& name) {
  bool all;
  std::vector<int> ord;
  if (!parse_cuda_spec(name, all, ord)) return {};
  if (!cuda_backend_compiled())
    throw BackendError("device '" + name + "' asked for, but this build of boundtree has no CUDA backend "
                       "(rebuild with nvcc on PATH, or use device='cpu')");
  const int n = cuda_device_count();
  if (n == 0)
    throw BackendError("device '" + name + "' asked for, but no CUDA device is present (use device='cpu')");
  if (all) {
    for (int k = 0; k < n; ++k) ord.push_back(k);
    return ord;
  }
  for (int k : ord)
    if (k >= n)
      throw BackendError("device '" + name + "' names cuda:" + std::to_string(k) + ", but only " +
                         std::to_string(n) + " CUDA device" + (n == 1 ? " is" : "s are") + " visible");
  return ord;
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

KdTree build_kdtree(const MeshView& mesh, const KdTreeOptions& options) {
  validate_mesh(mesh);
  check_costs(options.traversal_cost, options.intersection_cost);
  if (options.method == "reference") return build_kdtree_reference(mesh, options);
  if (options.method != "gpu")
    throw Error("unknown kd-tree method '" + options.method + "' (use 'gpu' or 'reference')");
  if (options.large_node_threshold < 1 || options.large_node_threshold > 64)
    throw Error("large_node_threshold must be in 1..64 (small nodes keep 64-bit masks), got " +
                std::to_string(options.large_node_threshold));
  if (options.large_node_sah_bins == 1 || options.large_node_sah_bins > 64)
    throw Error("large_node_sah_bins must be 0 (spatial median) or in 2..64, got " +
                std::to_string(options.large_node_sah_bins));
  if (!(options.empty_space_ratio >= 0.f && options.empty_space_ratio <= 1.f))
    throw Error("empty_space_ratio must be in [0, 1], got " + std::to_string(options.empty_space_ratio));
  if (options.max_depth > 60)
    throw Error("max_depth must be at most 60 (0: the default depth limit), got " + std::to_string(options.max_depth));
  if (!(options.clipped_slot_factor >= 1.0 && options.clipped_slot_factor <= 16.0))
    throw Error("clipped_slot_factor must be in [1, 16] (slots per triangle), got " +
                std::to_string(options.clipped_slot_factor));
  if (!(options.small_root_overhead_bytes >= 0.0 && options.small_root_overhead_bytes <= 1e9))
    throw Error("small_root_overhead_bytes must be in [0, 1e9] (0: the default start), got " +
                std::to_string(options.small_root_overhead_bytes));
  Device dev = resolve_device(options.device);
  return BT_DISPATCH(dev, build_kdtree(mesh, options));
}

Bvh build_bvh(const MeshView& mesh, const BvhOptions& options) {
  validate_mesh(mesh);
  check_costs(options.traversal_cost, options.intersection_cost);
  if (options.method == "reference") return build_bvh_reference(mesh, options);
  if (options.method != "gpu")
    throw Error("unknown BVH method '" + options.method + "' (use 'gpu' or 'reference')");
  if (options.bins < 2 || options.bins > 64) throw Error("bins must be in 2..64, got " + std::to_string(options.bins));
  if (options.max_leaf_size < 1 || options.max_leaf_size > 1024)
    throw Error("max_leaf_size must be in 1..1024, got " + std::to_string(options.max_leaf_size));
  if (options.morton_levels > 63)
    throw Error("morton_levels must be at most 63 (the Morton codes' bits; 0: automatic), got " +
                std::to_string(options.morton_levels));
  Device dev = resolve_device(options.device);
  return BT_DISPATCH(dev, build_bvh(mesh, options));
}

namespace {
void check_rays(const RayBatch& rays) {
  if (rays.count && (!rays.origins || !rays.directions)) throw Error("ray arrays are missing");
  if (std::isnan(rays.tmin) || std::isnan(rays.tmax)) throw Error("tmin/tmax must not be NaN");
}
}  // namespace

void check_tree_matches_mesh(uint64_t tree_triangles, const MeshView& mesh) {
  if (mesh.num_triangles != tree_triangles)
    throw Error("mesh has " + std::to_string(mesh.num_triangles) + " triangles but the tree was built over " +
                std::to_string(tree_triangles));
}

Hits trace_bruteforce(const MeshView& mesh, const RayBatch& rays, Device device) {
  check_rays(rays);
  Device dev = resolve_device(device);
  return BT_DISPATCH(dev, trace_bruteforce(mesh, rays));
}

namespace {
// device="auto" traces on the GPU when the tree fits its free memory. When it does not (the
// GPU holds other data), host arrays are traced on the CPU instead and the stats say so
// (gpu_fallback = 1, with the tree's bytes and the room the GPU had); device="cuda" keeps
// the MemoryLimitError. GPU arrays cannot move to the CPU unasked: they keep the error too.
template <class Gpu, class Cpu>
Hits trace_auto(Device asked, const MeshView& mesh, const RayBatch& rays, Gpu gpu, Cpu cpu_trace) {
  Device dev = resolve_device(asked);
  if (dev == Device::CPU) return cpu_trace();
  try {
    Hits h = gpu();
    h.stats.set("gpu_fallback", 0);
    return h;
  } catch (const MemoryLimitError& e) {
    if (asked != Device::Auto || mesh.on_device || rays.on_device) throw;
    Hits h = cpu_trace();
    h.stats.set("gpu_fallback", 1);
    h.stats.set("gpu_needed_bytes", double(e.required_bytes));
    return h;
  }
}
}  // namespace

Hits trace_kdtree(const KdTree& tree, const MeshView& mesh, const RayBatch& rays, Device device) {
  check_rays(rays);
  check_tree_matches_mesh(tree.num_triangles, mesh);
  return trace_auto(device, mesh, rays, [&] { return BT_DISPATCH(Device::CUDA, trace_kdtree(tree, mesh, rays)); },
                    [&] { return cpu::trace_kdtree(tree, mesh, rays); });
}

namespace {
void require_cuda_for_device_arrays() {
#if defined(BOUNDTREE_HAS_CUDA)
  if (cuda::device_present()) return;
#endif
  throw Error("a tree's GPU arrays need a CUDA device (none is present, or this build has no CUDA backend)");
}
}  // namespace

TreeDeviceArrays kdtree_device_arrays(const KdTree& tree) {
  require_cuda_for_device_arrays();
  return BT_DISPATCH(Device::CUDA, kdtree_device_arrays(tree));
}

TreeDeviceArrays bvh_device_arrays(const Bvh& tree) {
  require_cuda_for_device_arrays();
  return BT_DISPATCH(Device::CUDA, bvh_device_arrays(tree));
}

Hits trace_bvh(const Bvh& tree, const MeshView& mesh, const RayBatch& rays, Device device) {
  check_rays(rays);
  check_tree_matches_mesh(tree.num_triangles, mesh);
  return trace_auto(device, mesh, rays, [&] { return BT_DISPATCH(Device::CUDA, trace_bvh(tree, mesh, rays)); },
                    [&] { return cpu::trace_bvh(tree, mesh, rays); });
}

}  // namespace boundtree
