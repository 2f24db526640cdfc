// BVH builder tests: oracle hits, in-core == out-of-core, workers, bounds, faults, edges.
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

#include "boundtree/bvh.h"
#include "boundtree/errors.h"
#include "boundtree/render.h"
#include "boundtree/trace.h"
#include "bvh/bvh_host.h"
#include "bvh/bvh_traverse.h"

using namespace boundtree;

namespace {

Mesh bvh_test_soup(uint32_t n, uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(0.f, 1.f);
  Mesh m;
  for (uint32_t t = 0; t < n; ++t) {
    float cx = u(rng) * 10, cy = u(rng) * 10, cz = u(rng) * 10;
    for (int k = 0; k < 3; ++k) {
      m.vertices.push_back(cx + (u(rng) - 0.5f) * 0.5f);
      m.vertices.push_back(cy + (u(rng) - 0.5f) * 0.5f);
      m.vertices.push_back(cz + (u(rng) - 0.5f) * 0.5f);
      m.indices.push_back(3 * t + k);
    }
  }
  return m;
}

void bvh_test_rays(uint32_t n, uint32_t seed, std::vector<float>& o, std::vector<float>& d) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(0.f, 1.f);
  for (uint32_t i = 0; i < n; ++i) {
    float ox = u(rng) * 14 - 2, oy = u(rng) * 14 - 2, oz = u(rng) * 14 - 2;
    float tx = u(rng) * 10, ty = u(rng) * 10, tz = u(rng) * 10;
    o.insert(o.end(), {ox, oy, oz});
    d.insert(d.end(), {tx - ox, ty - oy, tz - oz});
  }
}

void bvh_expect_oracle(const Bvh& t, const Mesh& m, bool any_hit) {
  std::vector<float> o, d;
  bvh_test_rays(300, 7, o, d);
  RayBatch rb{o.data(), d.data(), 300, 0.f, INFINITY, any_hit};
  Hits a = trace_bvh(t, m.view(), rb, Device::CPU);
  Hits b = trace_bruteforce(m.view(), rb, Device::CPU);
  for (size_t i = 0; i < 300; ++i) {
    if (any_hit) {
      EXPECT_EQ(a.prim[i] >= 0, b.prim[i] >= 0) << i;
    } else {
      EXPECT_EQ(a.prim[i], b.prim[i]) << i;
      if (a.prim[i] >= 0) EXPECT_EQ(a.t[i], b.t[i]) << i;
    }
  }
}

}  // namespace

TEST(Bvh, InCoreMatchesBruteForceAndInvariants) {
  Mesh m = bvh_test_soup(3000, 1);
  BvhOptions o;
  o.device = Device::CPU;
  Bvh t = build_bvh(m.view(), o);
  BvhCheckReport r = check_bvh(t, m.view());
  EXPECT_TRUE(r.ok) << (r.errors.empty() ? "" : r.errors[0]);
  EXPECT_NEAR(t.stats.get("sah_cost"), t.sah_cost(), 1e-9);
  bvh_expect_oracle(t, m, false);
  bvh_expect_oracle(t, m, true);
}

TEST(Bvh, OutOfCoreEqualsInCore) {
  Mesh m = bvh_test_soup(40000, 2);
  BvhOptions o;
  o.device = Device::CPU;
  o.morton_levels = 3;
  Bvh a = build_bvh(m.view(), o);
  o.out_of_core = OutOfCore::On;
  o.splitting_nodes = 64;
  o.memory_limit = 4ull << 20;
  Bvh b = build_bvh(m.view(), o);
  EXPECT_EQ(a.digest(), b.digest());
  EXPECT_GT(b.stats.get("batches"), 1);
  EXPECT_LE(b.stats.get("peak_bytes"), double(o.memory_limit));
  EXPECT_TRUE(check_bvh(b, m.view()).ok);
  o.workers = 3;
  EXPECT_EQ(build_bvh(m.view(), o).digest(), a.digest());
}

// A chain `depth` inner nodes deep: inner node j has triangle j's leaf and inner node j + 1 as
// children (the last inner node's second child is the leaf of triangle `depth`). Every box is
// the same, so a traversal visits every node; with `inner_first` the inner child comes first and
// is visited first, so every leaf waits on the stack: the stack grows to `depth` entries.
Bvh bvh_chain_tree(uint32_t depth, bool inner_first) {
  Bvh t;
  t.num_triangles = depth + 1;
  BvhArrays& a = t.edit();
  const Aabb box{{-5.f, -5.f, -5.f}, {15.f, 15.f, 15.f}};
  a.nodes.assign(2 * depth + 1, BvhNode{});
  uint32_t id = 0;  // inner node j's id
  for (uint32_t j = 0; j < depth; ++j) {
    const uint32_t first = 2 * j + 1;
    const uint32_t next = inner_first ? first : first + 1, leaf = inner_first ? first + 1 : first;
    a.nodes[id].box = box;
    a.nodes[id].first = first;
    a.nodes[leaf].box = box;
    a.nodes[leaf].first = j;
    a.nodes[leaf].count = 1;
    id = next;
  }
  a.nodes[id].box = box;
  a.nodes[id].first = depth;
  a.nodes[id].count = 1;
  for (uint32_t i = 0; i <= depth; ++i) a.prim_indices.push_back(i);
  return t;
}

// A tree deeper than the short traversal stack is traced with the long one: the same hits as
// the brute force, closest and any.
TEST(Bvh, TreeDeeperThanShortStackTracesExactly) {
  const uint32_t depth = 100;
  static_assert(100 > kBvhShortStackSize && 100 < kBvhStackSize, "between the two stacks");
  Mesh m = bvh_test_soup(depth + 1, 5);
  Bvh t = bvh_chain_tree(depth, true);
  bvh_expect_oracle(t, m, false);
  bvh_expect_oracle(t, m, true);
}

