// Meshes in backend memory. validate_mesh_on_backend (the GPU's check of device meshes, run
// here by the CPU backend over host memory) gives the host scan's report bit for bit and
// its error messages word for word; a mesh marked as GPU memory is refused by every path
// that reads host memory, with a message saying so.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <functional>
#include <string>

#include "api/backend_api.h"
#include "boundtree/errors.h"
#include "boundtree/scene.h"

namespace {

using namespace boundtree;

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const std::exception& e) {
    return e.what();
  }
  return "no error";
}

bool same_bits(float a, float b) { return std::memcmp(&a, &b, sizeof(a)) == 0; }

void expect_same_report(const MeshView& m) {
  MeshReport h = validate_mesh(m), b = cpu::validate_mesh_on_backend(m);
  EXPECT_EQ(h.triangles, b.triangles);
  EXPECT_EQ(h.vertices, b.vertices);
  EXPECT_EQ(h.degenerate, b.degenerate);
  EXPECT_EQ(h.first_degenerate, b.first_degenerate);
  for (int a = 0; a < 3; ++a) {
    EXPECT_TRUE(same_bits(h.bounds.lo[a], b.bounds.lo[a])) << a;
    EXPECT_TRUE(same_bits(h.bounds.hi[a], b.bounds.hi[a])) << a;
  }
}

TEST(MeshOnBackend, ReportEqualsHostScan) {
  for (const char* kind : {"terrain", "slivers", "soup"}) {
    SCOPED_TRACE(kind);
    Mesh m = make_scene(kind, 30000, 3);
    // Degenerate triangles (repeated index, collinear) and a signed zero coordinate.
    m.indices[3 * 100 + 1] = m.indices[3 * 100];
    m.indices[3 * 20000 + 2] = m.indices[3 * 20000 + 1];
    m.vertices[0] = -0.0f;
    expect_same_report(m.view());
  }
  Mesh empty;
  expect_same_report(empty.view());
}

TEST(MeshOnBackend, FirstBadTriangleHasTheHostMessage) {
  Mesh base = make_scene("terrain", 5000, 1);
  auto both = [](const Mesh& m) {
    std::string h = error_of([&] { validate_mesh(m.view()); });
    std::string b = error_of([&] { cpu::validate_mesh_on_backend(m.view()); });
    EXPECT_EQ(h, b);
    return b;
  };
  // A vertex of its own, so no earlier triangle shares it.
  auto with_bad_vertex = [&](uint64_t tri, float x) {
    Mesh m = base;
    m.indices[3 * tri + 2] = uint32_t(m.num_vertices());
    m.vertices.insert(m.vertices.end(), {1.0f, x, 2.0f});
    return m;
  };
  Mesh nan = with_bad_vertex(4321, NAN);
  EXPECT_NE(both(nan).find("triangle 4321"), std::string::npos);
  Mesh range = base;
  range.indices[3 * 999 + 1] = uint32_t(range.num_vertices() + 7);
  EXPECT_NE(both(range).find("triangle 999 has vertex index"), std::string::npos);
  // Both faults: the earlier triangle is named, as the host scan meets it first.
  Mesh two = nan;
  two.indices[3 * 4000] = uint32_t(two.num_vertices() + 1);
  EXPECT_NE(both(two).find("triangle 4000 has vertex index"), std::string::npos);
  Mesh inf = with_bad_vertex(7, -INFINITY);
  EXPECT_NE(both(inf).find("triangle 7"), std::string::npos);
}

TEST(MeshOnBackend, GpuMarkedMeshIsRefusedByHostPaths) {
  Mesh m = make_scene("terrain", 2000, 1);
  MeshView dv = m.view();
  dv.on_device = true;
  KdTreeOptions ko;
  ko.device = Device::CPU;
  BvhOptions bo;
  bo.device = Device::CPU;
  // The public entry points validate first: without a CUDA device that is the error.
  EXPECT_NE(error_of([&] { build_kdtree(dv, ko); }).find("GPU memory"), std::string::npos);
  // The CPU backend itself and the host-only builders refuse it.
  EXPECT_NE(error_of([&] { cpu::build_kdtree(dv, ko); }).find("the CPU backend cannot read"), std::string::npos);
  EXPECT_NE(error_of([&] { cpu::build_bvh(dv, bo); }).find("the CPU backend cannot read"), std::string::npos);
  EXPECT_NE(error_of([&] { build_kdtree_reference(dv, ko); }).find("reads the mesh on the host"), std::string::npos);
  EXPECT_NE(error_of([&] { build_bvh_reference(dv, bo); }).find("reads the mesh on the host"), std::string::npos);
  RayBatch rays;
  float o[3] = {0, 0, -1}, d[3] = {0, 0, 1};
  rays.origins = o;
  rays.directions = d;
  rays.count = 1;
  rays.on_device = true;
  Bvh bvh = cpu::build_bvh(m.view(), bo);
  EXPECT_NE(error_of([&] { cpu::trace_bvh(bvh, m.view(), rays); }).find("rays are in GPU memory"), std::string::npos);
}

}  // namespace

namespace {

// A tree's GPU copy belongs to that tree: a copy (which may be edited) starts without it, a
// move keeps it, and assignment drops what the target held.
TEST(TraversalCache, CopiesStartEmptyMovesKeep) {
  boundtree::KdTree a;
  auto token = std::make_shared<int>(7);
  a.traversal_cache.store(token);
  boundtree::KdTree b = a;
  EXPECT_EQ(b.traversal_cache.load(), nullptr);
  EXPECT_EQ(a.traversal_cache.load(), token);
  b.traversal_cache.store(std::make_shared<int>(8));
  b = a;
  EXPECT_EQ(b.traversal_cache.load(), nullptr);
  boundtree::KdTree c = std::move(a);
  EXPECT_EQ(c.traversal_cache.load(), token);
  c.traversal_cache.reset();
  EXPECT_EQ(c.traversal_cache.load(), nullptr);
  EXPECT_EQ(token.use_count(), 1);  // nothing else holds it
}

}  // namespace
