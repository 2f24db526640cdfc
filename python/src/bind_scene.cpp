// Mesh validation, loaders and procedural scenes.
#include "bindings.h"

#include "boundtree/scene.h"

namespace boundtree::py {

namespace {
nb::tuple mesh_to_numpy(Mesh&& mesh) {
  size_t nv = mesh.num_vertices(), nt = mesh.num_triangles();
  auto v = to_numpy(std::move(mesh.vertices), {nv, 3});
  auto i = to_numpy(std::move(mesh.indices), {nt, 3});
  return nb::make_tuple(v, i);
}
}  // namespace

void bind_scene(nb::module_& m) {
  m.def("validate_mesh", [](const Vertices& v, const Indices& i) {
    MeshReport r;
    {
      nb::gil_scoped_release nogil;
      r = validate_mesh(mesh_view(v, i));
    }
    nb::dict d;
    d["triangles"] = r.triangles;
    d["vertices"] = r.vertices;
    d["degenerate"] = r.degenerate;
    d["first_degenerate"] = r.first_degenerate;
    d["bounds_lo"] = nb::make_tuple(r.bounds.lo.x, r.bounds.lo.y, r.bounds.lo.z);
    d["bounds_hi"] = nb::make_tuple(r.bounds.hi.x, r.bounds.hi.y, r.bounds.hi.z);
    return d;
  });
  m.def("load_mesh", [](const std::string& path) {
    Mesh mesh;
    {
      nb::gil_scoped_release nogil;
      mesh = load_mesh(path);
    }
    return mesh_to_numpy(std::move(mesh));
  });
  m.def("make_scene", [](const std::string& name, uint64_t triangles, uint64_t seed) {
    Mesh mesh;
    {
      nb::gil_scoped_release nogil;
      mesh = make_scene(name, triangles, seed);
    }
    return mesh_to_numpy(std::move(mesh));
  });
  m.def("make_animation_frame", [](uint64_t frame, uint64_t frames, uint64_t max_triangles, uint64_t seed) {
    Mesh mesh;
    {
      nb::gil_scoped_release nogil;
      mesh = make_animation_frame(frame, frames, max_triangles, seed);
    }
    return mesh_to_numpy(std::move(mesh));
  }, nb::arg("frame"), nb::arg("frames"), nb::arg("max_triangles"), nb::arg("seed") = 0);
  m.def("scene_names", &scene_names);
}

}  // namespace boundtree::py
