// Reference SAH kd-tree builder, digest, SAH recomputation, invariant checker, save/load.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <unistd.h>
#include <cstdio>
#include <fstream>
#include <random>
#include <string>
#include <vector>

#include "api/backend_api.h"
#include "api/tree_file.h"
#include "boundtree/errors.h"
#include "boundtree/kd_checks.h"
#include "boundtree/kdtree.h"
#include "boundtree/trace.h"
#include "boundtree/tree_io.h"

using namespace boundtree;

namespace {

Mesh ref_random_mesh(int n, uint32_t seed, float size = 0.08f) {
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

KdTree ref_build(const Mesh& m, KdTreeOptions o = {}) {
  o.method = "reference";
  return build_kdtree(m.view(), o);
}

std::string tmp_path(const char* name) {
  return std::string(::testing::TempDir()) + "/boundtree_kd_" + name + "_" + std::to_string(::getpid());
}

std::vector<char> read_all(const std::string& p) {
  std::ifstream f(p, std::ios::binary);
  return std::vector<char>(std::istreambuf_iterator<char>(f), {});
}
void write_all(const std::string& p, const std::vector<char>& d) {
  std::ofstream f(p, std::ios::binary | std::ios::trunc);
  f.write(d.data(), std::streamsize(d.size()));
}

void expect_error_containing(const std::string& path, const char* what) {
  try {
    load_kdtree(path);
    ADD_FAILURE() << "loading " << path << " did not fail (expected '" << what << "')";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(what), std::string::npos) << e.what();
  }
}

}  // namespace

TEST(KdReference, InvariantsAndStats) {
  for (uint32_t seed : {1u, 2u}) {
    Mesh m = ref_random_mesh(3000, seed);
    KdTree t = ref_build(m);
    KdCheckReport r = check_kdtree(t, m.view());
    EXPECT_TRUE(r.ok()) << (r.examples.empty() ? "" : r.examples[0]);
    EXPECT_EQ(r.missing_references, 0u);
    EXPECT_EQ(r.bad_references, 0u);
    EXPECT_EQ(t.stats.backend, "reference");
    EXPECT_EQ(t.stats.get("nodes"), double(t.nodes.size()));
    EXPECT_EQ(t.stats.get("references"), double(t.leaf_indices.size()));
    EXPECT_EQ(t.stats.get("leaves") + t.stats.get("inner_nodes"), double(t.nodes.size()));
    EXPECT_EQ(t.stats.get("peak_bytes"), 0.0);
    EXPECT_NEAR(t.stats.get("sah_cost"), t.sah_cost(), 1e-9 * t.sah_cost());
    EXPECT_NEAR(r.sah_cost, t.sah_cost(), 1e-12 * t.sah_cost());
    EXPECT_LE(t.stats.get("depth"), t.stats.get("max_depth"));
    // A good tree: far cheaper than one leaf holding everything.
    EXPECT_LT(t.sah_cost(), 0.05 * 1.5 * 3000);
    // Children adjacent and after their parent, root at 0.
    for (const KdNode& n : t.nodes)
      if (!n.is_leaf()) { EXPECT_GT(n.left(), 0u); EXPECT_LT(n.left() + 1, t.nodes.size()); }
  }
}

TEST(KdReference, SahMatchesHandComputation) {
  // Two far-apart triangles: one split between them beats the single leaf.
  Mesh m;
  m.vertices = {0, 0, 0, 1, 0, 0, 0, 1, 0, 10, 0, 0, 11, 0, 0, 10, 1, 0.5f};
  m.indices = {0, 1, 2, 3, 4, 5};
  KdTree t = ref_build(m);
  ASSERT_GE(t.nodes.size(), 3u);
  EXPECT_FALSE(t.nodes[0].is_leaf());
  // Recompute by hand from the cells.
  double total = 0;
  struct It { uint32_t n; Aabb c; };
  std::vector<It> st{{0, t.bounds}};
  auto area = [](const Aabb& b) {
    double x = double(b.hi.x) - b.lo.x, y = double(b.hi.y) - b.lo.y, z = double(b.hi.z) - b.lo.z;
    return x * y + y * z + z * x;
  };
  while (!st.empty()) {
    It it = st.back(); st.pop_back();
    const KdNode& n = t.nodes[it.n];
    if (n.is_leaf()) { total += 1.5 * n.count() * area(it.c); continue; }
    total += 1.0 * area(it.c);
    Aabb l = it.c, r = it.c;
    l.hi[n.axis()] = n.split(); r.lo[n.axis()] = n.split();
    st.push_back({n.left(), l}); st.push_back({n.left() + 1, r});
  }
  EXPECT_NEAR(t.sah_cost(), total / area(t.bounds), 1e-12);
}

