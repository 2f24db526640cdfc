// The brute-force oracle against an independent reference: a float64 Moller-Trumbore written
// here, plus exact cases (tmin/tmax, degenerate and parallel triangles) and watertightness on
// closed meshes (rays through shared edges and vertices never fall through).
#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <random>
#include <vector>

#include "boundtree/mesh.h"
#include "boundtree/trace.h"

using namespace boundtree;

namespace {

struct D3 {
  double x, y, z;
};
D3 sub(D3 a, D3 b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
D3 crs(D3 a, D3 b) { return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x}; }
double dt(D3 a, D3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }

// float64 Moller-Trumbore. margin = min barycentric (negative outside), in units of the
// triangle: a hit with margin near 0 grazes an edge.
struct RefHit {
  bool hit = false;
  double t = INFINITY, margin = -INFINITY;
};
RefHit mt64(const Mesh& m, uint64_t tri, const float* o, const float* d) {
  auto V = [&](int k) {
    uint32_t v = m.indices[3 * tri + k];
    return D3{m.vertices[3 * v], m.vertices[3 * v + 1], m.vertices[3 * v + 2]};
  };
  D3 a = V(0), b = V(1), c = V(2), org{o[0], o[1], o[2]}, dir{d[0], d[1], d[2]};
  D3 e1 = sub(b, a), e2 = sub(c, a), p = crs(dir, e2);
  double det = dt(e1, p);
  RefHit r;
  if (det == 0) return r;
  double inv = 1.0 / det;
  D3 s = sub(org, a);
  double u = dt(s, p) * inv;
  D3 q = crs(s, e1);
  double v = dt(dir, q) * inv;
  r.t = dt(e2, q) * inv;
  r.margin = std::min({u, v, 1 - u - v});
  r.hit = r.margin >= 0;
  return r;
}

bool degenerate64(const Mesh& m, uint64_t t) {
  // The library's rule is on the float cross product; the test scenes only hold triangles
  // that are exactly degenerate (repeated or collinear, exactly representable points).
  return is_degenerate_triangle(m.view(), t);
}

Hits trace(const Mesh& m, const std::vector<float>& o, const std::vector<float>& d, float tmin = 0.f,
           float tmax = INFINITY, bool any = false) {
  RayBatch b;
  b.origins = o.data();
  b.directions = d.data();
  b.count = o.size() / 3;
  b.tmin = tmin;
  b.tmax = tmax;
  b.any_hit = any;
  return trace_bruteforce(m.view(), b, Device::CPU);
}

void add_tri(Mesh& m, D3 a, D3 b, D3 c) {
  uint32_t base = uint32_t(m.num_vertices());
  for (D3 p : {a, b, c}) {
    m.vertices.push_back(float(p.x));
    m.vertices.push_back(float(p.y));
    m.vertices.push_back(float(p.z));
  }
  for (uint32_t k = 0; k < 3; ++k) m.indices.push_back(base + k);
}

// A random soup with exactly degenerate triangles mixed in.
Mesh soup(uint64_t n, uint64_t seed, uint64_t* degenerate_count) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0, 1), s(-0.15, 0.15);
  Mesh m;
  *degenerate_count = 0;
  for (uint64_t i = 0; i < n; ++i) {
    D3 c{u(rng), u(rng), u(rng)};
    D3 a{c.x + s(rng), c.y + s(rng), c.z + s(rng)}, b{c.x + s(rng), c.y + s(rng), c.z + s(rng)};
    if (i % 25 == 7) {
      add_tri(m, a, a, b);  // repeated vertex
      ++*degenerate_count;
    } else if (i % 25 == 13) {
      uint32_t base = uint32_t(m.num_vertices());
      add_tri(m, a, a, a);
      m.indices[3 * (m.num_triangles() - 1) + 1] = base;  // repeated index
      ++*degenerate_count;
    } else {
      add_tri(m, a, b, c);
    }
  }
  return m;
}

