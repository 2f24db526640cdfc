// GPU kd-tree builder (Zhou et al. + PBFS), run on the CPU backend: structure, invariants,
// determinism, PBFS tree == unbounded tree, memory bound, rollback, slots, fault injection.
#include <gtest/gtest.h>
#include <omp.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <random>

#include "api/backend_api.h"
#include "boundtree/errors.h"
#include "boundtree/kd_checks.h"
#include "boundtree/tree_io.h"
#include "kdtree/kd_build_state.h"

using namespace boundtree;

namespace {

void add_tri(Mesh& m, Vec3 a, Vec3 b, Vec3 c) {
  for (Vec3 p : {a, b, c}) {
    m.vertices.push_back(p.x);
    m.vertices.push_back(p.y);
    m.vertices.push_back(p.z);
    m.indices.push_back(uint32_t(m.indices.size()));
  }
}

// Random small triangles in the unit cube plus some long thin ones (they get clipped a lot).
Mesh soup(int n, uint32_t seed, float size = 0.03f, int slivers = 0) {
  Mesh m;
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(0.f, 1.f);
  for (int t = 0; t < n; ++t) {
    Vec3 c{u(rng), u(rng), u(rng)};
    add_tri(m, c, c + Vec3{size * u(rng), size * u(rng), size * u(rng)},
            c + Vec3{size * u(rng), size * u(rng), size * u(rng)});
  }
  for (int t = 0; t < slivers; ++t) {
    Vec3 a{u(rng), u(rng), u(rng)}, b{u(rng), u(rng), u(rng)};
    add_tri(m, a, b, b + Vec3{0.002f * u(rng), 0.002f, 0.f});
  }
  return m;
}

KdTree build(const Mesh& m, uint64_t limit = 0, KdTreeOptions o = KdTreeOptions()) {
  o.memory_limit = limit;
  o.device = Device::CPU;
  return cpu::build_kdtree(m.view(), o);
}

double stat(const KdTree& t, const char* k) { return t.stats.get(k, -1); }

void expect_valid(const KdTree& t, const Mesh& m) {
  KdCheckReport r = check_kdtree(t, m.view());
  // The small node stage classifies by clipped boxes without clipping (Zhou et al.). With
  // exact leaf references (the default) every leaf ref's triangle touches its cell; without,
  // a leaf may hold a triangle whose box, not the triangle, touches it. Nothing else may fail.
  if (t.options.exact_leaf_references) {
    EXPECT_EQ(r.bad_references, 0u);
  } else {
    EXPECT_EQ(r.bad_references, r.box_only_references);
    r.bad_references -= r.box_only_references;
  }
  EXPECT_TRUE(r.ok()) << "structure " << r.structure_errors << " bad " << r.bad_references << " missing "
                      << r.missing_references << " unreachable " << r.unreachable_triangles << " "
                      << (r.examples.empty() ? "" : r.examples[0]);
  EXPECT_NEAR(t.sah_cost(), stat(t, "sah_cost"), 1e-9 * std::max(1.0, t.sah_cost()));
}

}  // namespace

// Without warp code the lane version of the candidate list is the one-thread list (its warp
// branch is tested under the emulation in test_warp_lanes.cpp).
TEST(KdBuild, CandidateListLaneVersionOnOneThread) {
  std::mt19937 rng(9);
  std::uniform_int_distribution<int> grid(-4, 4);
  for (int trial = 0; trial < 30; ++trial) {
    const uint32_t n = uint32_t(trial * 2 % 65);
    std::vector<Aabb> boxes(n);
    for (auto& b : boxes)
      for (int a = 0; a < 3; ++a) {
        b.lo[a] = float(grid(rng)) * 0.5f;
        b.hi[a] = b.lo[a] + 0.5f * float(trial % 3);
      }
    float ref[6 * 64], got[6 * 64];
    uint32_t e_ref = 0, e_got = 0, e_count = 0;
    auto box = [&](uint32_t k) { return boxes[k]; };
    for (int a = 0; a < 3; ++a) {
      e_ref = cpu::kd_axis_candidates(boxes.data(), n, a, -1.5f, 1.75f, ref, e_ref);
      e_got = cpu::kd_axis_candidates_lanes(box, n, a, -1.5f, 1.75f, got, e_got, true, 0);
      e_count = cpu::kd_axis_candidates_lanes(box, n, a, -1.5f, 1.75f, nullptr, e_count, false, 0);
    }
    ASSERT_EQ(e_got, e_ref);
    ASSERT_EQ(e_count, e_ref);
    EXPECT_EQ(std::memcmp(ref, got, e_ref * sizeof(float)), 0);
  }
}