TEST(KdReference, EmptyAndDegenerate) {
  Mesh empty;
  KdTree t = ref_build(empty);
  ASSERT_EQ(t.nodes.size(), 1u);
  EXPECT_TRUE(t.nodes[0].is_leaf());
  EXPECT_EQ(t.nodes[0].count(), 0u);
  EXPECT_EQ(t.sah_cost(), 0.0);
  EXPECT_TRUE(check_kdtree(t, empty.view()).ok());
  EXPECT_FALSE(t.digest().empty());

  // Degenerate triangles (repeated index, collinear) never enter the tree.
  Mesh m = ref_random_mesh(500, 3);
  uint32_t nv = uint32_t(m.num_vertices());
  m.vertices.insert(m.vertices.end(), {0, 0, 0, 1, 1, 1, 2, 2, 2});
  m.indices.insert(m.indices.end(), {nv, nv + 1, nv + 2, 0, 0, 1});
  KdTree d = ref_build(m);
  for (uint32_t id : d.leaf_indices) EXPECT_LT(id, 500u);
  EXPECT_EQ(d.stats.get("degenerate"), 2.0);
  EXPECT_EQ(d.num_triangles, 502u);
  KdCheckReport r = check_kdtree(d, m.view());
  EXPECT_TRUE(r.ok()) << (r.examples.empty() ? "" : r.examples[0]);
}

TEST(KdReference, DepthLimit) {
  Mesh m = ref_random_mesh(2000, 5);
  KdTreeOptions o;
  o.max_depth = 4;
  KdTree t = ref_build(m, o);
  EXPECT_LE(t.stats.get("depth"), 4.0);
  EXPECT_TRUE(check_kdtree(t, m.view()).ok());
  o.max_depth = 0;
  KdTree u = ref_build(m, o);
  EXPECT_EQ(u.stats.get("max_depth"), 22.0);  // round(8 + 1.3 log2 2000) = round(22.26)
  // The GPU builders' rule: 8 + 1.3 log2 2500 = 22.67 rounds to 23 (truncation would give 22).
  Mesh m2 = ref_random_mesh(2500, 6);
  EXPECT_EQ(ref_build(m2, o).stats.get("max_depth"), 23.0);
}

TEST(KdReference, CostsChangeTheTree) {
  Mesh m = ref_random_mesh(2000, 6);
  KdTreeOptions cheap;
  cheap.intersection_cost = 0.2f;
  KdTree a = ref_build(m), b = ref_build(m, cheap);
  EXPECT_NE(a.digest(), b.digest());
  EXPECT_LT(b.nodes.size(), a.nodes.size());
}

TEST(KdDigest, StableAndSensitive) {
  Mesh m = ref_random_mesh(2000, 7);
  KdTree a = ref_build(m), b = ref_build(m);
  EXPECT_EQ(a.digest(), b.digest());
  EXPECT_EQ(a.digest().size(), 16u);
  // Another mesh, another tree.
  EXPECT_NE(a.digest(), ref_build(ref_random_mesh(2000, 8)).digest());
  // One split moved by an ulp.
  KdTree c = a;
  for (KdNode& n : c.nodes)
    if (!n.is_leaf()) { n.word1 += 1; break; }
  EXPECT_NE(a.digest(), c.digest());
  // One leaf reference changed.
  KdTree d = a;
  d.leaf_indices[0] ^= 1;
  EXPECT_NE(a.digest(), d.digest());
}

