// Kd-tree invariant checker (host-only; for tests and debugging of builders).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "boundtree/kdtree.h"
#include "boundtree/mesh.h"

namespace boundtree {

struct KdCheckReport {
  uint64_t nodes = 0;              // nodes in the array
  uint64_t reachable_nodes = 0;    // reached from the root
  uint64_t leaves = 0, inner_nodes = 0;
  uint64_t references = 0;         // leaf references reached
  uint64_t max_depth = 0;
  // (d) structure: child index out of range, node reached twice (cycle / shared child), leaf
  // range past leaf_indices, triangle id >= num_triangles, depth beyond the traversal stack,
  // split outside its cell, unreachable nodes.
  uint64_t structure_errors = 0;
  uint64_t unreachable_nodes = 0;
  // (a) a leaf references a triangle that does not touch its cell (beyond a tiny tolerance).
  uint64_t bad_references = 0;
  // Of those, the ones whose triangle's *box* still touches the cell (what a builder that
  // classifies by boxes without clipping, like Zhou et al.'s small node stage, produces):
  // harmless for traversal, only extra work.
  uint64_t box_only_references = 0;
  // degenerate (zero-area) triangles referenced by leaves: they must be left out.
  uint64_t degenerate_references = 0;
  // (b) a non-degenerate triangle overlaps the interior of a leaf's cell (cell shrunk by a
  // relative epsilon) but the leaf does not reference it.
  uint64_t missing_references = 0;
  // (c) non-degenerate triangles no reachable leaf references.
  uint64_t unreachable_triangles = 0;
  // (e) SAH recomputed from the tree (KdTree::sah_cost()); NaN when the structure is broken.
  double sah_cost = 0.0;
  std::vector<std::string> examples;  // the first few violations, in words
  bool ok() const {
    return structure_errors == 0 && unreachable_nodes == 0 && bad_references == 0 && degenerate_references == 0 &&
           missing_references == 0 && unreachable_triangles == 0;
  }
};

KdCheckReport check_kdtree(const KdTree& tree, const MeshView& mesh, int max_examples = 8);

}  // namespace boundtree