TEST(KdBuild, EmptyAndDegenerate) {
  Mesh empty;
  KdTree t = build(empty);
  ASSERT_EQ(t.nodes.size(), 1u);
  EXPECT_TRUE(t.nodes[0].is_leaf());
  EXPECT_EQ(t.nodes[0].count(), 0u);
  Mesh deg;
  add_tri(deg, {0, 0, 0}, {1, 1, 1}, {2, 2, 2});
  add_tri(deg, {0, 0, 0}, {0, 0, 0}, {1, 0, 0});
  t = build(deg);
  ASSERT_EQ(t.nodes.size(), 1u);
  EXPECT_EQ(t.nodes[0].count(), 0u);
  EXPECT_EQ(stat(t, "degenerate"), 2);
  // A few triangles: the root is a small root.
  Mesh few = soup(10, 3, 0.2f);
  add_tri(few, {0, 0, 0}, {0, 0, 0}, {1, 0, 0});
  t = build(few);
  expect_valid(t, few);
  EXPECT_EQ(stat(t, "small_roots"), 1);
}

TEST(KdBuild, StructureAndInvariants) {
  Mesh m = soup(12000, 1, 0.03f, 200);
  KdTree t = build(m);
  expect_valid(t, m);
  EXPECT_EQ(stat(t, "nodes"), double(t.nodes.size()));
  EXPECT_EQ(stat(t, "references"), double(t.leaf_indices.size()));
  EXPECT_GT(stat(t, "large_iterations"), 3);
  EXPECT_GT(stat(t, "clipped_slots"), 0);
  EXPECT_EQ(stat(t, "small_node_stages"), 1);  // unbounded: slots that run short are grown, not freed by a stage
  KdTreeOptions roomy;
  roomy.clipped_slot_factor = 4.0;
  KdTree two_stage = build(m, 0, roomy);
  EXPECT_EQ(stat(two_stage, "small_node_stages"), 1);  // plain two-stage BFS
  EXPECT_EQ(two_stage.digest(), t.digest());
  EXPECT_EQ(stat(t, "rollbacks"), 0);
  EXPECT_EQ(stat(t, "memory_limit"), 0);  // unbounded, as asked
  EXPECT_LE(stat(t, "peak_bytes"), stat(t, "reserved_bytes"));
  // Children adjacent, root at 0, leaf ranges inside leaf_indices.
  for (const KdNode& n : t.nodes) {
    if (n.is_leaf()) EXPECT_LE(uint64_t(n.first()) + n.count(), t.leaf_indices.size());
    else EXPECT_LT(n.left() + 1, t.nodes.size());
  }
}

// The options that came after the file's version 1 (exact leaf references, binned large
// SAH) come back from a saved tree, so checks on a loaded tree know which tree it is.
TEST(KdBuild, SavedTreeKeepsLeafAndLargeSplitOptions) {
  Mesh m = soup(3000, 4, 0.03f, 50);
  KdTreeOptions o;
  o.exact_leaf_references = false;
  o.large_node_sah_bins = 8;
  KdTree t = build(m, 0, o);
  const std::string p = testing::TempDir() + "kd_options.bt";
  save_kdtree(t, p);
  KdTree u = load_kdtree(p);
  std::remove(p.c_str());
  EXPECT_EQ(u.digest(), t.digest());
  EXPECT_FALSE(u.options.exact_leaf_references);
  EXPECT_EQ(u.options.large_node_sah_bins, 8u);
  expect_valid(u, m);
  KdTree d = build(m);
  save_kdtree(d, p);
  u = load_kdtree(p);
  std::remove(p.c_str());
  EXPECT_TRUE(u.options.exact_leaf_references);
  EXPECT_EQ(u.options.large_node_sah_bins, 0u);
}

TEST(KdBuild, DeterministicAcrossRunsAndThreads) {
  Mesh m = soup(5000, 2, 0.04f, 100);
  const int threads = omp_get_max_threads();
  std::string d1 = build(m).digest();
  EXPECT_EQ(build(m).digest(), d1);
  // Fixed thread counts (a 1- or 2-core CI machine would otherwise compare 1 with 1), odd ones
  // included so parallel loops split unevenly; node and leaf arrays too (same schedule), not
  // only the canonical form.
  omp_set_num_threads(1);
  KdTree one = build(m);
  for (int n : {3, 7}) {
    omp_set_num_threads(n);
    KdTree t = build(m);
    EXPECT_EQ(t.digest(), d1) << n << " threads";
    ASSERT_EQ(one.nodes.size(), t.nodes.size()) << n << " threads";
    EXPECT_EQ(0, std::memcmp(one.nodes.data(), t.nodes.data(), one.nodes.size() * sizeof(KdNode))) << n << " threads";
    EXPECT_EQ(one.leaf_indices, t.leaf_indices) << n << " threads";
  }
  omp_set_num_threads(threads);
  EXPECT_EQ(one.digest(), d1);
}

