// Shared helpers of the nanobind module; each bind_*.cpp registers one part of the API.
#pragma once

#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/pair.h>
#include <nanobind/stl/vector.h>

#include <vector>

#include "boundtree/mesh.h"
#include "boundtree/stats.h"

namespace nb = nanobind;

namespace boundtree::py {

using Vertices = nb::ndarray<const float, nb::shape<-1, 3>, nb::c_contig, nb::device::cpu>;
using Indices = nb::ndarray<const uint32_t, nb::shape<-1, 3>, nb::c_contig, nb::device::cpu>;
using Rays = nb::ndarray<const float, nb::shape<-1, 3>, nb::c_contig, nb::device::cpu>;

inline MeshView mesh_view(const Vertices& v, const Indices& i) {
  return {v.data(), uint64_t(v.shape(0)), i.data(), uint64_t(i.shape(0))};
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
