// KdTree and Bvh: build, stats, digest, trace, save/load.
#include "bindings.h"

#include <chrono>
#include <cmath>
#include <cstdint>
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

// Option values, read as the type each option takes: a wrong one is an Error that names the
// option and the value (nb::cast throws a bare std::bad_cast, and casts a negative number to
// unsigned without a word).
std::string value_text(nb::handle v) {
  return std::string(nb::repr(v).c_str()) + " (" + Py_TYPE(v.ptr())->tp_name + ")";
}

bool is_bool(nb::handle v) {
  const std::string type = Py_TYPE(v.ptr())->tp_name;
  return PyBool_Check(v.ptr()) || type == "numpy.bool_" || type == "numpy.bool";
}

int64_t int_option(const std::string& key, nb::handle v, int64_t lo, int64_t hi) {
  int64_t x = 0;
  if (is_bool(v) || !PyIndex_Check(v.ptr()) || !nb::try_cast(v, x) || x < lo || x > hi)
    throw Error(key + " must be an integer in " + std::to_string(lo) + ".." + std::to_string(hi) + ", got " +
                value_text(v));
  return x;
}

uint32_t uint32_option(const std::string& key, nb::handle v) { return uint32_t(int_option(key, v, 0, UINT32_MAX)); }

uint64_t uint64_option(const std::string& key, nb::handle v) { return uint64_t(int_option(key, v, 0, INT64_MAX)); }

// Any real number (ints, floats, NumPy scalars), finite.
double real_option(const std::string& key, nb::handle v) {
  const bool number = !is_bool(v) && !PyUnicode_Check(v.ptr()) && !PyBytes_Check(v.ptr()) &&
                      (PyFloat_Check(v.ptr()) || PyIndex_Check(v.ptr()) || PyObject_HasAttrString(v.ptr(), "__float__"));
  double x = number ? PyFloat_AsDouble(v.ptr()) : 0.0;
  if (number && x == -1.0 && PyErr_Occurred()) {
    PyErr_Clear();
    x = NAN;
  }
  if (!number || !std::isfinite(x)) throw Error(key + " must be a finite number, got " + value_text(v));
  return x;
}

bool bool_option(const std::string& key, nb::handle v) {
  if (!is_bool(v)) throw Error(key + " must be True or False, got " + value_text(v));
  return PyObject_IsTrue(v.ptr()) == 1;
}

std::string string_option(const std::string& key, nb::handle v) {
  if (!PyUnicode_Check(v.ptr())) throw Error(key + " must be a string, got " + value_text(v));
  return nb::cast<std::string>(v);
}

// Worker counts: at least 1.
int64_t worker_count(nb::handle v) { return int_option("workers", v, 1, 4096); }

// device=: "cuda:all" and lists such as "cuda:0,cuda:1" choose CUDA with one worker per
// device (parse_device_list throws BackendError where there is no CUDA device, as 'cuda' does).
// Returns the worker count the string implies, 0 when it implies none.
int64_t device_option(nb::handle v, Device& dev, std::string& name) {
  name = string_option("device", v);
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
    std::string key = string_option("option name", k);
    if (key == "device") list_workers = device_option(v, o.device, device);
    else if (key == "workers") workers = worker_count(v);
    else if (key == "memory_limit") o.memory_limit = uint64_option(key, v);
    else if (key == "method") o.method = string_option(key, v);
    else if (key == "traversal_cost") o.traversal_cost = float(real_option(key, v));
    else if (key == "intersection_cost") o.intersection_cost = float(real_option(key, v));
    else if (key == "large_node_threshold") o.large_node_threshold = uint32_option(key, v);
    else if (key == "empty_space_ratio") o.empty_space_ratio = float(real_option(key, v));
    else if (key == "large_node_sah_bins") o.large_node_sah_bins = uint32_option(key, v);
    else if (key == "exact_leaf_references") o.exact_leaf_references = bool_option(key, v);
    else if (key == "max_depth") o.max_depth = uint32_option(key, v);
    else if (key == "clipped_slot_factor") o.clipped_slot_factor = real_option(key, v);
    else if (key == "small_root_overhead_bytes") o.small_root_overhead_bytes = real_option(key, v);
    else if (key == "freeze_estimator") o.freeze_estimator = bool_option(key, v);
    else if (key == "fail_allocation") o.fail_allocation = int_option(key, v, -1, INT64_MAX);
    else if (key == "profile") o.profile = bool_option(key, v);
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
    std::string key = string_option("option name", k);
    if (key == "device") list_workers = device_option(v, o.device, device);
    else if (key == "memory_limit") o.memory_limit = uint64_option(key, v);
    else if (key == "method") o.method = string_option(key, v);
    else if (key == "out_of_core") {
      std::string s = string_option(key, v);
      if (s == "auto") o.out_of_core = OutOfCore::Auto;
      else if (s == "on" || s == "true") o.out_of_core = OutOfCore::On;
      else if (s == "off" || s == "false") o.out_of_core = OutOfCore::Off;
      else throw Error("out_of_core must be 'auto', True or False, got '" + s + "'");
    }
    else if (key == "traversal_cost") o.traversal_cost = float(real_option(key, v));
    else if (key == "intersection_cost") o.intersection_cost = float(real_option(key, v));
    else if (key == "bins") o.bins = uint32_option(key, v);
    else if (key == "max_leaf_size") o.max_leaf_size = uint32_option(key, v);
    else if (key == "morton_levels") o.morton_levels = uint32_option(key, v);
    else if (key == "splitting_nodes") o.splitting_nodes = uint32_option(key, v);
    else if (key == "workers") workers = worker_count(v);
    else if (key == "overlap_transfers") o.overlap_transfers = bool_option(key, v);
    else if (key == "phase2_max_prims") o.phase2_max_prims = uint64_option(key, v);
    else if (key == "phase1_chunk_tris") o.phase1_chunk_tris = uint64_option(key, v);
    else if (key == "fail_allocation") o.fail_allocation = int_option(key, v, -1, INT64_MAX);
    else if (key == "fail_incore_allocation") o.fail_incore_allocation = int_option(key, v, -1, INT64_MAX);
    else if (key == "profile") o.profile = bool_option(key, v);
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