TEST(KdDigest, IndependentOfConstructionOrder) {
  // Relabel the node array (children swapped in storage but same tree): same digest.
  Mesh m = ref_random_mesh(1000, 9);
  KdTree a = ref_build(m);
  // Rebuild the array in BFS order and reverse each leaf's index list.
  KdTree b = a;
  b.nodes.clear();
  b.leaf_indices.clear();
  std::vector<uint32_t> queue{0};
  b.nodes.push_back(a.nodes[0]);
  std::vector<uint32_t> where{0};
  for (size_t q = 0; q < queue.size(); ++q) {
    const KdNode& n = a.nodes[queue[q]];
    uint32_t self = where[q];
    if (n.is_leaf()) {
      uint32_t first = uint32_t(b.leaf_indices.size());
      for (uint32_t k = n.count(); k-- > 0;) b.leaf_indices.push_back(a.leaf_indices[n.first() + k]);
      b.nodes[self] = KdNode::leaf(first, n.count());
    } else {
      uint32_t l = uint32_t(b.nodes.size());
      b.nodes.push_back({});
      b.nodes.push_back({});
      b.nodes[self] = KdNode::inner(n.axis(), n.split(), l);
      queue.push_back(n.left()); where.push_back(l);
      queue.push_back(n.left() + 1); where.push_back(l + 1);
    }
  }
  EXPECT_NE(a.nodes[1].word0, b.nodes[1].word0 + 1);  // (the layouts differ in general)
  EXPECT_EQ(a.digest(), b.digest());
  EXPECT_DOUBLE_EQ(a.sah_cost(), b.sah_cost());
}

TEST(KdChecks, DetectsBrokenTrees) {
  Mesh m = ref_random_mesh(1000, 10);
  KdTree t = ref_build(m);
  ASSERT_TRUE(check_kdtree(t, m.view()).ok());
  // Drop a reference from a leaf: missing + maybe unreachable.
  KdTree a = t;
  for (KdNode& n : a.nodes)
    if (n.is_leaf() && n.count() > 1) { n = KdNode::leaf(n.first() + 1, n.count() - 1); break; }
  KdCheckReport ra = check_kdtree(a, m.view());
  EXPECT_FALSE(ra.ok());
  EXPECT_GE(ra.missing_references, 1u);
  EXPECT_FALSE(ra.examples.empty());
  // Reference a far-away triangle.
  KdTree b = t;
  for (KdNode& n : b.nodes)
    if (n.is_leaf() && n.count() > 0) {
      // Find a triangle whose box is far from this leaf: use the cell test via the checker.
      for (uint32_t cand = 0; cand < 1000; ++cand) {
        b.leaf_indices[n.first()] = cand;
        if (check_kdtree(b, m.view()).bad_references > 0) break;
      }
      break;
    }
  EXPECT_GE(check_kdtree(b, m.view()).bad_references, 1u);
  // A cycle.
  KdTree c = t;
  for (size_t i = 1; i < c.nodes.size(); ++i)
    if (!c.nodes[i].is_leaf()) { c.nodes[i] = KdNode::inner(0, c.nodes[i].split(), 0); break; }
  EXPECT_GE(check_kdtree(c, m.view()).structure_errors, 1u);
  EXPECT_THROW(c.digest(), Error);
}

TEST(KdTreeIo, RoundTrip) {
  Mesh m = ref_random_mesh(1500, 11);
  KdTree t = ref_build(m);
  std::string p = tmp_path("rt");
  save_kdtree(t, p);
  EXPECT_EQ(saved_tree_kind(p), "kdtree");
  KdTree u = load_kdtree(p);
  EXPECT_EQ(u.digest(), t.digest());
  EXPECT_EQ(u.nodes.size(), t.nodes.size());
  EXPECT_EQ(u.num_triangles, t.num_triangles);
  EXPECT_EQ(u.stats.backend, "reference");
  EXPECT_EQ(u.stats.values, t.stats.values);
  EXPECT_EQ(u.options.method, "reference");
  EXPECT_EQ(u.options.intersection_cost, t.options.intersection_cost);
  EXPECT_DOUBLE_EQ(u.sah_cost(), t.sah_cost());
  // Empty tree too.
  KdTree e = ref_build(Mesh{});
  save_kdtree(e, p);
  EXPECT_EQ(load_kdtree(p).digest(), e.digest());
  std::remove(p.c_str());
}