void random_rays(uint64_t n, uint64_t seed, std::vector<float>& o, std::vector<float>& d) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<float> u(-0.5f, 1.5f), t(0.f, 1.f), len(0.3f, 3.f);
  o.resize(3 * n);
  d.resize(3 * n);
  for (uint64_t i = 0; i < n; ++i) {
    float dir[3], l2 = 0, scale = len(rng);
    for (int k = 0; k < 3; ++k) {
      o[3 * i + k] = u(rng);
      dir[k] = t(rng) - o[3 * i + k];
      l2 += dir[k] * dir[k];
    }
    for (int k = 0; k < 3; ++k) d[3 * i + k] = dir[k] / std::sqrt(l2) * scale;  // unnormalised on purpose
  }
}

struct Comparison {
  uint64_t rays = 0, hits = 0, agree = 0, grazing = 0, bad = 0;
  std::string first_bad;
};

// The closest hit of each ray in float64, skipping degenerate triangles, with the
// tolerance classes of the comparison.
Comparison compare_closest(const Mesh& m, const std::vector<float>& o, const std::vector<float>& d, const Hits& h,
                           float tmin, float tmax) {
  const double eps = 1e-5;
  Comparison cmp;
  uint64_t n = o.size() / 3;
  cmp.rays = n;
  for (uint64_t i = 0; i < n; ++i) {
    int32_t best = -1;
    double bt = INFINITY, bmargin = 0, second = INFINITY;
    bool near_edge = false;  // some triangle in range is hit or missed within eps of an edge
    for (uint64_t k = 0; k < m.num_triangles(); ++k) {
      if (degenerate64(m, k)) continue;
      RefHit r = mt64(m, k, &o[3 * i], &d[3 * i]);
      bool in_range = r.t >= tmin && r.t <= tmax;
      if (std::fabs(r.margin) < eps && std::isfinite(r.t) &&
          r.t >= tmin - eps * std::fabs(r.t) && r.t <= tmax + eps * std::fabs(r.t))
        near_edge = true;
      if (r.hit && in_range) {
        if (r.t < bt) {
          second = bt;
          bt = r.t;
          best = int32_t(k);
          bmargin = r.margin;
        } else if (r.t < second) {
          second = r.t;
        }
      }
    }
    (void)bmargin;
    if (h.prim[i] >= 0) ++cmp.hits;
    bool tie = best >= 0 && second - bt <= eps * std::max(1.0, std::fabs(bt));
    if (h.prim[i] == best && (best < 0 ? std::isinf(h.t[i]) : std::fabs(h.t[i] - bt) <= eps * std::max(1.0, std::fabs(bt)))) {
      ++cmp.agree;
    } else if (near_edge || tie) {
      ++cmp.grazing;
    } else {
      if (cmp.bad == 0)
        cmp.first_bad = "ray " + std::to_string(i) + ": got prim " + std::to_string(h.prim[i]) + " t " +
                        std::to_string(h.t[i]) + ", float64 reference prim " + std::to_string(best) + " t " +
                        std::to_string(bt);
      ++cmp.bad;
    }
  }
  return cmp;
}

}  // namespace

TEST(BruteForce, ClosestHitsAgreeWithFloat64MollerTrumbore) {
  uint64_t ndeg = 0;
  Mesh m = soup(400, 7, &ndeg);
  std::vector<float> o, d;
  random_rays(20000, 8, o, d);
  Hits h = trace(m, o, d);
  ASSERT_EQ(h.t.size(), 20000u);
  ASSERT_EQ(h.prim.size(), 20000u);
  EXPECT_EQ(h.stats.backend, "cpu");
  Comparison cmp = compare_closest(m, o, d, h, 0.f, INFINITY);
  EXPECT_EQ(cmp.bad, 0u) << cmp.first_bad;
  EXPECT_GT(cmp.hits, 5000u);             // the scene is actually hit
  EXPECT_LT(cmp.hits, 20000u);            // and missed
  EXPECT_LE(cmp.grazing, cmp.rays / 500);  // grazing cases are rare: bounded at 0.2%
  for (uint64_t i = 0; i < h.prim.size(); ++i) {
    if (h.prim[i] < 0) ASSERT_TRUE(std::isinf(h.t[i]) && h.t[i] > 0) << i;
    else ASSERT_FALSE(is_degenerate_triangle(m.view(), uint64_t(h.prim[i]))) << "degenerate triangle hit";
  }
}