// A tree deeper than the traversal stack (as a corrupt or foreign saved tree could be) is
// refused by trace and render alike, before any kernel could overrun the stack.
TEST(Bvh, TreeDeeperThanTraversalStackIsRefused) {
  const uint32_t depth = 200;
  Mesh m = bvh_test_soup(depth + 1, 3);
  Bvh t = bvh_chain_tree(depth, false);
  std::vector<float> o, d;
  bvh_test_rays(4, 1, o, d);
  RayBatch rb{o.data(), d.data(), 4, 0.f, INFINITY, false};
  auto refused = [](auto&& call) {
    try {
      call();
    } catch (const Error& e) {
      return std::string(e.what()).find("deeper than the traversal stack") != std::string::npos;
    }
    return false;
  };
  EXPECT_TRUE(refused([&] { trace_bvh(t, m.view(), rb, Device::CPU); }));
  RenderOptions ro;
  ro.width = ro.height = 8;
  ro.device = Device::CPU;
  EXPECT_TRUE(refused([&] { render_bvh(t, m.view(), ro); }));
}

// A child pointing back at its node (a cycle) or a child id that wraps: the digest and the
// SAH refuse the tree, the checker reports it; none of them loops.
TEST(Bvh, CyclesAndWrappedChildrenAreRefused) {
  Mesh m = bvh_test_soup(5, 3);
  Bvh cyclic = bvh_chain_tree(4, true);
  cyclic.edit().nodes[1].first = 1;  // inner node 1's children would be 1 and 2
  EXPECT_THROW(cyclic.digest(), Error);
  EXPECT_THROW(cyclic.sah_cost(), Error);
  EXPECT_FALSE(check_bvh(cyclic, m.view()).ok);
  for (uint32_t first : {0xfffffffeu, 0xffffffffu}) {
    Bvh wrapped = bvh_chain_tree(4, true);
    wrapped.edit().nodes[0].first = first;
    EXPECT_THROW(wrapped.digest(), Error);
    EXPECT_THROW(wrapped.sah_cost(), Error);
    EXPECT_FALSE(check_bvh(wrapped, m.view()).ok) << first;
  }
}

// The checker catches each kind of damage a builder could do: a child box sticking out of its
// parent, a leaf box that misses part of its triangle, a triangle dropped from the leaves.
TEST(Bvh, CheckerDetectsBrokenTrees) {
  Mesh m = bvh_test_soup(2000, 7);
  BvhOptions o;
  o.device = Device::CPU;
  const Bvh t = build_bvh(m.view(), o);
  ASSERT_TRUE(check_bvh(t, m.view()).ok);
  const auto& nodes = t.nodes();
  uint32_t inner = 0, leaf = 0;
  while (nodes[inner].is_leaf() || inner == 0) ++inner;  // an inner node below the root
  while (!nodes[leaf].is_leaf() || nodes[leaf].count < 2) ++leaf;
  Bvh a = t;
  a.edit().nodes[inner].box.hi.x = nodes[0].box.hi.x + 1.0f;  // out of every ancestor
  BvhCheckReport ra = check_bvh(a, m.view());
  EXPECT_FALSE(ra.ok);
  Bvh b = t;
  Aabb& lb = b.edit().nodes[leaf].box;
  lb.hi.x = lb.lo.x + 0.25f * (lb.hi.x - lb.lo.x);  // no longer holds its triangles
  EXPECT_FALSE(check_bvh(b, m.view()).ok);
  Bvh c = t;
  c.edit().nodes[leaf].count -= 1;  // the leaf's last triangle is reached by no one
  BvhCheckReport rc = check_bvh(c, m.view());
  EXPECT_FALSE(rc.ok);
  EXPECT_EQ(rc.reachable_prims + 1, rc.expected_prims);
}

TEST(Bvh, EmptyAndSingle) {
  Mesh e;
  BvhOptions o;
  o.device = Device::CPU;
  Bvh t = build_bvh(e.view(), o);
  EXPECT_EQ(t.nodes().size(), 0u);
  Mesh one;
  one.vertices = {0, 0, 0, 1, 0, 0, 0, 1, 0};
  one.indices = {0, 1, 2};
  Bvh s = build_bvh(one.view(), o);
  EXPECT_EQ(s.nodes().size(), 1u);
  EXPECT_TRUE(check_bvh(s, one.view()).ok);
}

// An allocation made to fail surfaces as the injected PoolExhausted (never another error, a
// crash or a wrong tree); a build whose failing allocation never comes gives the clean build's tree.
TEST(Bvh, FaultInjectionIsTypedError) {
  Mesh m = bvh_test_soup(2000, 3);
  BvhOptions clean;
  clean.device = Device::CPU;
  const std::string want = build_bvh(m.view(), clean).digest();
  int failures = 0;
  for (int k = 0; k < 40; k += 3) {
    BvhOptions o = clean;
    o.fail_allocation = k;
    try {
      EXPECT_EQ(build_bvh(m.view(), o).digest(), want) << "allocation " << k;
    } catch (const PoolExhausted& e) {
      EXPECT_TRUE(e.injected) << "allocation " << k << ": " << e.what();
      ++failures;
    } catch (const Error& e) {
      ADD_FAILURE() << "allocation " << k << ": not the injected failure: " << e.what();
    }
  }
  EXPECT_GT(failures, 0) << "no injected allocation failure reached the caller";
}
