// BVH invariant checks exposed for tests: _core.check_bvh(tree, vertices, indices) -> dict.
#include "bindings.h"

#include "boundtree/bvh.h"
#include "bvh/bvh_host.h"

namespace boundtree::py {
void bind_bvh_checks(nb::module_& m) {
  m.def("check_bvh", [](const Bvh& t, const Vertices& v, const Indices& i) {
    BvhCheckReport r = check_bvh(t, mesh_view(v, i));
    nb::dict d;
    d["ok"] = r.ok;
    d["errors"] = r.errors;
    d["nodes"] = r.nodes;
    d["leaves"] = r.leaves;
    d["depth"] = r.depth;
    d["reachable_prims"] = r.reachable_prims;
    d["expected_prims"] = r.expected_prims;
    d["max_leaf"] = r.max_leaf;
    d["reached_nodes"] = r.reached_nodes;
    return d;
  }, nb::arg("tree"), nb::arg("vertices"), nb::arg("indices"));
}
}  // namespace boundtree::py