TEST(BruteForce, RayIntervalIsRespected) {
  uint64_t ndeg = 0;
  Mesh m = soup(300, 17, &ndeg);
  std::vector<float> o, d;
  random_rays(5000, 18, o, d);
  const float tmin = 0.4f, tmax = 1.1f;
  Hits h = trace(m, o, d, tmin, tmax);
  Comparison cmp = compare_closest(m, o, d, h, tmin, tmax);
  EXPECT_EQ(cmp.bad, 0u) << cmp.first_bad;
  EXPECT_LE(cmp.grazing, cmp.rays / 200);
  for (uint64_t i = 0; i < h.t.size(); ++i)
    if (h.prim[i] >= 0) ASSERT_TRUE(h.t[i] >= tmin && h.t[i] <= tmax) << i;
}

TEST(BruteForce, AnyHitFindsAHitExactlyWhenClosestDoes) {
  uint64_t ndeg = 0;
  Mesh m = soup(300, 27, &ndeg);
  std::vector<float> o, d;
  random_rays(5000, 28, o, d);
  for (float tmax : {INFINITY, 0.8f}) {
    Hits closest = trace(m, o, d, 0.f, tmax, false);
    Hits any = trace(m, o, d, 0.f, tmax, true);
    uint64_t differ = 0;
    for (uint64_t i = 0; i < o.size() / 3; ++i) {
      ASSERT_EQ(any.prim[i] >= 0, closest.prim[i] >= 0) << "ray " << i;  // same predicate, same triangles
      if (any.prim[i] < 0) {
        ASSERT_TRUE(std::isinf(any.t[i]));
        continue;
      }
      ASSERT_GE(any.t[i], closest.t[i]);
      ASSERT_LE(any.t[i], tmax);
      differ += any.prim[i] != closest.prim[i];
      // The reported triangle is really hit there (float64, within grazing tolerance).
      RefHit r = mt64(m, uint64_t(any.prim[i]), &o[3 * i], &d[3 * i]);
      ASSERT_GT(r.margin, -1e-5) << "ray " << i;
      ASSERT_NEAR(r.t, any.t[i], 1e-5 * std::max(1.0, r.t)) << "ray " << i;
    }
    EXPECT_GT(differ, 0u);  // any-hit does stop early
  }
}

namespace {
// Two axis-aligned squares (two triangles each) at z = 2 and z = 4.
Mesh stacked() {
  Mesh m;
  for (double z : {2.0, 4.0}) {
    add_tri(m, {0, 0, z}, {1, 0, z}, {1, 1, z});
    add_tri(m, {0, 0, z}, {1, 1, z}, {0, 1, z});
  }
  return m;
}
}  // namespace

TEST(BruteForce, TminTmaxAreInclusiveAndExact) {
  Mesh m = stacked();
  std::vector<float> o = {0.75f, 0.25f, 0.f}, d = {0.f, 0.f, 1.f};
  auto one = [&](float tmin, float tmax) {
    Hits h = trace(m, o, d, tmin, tmax);
    return std::make_pair(h.prim[0], h.t[0]);
  };
  EXPECT_EQ(one(0, INFINITY), std::make_pair(0, 2.0f));
  EXPECT_EQ(one(0, 2.0f), std::make_pair(0, 2.0f));  // t == tmax is a hit
  EXPECT_EQ(one(0, std::nextafter(2.0f, 0.f)).first, -1);
  EXPECT_EQ(one(2.0f, 3.0f), std::make_pair(0, 2.0f));  // t == tmin is a hit
  EXPECT_EQ(one(std::nextafter(2.0f, 3.f), INFINITY), std::make_pair(2, 4.0f));
  EXPECT_EQ(one(4.0f, 4.0f), std::make_pair(2, 4.0f));
  EXPECT_EQ(one(4.5f, INFINITY).first, -1);
  EXPECT_TRUE(std::isinf(one(4.5f, INFINITY).second));
  // t is measured along the unnormalised direction.
  d = {0.f, 0.f, 4.f};
  EXPECT_EQ(one(0, INFINITY), std::make_pair(0, 0.5f));
  // Pointing away: nothing.
  d = {0.f, 0.f, -1.f};
  EXPECT_EQ(one(0, INFINITY).first, -1);
}

