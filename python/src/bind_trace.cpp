// Brute-force ray casting (the oracle).
#include "bindings.h"

#include "boundtree/errors.h"
#include "boundtree/trace.h"

namespace boundtree::py {

RayBatch ray_batch(const Rays& o, const Rays& d, float tmin, float tmax, bool any_hit) {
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
  return b;
}

nb::tuple hits_to_numpy(Hits&& h) {
  size_t n = h.t.size();
  Stats s = h.stats;
  auto t = to_numpy(std::move(h.t), {n});
  auto p = to_numpy(std::move(h.prim), {n});
  return nb::make_tuple(t, p, stats_to_dict(s));
}

void bind_trace(nb::module_& m) {
  m.def("trace_bruteforce", [](const Vertices& v, const Indices& i, const Rays& o, const Rays& d, float tmin,
                               float tmax, bool any_hit, const std::string& device) {
    RayBatch b = ray_batch(o, d, tmin, tmax, any_hit);
    Device dev = parse_device(device);
    Hits h;
    {
      nb::gil_scoped_release nogil;
      h = trace_bruteforce(mesh_view(v, i), b, dev);
    }
    return hits_to_numpy(std::move(h));
  });
}

}  // namespace boundtree::py
