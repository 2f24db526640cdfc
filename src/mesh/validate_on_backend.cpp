// validate_mesh for meshes in backend memory (device meshes on CUDA): one parallel pass finds
// the first bad triangle, counts degenerate ones and bounds the rest; the first bad triangle
// is then read back and reported by the host's own check, so messages match the host scan.
#include <cmath>
#include <string>

#include "api/backend_api.h"
#include "core/triangle.h"
#include "exec/exec.h"
#include "scene/validate_triangle.h"

namespace boundtree {
namespace BT_BACKEND {

namespace {

constexpr uint64_t kNone = ~0ull;

BT_INLINE bool coordinate_in_range(float x) { return fabsf(x) <= kMaxCoordinate; }  // false for NaN

struct MeshScan {
  uint64_t first_bad;         // smallest triangle with an out-of-range index or coordinate
  uint64_t first_degenerate;  // smallest zero-area triangle
  uint64_t degenerate;
  Aabb bounds;                // of the triangles that are neither
};

struct MeshScanOf {
  TriangleArrays tris;
  uint64_t num_vertices;
  BT_INLINE MeshScan operator()(uint64_t t) const {
    MeshScan s{kNone, kNone, 0, Aabb::empty()};
    for (int k = 0; k < 3; ++k) {
      uint32_t v = tris.indices[3 * t + k];
      if (v >= num_vertices) { s.first_bad = t; return s; }
      for (int a = 0; a < 3; ++a)
        if (!coordinate_in_range(tris.vertices[3 * uint64_t(v) + a])) { s.first_bad = t; return s; }
    }
    Vec3 a, b, c;
    tris.get(t, a, b, c);
    if (triangle_is_degenerate(a, b, c)) {
      s.first_degenerate = t;
      s.degenerate = 1;
    } else {
      s.bounds = tris.bounds(t);
    }
    return s;
  }
};

struct MeshScanMerge {
  BT_INLINE MeshScan operator()(const MeshScan& x, const MeshScan& y) const {
    return {x.first_bad < y.first_bad ? x.first_bad : y.first_bad,
            x.first_degenerate < y.first_degenerate ? x.first_degenerate : y.first_degenerate,
            x.degenerate + y.degenerate, merge(x.bounds, y.bounds)};
  }
};

struct FirstBadIndexOf {
  const uint32_t* indices;
  uint64_t num_vertices;
  BT_INLINE uint64_t operator()(uint64_t t) const {
    for (int k = 0; k < 3; ++k)
      if (indices[3 * t + k] >= num_vertices) return t;
    return kNone;
  }
};

struct MinIndex {
  BT_INLINE uint64_t operator()(uint64_t x, uint64_t y) const { return x < y ? x : y; }
};

}  // namespace

void check_trace_indices(const uint32_t* indices, uint64_t num_triangles, uint64_t num_vertices) {
  if (num_triangles == 0) return;
  MemoryPool pool(reserve_backend_memory(1ull << 20));  // the reduction's scratch, as below
  Context c;
  c.pool = &pool;
  const uint64_t bad = transform_reduce(c, "trace: check indices", num_triangles, FirstBadIndexOf{indices, num_vertices},
                                        kNone, MinIndex{});
  if (bad == kNone) return;
  uint32_t idx[3];
  copy_to_host(c, idx, indices + 3 * bad, sizeof(idx));
  const float coords[3][3] = {};  // only the indices are in question here
  try {
    check_triangle_values(bad, idx, coords, num_vertices);
  } catch (const InvalidMeshError& e) {
    throw InvalidMeshError(std::string(e.what()) + "; was the mesh changed after it was validated?");
  }
  throw Error("check_trace_indices: triangle " + std::to_string(bad) + " was flagged on the " + backend_label() +
              " backend but passes the host check (please report)");
}

MeshReport validate_mesh_on_backend(const MeshView& mesh) {
  MeshReport r;
  r.triangles = mesh.num_triangles;
  r.vertices = mesh.num_vertices;
  if (mesh.num_triangles == 0) return r;
  // A pointer that is not this device's memory would fault inside the kernel (and leave the
  // CUDA context unusable): refuse it with a message first.
  check_backend_pointer(mesh.vertices, "the mesh's vertices");
  check_backend_pointer(mesh.indices, "the mesh's indices");
  // The reduction's scratch (a few KB) comes from a small pool of its own, like every other
  // backend allocation; the mesh itself is read in place.
  MemoryPool pool(reserve_backend_memory(1ull << 20));
  Context c;
  c.pool = &pool;
  TriangleArrays tris{mesh.vertices, mesh.indices, mesh.num_triangles};
  MeshScan s = transform_reduce(c, "validate_mesh", mesh.num_triangles, MeshScanOf{tris, mesh.num_vertices},
                                MeshScan{kNone, kNone, 0, Aabb::empty()}, MeshScanMerge{});
  if (s.first_bad != kNone) {
    uint32_t idx[3];
    float coords[3][3] = {};
    copy_to_host(c, idx, mesh.indices + 3 * s.first_bad, sizeof(idx));
    for (int k = 0; k < 3; ++k)
      if (idx[k] < mesh.num_vertices) copy_to_host(c, coords[k], mesh.vertices + 3 * uint64_t(idx[k]), sizeof(coords[k]));
    check_triangle_values(s.first_bad, idx, coords, mesh.num_vertices);
    throw Error("validate_mesh: triangle " + std::to_string(s.first_bad) + " was flagged on the " + backend_label() +
                " backend but passes the host check (please report)");
  }
  r.degenerate = s.degenerate;
  r.first_degenerate = s.first_degenerate == kNone ? -1 : int64_t(s.first_degenerate);
  r.bounds = s.bounds;
  return r;
}

}  // namespace BT_BACKEND
}  // namespace boundtree