TEST(KdBuild, PbfsTreeEqualsUnboundedTree) {
  Mesh m = soup(8000, 4, 0.03f, 100);
  KdTree full = build(m);
  const std::string d = full.digest();
  const uint64_t peak = uint64_t(stat(full, "peak_bytes"));
  // Smallest bound that works, by bisection.
  uint64_t lo = peak / 20, hi = peak;
  while (hi - lo > peak / 64) {
    uint64_t mid = (lo + hi) / 2;
    try {
      KdTree t = build(m, mid);
      EXPECT_EQ(t.digest(), d);
      hi = mid;
    } catch (const MemoryLimitError&) {
      lo = mid;
    }
  }
  double prev_stages = stat(full, "small_node_stages");
  for (uint64_t bound : {peak * 3 / 4, peak / 2, peak / 3, hi}) {
    if (bound < hi) continue;
    KdTree t = build(m, bound);
    EXPECT_EQ(t.digest(), d) << "bound " << bound;
    EXPECT_LE(stat(t, "peak_bytes"), double(bound));
    EXPECT_GE(stat(t, "small_node_stages"), prev_stages);
    prev_stages = stat(t, "small_node_stages");
  }
  EXPECT_GT(prev_stages, 1);
  EXPECT_LT(hi, peak * 3 / 4);
}

TEST(KdBuild, RollbackOnForcedUnderestimate) {
  Mesh m = soup(8000, 5, 0.03f, 100);
  KdTree full = build(m);
  uint64_t peak = uint64_t(stat(full, "peak_bytes"));
  KdTreeOptions o;
  o.freeze_estimator = true;
  o.small_root_overhead_bytes = 1;
  KdTree t = build(m, peak * 2 / 3, o);
  EXPECT_GT(stat(t, "rollbacks"), 0);
  EXPECT_EQ(t.digest(), full.digest());
  EXPECT_LE(stat(t, "peak_bytes"), double(peak * 2 / 3));
}

TEST(KdBuild, SlotsReusedAndGrown) {
  Mesh m = soup(5000, 6, 0.03f, 1000);
  KdTree full = build(m);
  KdTreeOptions o;
  o.clipped_slot_factor = 1.0;  // no spare slots: the unbounded pool affords growing them
  KdTree t = build(m, 0, o);
  EXPECT_EQ(t.digest(), full.digest());
  EXPECT_GT(stat(t, "clipped_slot_grows"), 0);
  // Bounded: slots of finished small roots are reused by later clipping.
  KdTree b = build(m, uint64_t(stat(full, "peak_bytes") * 0.6));
  EXPECT_EQ(b.digest(), full.digest());
  EXPECT_LT(stat(b, "clipped_slots_peak"), stat(b, "clipped_slots_used"));
}

TEST(KdBuild, ForcedLeavesThroughOnePoint) {
  Mesh m = soup(2000, 7, 0.05f);
  for (int i = 0; i < 200; ++i) {
    float a = 0.0314f * i;
    add_tri(m, {0.5f, 0.5f, 0.5f}, {0.5f + 0.3f * std::cos(a), 0.5f + 0.3f * std::sin(a), 0.2f},
            {0.5f + 0.3f * std::cos(a + 0.02f), 0.5f + 0.3f * std::sin(a + 0.02f), 0.8f});
  }
  KdTree t = build(m);
  EXPECT_GT(stat(t, "forced_leaves"), 0);
  expect_valid(t, m);
}

// Node ids have 30 bits and leaf offsets 32: a build past them is refused before anything is
// written, not wrapped into a wrong tree.
TEST(KdBuild, NodeFormatLimitsRefusedNotWrapped) {
  MemoryPool pool(cpu::reserve_backend_memory(16ull << 20), 1ull << 20);
  cpu::Context c;
  c.pool = &pool;
  KdTreeOptions o;
  cpu::KdBuild b(c, pool, o);
  b.tris.count = 123;
  try {
    cpu::kd_ensure_nodes(b, kKdMaxNodes + 1);
    FAIL() << "expected an Error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("2^30"), std::string::npos) << e.what();
  }
  EXPECT_THROW(cpu::kd_ensure_leaves(b, kKdMaxLeafIndices + 1), Error);
  EXPECT_TRUE(b.node_blocks.empty());
  EXPECT_TRUE(b.leaf_blocks.empty());
}

TEST(KdBuild, BoundTooSmallSaysWhatWorks) {
  Mesh m = soup(2000, 8, 0.03f, 50);
  try {
    build(m, 64 << 10);
    FAIL() << "expected MemoryLimitError";
  } catch (const MemoryLimitError& e) {
    ASSERT_GT(e.required_bytes, uint64_t(64 << 10));
    KdTree t = build(m, e.required_bytes);
    EXPECT_EQ(t.digest(), build(m).digest());
  }
}

TEST(KdBuild, FaultInjectionEveryAllocation) {
  Mesh m = soup(600, 9, 0.05f, 20);
  KdTree ok = build(m, 0);
  uint64_t allocs = uint64_t(stat(ok, "pool_allocations"));
  ASSERT_GT(allocs, 10u);
  for (uint64_t k = 0; k < allocs; ++k) {
    KdTreeOptions o;
    o.fail_allocation = int64_t(k);
    try {
      build(m, 0, o);
      ADD_FAILURE() << "allocation " << k << " failed silently";
    } catch (const PoolExhausted& e) {
      EXPECT_TRUE(e.injected);
    } catch (const MemoryLimitError&) {
    }
  }
  // Past the last allocation: builds.
  KdTreeOptions o;
  o.fail_allocation = int64_t(allocs + 5);
  EXPECT_EQ(build(m, 0, o).digest(), ok.digest());
}