TEST(KdTreeIo, BadFiles) {
  Mesh m = ref_random_mesh(300, 12);
  KdTree t = ref_build(m);
  std::string p = tmp_path("bad");
  save_kdtree(t, p);
  std::vector<char> good = read_all(p);

  expect_error_containing(p + ".missing", "cannot open");
  write_all(p, std::vector<char>(good.begin(), good.begin() + good.size() / 2));
  expect_error_containing(p, "truncated");
  write_all(p, std::vector<char>(good.begin(), good.begin() + 10));
  expect_error_containing(p, "not a boundtree tree file");
  std::vector<char> longer = good;
  longer.push_back(0);
  write_all(p, longer);
  expect_error_containing(p, "longer than");
  write_all(p, std::vector<char>{'h', 'e', 'l', 'l', 'o', '\n'});
  expect_error_containing(p, "not a boundtree tree file");
  EXPECT_THROW(saved_tree_kind(p), Error);
  // Newer version: the u32 after magic (16) + name length (4) + name (16).
  std::vector<char> newer = good;
  newer[16 + 4 + 16] = char(kTreeFormatVersion + 1);
  write_all(p, newer);
  expect_error_containing(p, "newer boundtree");
  // Another kind of tree.
  std::vector<char> other = good;
  const char bvh_name[] = "boundtree-bvh";
  other.erase(other.begin() + 20, other.begin() + 36);
  other.insert(other.begin() + 20, bvh_name, bvh_name + 13);
  other[16] = 13;
  write_all(p, other);
  EXPECT_EQ(saved_tree_kind(p), "bvh");
  expect_error_containing(p, "not a 'boundtree-kdtree'");
  // A corrupted node pointing out of range: the checksum finds it; with the checksum made to
  // match (header consistent), the structure check does.
  std::vector<char> corrupt = good;
  size_t nodes_at = good.size() - 8 - 4 * t.leaf_indices.size() - 8 * t.nodes.size();
  uint32_t w = 0xfffffff0u;  // inner node, left child far out of range
  std::memcpy(&corrupt[nodes_at], &w, 4);
  write_all(p, corrupt);
  expect_error_containing(p, "damaged");
  // magic (16), name length (4), name (16), version (4), body length (8), checksum (8), body
  auto reseal = [](std::vector<char>& f) {
    const uint64_t h = tree_file::body_checksum(f.data() + 56, f.size() - 56);
    for (int i = 0; i < 8; ++i) f[48 + i] = char(uint8_t(h >> (8 * i)));
  };
  reseal(corrupt);
  write_all(p, corrupt);
  expect_error_containing(p, "corrupt kd-tree");
  // The root's left child pointing back at the root: a cycle traversal would follow forever.
  std::vector<char> cycle = good;
  uint32_t self = (0u << 2) | 0u;
  ASSERT_FALSE(t.nodes[0].is_leaf());
  std::memcpy(&cycle[nodes_at], &self, 4);
  reseal(cycle);
  write_all(p, cycle);
  expect_error_containing(p, "corrupt kd-tree");
  std::remove(p.c_str());
}

TEST(KdReference, LargeSceneBuildsAValidTree) {
  // 200k triangles: the sweep's tree at scale passes the invariant checker (its speed is a
  // benchmark's business, not a test's).
  Mesh m = ref_random_mesh(200000, 13, 0.004f);
  KdTree t = ref_build(m);
  EXPECT_GT(t.nodes.size(), 100000u);
  const KdCheckReport r = check_kdtree(t, m.view());
  EXPECT_TRUE(r.ok()) << (r.examples.empty() ? std::string() : r.examples.front());
}

