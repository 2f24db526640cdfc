// Mesh validation: non-finite coordinates and out-of-range indices are errors naming the
// first bad triangle; zero-area triangles are counted (trees leave them out).
#include <algorithm>
#include <cmath>
#include <string>

#include "boundtree/errors.h"
#include "boundtree/mesh.h"
#include "api/backend_api.h"
#include "core/triangle.h"
#include "scene/validate_triangle.h"

namespace boundtree {

bool is_degenerate_triangle(const MeshView& m, uint64_t t) {
  TriangleArrays tris{m.vertices, m.indices, m.num_triangles};
  Vec3 a, b, c;
  tris.get(t, a, b, c);
  return triangle_is_degenerate(a, b, c);
}

void check_triangle_values(uint64_t t, const uint32_t idx[3], const float coords[3][3], uint64_t num_vertices) {
  for (int k = 0; k < 3; ++k) {
    uint32_t v = idx[k];
    if (v >= num_vertices)
      throw InvalidMeshError("triangle " + std::to_string(t) + " has vertex index " + std::to_string(v) +
                             " out of range (mesh has " + std::to_string(num_vertices) + " vertices)");
    for (int a = 0; a < 3; ++a) {
      float x = coords[k][a];
      if (!std::isfinite(x))
        throw InvalidMeshError("triangle " + std::to_string(t) + " uses vertex " + std::to_string(v) +
                               " whose coordinate " + "xyz"[a] + " is " + std::to_string(x) +
                               " (non-finite coordinates are not allowed)");
    }
  }
}

void require_host_mesh(const MeshView& m, const char* what) {
  if (m.on_device)
    throw Error(std::string(what) + " reads the mesh on the host, but this mesh is in GPU memory " +
                "(copy it to host arrays first: Mesh.to_host() in Python)");
}

MeshReport validate_mesh(const MeshView& m) {
  MeshReport r;
  r.triangles = m.num_triangles;
  r.vertices = m.num_vertices;
  if (m.num_triangles > 0 && (!m.indices || !m.vertices)) throw InvalidMeshError("mesh arrays are missing");
  if (m.num_triangles >= (1ull << 31))
    throw InvalidMeshError("mesh has " + std::to_string(m.num_triangles) +
                           " triangles; at most 2^31 - 1 are supported (triangle ids are int32)");
  if (m.on_device) {
#if defined(BOUNDTREE_HAS_CUDA)
    if (!cuda::device_present())
      throw BackendError("the mesh is in GPU memory, but no CUDA device is present");
    return cuda::validate_mesh_on_backend(m);
#else
    throw BackendError("the mesh is in GPU memory, but this build of boundtree has no CUDA backend");
#endif
  }
  // On all host cores (one core took ~0.27 s for 8M triangles, before every build): each
  // thread keeps its first bad and first degenerate triangle, its count and its box; the
  // lowest indices win, so the report and the error (rethrown for the first bad triangle, as
  // the sequential scan would) do not depend on the thread count.
  TriangleArrays tris{m.vertices, m.indices, m.num_triangles};
  const int64_t n = int64_t(m.num_triangles);
  auto coords_of = [&m](uint64_t t, float coords[3][3]) {
    const uint32_t* idx = m.indices + 3 * t;
    for (int k = 0; k < 3; ++k)
      for (int a = 0; a < 3; ++a) coords[k][a] = idx[k] < m.num_vertices ? m.vertices[3 * uint64_t(idx[k]) + a] : 0.f;
  };
  int64_t first_bad = n, first_degenerate = n;
  uint64_t degenerate = 0;
  Aabb bounds = Aabb::empty();
#pragma omp parallel
  {
    int64_t my_bad = n, my_first_degenerate = n;
    uint64_t my_degenerate = 0;
    Aabb my_bounds = Aabb::empty();
#pragma omp for schedule(static) nowait
    for (int64_t t = 0; t < n; ++t) {
      const uint32_t* idx = m.indices + 3 * t;
      float coords[3][3];
      coords_of(uint64_t(t), coords);
      bool ok = true;
      for (int k = 0; k < 3; ++k) {
        ok = ok && idx[k] < m.num_vertices;
        for (int a = 0; a < 3; ++a) ok = ok && std::isfinite(coords[k][a]);
      }
      if (!ok) {
        if (t < my_bad) my_bad = t;
        continue;
      }
      if (is_degenerate_triangle(m, uint64_t(t))) {
        if (my_degenerate++ == 0) my_first_degenerate = t;
      } else {
        my_bounds.grow(tris.bounds(uint64_t(t)));
      }
    }
#pragma omp critical(boundtree_validate_mesh)
    {
      first_bad = std::min(first_bad, my_bad);
      first_degenerate = std::min(first_degenerate, my_first_degenerate);
      degenerate += my_degenerate;
      bounds.grow(my_bounds);
    }
  }
  if (first_bad < n) {
    float coords[3][3];
    coords_of(uint64_t(first_bad), coords);
    check_triangle_values(uint64_t(first_bad), m.indices + 3 * first_bad, coords, m.num_vertices);
    throw InvalidMeshError("triangle " + std::to_string(first_bad) + " is invalid");  // not reached
  }
  r.degenerate = degenerate;
  if (degenerate) r.first_degenerate = first_degenerate;
  r.bounds = bounds;
  return r;
}

}  // namespace boundtree
