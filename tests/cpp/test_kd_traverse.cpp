// Kd-tree traversal against the brute-force oracle, on reference-builder trees.
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

#include "api/backend_api.h"
#include "boundtree/kdtree.h"
#include "boundtree/trace.h"
#include "core/triangle.h"

using namespace boundtree;

namespace {

struct RaySet {
  std::vector<float> o, d;
  void add(Vec3 org, Vec3 dir) {
    o.insert(o.end(), {org.x, org.y, org.z});
    d.insert(d.end(), {dir.x, dir.y, dir.z});
  }
  uint64_t size() const { return o.size() / 3; }
  RayBatch batch(float tmin = 0.f, float tmax = INFINITY, bool any = false) const {
    RayBatch b;
    b.origins = o.data();
    b.directions = d.data();
    b.count = size();
    b.tmin = tmin;
    b.tmax = tmax;
    b.any_hit = any;
    return b;
  }
};

Ray load_ray_host(const RaySet& rays, uint64_t i, float tmin, float tmax) {
  Ray r;
  r.org = {rays.o[3 * i], rays.o[3 * i + 1], rays.o[3 * i + 2]};
  r.dir = {rays.d[3 * i], rays.d[3 * i + 1], rays.d[3 * i + 2]};
  r.tmin = tmin;
  r.tmax = tmax;
  return r;
}

Mesh random_mesh(int n, uint32_t seed, float size = 0.08f) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(0.f, 1.f), s(-size, size);
  Mesh m;
  for (int i = 0; i < n; ++i) {
    float cx = u(rng), cy = u(rng), cz = u(rng);
    for (int k = 0; k < 3; ++k) m.vertices.insert(m.vertices.end(), {cx + s(rng), cy + s(rng), cz + s(rng)});
    m.indices.insert(m.indices.end(), {uint32_t(3 * i), uint32_t(3 * i + 1), uint32_t(3 * i + 2)});
  }
  return m;
}

void add_quad(Mesh& m, Vec3 a, Vec3 b, Vec3 c, Vec3 d) {
  uint32_t base = uint32_t(m.num_vertices());
  for (Vec3 v : {a, b, c, d}) m.vertices.insert(m.vertices.end(), {v.x, v.y, v.z});
  m.indices.insert(m.indices.end(), {base, base + 1, base + 2, base, base + 2, base + 3});
}

// Axis-aligned boxes on a coarse grid: many triangles lie exactly in (shared) planes.
Mesh box_mesh(int n, uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> g(0, 7), len(1, 3);
  Mesh m;
  for (int i = 0; i < n; ++i) {
    float x0 = g(rng) / 8.f, y0 = g(rng) / 8.f, z0 = g(rng) / 8.f;
    float x1 = x0 + len(rng) / 8.f, y1 = y0 + len(rng) / 8.f, z1 = z0 + len(rng) / 8.f;
    Vec3 p[8];
    for (int k = 0; k < 8; ++k) p[k] = {k & 1 ? x1 : x0, k & 2 ? y1 : y0, k & 4 ? z1 : z0};
    add_quad(m, p[0], p[1], p[3], p[2]);
    add_quad(m, p[4], p[5], p[7], p[6]);
    add_quad(m, p[0], p[1], p[5], p[4]);
    add_quad(m, p[2], p[3], p[7], p[6]);
    add_quad(m, p[0], p[2], p[6], p[4]);
    add_quad(m, p[1], p[3], p[7], p[5]);
  }
  return m;
}

// A grid of n x n quads in the plane z = 0 over [0,1]^2.
Mesh grid_mesh(int n) {
  Mesh m;
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      float x0 = float(i) / n, x1 = float(i + 1) / n, y0 = float(j) / n, y1 = float(j + 1) / n;
      add_quad(m, {x0, y0, 0}, {x1, y0, 0}, {x1, y1, 0}, {x0, y1, 0});
    }
  return m;
}

RaySet random_rays(int n, uint32_t seed, float lo = -0.5f, float hi = 1.5f) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> o(lo, hi), t(0.f, 1.f);
  RaySet r;
  for (int i = 0; i < n; ++i) {
    Vec3 org{o(rng), o(rng), o(rng)};
    Vec3 tgt{t(rng), t(rng), t(rng)};
    r.add(org, tgt - org);
  }
  return r;
}

KdTree build_ref(const Mesh& m) {
  KdTreeOptions o;
  o.method = "reference";
  return build_kdtree(m.view(), o);
}