TEST(KdReference, PlanarTrianglesOnCellFacesAreCutOff) {
  // A tall "building": a fan-tessellated floor (z = 0) and roof (z = 10) over the unit square.
  // Every triangle shares the centre vertex, so x/y planes barely separate them, and the only
  // z events lie on the cell's faces. The sweep must cut each fan off into a flat cell (a
  // plane on a face of the cell, planar triangles on the flat side): SAH far below what
  // x/y splits alone reach (about 33 for this mesh).
  const int k = 32;
  Mesh m;
  for (float z : {0.f, 10.f}) {
    uint32_t c = uint32_t(m.num_vertices());
    m.vertices.insert(m.vertices.end(), {0.5f, 0.5f, z});
    for (int i = 0; i < k; ++i) {
      // Rim of the square, walked counter-clockwise: 8 points per side.
      int s = i / 8, j = i % 8;
      float f = j / 8.f, x = s == 0 ? f : s == 1 ? 1.f : s == 2 ? 1.f - f : 0.f;
      float y = s == 0 ? 0.f : s == 1 ? f : s == 2 ? 1.f : 1.f - f;
      m.vertices.insert(m.vertices.end(), {x, y, z});
    }
    for (int i = 0; i < k; ++i) m.indices.insert(m.indices.end(), {c, c + 1 + uint32_t(i), c + 1 + uint32_t((i + 1) % k)});
  }
  KdTree t = ref_build(m);
  KdCheckReport r = check_kdtree(t, m.view());
  EXPECT_TRUE(r.ok()) << (r.examples.empty() ? "" : r.examples[0]);
  EXPECT_NEAR(t.stats.get("sah_cost"), t.sah_cost(), 1e-9 * t.sah_cost());
  bool flat_cut = false;
  for (const KdNode& n : t.nodes)
    if (!n.is_leaf() && n.axis() == 2 && (n.split() == 0.f || n.split() == 10.f)) flat_cut = true;
  EXPECT_TRUE(flat_cut);
  EXPECT_LT(t.sah_cost(), 20.0) << "nodes " << t.nodes.size();

  // Traced hits equal brute force, also for rays in, along and starting on the two planes.
  std::mt19937 rng(31);
  std::uniform_real_distribution<float> u(-0.2f, 1.2f), h(-1.f, 11.f);
  std::uniform_int_distribution<int> g(0, 8);
  std::vector<float> o, d;
  auto add = [&](Vec3 a, Vec3 b) { o.insert(o.end(), {a.x, a.y, a.z}); d.insert(d.end(), {b.x, b.y, b.z}); };
  for (int i = 0; i < 500; ++i) {
    float zp = (i & 1) ? 10.f : 0.f;
    add({u(rng), u(rng), h(rng)}, {u(rng) - 0.5f, u(rng) - 0.5f, u(rng) - 0.5f});  // oblique
    add({u(rng), u(rng), 12.f}, {0, 0, -1});                                     // straight down
    add({g(rng) / 8.f, g(rng) / 8.f, -1.f}, {0, 0, 1});                          // up, on rim vertices
    add({u(rng), u(rng), zp}, {u(rng) - 0.5f, u(rng) - 0.5f, 0});                // in a plane
    add({u(rng), u(rng), zp}, {u(rng) - 0.5f, u(rng) - 0.5f, u(rng) - 0.5f});    // starting on a plane
    add({-0.5f, g(rng) / 8.f, zp}, {1, 0, 0});                                   // along an axis, in a plane
  }
  for (bool any : {false, true}) {
    RayBatch b;
    b.origins = o.data();
    b.directions = d.data();
    b.count = o.size() / 3;
    b.any_hit = any;
    Hits kd = trace_kdtree(t, m.view(), b, Device::CPU), bf = trace_bruteforce(m.view(), b, Device::CPU);
    ASSERT_EQ(kd.prim.size(), bf.prim.size());
    int bad = 0, hits = 0;
    for (size_t i = 0; i < kd.prim.size(); ++i) {
      hits += bf.prim[i] >= 0;
      bool ok = any ? (kd.prim[i] >= 0) == (bf.prim[i] >= 0)
                    : kd.prim[i] == bf.prim[i] ? (kd.t[i] == bf.t[i] || (std::isinf(kd.t[i]) && std::isinf(bf.t[i])))
                                               : (kd.prim[i] >= 0 && bf.prim[i] >= 0 &&
                                                  std::fabs(kd.t[i] - bf.t[i]) <= 1e-5f * std::fabs(bf.t[i]));
      if (!ok && ++bad <= 5)
        ADD_FAILURE() << (any ? "any-hit" : "closest") << " ray " << i << ": kd " << kd.prim[i] << "@" << kd.t[i]
                      << " vs oracle " << bf.prim[i] << "@" << bf.t[i];
    }
    EXPECT_EQ(bad, 0);
    EXPECT_GT(hits, 500);
  }
}
