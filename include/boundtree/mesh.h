// Triangle meshes: a non-owning view for builders and an owning Mesh.
#pragma once

#include <cstdint>
#include <string>
#include <vector>
#include "boundtree/math.h"

namespace boundtree {

// Non-owning view over vertices (V x 3 float32) and indices (T x 3 uint32). With on_device
// the arrays are CUDA device memory of the current device (zero-copy input from CuPy or
// PyTorch): the CUDA backend reads them in place; host-only code (reference builders,
// invariant checks, the CPU backend) refuses them with an error saying so.
struct MeshView {
  const float* vertices = nullptr;
  uint64_t num_vertices = 0;
  const uint32_t* indices = nullptr;
  uint64_t num_triangles = 0;
  bool on_device = false;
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
// non-finite vertex coordinate. Counts degenerate (zero-area) triangles. A device mesh is
// checked on the GPU, with the same report and the same messages.
MeshReport validate_mesh(const MeshView& mesh);

// Throws Error unless `mesh` is in host memory; `what` names the host-only code that needs it.
void require_host_mesh(const MeshView& mesh, const char* what);

// True when the triangle has zero area (repeated index or collinear vertices): such
// triangles can never be hit by the watertight test and are kept out of trees (host mesh).
bool is_degenerate_triangle(const MeshView& mesh, uint64_t tri);

}  // namespace boundtree
