// Whole builds with the GPU's warp-cooperative kernels (BVH small nodes, kd candidate lists and
// SAH) run by 32 host threads per item — the boundtree_warp_emulation library — against the
// CPU backend, which runs their one-thread twins: the same trees, in core, out of core and
// under a PBFS bound.
#include <gtest/gtest.h>

#include <vector>

#include "api/backend_api.h"
#include "boundtree/scene.h"

namespace {

using namespace boundtree;

Mesh make(const char* kind, uint64_t triangles, uint64_t seed) { return make_scene(kind, triangles, seed); }

TEST(WarpBackend, KdTreesEqualCpuTrees) {
  // Small scenes: every collective of the emulated warp is a rendezvous of 32 threads.
  for (const char* kind : {"terrain", "slivers"}) {
    Mesh s = make(kind, 800, 1);
    KdTreeOptions o;
    o.device = Device::CPU;
    KdTree a = cpu::build_kdtree(s.view(), o);
    KdTree b = warp_emulation::build_kdtree(s.view(), o);
    EXPECT_EQ(a.digest(), b.digest()) << kind;
    EXPECT_GT(a.stats.get("nodes"), 100) << kind;
    // PBFS under a bound: several small node stages
    KdTreeOptions lim = o;
    lim.memory_limit = uint64_t(a.stats.get("peak_bytes") * 0.9);
    KdTree c = cpu::build_kdtree(s.view(), lim);
    KdTree d = warp_emulation::build_kdtree(s.view(), lim);
    EXPECT_EQ(c.digest(), d.digest()) << kind;
    EXPECT_EQ(c.digest(), a.digest()) << kind;
  }
}

TEST(WarpBackend, BvhsEqualCpuBvhs) {
  for (const char* kind : {"soup"}) {
    Mesh s = make(kind, 700, 2);
    BvhOptions o;
    o.device = Device::CPU;
    Bvh a = cpu::build_bvh(s.view(), o);
    Bvh b = warp_emulation::build_bvh(s.view(), o);
    EXPECT_EQ(a.digest(), b.digest()) << kind;
    BvhOptions ooc = o;
    ooc.out_of_core = OutOfCore::On;
    ooc.memory_limit = 2u << 20;
    ooc.splitting_nodes = 16;
    Bvh c = warp_emulation::build_bvh(s.view(), ooc);
    EXPECT_EQ(c.stats.get("out_of_core"), 1) << kind;
    EXPECT_EQ(a.digest(), c.digest()) << kind;
    BvhOptions wide = o;  // above 32 bins a lane owns two of a small node's bins
    wide.bins = 64;
    Mesh w = make(kind, 150, 3);
    EXPECT_EQ(cpu::build_bvh(w.view(), wide).digest(), warp_emulation::build_bvh(w.view(), wide).digest()) << kind;
  }
}

// The levels' two modes and the nodes that move nothing: LBVH levels in place, then ping-pong
// levels (morton_levels = 2 on 700 triangles), large nodes made leaves (a high traversal cost
// and a leaf size above a chunk), and large middle splits (300 copies of one triangle, whose
// centroids are all equal). The warp form equals the one-thread form, in core and out of core.
TEST(WarpBackend, BvhLevelModesEqualCpu) {
  Mesh soup = make("soup", 700, 4);
  std::vector<float> v = soup.vertices;
  std::vector<uint32_t> idx = soup.indices;
  for (int k = 0; k < 300; ++k) idx.insert(idx.end(), {soup.indices[0], soup.indices[1], soup.indices[2]});
  Mesh copies{std::move(v), std::move(idx)};
  BvhOptions lbvh;
  lbvh.device = Device::CPU;
  lbvh.morton_levels = 2;
  BvhOptions large_leaves = lbvh;
  large_leaves.morton_levels = 0;
  large_leaves.max_leaf_size = 1024;
  large_leaves.traversal_cost = 20.f;
  for (const Mesh* m : {&soup, &copies})
    for (const BvhOptions* o : {&lbvh, &large_leaves}) {
      Bvh a = cpu::build_bvh(m->view(), *o);
      Bvh b = warp_emulation::build_bvh(m->view(), *o);
      EXPECT_EQ(a.digest(), b.digest());
      EXPECT_GT(a.stats.get("nodes"), 2);
      BvhOptions ooc = *o;
      ooc.out_of_core = OutOfCore::On;
      ooc.memory_limit = 2u << 20;
      ooc.splitting_nodes = 8;
      EXPECT_EQ(a.digest(), warp_emulation::build_bvh(m->view(), ooc).digest());
    }
}

}  // namespace