TEST(BruteForce, DegenerateTrianglesAreNeverHit) {
  Mesh m;
  add_tri(m, {0, 0, 1}, {0, 0, 1}, {1, 1, 1});         // repeated point
  add_tri(m, {-1, 0, 1}, {1, 0, 1}, {0.5, 0, 1});      // collinear, along the ray's target line
  add_tri(m, {0.25, 0, 1}, {0.25, 0, 1}, {0.25, 0, 1});  // a point
  add_tri(m, {-1, -1, 3}, {2, -1, 3}, {-1, 2, 3});     // a real one behind them
  uint32_t base = uint32_t(m.num_vertices());
  m.vertices.insert(m.vertices.end(), {-1, -1, 1.5f, 2, -1, 1.5f});
  m.indices.insert(m.indices.end(), {base, base + 1, base});  // repeated index
  for (uint64_t t : {0, 1, 2, 4}) EXPECT_TRUE(is_degenerate_triangle(m.view(), t)) << t;
  std::vector<float> o, d;
  for (float x : {0.f, 0.25f, 0.5f, 0.75f}) {
    o.insert(o.end(), {x, 0.f, 0.f});
    d.insert(d.end(), {0.f, 0.f, 1.f});
  }
  Hits h = trace(m, o, d);
  for (size_t i = 0; i < h.prim.size(); ++i) {
    EXPECT_EQ(h.prim[i], 3) << "ray " << i;
    EXPECT_NEAR(h.t[i], 3.0f, 1e-6f);
  }
  // Only degenerate triangles: every ray misses.
  m.indices.resize(9);
  m.indices.insert(m.indices.end(), {base, base + 1, base});
  h = trace(m, o, d);
  for (size_t i = 0; i < h.prim.size(); ++i) EXPECT_EQ(h.prim[i], -1);
}

TEST(BruteForce, RaysParallelToATriangleMissIt) {
  Mesh m;
  add_tri(m, {0, 0, 2}, {4, 0, 2}, {0, 4, 2});   // in z = 2
  add_tri(m, {0, 0, 0}, {1, 1, 0}, {0, 0, 1});   // in the plane x = y
  std::vector<float> o = {-1, 1, 2,   -1, 1, 1,   -1, -1, 0.25f,   -1, -1, 5},
                     d = {1, 0, 0,    1, 0, 0,    1, 1, 0,          1, 1, 0};
  Hits h = trace(m, o, d);
  for (size_t i = 0; i < h.prim.size(); ++i) EXPECT_EQ(h.prim[i], -1) << "ray " << i;
}

TEST(BruteForce, EmptyInputs) {
  Mesh m = stacked();
  std::vector<float> none;
  Hits h = trace(m, none, none);
  EXPECT_EQ(h.t.size(), 0u);
  Mesh empty;
  std::vector<float> o = {0, 0, 0}, d = {0, 0, 1};
  h = trace(empty, o, d);
  ASSERT_EQ(h.prim.size(), 1u);
  EXPECT_EQ(h.prim[0], -1);
}

