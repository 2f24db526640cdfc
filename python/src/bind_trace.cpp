// Brute-force ray casting (the oracle).
#include "bindings.h"

#include "boundtree/errors.h"
#include "boundtree/trace.h"

namespace boundtree::py {

RayBatch ray_batch(const Rays& o, const Rays& d, float tmin, float tmax, bool any_hit,
                   const std::optional<HitDistances>& out_t, const std::optional<HitTriangles>& out_prim) {
  if (o.shape(0) != d.shape(0))
    throw Error("origins has " + std::to_string(o.shape(0)) + " rays but directions has " +
                std::to_string(d.shape(0)));
  RayBatch b;
  b.origins = o.data();
  b.directions = d.data();
  b.count = o.shape(0);
  b.tmin = tmin;
  b.tmax = tmax;
  b.any_hit = any_hit;
  b.on_device = on_device(o, "origins");
  if (on_device(d, "directions") != b.on_device)
    throw Error("origins and directions must both be host arrays or both GPU arrays");
  if (b.on_device) {
    if (!out_t || !out_prim) throw Error("GPU rays need GPU arrays for the hits (out_t, out_prim)");
    if (!on_device(*out_t, "out_t") || !on_device(*out_prim, "out_prim"))
      throw Error("GPU rays need their hit arrays in GPU memory too");
    if (out_t->shape(0) != b.count || out_prim->shape(0) != b.count)
      throw Error("hit arrays must have one entry per ray (" + std::to_string(b.count) + ")");
    b.out_t = out_t->data();
    b.out_prim = out_prim->data();
  }
  return b;
}

// (t, prim, stats): NumPy arrays for host rays; None, None where the hits went to the
// caller's GPU arrays.
nb::tuple hits_to_numpy(Hits&& h, bool on_device) {
  if (on_device) return nb::make_tuple(nb::none(), nb::none(), stats_to_dict(h.stats));
  size_t n = h.t.size();
  Stats s = h.stats;
  auto t = to_numpy(std::move(h.t), {n});
  auto p = to_numpy(std::move(h.prim), {n});
  return nb::make_tuple(t, p, stats_to_dict(s));
}

void bind_trace(nb::module_& m) {
  m.def("trace_bruteforce", [](const Vertices& v, const Indices& i, const Rays& o, const Rays& d, float tmin,
                               float tmax, bool any_hit, const std::string& device,
                               std::optional<HitDistances> out_t, std::optional<HitTriangles> out_prim) {
    RayBatch b = ray_batch(o, d, tmin, tmax, any_hit, out_t, out_prim);
    Device dev = parse_device(device);
    Hits h;
    {
      nb::gil_scoped_release nogil;
      h = trace_bruteforce(mesh_view(v, i), b, dev);
    }
    return hits_to_numpy(std::move(h), b.on_device);
  }, nb::arg("vertices"), nb::arg("indices"), nb::arg("origins"), nb::arg("directions"), nb::arg("tmin"),
     nb::arg("tmax"), nb::arg("any_hit"), nb::arg("device"), nb::arg("out_t") = nb::none(),
     nb::arg("out_prim") = nb::none());
}

}  // namespace boundtree::py
