// Triangle meshes: a non-owning view for builders and an owning Mesh.
#pragma once

#include <cstdint>
#include <string>
#include <vector>
#include "boundtree/math.h"

namespace boundtree {

// Non-owning view over host arrays: vertices (V x 3 float32), indices (T x 3 uint32).
struct MeshView {
  const float* vertices = nullptr;
  uint64_t num_vertices = 0;
  const uint32_t* indices = nullptr;
  uint64_t num_triangles = 0;
};

struct Mesh {
  std::vector<float> vertices;    // 3 per vertex
  std::vector<uint32_t> indices;  // 3 per triangle
  uint64_t num_vertices() const { return vertices.size() / 3; }
  uint64_t num_triangles() const { return indices.size() / 3; }
  MeshView view() const { return {vertices.data(), num_vertices(), indices.data(), num_triangles()}; }
};

struct MeshReport {
  uint64_t triangles = 0, vertices = 0;
  uint64_t degenerate = 0;  // zero-area triangles: kept in the mesh, left out of trees
  int64_t first_degenerate = -1;
  Aabb bounds = Aabb::empty();
};

// Throws InvalidMeshError naming the first triangle with an out-of-range index or a
// non-finite vertex coordinate. Counts degenerate (zero-area) triangles.
MeshReport validate_mesh(const MeshView& mesh);

// True when the triangle has zero area (repeated index or collinear vertices): such
// triangles can never be hit by the watertight test and are kept out of trees.
bool is_degenerate_triangle(const MeshView& mesh, uint64_t tri);

}  // namespace boundtree