namespace {
// Closed meshes: an icosphere (irrational vertex coordinates), rotated; a cube; an octahedron.
Mesh icosphere(int levels, uint64_t seed) {
  const double p = (1 + std::sqrt(5.0)) / 2;
  std::vector<D3> v = {{-1, p, 0}, {1, p, 0}, {-1, -p, 0}, {1, -p, 0}, {0, -1, p}, {0, 1, p},
                       {0, -1, -p}, {0, 1, -p}, {p, 0, -1}, {p, 0, 1}, {-p, 0, -1}, {-p, 0, 1}};
  std::vector<uint32_t> f = {0, 11, 5, 0, 5, 1, 0, 1, 7, 0, 7, 10, 0, 10, 11, 1, 5, 9, 5, 11, 4, 11, 10, 2,
                             10, 7, 6, 7, 1, 8, 3, 9, 4, 3, 4, 2, 3, 2, 6, 3, 6, 8, 3, 8, 9, 4, 9, 5,
                             2, 4, 11, 6, 2, 10, 8, 6, 7, 9, 8, 1};
  for (int l = 0; l < levels; ++l) {
    std::map<std::pair<uint32_t, uint32_t>, uint32_t> mid;
    auto midpoint = [&](uint32_t a, uint32_t b) {
      auto key = std::make_pair(std::min(a, b), std::max(a, b));
      auto it = mid.find(key);
      if (it != mid.end()) return it->second;
      v.push_back({(v[a].x + v[b].x) / 2, (v[a].y + v[b].y) / 2, (v[a].z + v[b].z) / 2});
      return mid[key] = uint32_t(v.size() - 1);
    };
    std::vector<uint32_t> g;
    for (size_t t = 0; t < f.size(); t += 3) {
      uint32_t a = f[t], b = f[t + 1], c = f[t + 2], ab = midpoint(a, b), bc = midpoint(b, c), ca = midpoint(c, a);
      g.insert(g.end(), {a, ab, ca, b, bc, ab, c, ca, bc, ab, bc, ca});
    }
    f = g;
  }
  // Random rotation (Gram-Schmidt of random vectors) and offset.
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> nd;
  D3 x{nd(rng), nd(rng), nd(rng)}, y{nd(rng), nd(rng), nd(rng)};
  auto norm = [](D3 a) { double l = std::sqrt(dt(a, a)); return D3{a.x / l, a.y / l, a.z / l}; };
  x = norm(x);
  double k = dt(x, y);
  y = norm({y.x - k * x.x, y.y - k * x.y, y.z - k * x.z});
  D3 z = crs(x, y);
  Mesh m;
  for (D3 q : v) {
    q = norm(q);
    D3 r{dt(q, x) + 0.3, dt(q, y) - 0.2, dt(q, z) + 0.1};
    m.vertices.insert(m.vertices.end(), {float(r.x), float(r.y), float(r.z)});
  }
  m.indices = f;
  return m;
}

Mesh box_mesh() {
  Mesh m;
  m.vertices = {0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0, 0, 0, 1, 1, 0, 1, 1, 1, 1, 0, 1, 1};
  m.indices = {0, 2, 1, 0, 3, 2, 4, 5, 6, 4, 6, 7, 0, 1, 5, 0, 5, 4,
               1, 2, 6, 1, 6, 5, 2, 3, 7, 2, 7, 6, 3, 0, 4, 3, 4, 7};
  return m;
}

Mesh octahedron() {
  Mesh m;
  m.vertices = {1, 0, 0, -1, 0, 0, 0, 1, 0, 0, -1, 0, 0, 0, 1, 0, 0, -1};
  m.indices = {0, 2, 4, 2, 1, 4, 1, 3, 4, 3, 0, 4, 2, 0, 5, 1, 2, 5, 3, 1, 5, 0, 3, 5};
  return m;
}

// Rays from interior points toward every vertex and many points on every edge, and rays from
// outside through the same points toward the interior point: all must hit, near t = 1
// (interior, the target is on the surface) or t = 2 (exterior, origin at centre + 3 (p - centre)).
void expect_watertight(const Mesh& m, const std::vector<D3>& centres, const char* name) {
  std::vector<float> o, d;
  std::vector<float> expected_t;
  std::mt19937_64 rng(99);
  std::uniform_real_distribution<float> s(0.f, 1.f);
  auto vert = [&](uint32_t i) { return D3{m.vertices[3 * i], m.vertices[3 * i + 1], m.vertices[3 * i + 2]}; };
  for (D3 c : centres) {
    std::vector<D3> targets;
    for (uint64_t v = 0; v < m.num_vertices(); ++v) targets.push_back(vert(uint32_t(v)));
    for (uint64_t t = 0; t < m.num_triangles(); ++t)
      for (int e = 0; e < 3; ++e) {
        D3 a = vert(m.indices[3 * t + e]), b = vert(m.indices[3 * t + (e + 1) % 3]);
        for (float u : {0.5f, s(rng), s(rng), s(rng)}) {
          // The target is computed in float: on the edge up to rounding, which is the point.
          float px = float(a.x) + u * (float(b.x) - float(a.x)), py = float(a.y) + u * (float(b.y) - float(a.y)),
                pz = float(a.z) + u * (float(b.z) - float(a.z));
          targets.push_back({px, py, pz});
        }
      }
    for (D3 p : targets) {
      float dx = float(p.x - c.x), dy = float(p.y - c.y), dz = float(p.z - c.z);
      o.insert(o.end(), {float(c.x), float(c.y), float(c.z)});
      d.insert(d.end(), {dx, dy, dz});
      expected_t.push_back(1.f);
      o.insert(o.end(), {float(c.x) + 3 * dx, float(c.y) + 3 * dy, float(c.z) + 3 * dz});
      d.insert(d.end(), {-dx, -dy, -dz});
      expected_t.push_back(2.f);
    }
  }
  Hits h = trace(m, o, d);
  uint64_t through = 0, far_off = 0;
  for (size_t i = 0; i < h.prim.size(); ++i) {
    if (h.prim[i] < 0) {
      if (through++ < 5)
        ADD_FAILURE() << name << ": ray " << i << " fell through (org " << o[3 * i] << "," << o[3 * i + 1] << ","
                      << o[3 * i + 2] << " dir " << d[3 * i] << "," << d[3 * i + 1] << "," << d[3 * i + 2] << ")";
    } else if (std::fabs(h.t[i] - expected_t[i]) > 1e-4f) {
      ++far_off;
    }
  }
  EXPECT_EQ(through, 0u) << name << ": " << through << " of " << h.prim.size() << " rays fell through";
  EXPECT_EQ(far_off, 0u) << name << ": hits away from the aimed-at surface point";
}
}  // namespace