// Closest hit: same triangle, or (ties) both hit with t within 1e-5 relative.
// Any hit: the same hit/miss answer, and the triangle returned really is hit at that t.
void expect_matches_oracle(const KdTree& tree, const Mesh& m, const RaySet& rays, float tmin = 0.f,
                           float tmax = INFINITY) {
  for (bool any : {false, true}) {
    RayBatch b = rays.batch(tmin, tmax, any);
    Hits kd = trace_kdtree(tree, m.view(), b, Device::CPU);
    Hits bf = trace_bruteforce(m.view(), b, Device::CPU);
    ASSERT_EQ(kd.prim.size(), rays.size());
    TriangleArrays tris{m.vertices.data(), m.indices.data(), m.num_triangles()};
    int bad = 0;
    for (uint64_t i = 0; i < rays.size(); ++i) {
      bool ok;
      if (!any) {
        ok = kd.prim[i] == bf.prim[i] ? (kd.t[i] == bf.t[i] || (std::isinf(kd.t[i]) && std::isinf(bf.t[i])))
                                      : (kd.prim[i] >= 0 && bf.prim[i] >= 0 &&
                                         std::fabs(kd.t[i] - bf.t[i]) <= 1e-5f * std::fabs(bf.t[i]));
      } else {
        ok = (kd.prim[i] >= 0) == (bf.prim[i] >= 0);
        if (ok && kd.prim[i] >= 0) {
          Ray r = load_ray_host(rays, i, tmin, tmax);
          Vec3 a, bb, c;
          tris.get(uint64_t(kd.prim[i]), a, bb, c);
          float t;
          ok = intersect_triangle(r, RayShear::make(r.dir), a, bb, c, t) && t == kd.t[i];
        }
      }
      if (!ok && ++bad <= 5)
        ADD_FAILURE() << (any ? "any-hit" : "closest") << " ray " << i << " o=(" << rays.o[3 * i] << ","
                      << rays.o[3 * i + 1] << "," << rays.o[3 * i + 2] << ") d=(" << rays.d[3 * i] << ","
                      << rays.d[3 * i + 1] << "," << rays.d[3 * i + 2] << "): kd " << kd.prim[i] << "@" << kd.t[i]
                      << " vs oracle " << bf.prim[i] << "@" << bf.t[i];
    }
    EXPECT_EQ(bad, 0) << (any ? "any-hit" : "closest") << " mismatches out of " << rays.size();
    EXPECT_EQ(kd.stats.backend, "cpu");
    EXPECT_TRUE(kd.stats.has("mrays_per_s"));
  }
}

}  // namespace

TEST(KdTraverse, RandomMeshesMatchOracle) {
  for (uint32_t seed : {1u, 2u, 3u}) {
    Mesh m = random_mesh(1500, seed);
    KdTree t = build_ref(m);
    expect_matches_oracle(t, m, random_rays(3000, seed + 10));
  }
}

TEST(KdTraverse, BigTrianglesManyReferences) {
  Mesh m = random_mesh(400, 7, 0.4f);  // large overlapping triangles: many leaves per triangle
  KdTree t = build_ref(m);
  EXPECT_GT(t.leaf_indices.size(), 2 * size_t(400));
  expect_matches_oracle(t, m, random_rays(3000, 8));
}

TEST(KdTraverse, OriginsInsideScene) {
  Mesh m = random_mesh(2000, 4);
  KdTree t = build_ref(m);
  expect_matches_oracle(t, m, random_rays(3000, 5, 0.f, 1.f));
}

TEST(KdTraverse, TminTmaxClipping) {
  Mesh m = random_mesh(1500, 6);
  KdTree t = build_ref(m);
  RaySet r = random_rays(2000, 9);
  expect_matches_oracle(t, m, r, 0.4f, 0.9f);
  expect_matches_oracle(t, m, r, 0.f, 0.5f);
  expect_matches_oracle(t, m, r, 1.0f, INFINITY);
  expect_matches_oracle(t, m, r, 0.7f, 0.7f);
}

TEST(KdTraverse, EmptyMesh) {
  Mesh m;
  KdTree t = build_ref(m);
  RaySet r = random_rays(50, 1);
  Hits h = trace_kdtree(t, m.view(), r.batch(), Device::CPU);
  for (uint64_t i = 0; i < r.size(); ++i) {
    EXPECT_EQ(h.prim[i], -1);
    EXPECT_TRUE(std::isinf(h.t[i]));
  }
  // A tree with no nodes at all (another builder's empty tree) is a miss too.
  KdTree none;
  h = trace_kdtree(none, m.view(), r.batch(), Device::CPU);
  for (int32_t p : h.prim) EXPECT_EQ(p, -1);
}

TEST(KdTraverse, OneTriangle) {
  Mesh m;
  m.vertices = {0, 0, 0, 1, 0, 0, 0, 1, 0};
  m.indices = {0, 1, 2};
  KdTree t = build_ref(m);
  RaySet r;
  r.add({0.2f, 0.2f, 1}, {0, 0, -1});     // hit, axis-aligned
  r.add({0.2f, 0.2f, -1}, {0, 0, 1});     // hit from below
  r.add({0.9f, 0.9f, 1}, {0, 0, -1});     // miss
  r.add({0.5f, 0.5f, 1}, {0, 0, -1});     // on the hypotenuse
  r.add({0, 0, 1}, {0, 0, -1});           // on a vertex
  r.add({-1, 0.2f, 0}, {1, 0, 0});        // in the triangle's plane
  r.add({0.2f, 0.2f, 0}, {0, 0, 1});      // origin on the triangle
  r.add({0.2f, 0.2f, 1}, {0.01f, 0.02f, -1});
  for (int i = 0; i < 200; ++i) r.add({i / 200.f, 0.3f, 2}, {0, 0, -1});
  expect_matches_oracle(t, m, r);
  Hits h = trace_kdtree(t, m.view(), r.batch(), Device::CPU);
  EXPECT_EQ(h.prim[0], 0);
  EXPECT_FLOAT_EQ(h.t[0], 1.f);
  EXPECT_EQ(h.prim[2], -1);
}

