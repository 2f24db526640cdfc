// Shared helpers of the nanobind module; each bind_*.cpp registers one part of the API.
#pragma once

#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/pair.h>
#include <nanobind/stl/optional.h>
#include <nanobind/stl/vector.h>

#include <optional>

#include <vector>

#include "boundtree/errors.h"
#include "boundtree/mesh.h"
#include "boundtree/stats.h"

namespace nb = nanobind;

namespace boundtree::py {

// Arrays come in from NumPy (host) or through DLPack from CuPy/PyTorch (host or CUDA device
// memory); device arrays reach the CUDA backend without a copy (MeshView/RayBatch::on_device).
using Vertices = nb::ndarray<const float, nb::shape<-1, 3>, nb::c_contig>;
using Indices = nb::ndarray<const uint32_t, nb::shape<-1, 3>, nb::c_contig>;
using Rays = nb::ndarray<const float, nb::shape<-1, 3>, nb::c_contig>;
using HitDistances = nb::ndarray<float, nb::ndim<1>, nb::c_contig>;
using HitTriangles = nb::ndarray<int32_t, nb::ndim<1>, nb::c_contig>;

// True for CUDA device (or managed) memory; throws for memory no backend reads.
template <class Array>
bool on_device(const Array& a, const char* what) {
  int t = a.device_type();
  if (t == nb::device::cpu::value) return false;
  if (t == nb::device::cuda::value || t == nb::device::cuda_managed::value) return true;
  throw Error(std::string(what) + " is in memory of DLPack device type " + std::to_string(t) +
              " (boundtree reads host and CUDA memory)");
}

inline MeshView mesh_view(const Vertices& v, const Indices& i) {
  bool dv = on_device(v, "vertices"), di = on_device(i, "indices");
  if (dv != di)
    throw InvalidMeshError(std::string("vertices are in ") + (dv ? "GPU" : "host") + " memory but indices in " +
                           (di ? "GPU" : "host") + " memory: pass both from the same place");
  return {v.data(), uint64_t(v.shape(0)), i.data(), uint64_t(i.shape(0)), dv};
}

// Moves a std::vector into a NumPy array without copying.
template <class T>
nb::ndarray<nb::numpy, T> to_numpy(std::vector<T>&& v, std::vector<size_t> shape) {
  auto* owner = new std::vector<T>(std::move(v));
  nb::capsule cap(owner, [](void* p) noexcept { delete static_cast<std::vector<T>*>(p); });
  return nb::ndarray<nb::numpy, T>(owner->data(), shape.size(), shape.data(), cap);
}

nb::dict stats_to_dict(const Stats& s);

void bind_scene(nb::module_& m);
void bind_trace(nb::module_& m);
void bind_trees(nb::module_& m);
void bind_render(nb::module_& m);
void bind_kd_checks(nb::module_& m);
void bind_bvh_checks(nb::module_& m);
void bind_selftest(nb::module_& m);

}  // namespace boundtree::py
