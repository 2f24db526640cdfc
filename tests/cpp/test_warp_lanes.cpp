// The GPU's warp-per-node code against the one-thread code it must equal, on the host through
// the warp emulation: the BVH small-node pass (bounds, bins, sweep, leaf rule, stable
// partition) and its in-register tiny-node twin, the kd-tree small-node SAH choice and
// lanes_argmin, on random, tied and degenerate inputs.
#include "warp_emulation.h"  // first: selects the emulated backend namespace

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

#include "bvh/bvh_levels.h"
#include "kdtree/kd_build_state.h"
#include "kdtree/kd_small_sah.h"

namespace {

using namespace boundtree;
using namespace boundtree::warp_emulation;

// Primitive boxes of one node: kind 0 random, 1 on a coarse grid (equal centroids and tied
// costs), 2 flat in z (a zero-extent centroid axis), 3 all the same box, 4 random boxes in
// the order of their x (neighbours share bins, as in a built tree's order).
std::vector<Aabb> node_boxes(std::mt19937& rng, uint32_t c, int kind) {
  std::uniform_real_distribution<float> u(-10.f, 10.f), w(0.f, 2.f);
  std::uniform_int_distribution<int> grid(0, 3);
  std::vector<Aabb> out(c);
  for (uint32_t i = 0; i < c; ++i) {
    Vec3 p{u(rng), u(rng), u(rng)};
    Vec3 e{w(rng), w(rng), w(rng)};
    if (kind == 1) { p = {float(grid(rng)), float(grid(rng)), float(grid(rng))}; e = {1.f, 1.f, 1.f}; }
    if (kind == 2) { p.z = 1.5f; e.z = 0.f; }
    if (kind == 3) { p = {1.f, 2.f, 3.f}; e = {0.5f, 0.5f, 0.5f}; }
    out[i].lo = p;
    out[i].hi = {p.x + e.x, p.y + e.y, p.z + e.z};
  }
  if (kind == 4) std::sort(out.begin(), out.end(), [](const Aabb& a, const Aabb& b) { return a.lo.x < b.lo.x; });
  return out;
}

bool same_bits(const void* a, const void* b, size_t n) { return std::memcmp(a, b, n) == 0; }

// Runs the one-thread binned pass (bvh_small_node) and `other` on copies of one node of boxes
// starting at `off`, each in place and into the tmp arrays (a ping-pong level), and checks
// that all give the same box, split position and partition, bit for bit (into the tmp
// arrays: a leaf's ids only). Returns the split position.
template <class Other>
uint32_t expect_same_node_pass(const BvhParams& p, const std::vector<Aabb>& boxes, uint32_t off, Other other) {
  const uint32_t c = uint32_t(boxes.size());
  struct Run {
    std::vector<Aabb> a, t;
    std::vector<uint32_t> i, u;
    BvhNode node{};
    uint32_t split = 0;
  };
  auto run = [&](bool to_tmp, auto pass) {
    Run r;
    r.a.resize(off + c);
    r.t.resize(off + c);
    r.i.resize(off + c);
    r.u.resize(off + c);
    for (uint32_t k = 0; k < c; ++k) {
      r.a[off + k] = boxes[k];
      r.i[off + k] = 1000 + k;
    }
    BvhPrims P{r.a.data(), r.i.data(), nullptr, r.t.data(), r.u.data()};
    const BvhPrimsOut to = to_tmp ? BvhPrimsOut{r.t.data(), r.u.data()} : BvhPrimsOut{r.a.data(), r.i.data()};
    pass(P, to, off, c, &r.node, &r.split);
    if (to_tmp) {  // the results are where the next level reads them
      std::swap(r.a, r.t);
      std::swap(r.i, r.u);
    }
    return r;
  };
  auto one = [&](const BvhPrims& P, const BvhPrimsOut& to, uint32_t b, uint32_t n, BvhNode* nd, uint32_t* sp) {
    bvh_small_node(p, P, to, b, n, nd, sp);
  };
  const Run ref = run(false, one);
  for (const Run& r : {run(true, one), run(false, other), run(true, other)}) {
    EXPECT_TRUE(same_bits(&ref.node.box, &r.node.box, sizeof(Aabb)));
    EXPECT_EQ(ref.split, r.split);
    EXPECT_TRUE(std::equal(ref.i.begin() + off, ref.i.end(), r.i.begin() + off));
    if (ref.split != kBvhLeafMarker) EXPECT_TRUE(same_bits(ref.a.data() + off, r.a.data() + off, c * sizeof(Aabb)));
  }
  return ref.split;
}

TEST(WarpLanes, BvhSmallNodeEqualsOneThread) {
  std::mt19937 rng(7);
  const uint32_t sizes[] = {1, 2, 3, 5, 8, 9, 31, 32, 33, 64, 100, 127, 128, 129, 200, 256};
  const uint32_t bins_choices[] = {2, 7, 16, 32, 33, 48, 64};
  int cases = 0;
  for (uint32_t c : sizes)
    for (int kind = 0; kind < 5; ++kind)
      for (uint32_t bins : bins_choices) {
        BvhParams p;
        p.bins = bins;
        p.max_leaf = 1 + (c % 8);
        p.ci = kind == 1 ? 1.f : 1.5f;
        SCOPED_TRACE("c=" + std::to_string(c) + " kind=" + std::to_string(kind) + " bins=" + std::to_string(bins));
        // The node does not start at 0.
        expect_same_node_pass(p, node_boxes(rng, c, kind), 3, [&](const BvhPrims& P, const BvhPrimsOut& to, uint32_t b,
                                                                   uint32_t n, BvhNode* nd, uint32_t* sp) {
          run_warp([&](uint32_t lane) { bvh_small_node_lanes(p, P, to, b, n, nd, sp, lane); });
        });
        ++cases;
      }
  EXPECT_GT(cases, 100);
}

// The one-thread, in-register pass for tiny nodes (bvh_tiny_node.h) against the binned pass it
// stands in for: the same box, split position and partition, bit for bit, for every size it
// takes, every kind of input and bin counts from 2 to 64.
// A node's arrays: its boxes from `off` on, ids 500, 501, ..., and the other pair of a
// ping-pong level.
struct NodeArrays {
  std::vector<Aabb> a, t;
  std::vector<uint32_t> i, u;
  NodeArrays(const std::vector<Aabb>& boxes, uint32_t off)
      : a(off + boxes.size()), t(a.size()), i(a.size()), u(a.size()) {
    for (size_t k = 0; k < boxes.size(); ++k) {
      a[off + k] = boxes[k];
      i[off + k] = uint32_t(500 + k);
    }
  }
  BvhPrims prims() { return {a.data(), i.data(), nullptr, t.data(), u.data()}; }
};

// Every node size up to max_c, input kind below `kinds`, bin count from 2 to 64 and
// repetition below `reps`: f(params, size, kind), the leaf size 1 + rep % leaf_sizes.
template <class F>
void for_each_tiny_case(uint32_t max_c, int kinds, int reps, uint32_t leaf_sizes, F f) {
  for (uint32_t c = 1; c <= max_c; ++c)
    for (int kind = 0; kind < kinds; ++kind)
      for (uint32_t bins : {2u, 3u, 7u, 16u, 32u, 64u})
        for (int rep = 0; rep < reps; ++rep) {
          BvhParams p;
          p.bins = bins;
          p.max_leaf = 1 + uint32_t(rep) % leaf_sizes;
          p.ci = kind == 1 ? 1.f : 1.5f;
          SCOPED_TRACE("c=" + std::to_string(c) + " kind=" + std::to_string(kind) + " bins=" + std::to_string(bins));
          f(p, c, kind);
        }
}

// bvh_tiny_node<N> against bvh_small_node on every case of for_each_tiny_case up to N
// primitives, the node starting at `off`; counts the cases and those that reach an SAH
// split's partition (not only the leaf rule or the middle split).
template <uint32_t N>
void expect_tiny_node_equals_small_node(std::mt19937& rng, int kinds, int reps, uint32_t leaf_sizes, uint32_t off,
                                        int& cases, int& splits) {
  for_each_tiny_case(N, kinds, reps, leaf_sizes, [&](const BvhParams& p, uint32_t c, int kind) {
    const uint32_t s = expect_same_node_pass(p, node_boxes(rng, c, kind), off,
        [&](const BvhPrims& P, const BvhPrimsOut& to, uint32_t b, uint32_t n, BvhNode* nd, uint32_t* sp) {
          bvh_tiny_node<N>(p, P, to, b, n, nd, sp);
        });
    if (s != kBvhLeafMarker && s != off + c / 2) ++splits;
    ++cases;
  });
}

TEST(WarpLanes, BvhTinyNodeEqualsSmallNode) {
  std::mt19937 rng(5);
  int cases = 0, splits = 0;
  expect_tiny_node_equals_small_node<kBvhTiny>(rng, 4, 8, 8, 2, cases, splits);
  EXPECT_EQ(cases, 8 * 4 * 6 * 8);
  EXPECT_GT(splits, 200);  // most cases reach the partition, not only the leaf rule
}

// The same pass with room for kBvhThreadNode primitives (the nodes above kBvhTiny that take a
// thread each), on every size it takes, sorted inputs too, and leaf sizes up to 16 (leaves
// above kBvhTiny primitives).
TEST(WarpLanes, BvhThreadNodeEqualsSmallNode) {
  std::mt19937 rng(13);
  int cases = 0, splits = 0;
  expect_tiny_node_equals_small_node<kBvhThreadNode>(rng, 5, 16, 16, 5, cases, splits);
  EXPECT_EQ(cases, 16 * 5 * 6 * 16);
  EXPECT_GT(splits, 2000);
}

// A tiny node's whole subtree by one thread (bvh_tiny_subtree, then bvh_tiny_emit's records)
// against the node by node build it replaces (bvh_small_node on the node, then on each child,
// in place): the same nodes in pre-order (box bits, leaf ranges), the same final order of
// ids and boxes, both pairs of arrays holding the ids where the subtree went to the other
// pair, the descendant count and the height; every size, every kind of input, 2 to 64 bins.
TEST(WarpLanes, BvhTinySubtreeEqualsNodeByNode) {
  std::mt19937 rng(11);
  struct Rec {
    Aabb box;
    uint32_t first, count;  // a leaf's range; count 0 for an inner node
  };
  int cases = 0, deep = 0;
  for_each_tiny_case(kBvhTiny, 5, 6, 3, [&](const BvhParams& p, uint32_t c, int kind) {
    const std::vector<Aabb> boxes = node_boxes(rng, c, kind);
    const uint32_t off = 3;
    // Node by node, in place, pre-order.
    NodeArrays ref(boxes, off);
    std::vector<Aabb>& ra = ref.a;
    std::vector<uint32_t>& ri = ref.i;
    const BvhPrims RP = ref.prims();
    std::vector<Rec> want;
    uint32_t want_height = 0;
    struct Range { uint32_t b, c, depth; };
    std::vector<Range> stack{{off, c, 0}};
    while (!stack.empty()) {
      const Range r = stack.back();
      stack.pop_back();
      BvhNode nd{};
      uint32_t sp = 0;
      bvh_small_node(p, RP, BvhPrimsOut{ra.data(), ri.data()}, r.b, r.c, &nd, &sp);
      want_height = std::max(want_height, r.depth);
      if (sp == kBvhLeafMarker) {
        want.push_back({nd.box, r.b, r.c});
      } else {
        want.push_back({nd.box, 0, 0});
        stack.push_back({sp, r.b + r.c - sp, r.depth + 1});
        stack.push_back({r.b, sp - r.b, r.depth + 1});
      }
    }
    for (bool to_tmp : {false, true}) {
      NodeArrays run(boxes, off);
      const BvhPrims P = run.prims();
      const BvhPrimsOut to = to_tmp ? BvhPrimsOut{P.tmp_aabb, P.tmp_ids} : BvhPrimsOut{P.aabb, P.ids};
      BvhNode root{};
      uint32_t sp = 0;
      const uint64_t code = bvh_tiny_subtree(p, P, to, off, c, &root, &sp);
      const uint32_t nd = bvh_tiny_descendants(code);
      EXPECT_EQ(nd + 1, uint32_t(want.size()));
      EXPECT_EQ(bvh_tiny_height(code), want_height);
      std::vector<BvhNode> block(16, BvhNode{Aabb::empty(), 0xdeadu, 0xdeadu});
      const uint32_t block_id = 100;  // where the level put the block
      bvh_tiny_emit(code, to.aabb, off, c, &root, block.data(), block_id);
      // The emitted nodes in pre-order against the node by node build's.
      std::vector<const BvhNode*> walk{&root};
      size_t k = 0;
      while (!walk.empty() && k < want.size()) {
        const BvhNode* n = walk.back();
        walk.pop_back();
        EXPECT_TRUE(same_bits(&n->box, &want[k].box, sizeof(Aabb))) << "node " << k;
        EXPECT_EQ(n->count, want[k].count) << "node " << k;
        if (n->is_leaf()) {
          EXPECT_EQ(n->first, want[k].first) << "node " << k;
        } else {
          ASSERT_GE(n->first, block_id);
          ASSERT_LT(n->first + 1 - block_id, nd);
          walk.push_back(&block[n->first + 1 - block_id]);
          walk.push_back(&block[n->first - block_id]);
        }
        ++k;
      }
      EXPECT_EQ(k, want.size());
      EXPECT_TRUE(walk.empty());
      for (uint32_t j = nd; j < block.size(); ++j) EXPECT_EQ(block[j].first, 0xdeadu);  // nothing past the block
      // The final order, where the next level (here: none) would read it; both pairs'
      // ids where the subtree went to the other pair (a leaf root: its ids only).
      EXPECT_TRUE(std::equal(ri.begin() + off, ri.end(), to.ids + off));
      if (nd) EXPECT_TRUE(same_bits(ra.data() + off, to.aabb + off, c * sizeof(Aabb)));
      if (to_tmp) EXPECT_TRUE(std::equal(ri.begin() + off, ri.end(), run.i.begin() + off));
    }
    deep += want_height >= 2;
    ++cases;
  });
  EXPECT_EQ(cases, 8 * 5 * 6 * 6);
  EXPECT_GT(deep, 150);  // most subtrees have grandchildren
}

// A large node's bins: each chunk's bins gathered by a warp (its lanes' runs merged by
// shared-memory atomics) and merged into the node's bin words with atomics, chunks in reverse
// order, equal the one-thread pass's per-chunk bins reduced over the chunks (bvh/bin_reduce),
// bit for bit, empty bins included, on every axis, including axes of zero extent, chunks
// shorter than a warp and sorted input (long runs of one bin).
TEST(WarpLanes, BvhChunkBinsMergeEqualsOneThread) {
  std::mt19937 rng(11);
  int cases = 0;
  for (uint32_t c : {1u, 7u, 32u, 100u, 256u, 700u})
    for (int kind = 0; kind < 5; ++kind)
      for (uint32_t bins : {2u, 13u, 32u, 64u}) {
        const uint32_t off = 5;
        std::vector<Aabb> boxes(off + c);
        std::vector<Aabb> node = node_boxes(rng, c, kind);
        std::copy(node.begin(), node.end(), boxes.begin() + off);
        Aabb cbox = Aabb::empty();
        for (const Aabb& b : node) cbox.grow(bvh_centroid(b));
        const uint32_t chunks = (c + kBvhChunk - 1) / kBvhChunk;
        std::vector<BvhBin> one(3 * bins), chunk(3 * bins);
        for (uint32_t k = 0; k < chunks; ++k) {
          const uint32_t b = off + k * kBvhChunk, e = std::min(b + kBvhChunk, off + c);
          bvh_chunk_bins(boxes.data(), b, e, cbox, bins, k ? chunk.data() : one.data());
          for (uint32_t j = 0; k && j < 3 * bins; ++j) {
            one[j].box.grow(chunk[j].box);
            one[j].count += chunk[j].count;
          }
        }
        std::vector<uint32_t> words(bvh_node_bin_words(bins));
        for (uint32_t s = 0; s < 3 * bins; ++s) bvh_bin_words_clear(words.data(), 3 * bins, s);
        const BvhBinFrame frame = bvh_bin_frame(cbox, bins);
        run_warp([&](uint32_t lane) {
          for (uint32_t k = chunks; k-- > 0;) {
            const uint32_t b = off + k * kBvhChunk, e = std::min(b + kBvhChunk, off + c);
            bvh_chunk_bins_merge_lanes(boxes.data(), b, e, frame, words.data(), lane);
          }
        });
        SCOPED_TRACE("c=" + std::to_string(c) + " kind=" + std::to_string(kind) + " bins=" + std::to_string(bins));
        uint32_t total = 0;
        for (uint32_t j = 0; j < 3 * bins; ++j) {
          const BvhBin w = BvhBinWords{words.data(), 3 * bins}(j);
          EXPECT_EQ(one[j].count, w.count);
          EXPECT_TRUE(same_bits(&one[j].box, &w.box, sizeof(Aabb)));
          total += one[j].count;
        }
        EXPECT_EQ(total % c, 0u);  // each axis bins every primitive, or none (zero extent)
        ++cases;
      }
  EXPECT_EQ(cases, 120);
}

// A large node's sweep: the warp's (bins' scans by shuffles, lanes_argmin) equals one thread's
// (bvh_sweep_axis), split position and partition code, on bins of every kind of input, bin
// counts up to 64 and both leaf outcomes (max_leaf below and above the node's count).
TEST(WarpLanes, BvhLargeSweepEqualsOneThread) {
  std::mt19937 rng(19);
  int cases = 0, partitions = 0;
  for (uint32_t c : {2u, 9u, 40u, 256u, 1000u})
    for (int kind = 0; kind < 5; ++kind)
      for (uint32_t bins : {2u, 13u, 32u, 33u, 64u}) {
        BvhParams p;
        p.bins = bins;
        p.max_leaf = (c + kind) % 2 ? 8 : c + 1;  // large nodes never make leaves; small ones may
        p.ci = kind == 1 ? 1.f : 1.5f;
        const std::vector<Aabb> node = node_boxes(rng, c, kind);
        Aabb box = Aabb::empty(), cbox = Aabb::empty();
        for (const Aabb& b : node) {
          box.grow(b);
          cbox.grow(bvh_centroid(b));
        }
        std::vector<BvhBin> nbins(3 * bins);
        bvh_chunk_bins(node.data(), 0, c, cbox, bins, nbins.data());
        const uint32_t begin = 77;
        uint32_t sp1 = 0, code1 = 0, sp2[32], code2[32];
        bvh_large_sweep(p, nbins.data(), bins, box.half_area(), begin, c, &sp1, &code1);
        // The warp reads the bins as words, as the GPU build's node bins hold them.
        std::vector<uint32_t> words(bvh_node_bin_words(bins));
        for (uint32_t s = 0; s < 3 * bins; ++s) {
          bvh_bin_words_clear(words.data(), 3 * bins, s);
          if (nbins[s].count) bvh_bin_words_merge(words.data(), 3 * bins, s, nbins[s].box, nbins[s].count);
        }
        run_warp([&](uint32_t lane) {
          sp2[lane] = code2[lane] = 0;
          bvh_large_sweep_lanes(p, BvhBinWords{words.data(), 3 * bins}, bins, box.half_area(), begin, c, &sp2[lane],
                                &code2[lane], lane);
        });
        SCOPED_TRACE("c=" + std::to_string(c) + " kind=" + std::to_string(kind) + " bins=" + std::to_string(bins));
        EXPECT_EQ(sp1, sp2[0]);
        EXPECT_EQ(code1, code2[0]);
        if (code1 != kBvhNoPartition) ++partitions;
        ++cases;
      }
  EXPECT_EQ(cases, 125);
  EXPECT_GT(partitions, 60);  // most cases choose an SAH split
}

// A large node's chunk passes (bounds, left count, stable partition to offsets, copy back):
// the warp's results equal one thread's, bit for bit, for chunks not a multiple of 32 long.
TEST(WarpLanes, BvhChunkPassesEqualOneThread) {
  std::mt19937 rng(13);
  int cases = 0;
  for (uint32_t c : {1u, 5u, 32u, 33u, 200u, 256u})
    for (int kind = 0; kind < 4; ++kind) {
      const uint32_t off = 9, nb = 16;
      std::vector<Aabb> node = node_boxes(rng, c, kind);
      std::vector<Aabb> a1(off + c + 40), a2;
      std::vector<uint32_t> i1(off + c + 40), i2;
      std::copy(node.begin(), node.end(), a1.begin() + off);
      for (uint32_t k = 0; k < i1.size(); ++k) i1[k] = 500 + k;
      a2 = a1;
      i2 = i1;
      std::vector<Aabb> t1(a1.size()), t2(a1.size());
      std::vector<uint32_t> u1(a1.size()), u2(a1.size());
      BvhPrims P1{a1.data(), i1.data(), nullptr, t1.data(), u1.data()};
      BvhPrims P2{a2.data(), i2.data(), nullptr, t2.data(), u2.data()};
      Aabb box1, cbox1, box2[32], cbox2[32];  // a lane's results are its own (registers)
      bvh_range_bounds(a1.data(), off, off + c, box1, cbox1, false, 0);
      run_warp([&](uint32_t lane) { bvh_range_bounds(a2.data(), off, off + c, box2[lane], cbox2[lane], true, lane); });
      for (uint32_t l = 0; l < 32; ++l)
        EXPECT_TRUE(same_bits(&box1, &box2[l], sizeof(Aabb)) && same_bits(&cbox1, &cbox2[l], sizeof(Aabb)));
      const BvhPartitionPlane plane = bvh_partition_plane((uint32_t(c % 3) << 16) | 7u, cbox1, nb);
      const uint32_t n1 = bvh_range_count_left(a1.data(), off, off + c, plane, false, 0);
      uint32_t n2[32];
      run_warp([&](uint32_t lane) { n2[lane] = bvh_range_count_left(a2.data(), off, off + c, plane, true, lane); });
      for (uint32_t l = 0; l < 32; ++l) EXPECT_EQ(n1, n2[l]);
      // Left ones from the chunk's start, right ones after them.
      const uint32_t li = off, ri = off + n1;
      bvh_range_partition(P1, off, off + c, li, ri, plane, false, 0);
      run_warp([&](uint32_t lane) { bvh_range_partition(P2, off, off + c, li, ri, plane, true, lane); });
      EXPECT_TRUE(same_bits(t1.data() + off, t2.data() + off, c * sizeof(Aabb)));
      EXPECT_TRUE(std::equal(u1.begin() + off, u1.begin() + off + c, u2.begin() + off));
      bvh_range_copy_back(P1, off, off + c, false, 0);
      run_warp([&](uint32_t lane) { bvh_range_copy_back(P2, off, off + c, true, lane); });
      EXPECT_TRUE(same_bits(a1.data(), a2.data(), a1.size() * sizeof(Aabb)));
      EXPECT_EQ(i1, i2);
      ++cases;
    }
  EXPECT_EQ(cases, 24);
}

// The exact-reference filter of a small node (one thread per node on both backends: a warp
// per node measured slower on the H100) keeps exactly the tested refs the triangle-cell
// predicate accepts and every untested ref of the mask, for masks with bits in both halves,
// empty masks, slots in a grown chunk and cells that cut through the triangles.
TEST(KdExactRefs, KeepWhatThePredicateAccepts) {
  std::mt19937_64 rng(17);
  std::uniform_real_distribution<float> u(0.f, 10.f);
  const uint32_t nt = 64;
  std::vector<float> verts;
  std::vector<uint32_t> idx;
  for (uint32_t t = 0; t < nt; ++t)
    for (int k = 0; k < 3; ++k) {
      idx.push_back(uint32_t(verts.size() / 3));
      verts.insert(verts.end(), {u(rng), u(rng), u(rng)});
    }
  const TriangleArrays tris{verts.data(), idx.data(), nt};
  std::vector<KdRef> slot_store(nt);
  std::vector<uint32_t> refs(nt);
  for (uint32_t i = 0; i < nt; ++i) {
    slot_store[i].tri = (i * 37) % nt;  // refs name triangles in another order
    refs[i] = (i * 11 + 5) % nt;        // and slots in yet another
    Aabb box = Aabb::empty();           // the unclipped ref's box: its triangle's
    for (int k = 0; k < 3; ++k) {
      const float* v = &verts[3 * idx[3 * slot_store[i].tri + k]];
      box.grow(Vec3{v[0], v[1], v[2]});
    }
    slot_store[i].box = box;
  }
  // The upper half of the slots as a grown chunk, as a build that ran out of static slots sees them.
  const KdSlotChunk grown{slot_store.data() + nt / 2, nt / 2};
  KdSlotView slots{};
  slots.first = slot_store.data();
  slots.first_end = nt / 2;
  slots.grown = &grown;
  slots.grown_count = 1;
  int kept_some = 0, dropped_some = 0;
  for (int trial = 0; trial < 100; ++trial) {
    const uint64_t mask = trial == 0 ? 0 : (trial == 1 ? ~0ull : rng());
    Aabb cell;
    const float a = u(rng) * 0.8f, b = u(rng) * 0.8f, c = u(rng) * 0.8f;
    cell.lo = {a, b, c};
    cell.hi = {a + 1.f + u(rng) * 0.3f, b + 1.f + u(rng) * 0.3f, c + 1.f + u(rng) * 0.3f};
    // Every ref tested, or a random part (the rest of the mask is kept untested).
    const uint64_t test = trial % 3 == 0 ? ~0ull : rng();
    const uint64_t one = kd_refs_touching_cell(tris, slots, refs.data(), mask, test, cell);
    EXPECT_EQ(one & ~mask, 0u);
    EXPECT_EQ(one & mask & ~test, mask & ~test);
    for (uint32_t i = 0; i < nt; ++i) {  // each tested bit is the predicate's answer
      if (!((mask & test) >> i & 1u)) continue;
      Vec3 v0, v1, v2;
      tris.get(slot_store[refs[i]].tri, v0, v1, v2);
      EXPECT_EQ(bool(one >> i & 1u), tri_touches_cell(v0, v1, v2, cell)) << "trial " << trial << " ref " << i;
    }
    kept_some += one != 0;
    dropped_some += one != mask;
  }
  EXPECT_GT(kept_some, 10);
  EXPECT_GT(dropped_some, 10);
}

// A small root's candidates on a coarse grid (many equal costs), random masks, and nodes with
// random sub-cells: the warp's choice (strided lanes + lanes_argmin) is the one-lane scan's.
TEST(WarpLanes, KdSmallNodeSahEqualsOneLane) {
  std::mt19937_64 rng(5);
  std::uniform_int_distribution<int> gridpos(1, 15), count(0, 40);
  const float ct = 1.f, ci = 1.5f;
  int compared = 0, split = 0;
  for (int trial = 0; trial < 120; ++trial) {
    std::vector<float> cpos;
    KdCandEnds ends{};
    for (int a = 0; a < 3; ++a) {
      std::vector<float> axis;
      for (int k = count(rng); k > 0; --k) axis.push_back(float(gridpos(rng)) * (trial % 2 ? 0.5f : 1.f));
      std::sort(axis.begin(), axis.end());
      axis.erase(std::unique(axis.begin(), axis.end()), axis.end());
      cpos.insert(cpos.end(), axis.begin(), axis.end());
      ends.end[a] = uint32_t(cpos.size());
    }
    std::vector<KdCandMask> masks(cpos.size() + 1);
    for (auto& m : masks) m = {rng(), rng()};
    const uint64_t coff = 0;
    KdSmallNode nd{};
    std::uniform_int_distribution<int> lo(0, 7), hi(8, 16);
    nd.cell.lo = {float(lo(rng)), float(lo(rng)), float(lo(rng))};
    nd.cell.hi = {float(hi(rng)), float(hi(rng)), float(hi(rng))};
    nd.mask = trial % 7 == 0 ? 0 : rng();
    nd.depth = trial % 11 == 0 ? 40 : 3;
    nd.root = 0;
    float c1;
    int32_t b1;
    kd_small_node_sah(nd, &coff, cpos.data(), masks.data(), &ends, ct, ci, 32, 0, 1, c1, b1);
    float c2[32];
    int32_t b2[32];
    run_warp([&](uint32_t lane) {
      float c;
      int32_t b;
      kd_small_node_sah(nd, &coff, cpos.data(), masks.data(), &ends, ct, ci, 32, lane, 32, c, b);
      lanes_argmin(c, b);
      c2[lane] = c;
      b2[lane] = b;
    });
    for (int l = 0; l < 32; ++l) {
      EXPECT_EQ(b2[l], b1) << "trial " << trial << " lane " << l;
      EXPECT_TRUE(c2[l] == c1) << "trial " << trial << " lane " << l;
    }
    ++compared;
    split += b1 >= 0;
  }
  EXPECT_EQ(compared, 120);
  EXPECT_GT(split, 30);  // most nodes split: the candidate scan is exercised, not only leaves
}

// A small root's candidate list per axis: ballots and ranks across the warp give the one
// thread's insertion-sorted, duplicate-free list, bit for bit (grid values for duplicates,
// faces outside the cell, -0 and +0 faces), and the count-only call gives its length.
TEST(WarpLanes, KdCandidatesEqualInsertionSort) {
  std::mt19937 rng(3);
  std::uniform_int_distribution<int> grid(-4, 4), count(0, 64);
  std::uniform_real_distribution<float> u(-3.f, 3.f);
  for (int trial = 0; trial < 150; ++trial) {
    const uint32_t n = trial < 3 ? uint32_t(trial) : (trial % 10 == 0 ? 64u : uint32_t(count(rng)));
    std::vector<Aabb> boxes(n);
    for (auto& b : boxes)
      for (int a = 0; a < 3; ++a) {
        float lo = trial % 2 ? float(grid(rng)) * 0.5f : u(rng);
        float hi = lo + (trial % 3 == 0 ? 0.f : (trial % 2 ? 0.5f * float(1 + grid(rng) % 2) : std::fabs(u(rng))));
        if (lo == 0.f && trial % 4 == 1) lo = -0.f;
        b.lo[a] = lo;
        b.hi[a] = hi;
      }
    const float clo = -2.f, chi = 2.5f;
    float ref[3 * 2 * kKdSmallMaxRefs + 1], got[3 * 2 * kKdSmallMaxRefs + 1];
    uint32_t ref_end[3], got_end[32][3], count_only[32];
    uint32_t m = 0;
    for (int a = 0; a < 3; ++a) ref_end[a] = m = kd_axis_candidates(boxes.data(), n, a, clo, chi, ref, m);
    run_warp([&](uint32_t lane) {
      auto box = [&](uint32_t k) { return boxes[k]; };
      uint32_t e = 0, t = 0;
      for (int a = 0; a < 3; ++a) {
        got_end[lane][a] = e = kd_axis_candidates_lanes(box, n, a, clo, chi, got, e, true, lane);
        t = kd_axis_candidates_lanes(box, n, a, clo, chi, nullptr, t, false, lane);
      }
      count_only[lane] = t;
    });
    SCOPED_TRACE("trial " + std::to_string(trial) + " refs " + std::to_string(n));
    for (uint32_t l = 0; l < 32; ++l) {
      for (int a = 0; a < 3; ++a) EXPECT_EQ(got_end[l][a], ref_end[a]);
      EXPECT_EQ(count_only[l], m);
    }
    EXPECT_TRUE(same_bits(ref, got, m * sizeof(float)));
  }
}

TEST(WarpLanes, ArgminIsTheInOrderScan) {
  std::mt19937 rng(11);
  std::uniform_int_distribution<int> level(0, 3);
  for (int trial = 0; trial < 40; ++trial) {
    float cost[32];
    int32_t index[32];
    for (int l = 0; l < 32; ++l) {
      int v = level(rng);  // few distinct values: many ties
      cost[l] = v == 3 ? INFINITY : float(v);
      index[l] = (trial % 3 == 0 && l % 5 == 0) ? -1 : 32 * (trial % 4) + (31 - l);
    }
    float best_cost = cost[0];
    int32_t best_index = index[0];
    for (int l = 1; l < 32; ++l)
      if (cost[l] < best_cost || (cost[l] == best_cost && index[l] < best_index)) {
        best_cost = cost[l];
        best_index = index[l];
      }
    float got_cost[32];
    int32_t got_index[32];
    run_warp([&](uint32_t lane) {
      float c = cost[lane];
      int32_t i = index[lane];
      lanes_argmin(c, i);
      got_cost[lane] = c;
      got_index[lane] = i;
    });
    for (int l = 0; l < 32; ++l) {
      EXPECT_EQ(got_index[l], best_index) << "lane " << l;
      EXPECT_TRUE(got_cost[l] == best_cost) << "lane " << l;
    }
  }
}

}  // namespace
