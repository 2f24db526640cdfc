// Mesh validation: non-finite coordinates and out-of-range indices are errors naming the
// first bad triangle; zero-area triangles are counted (trees leave them out).
#include <cmath>
#include <cstdio>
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
      if (!(std::fabs(x) <= kMaxCoordinate)) {
        char value[32];
        std::snprintf(value, sizeof value, "%g", double(x));
        throw InvalidMeshError("triangle " + std::to_string(t) + " uses vertex " + std::to_string(v) +
                               " whose coordinate " + "xyz"[a] + " is " + value +
                               " (at most 1e18 in magnitude: the float ray test would overflow; rescale the scene)");
      }
    }
  }
}

void require_host_mesh(const MeshView& m, const char* what) {
  if (m.on_device)
    throw Error(std::string(what) + " reads the mesh on the host, but this mesh is in GPU memory " +
                "(copy it to host arrays first: Mesh.to_host() in Python)");
}

MeshReport validate_mesh(const MeshView& m) {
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
  // The CPU backend's parallel scan (the device scan's code on host memory, on all host cores):
  // the lowest bad and degenerate indices win, and the first bad triangle is reported by
  // check_triangle_values, so the messages are those of a sequential scan.
  return cpu::validate_mesh_on_backend(m);
}

}  // namespace boundtree