TEST(KdTraverse, CoplanarGrid) {
  Mesh m = grid_mesh(24);
  KdTree t = build_ref(m);
  EXPECT_GT(t.nodes.size(), 1u);
  EXPECT_EQ(t.bounds.lo.z, 0.f);
  EXPECT_EQ(t.bounds.hi.z, 0.f);
  RaySet r;
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> u(-0.2f, 1.2f);
  std::uniform_int_distribution<int> g(0, 24);
  for (int i = 0; i < 400; ++i) {
    r.add({u(rng), u(rng), 1}, {0, 0, -1});                           // straight down
    r.add({g(rng) / 24.f, g(rng) / 24.f, 1}, {0, 0, -1});             // exactly on grid vertices
    r.add({g(rng) / 24.f, u(rng), -1}, {0, 0, 1});                    // on grid lines, from below
    r.add({u(rng), u(rng), 0}, {u(rng) - 0.5f, u(rng) - 0.5f, 0});    // in the plane
    r.add({-0.5f, g(rng) / 24.f, 0}, {1, 0, 0});                      // along an axis, in the plane
    r.add({u(rng), u(rng), 2}, {u(rng) - 0.5f, u(rng) - 0.5f, -1});   // oblique
  }
  expect_matches_oracle(t, m, r);
}

TEST(KdTraverse, AxisAlignedBoxesAndRays) {
  Mesh m = box_mesh(40, 11);
  KdTree t = build_ref(m);
  RaySet r;
  std::mt19937 rng(12);
  std::uniform_int_distribution<int> g(-2, 12);
  std::uniform_real_distribution<float> u(-0.2f, 1.5f);
  const Vec3 axes[6] = {{1, 0, 0}, {-1, 0, 0}, {0, 1, 0}, {0, -1, 0}, {0, 0, 1}, {0, 0, -1}};
  for (int i = 0; i < 3000; ++i) {
    Vec3 d = axes[i % 6];
    // Origins on the 1/8 grid (exactly on face planes and edges) or random.
    Vec3 o = (i % 2) ? Vec3{g(rng) / 8.f, g(rng) / 8.f, g(rng) / 8.f} : Vec3{u(rng), u(rng), u(rng)};
    r.add(o, d);
  }
  for (int i = 0; i < 1000; ++i) r.add({g(rng) / 8.f, g(rng) / 8.f, g(rng) / 8.f}, {u(rng) - 0.6f, u(rng) - 0.6f, u(rng) - 0.6f});
  expect_matches_oracle(t, m, r);
}

TEST(KdTraverse, RaysThroughSplitPlanes) {
  Mesh m = random_mesh(1500, 21);
  KdTree t = build_ref(m);
  RaySet r;
  std::mt19937 rng(22);
  std::uniform_real_distribution<float> u(0.f, 1.f);
  int n = 0;
  for (const KdNode& node : t.nodes) {
    if (node.is_leaf() || n >= 1500) continue;
    ++n;
    int a = node.axis();
    float s = node.split();
    Vec3 o{u(rng), u(rng), u(rng)};
    o[a] = s;
    Vec3 d{u(rng) - 0.5f, u(rng) - 0.5f, u(rng) - 0.5f};
    Vec3 dp = d;
    dp[a] = 0.f;        // lying in the plane
    r.add(o, dp);
    r.add(o, d);        // starting on the plane
    Vec3 o2 = o;
    o2[a] = s - 0.5f;   // crossing the plane at a known point
    Vec3 tgt{u(rng), u(rng), u(rng)};
    tgt[a] = s;
    r.add(o2, tgt - o2);
  }
  expect_matches_oracle(t, m, r);
}

TEST(KdTraverse, SharedEdgesWatertight) {
  // A closed, tessellated surface: rays through shared edges must hit exactly as the oracle.
  Mesh m;
  const int n = 16;
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      auto h = [&](int x, int y) { return 0.1f * std::sin(0.7f * x) * std::cos(0.5f * y); };
      float x0 = float(i) / n, x1 = float(i + 1) / n, y0 = float(j) / n, y1 = float(j + 1) / n;
      add_quad(m, {x0, y0, h(i, j)}, {x1, y0, h(i + 1, j)}, {x1, y1, h(i + 1, j + 1)}, {x0, y1, h(i, j + 1)});
    }
  KdTree t = build_ref(m);
  RaySet r;
  std::uniform_int_distribution<int> g(0, n);
  std::mt19937 rng(2);
  for (int i = 0; i < 2000; ++i) r.add({g(rng) / float(n), g(rng) / float(n), 1}, {0, 0, -1});
  expect_matches_oracle(t, m, r);
}
