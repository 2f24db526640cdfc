// Kd-tree invariant checks exposed for tests: _core.check_kdtree(tree, vertices, indices).
#include "bindings.h"

#include "boundtree/kd_checks.h"

namespace boundtree::py {
void bind_kd_checks(nb::module_& m) {
  m.def(
      "check_kdtree",
      [](const KdTree& t, const Vertices& v, const Indices& i, int max_examples) {
        KdCheckReport r;
        {
          nb::gil_scoped_release nogil;
          r = check_kdtree(t, mesh_view(v, i), max_examples);
        }
        nb::dict d;
        d["ok"] = r.ok();
        d["nodes"] = r.nodes;
        d["reachable_nodes"] = r.reachable_nodes;
        d["unreachable_nodes"] = r.unreachable_nodes;
        d["leaves"] = r.leaves;
        d["inner_nodes"] = r.inner_nodes;
        d["references"] = r.references;
        d["max_depth"] = r.max_depth;
        d["structure_errors"] = r.structure_errors;
        d["bad_references"] = r.bad_references;
        d["box_only_references"] = r.box_only_references;
        d["degenerate_references"] = r.degenerate_references;
        d["missing_references"] = r.missing_references;
        d["unreachable_triangles"] = r.unreachable_triangles;
        d["sah_cost"] = r.sah_cost;
        d["examples"] = r.examples;
        return d;
      },
      nb::arg("tree"), nb::arg("vertices"), nb::arg("indices"), nb::arg("max_examples") = 8,
      "Checks a kd-tree's invariants against its mesh; counts of violations and the first examples.");
}
}  // namespace boundtree::py
