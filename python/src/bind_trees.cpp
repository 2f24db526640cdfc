// KdTree and Bvh: build, stats, digest, trace, save/load.
#include "bindings.h"

#include <chrono>
#include <cstring>
#include <nanobind/stl/function.h>

#include "boundtree/errors.h"
#include "boundtree/trace.h"
#include "boundtree/tree_io.h"

namespace boundtree::py {

RayBatch ray_batch(const Rays& o, const Rays& d, float tmin, float tmax, bool any_hit,
                   const std::optional<HitDistances>& out_t, const std::optional<HitTriangles>& out_prim);
nb::tuple hits_to_numpy(Hits&& h, bool on_device);

namespace {

[[noreturn]] void unknown_option(const std::string& tree, const std::string& key) {
  throw Error("unknown " + tree + " option '" + key + "'");
}

ProgressFn progress_from(nb::handle f) {
  if (f.is_none()) return {};
  nb::object fn = nb::borrow(f);
  return [fn](const char* phase, double frac) {
    nb::gil_scoped_acquire gil;
    fn(std::string(phase), frac);
  };
}

// Worker counts: at least 1 (nb::cast of a negative number to unsigned is no clear error).
int64_t worker_count(nb::handle v) {
  int64_t w = nb::cast<int64_t>(v);
  if (w < 1 || w > 4096) throw Error("workers must be in 1..4096, got " + std::to_string(w));
  return w;
}

// device=: "cuda:all" and lists such as "cuda:0,cuda:1" choose CUDA with one worker per
// device (parse_device_list throws BackendError where there is no CUDA device, as 'cuda' does).
// Returns the worker count the string implies, 0 when it implies none.
int64_t device_option(nb::handle v, Device& dev, std::string& name) {
  name = nb::cast<std::string>(v);
  dev = parse_device(name);
  if (!is_device_list(name)) return 0;
  return int64_t(parse_device_list(name).size());
}

// An explicit workers= must agree with a device list.
int64_t merge_workers(int64_t explicit_workers, int64_t list_workers, const std::string& device) {
  if (list_workers == 0) return explicit_workers;
  if (explicit_workers && explicit_workers != list_workers)
    throw Error("workers=" + std::to_string(explicit_workers) + " contradicts device='" + device + "' (" +
                std::to_string(list_workers) + " device" + (list_workers == 1 ? "" : "s") +
                "; one worker per device)");
  return list_workers;
}

KdTreeOptions kd_options(const nb::dict& kw) {
  KdTreeOptions o;
  int64_t workers = 0, list_workers = 0;
  std::string device;
  for (auto [k, v] : kw) {
    std::string key = nb::cast<std::string>(k);
    if (key == "device") list_workers = device_option(v, o.device, device);
    else if (key == "workers") workers = worker_count(v);
    else if (key == "memory_limit") o.memory_limit = nb::cast<uint64_t>(v);
    else if (key == "method") o.method = nb::cast<std::string>(v);
    else if (key == "traversal_cost") o.traversal_cost = nb::cast<float>(v);
    else if (key == "intersection_cost") o.intersection_cost = nb::cast<float>(v);
    else if (key == "large_node_threshold") o.large_node_threshold = nb::cast<uint32_t>(v);
    else if (key == "empty_space_ratio") o.empty_space_ratio = nb::cast<float>(v);
    else if (key == "large_node_sah_bins") o.large_node_sah_bins = nb::cast<uint32_t>(v);
    else if (key == "exact_leaf_references") o.exact_leaf_references = nb::cast<bool>(v);
    else if (key == "max_depth") o.max_depth = nb::cast<uint32_t>(v);
    else if (key == "clipped_slot_factor") o.clipped_slot_factor = nb::cast<double>(v);
    else if (key == "small_root_overhead_bytes") o.small_root_overhead_bytes = nb::cast<double>(v);
    else if (key == "freeze_estimator") o.freeze_estimator = nb::cast<bool>(v);
    else if (key == "fail_allocation") o.fail_allocation = nb::cast<int64_t>(v);
    else if (key == "profile") o.profile = nb::cast<bool>(v);
    else if (key == "progress") o.progress = progress_from(v);
    else unknown_option("kd-tree", key);
  }
  workers = merge_workers(workers, list_workers, device);
  if (workers) o.workers = uint32_t(workers);
  return o;
}

BvhOptions bvh_options(const nb::dict& kw) {
  BvhOptions o;
  int64_t workers = 0, list_workers = 0;
  std::string device;
  for (auto [k, v] : kw) {
    std::string key = nb::cast<std::string>(k);
    if (key == "device") list_workers = device_option(v, o.device, device);
    else if (key == "memory_limit") o.memory_limit = nb::cast<uint64_t>(v);
    else if (key == "method") o.method = nb::cast<std::string>(v);
    else if (key == "out_of_core") {
      std::string s = nb::cast<std::string>(v);
      if (s == "auto") o.out_of_core = OutOfCore::Auto;
      else if (s == "on" || s == "true") o.out_of_core = OutOfCore::On;
      else if (s == "off" || s == "false") o.out_of_core = OutOfCore::Off;
      else throw Error("out_of_core must be 'auto', True or False, got '" + s + "'");
    }
    else if (key == "traversal_cost") o.traversal_cost = nb::cast<float>(v);
    else if (key == "intersection_cost") o.intersection_cost = nb::cast<float>(v);
    else if (key == "bins") o.bins = nb::cast<uint32_t>(v);
    else if (key == "max_leaf_size") o.max_leaf_size = nb::cast<uint32_t>(v);
    else if (key == "morton_levels") o.morton_levels = nb::cast<uint32_t>(v);
    else if (key == "splitting_nodes") o.splitting_nodes = nb::cast<uint32_t>(v);
    else if (key == "workers") workers = worker_count(v);
    else if (key == "overlap_transfers") o.overlap_transfers = nb::cast<bool>(v);
    else if (key == "phase2_max_prims") o.phase2_max_prims = nb::cast<uint64_t>(v);
    else if (key == "phase1_chunk_tris") o.phase1_chunk_tris = nb::cast<uint64_t>(v);
    else if (key == "fail_allocation") o.fail_allocation = nb::cast<int64_t>(v);
    else if (key == "fail_incore_allocation") o.fail_incore_allocation = nb::cast<int64_t>(v);
    else if (key == "profile") o.profile = nb::cast<bool>(v);
    else if (key == "progress") o.progress = progress_from(v);
    else unknown_option("BVH", key);
  }
  workers = merge_workers(workers, list_workers, device);
  if (workers) o.workers = int(workers);
  return o;
}

// Holds a tree's GPU copy alive for the Python views of it (boundtree.trees.Bvh.device_arrays).
struct DeviceMemory {
  std::shared_ptr<const void> keep;
};

// (device, node pointer, nodes, node bytes, index pointer, indices, keep-alive) of a tree's GPU
// copy, made (an upload, where there is none yet) without the GIL.
template <class Tree>
nb::tuple device_arrays_tuple(const Tree& t, TreeDeviceArrays (*get)(const Tree&)) {
  TreeDeviceArrays a;
  {
    nb::gil_scoped_release nogil;
    a = get(t);
  }
  return nb::make_tuple(a.device, uintptr_t(a.nodes), a.num_nodes, a.node_bytes, uintptr_t(a.indices), a.num_indices,
                        DeviceMemory{std::move(a.keep)});
}

}  // namespace

void bind_trees(nb::module_& m) {
  nb::class_<DeviceMemory>(m, "_DeviceMemory");
  nb::class_<KdTree>(m, "KdTree")
      .def_prop_ro("stats", [](const KdTree& t) { return stats_to_dict(t.stats); })
      .def_ro("num_triangles", &KdTree::num_triangles)
      .def("digest", &KdTree::digest)
      .def("sah_cost", &KdTree::sah_cost)
      .def("nodes", [](const KdTree& t) {
        std::vector<uint32_t> w(t.nodes.size() * 2);
        std::memcpy(w.data(), t.nodes.data(), w.size() * 4);
        return to_numpy(std::move(w), {t.nodes.size(), 2});
      })
      .def("leaf_indices", [](const KdTree& t) { return to_numpy(std::vector<uint32_t>(t.leaf_indices.begin(), t.leaf_indices.end()), {t.leaf_indices.size()}); })
      .def("bounds", [](const KdTree& t) {
        return nb::make_tuple(nb::make_tuple(t.bounds.lo.x, t.bounds.lo.y, t.bounds.lo.z),
                              nb::make_tuple(t.bounds.hi.x, t.bounds.hi.y, t.bounds.hi.z));
      })
      .def("trace", [](const KdTree& t, const Vertices& v, const Indices& i, const Rays& o, const Rays& d,
                       float tmin, float tmax, bool any_hit, const std::string& device,
                       std::optional<HitDistances> out_t, std::optional<HitTriangles> out_prim) {
        RayBatch b = ray_batch(o, d, tmin, tmax, any_hit, out_t, out_prim);
        Device dev = parse_device(device);
        Hits h;
        {
          nb::gil_scoped_release nogil;
          h = trace_kdtree(t, mesh_view(v, i), b, dev);
        }
        return hits_to_numpy(std::move(h), b.on_device);
      }, nb::arg("vertices"), nb::arg("indices"), nb::arg("origins"), nb::arg("directions"), nb::arg("tmin"),
         nb::arg("tmax"), nb::arg("any_hit"), nb::arg("device"), nb::arg("out_t") = nb::none(),
         nb::arg("out_prim") = nb::none())
      .def("release_device_copy", [](KdTree& t) { t.traversal_cache.reset(); })
      .def("device_arrays", [](const KdTree& t) { return device_arrays_tuple(t, &kdtree_device_arrays); })
      .def("save", [](const KdTree& t, const std::string& path) { save_kdtree(t, path); });

  nb::class_<Bvh>(m, "Bvh")
      .def_prop_ro("stats", [](const Bvh& t) { return stats_to_dict(t.stats); })
      .def_ro("num_triangles", &Bvh::num_triangles)
      .def("digest", &Bvh::digest)
      .def("sah_cost", &Bvh::sah_cost)
      .def("nodes", [](const Bvh& t) {
        const HostVector<BvhNode>& nodes = t.nodes();
        std::vector<float> boxes(nodes.size() * 6);
        std::vector<uint32_t> links(nodes.size() * 2);
        for (size_t k = 0; k < nodes.size(); ++k) {
          const BvhNode& n = nodes[k];
          float* b = &boxes[6 * k];
          b[0] = n.box.lo.x; b[1] = n.box.lo.y; b[2] = n.box.lo.z;
          b[3] = n.box.hi.x; b[4] = n.box.hi.y; b[5] = n.box.hi.z;
          links[2 * k] = n.first;
          links[2 * k + 1] = n.count;
        }
        size_t n = nodes.size();
        return nb::make_tuple(to_numpy(std::move(boxes), {n, 6}), to_numpy(std::move(links), {n, 2}));
      })
      .def("timeline", [](const Bvh& t) {
        nb::list out;
        for (const BvhTimelineEvent& e : t.timeline) {
          nb::dict d;
          d["what"] = e.what;
          d["batch"] = e.batch;
          d["start_ms"] = e.start_ms;
          d["end_ms"] = e.end_ms;
          d["bytes"] = e.bytes;
          out.append(d);
        }
        return out;
      })
      .def("prim_indices", [](const Bvh& t) {
        const HostVector<uint32_t>& ids = t.prim_indices();
        return to_numpy(std::vector<uint32_t>(ids.begin(), ids.end()), {ids.size()});
      })
      .def("trace", [](const Bvh& t, const Vertices& v, const Indices& i, const Rays& o, const Rays& d,
                       float tmin, float tmax, bool any_hit, const std::string& device,
                       std::optional<HitDistances> out_t, std::optional<HitTriangles> out_prim) {
        RayBatch b = ray_batch(o, d, tmin, tmax, any_hit, out_t, out_prim);
        Device dev = parse_device(device);
        Hits h;
        {
          nb::gil_scoped_release nogil;
          h = trace_bvh(t, mesh_view(v, i), b, dev);
        }
        return hits_to_numpy(std::move(h), b.on_device);
      }, nb::arg("vertices"), nb::arg("indices"), nb::arg("origins"), nb::arg("directions"), nb::arg("tmin"),
         nb::arg("tmax"), nb::arg("any_hit"), nb::arg("device"), nb::arg("out_t") = nb::none(),
         nb::arg("out_prim") = nb::none())
      .def("release_device_copy", [](Bvh& t) { t.release_device_copy(); })
      .def("device_arrays", [](const Bvh& t) { return device_arrays_tuple(t, &bvh_device_arrays); })
      .def("fetch_host_arrays", [](const Bvh& t) {
        // ms to bring a tree still only on the GPU into host memory (0 where it is there).
        nb::gil_scoped_release nogil;
        const auto t0 = std::chrono::steady_clock::now();
        t.nodes();
        return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
      })
      .def("save", [](const Bvh& t, const std::string& path) { save_bvh(t, path); });

  m.def("build_kdtree", [](const Vertices& v, const Indices& i, const nb::dict& kw) {
    KdTreeOptions o = kd_options(kw);
    MeshView mv = mesh_view(v, i);
    nb::gil_scoped_release nogil;
    return build_kdtree(mv, o);
  });
  m.def("build_bvh", [](const Vertices& v, const Indices& i, const nb::dict& kw) {
    BvhOptions o = bvh_options(kw);
    MeshView mv = mesh_view(v, i);
    nb::gil_scoped_release nogil;
    return build_bvh(mv, o);
  });
  m.def("saved_tree_kind", &saved_tree_kind);
  m.def("load_kdtree", &load_kdtree);
  m.def("load_bvh", &load_bvh);
}

}  // namespace boundtree::py
