// Kd-tree invariant checker: structure, references vs cells (exact triangle-box overlap by
// the separating axis theorem, in double: core/tri_box_overlap.h), completeness of every
// leaf, reachability, SAH.
//
// Tolerances: eps = 1e-5 * scale, scale = the largest |coordinate| or extent of the root box.
// (a) a reference must touch its cell grown by eps; (b) a triangle touching the cell shrunk
// by min(eps, extent/4) per axis must be referenced. Cells of zero extent on an axis where
// the root has positive extent have no interior and are not checked by (b).
#include <algorithm>
#include <cmath>
#include <vector>

#include "boundtree/errors.h"
#include "boundtree/kd_checks.h"
#include "core/tri_box_overlap.h"
#include "core/triangle.h"

namespace boundtree {
namespace {

struct LeafInfo {
  uint32_t node;
  Aabb cell;
};

bool boxes_touch(const Aabb& a, const Aabb& b, double eps) {
  for (int k = 0; k < 3; ++k)
    if (double(a.lo[k]) > double(b.hi[k]) + eps || double(a.hi[k]) < double(b.lo[k]) - eps) return false;
  return true;
}

}  // namespace

KdCheckReport check_kdtree(const KdTree& tree, const MeshView& mesh, int max_examples) {
  KdCheckReport r;
  r.nodes = tree.nodes.size();
  auto example = [&](const std::string& s) {
    if (int(r.examples.size()) < max_examples) r.examples.push_back(s);
  };
  if (mesh.num_triangles != tree.num_triangles) {
    ++r.structure_errors;
    example("tree was built over " + std::to_string(tree.num_triangles) + " triangles, mesh has " +
            std::to_string(mesh.num_triangles));
    r.sah_cost = NAN;
    return r;
  }
  require_host_mesh(mesh, "the kd-tree invariant check");
  TriangleArrays tris{mesh.vertices, mesh.indices, mesh.num_triangles};
  std::vector<uint8_t> degenerate(mesh.num_triangles, 0);
  for (uint64_t i = 0; i < mesh.num_triangles; ++i) {
    Vec3 a, b, c;
    tris.get(i, a, b, c);
    degenerate[i] = triangle_is_degenerate(a, b, c) ? 1 : 0;
  }
  if (tree.nodes.empty()) {
    uint64_t live = 0;
    for (uint8_t d : degenerate) live += d ? 0 : 1;
    r.unreachable_triangles = live;
    if (live) example("tree has no nodes but the mesh has " + std::to_string(live) + " non-degenerate triangles");
    return r;
  }

  // ---- (d) structure -------------------------------------------------------------------------
  std::vector<uint8_t> seen(tree.nodes.size(), 0);
  std::vector<LeafInfo> leaves;
  struct Item { uint32_t node, depth; Aabb cell; };
  std::vector<Item> stack{{0, 0, tree.bounds}};
  while (!stack.empty()) {
    Item it = stack.back();
    stack.pop_back();
    if (seen[it.node]) {
      ++r.structure_errors;
      example("node " + std::to_string(it.node) + " is reached twice (cycle or shared child)");
      continue;
    }
    seen[it.node] = 1;
    ++r.reachable_nodes;
    r.max_depth = std::max<uint64_t>(r.max_depth, it.depth);
    const KdNode& n = tree.nodes[it.node];
    if (n.is_leaf()) {
      ++r.leaves;
      if (uint64_t(n.first()) + n.count() > tree.leaf_indices.size()) {
        ++r.structure_errors;
        example("leaf " + std::to_string(it.node) + " range [" + std::to_string(n.first()) + ", +" +
                std::to_string(n.count()) + ") runs past leaf_indices (" + std::to_string(tree.leaf_indices.size()) + ")");
        continue;
      }
      leaves.push_back({it.node, it.cell});
      continue;
    }
    ++r.inner_nodes;
    uint64_t left = n.left();
    if (left == 0 || left + 1 >= tree.nodes.size()) {
      ++r.structure_errors;
      example("node " + std::to_string(it.node) + " has children " + std::to_string(left) + ", " +
              std::to_string(left + 1) + " out of range (" + std::to_string(tree.nodes.size()) + " nodes)");
      continue;
    }
    int a = n.axis();
    float s = n.split();
    if (!(s >= it.cell.lo[a] && s <= it.cell.hi[a])) {
      ++r.structure_errors;
      example("node " + std::to_string(it.node) + " splits axis " + std::to_string(a) + " at " + std::to_string(s) +
              " outside its cell [" + std::to_string(it.cell.lo[a]) + ", " + std::to_string(it.cell.hi[a]) + "]");
    }
    if (it.depth + 1 > 64) {
      ++r.structure_errors;
      example("node " + std::to_string(it.node) + " is at depth " + std::to_string(it.depth) +
              ": deeper than the traversal stack (64)");
      continue;
    }
    Aabb lc = it.cell, rc = it.cell;
    lc.hi[a] = s;
    rc.lo[a] = s;
    stack.push_back({uint32_t(left + 1), it.depth + 1, rc});
    stack.push_back({uint32_t(left), it.depth + 1, lc});
  }
  for (size_t i = 0; i < seen.size(); ++i)
    if (!seen[i]) {
      ++r.unreachable_nodes;
      if (r.unreachable_nodes == 1) example("node " + std::to_string(i) + " is not reachable from the root");
    }

  // Scale of the scene for tolerances.
  double scale = 0;
  for (int k = 0; k < 3; ++k)
    if (!tree.bounds.is_empty())
      scale = std::max({scale, std::fabs(double(tree.bounds.lo[k])), std::fabs(double(tree.bounds.hi[k])),
                        double(tree.bounds.hi[k]) - double(tree.bounds.lo[k])});
  const double eps = 1e-5 * std::max(scale, 1e-30);

  // ---- (a) references touch their cells; degenerate and out-of-range ids -----------------
  std::vector<uint8_t> referenced(mesh.num_triangles, 0);
  std::vector<uint32_t> sorted_refs(tree.leaf_indices.begin(), tree.leaf_indices.end());
  for (const LeafInfo& L : leaves) {
    const KdNode& n = tree.nodes[L.node];
    std::sort(sorted_refs.begin() + n.first(), sorted_refs.begin() + n.first() + n.count());
    double c[3], h[3];
    for (int k = 0; k < 3; ++k) {
      c[k] = 0.5 * (double(L.cell.lo[k]) + double(L.cell.hi[k]));
      h[k] = 0.5 * (double(L.cell.hi[k]) - double(L.cell.lo[k])) + eps;
    }
    for (uint32_t k = 0; k < n.count(); ++k) {
      uint32_t id = tree.leaf_indices[n.first() + k];
      ++r.references;
      if (id >= mesh.num_triangles) {
        ++r.structure_errors;
        example("leaf " + std::to_string(L.node) + " references triangle " + std::to_string(id) + " (mesh has " +
                std::to_string(mesh.num_triangles) + ")");
        continue;
      }
      referenced[id] = 1;
      if (degenerate[id]) {
        ++r.degenerate_references;
        example("leaf " + std::to_string(L.node) + " references degenerate triangle " + std::to_string(id));
        continue;
      }
      Vec3 a, b, cc;
      tris.get(id, a, b, cc);
      if (!tri_box_overlap(a, b, cc, c, h)) {
        ++r.bad_references;
        if (boxes_touch(tris.bounds(id), L.cell, eps)) ++r.box_only_references;
        example("leaf " + std::to_string(L.node) + " references triangle " + std::to_string(id) +
                " which does not touch its cell");
      }
    }
  }

  // ---- (c) reachability ------------------------------------------------------------------------
  for (uint64_t i = 0; i < mesh.num_triangles; ++i)
    if (!degenerate[i] && !referenced[i]) {
      ++r.unreachable_triangles;
      example("triangle " + std::to_string(i) + " is referenced by no reachable leaf");
    }

  // ---- (b) completeness: walk the tree with each triangle's box -------------------------------
  if (r.structure_errors == 0) {
    Vec3 root_ext = tree.bounds.extent();
    std::vector<Item> st;
    for (uint64_t i = 0; i < mesh.num_triangles; ++i) {
      if (degenerate[i]) continue;
      Vec3 a, b, cc;
      tris.get(i, a, b, cc);
      Aabb tb = tris.bounds(i);
      st.clear();
      st.push_back({0, 0, tree.bounds});
      while (!st.empty()) {
        Item it = st.back();
        st.pop_back();
        const KdNode& n = tree.nodes[it.node];
        if (!n.is_leaf()) {
          int ax = n.axis();
          float s = n.split();
          Aabb lc = it.cell, rc = it.cell;
          lc.hi[ax] = s;
          rc.lo[ax] = s;
          if (tb.hi[ax] >= s) st.push_back({n.left() + 1, 0, rc});
          if (tb.lo[ax] <= s) st.push_back({n.left(), 0, lc});
          continue;
        }
        double c[3], h[3];
        bool checkable = true;
        for (int k = 0; k < 3; ++k) {
          double ext = double(it.cell.hi[k]) - double(it.cell.lo[k]);
          if (ext <= 0 && root_ext[k] > 0) { checkable = false; break; }
          c[k] = 0.5 * (double(it.cell.lo[k]) + double(it.cell.hi[k]));
          h[k] = std::max(0.0, 0.5 * ext - std::min(eps, 0.25 * ext));
        }
        if (!checkable || !tri_box_overlap(a, b, cc, c, h)) continue;
        auto begin = sorted_refs.begin() + n.first(), end = begin + n.count();
        if (!std::binary_search(begin, end, uint32_t(i))) {
          ++r.missing_references;
          example("triangle " + std::to_string(i) + " overlaps the interior of leaf " + std::to_string(it.node) +
                  "'s cell but is not referenced there");
        }
      }
    }
  }

  // ---- (e) SAH ---------------------------------------------------------------------------------
  try {
    r.sah_cost = r.structure_errors ? NAN : tree.sah_cost();
  } catch (const Error&) {
    r.sah_cost = NAN;
  }
  return r;
}

}  // namespace boundtree