TEST(BruteForce, WatertightOnSharedEdgesAndVertices) {
  expect_watertight(octahedron(), {{0, 0, 0}, {0.1, -0.2, 0.05}, {0.3, 0.3, 0.3}}, "octahedron");
  expect_watertight(box_mesh(), {{0.5, 0.5, 0.5}, {0.1, 0.7, 0.3}, {0.25, 0.25, 0.75}}, "cube");
  expect_watertight(icosphere(2, 5), {{0.3, -0.2, 0.1}, {0.5, 0.1, -0.2}, {-0.1, -0.5, 0.4}}, "icosphere");
}

TEST(BruteForce, ClosedMeshNeverLetsRandomInteriorRaysOut) {
  Mesh m = icosphere(2, 11);
  std::mt19937_64 rng(12);
  std::normal_distribution<float> nd;
  std::vector<float> o, d;
  for (int i = 0; i < 40000; ++i) {
    o.insert(o.end(), {0.3f + 0.3f * nd(rng) * 0.3f, -0.2f + 0.3f * nd(rng) * 0.3f, 0.1f + 0.3f * nd(rng) * 0.3f});
    d.insert(d.end(), {nd(rng), nd(rng), nd(rng)});
  }
  Hits h = trace(m, o, d);
  uint64_t misses = 0;
  for (int32_t p : h.prim) misses += p < 0;
  EXPECT_EQ(misses, 0u);
}
