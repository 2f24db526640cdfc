// Mesh validation: non-finite coordinates and out-of-range indices are errors naming the
// first bad triangle; zero-area triangles are counted (trees leave them out).
#include <cmath>
#include <string>

#include "boundtree/errors.h"
#include "boundtree/mesh.h"
#include "core/triangle.h"

namespace boundtree {

bool is_degenerate_triangle(const MeshView& m, uint64_t t) {
  TriangleArrays tris{m.vertices, m.indices, m.num_triangles};
  Vec3 a, b, c;
  tris.get(t, a, b, c);
  return triangle_is_degenerate(a, b, c);
}

MeshReport validate_mesh(const MeshView& m) {
  MeshReport r;
  r.triangles = m.num_triangles;
  r.vertices = m.num_vertices;
  if (m.num_triangles > 0 && (!m.indices || !m.vertices)) throw InvalidMeshError("mesh arrays are missing");
  if (m.num_triangles >= (1ull << 31))
    throw InvalidMeshError("mesh has " + std::to_string(m.num_triangles) +
                           " triangles; at most 2^31 - 1 are supported (triangle ids are int32)");
  for (uint64_t t = 0; t < m.num_triangles; ++t) {
    for (int k = 0; k < 3; ++k) {
      uint32_t v = m.indices[3 * t + k];
      if (v >= m.num_vertices)
        throw InvalidMeshError("triangle " + std::to_string(t) + " has vertex index " + std::to_string(v) +
                               " out of range (mesh has " + std::to_string(m.num_vertices) + " vertices)");
      for (int a = 0; a < 3; ++a) {
        float x = m.vertices[3 * uint64_t(v) + a];
        if (!std::isfinite(x))
          throw InvalidMeshError("triangle " + std::to_string(t) + " uses vertex " + std::to_string(v) +
                                 " whose coordinate " + "xyz"[a] + " is " + std::to_string(x) +
                                 " (non-finite coordinates are not allowed)");
      }
    }
    if (is_degenerate_triangle(m, t)) {
      if (r.degenerate == 0) r.first_degenerate = int64_t(t);
      ++r.degenerate;
    } else {
      TriangleArrays tris{m.vertices, m.indices, m.num_triangles};
      r.bounds.grow(tris.bounds(t));
    }
  }
  return r;
}

}  // namespace boundtree
