// Small node stage (Zhou et al. 2008): SAH splits over bit masks relative to small roots.
//
// Per small root (<= 64 refs): candidate planes are the 6 AABB faces of each ref, kept when
// strictly inside the root's cell, sorted by (axis, position) with exact duplicates (same axis
// and position, hence identical masks) removed; -0 is canonicalised to +0 so the set does not
// depend on which face came first. Per axis the root stores where its candidates end, so a node
// binary-searches each axis and scans only the candidates strictly inside its own cell. Left/
// right ref sets are precomputed as 64-bit masks. Each root's distinct candidates are counted when
// it is queued (kd_count_small_candidates), so the stage allocates exactly that many, packed by
// an exclusive scan of the counts (the exact size known before the stage; see
// kKdSmallBytesPerCand). Ref boxes are gathered per group of roots, triangles read from the
// slots. The stage runs group by group (see kd_small_stage). Then BFS over small nodes, one
// thread per node: SAH = C_t + C_i (|L| A_L + |R| A_R) / A, lowest sorted candidate index on ties, leaf
// when no candidate beats C_i |node|. No clipping here: refs are split by their boxes, so a
// node can hold a triangle whose box touches its cell while the triangle misses it. With
// exact_leaf_references (default) each node first drops the refs whose triangle misses its
// cell (core/tri_box_overlap.h) before its SAH, so its choice, its children and a leaf's refs
// count only triangles in the cell; decided per node, so the tree is the same in any schedule.
// Below a small root only the refs that straddle the parent's plane can have left the cell, so
// only those are tested (kd_refs_to_test); at a small root a ref box inside the cell needs no
// mesh read.
#include <algorithm>
#include <vector>

#include "core/tri_box_overlap.h"
#include "kdtree/kd_build_state.h"
#include "kdtree/kd_small_sah.h"

namespace boundtree {
namespace BT_BACKEND {

static_assert(sizeof(KdSmallNode) + sizeof(KdCandEnds) + sizeof(uint64_t) == kKdSmallBytesPerRoot,
              "per-root data is part of the exact size");
static_assert(sizeof(float) + sizeof(KdCandMask) == kKdSmallBytesPerCand, "per-candidate data is part of the exact size");
static_assert(sizeof(Aabb) == kKdSmallBytesPerRef, "per-ref data is part of the exact size");

void kd_count_small_candidates(KdBuild& b, uint64_t first, uint64_t R, uint32_t* out) {
  if (R == 0) return;
  const KdSlotView slots = b.slots;
  const KdTask* roots = b.pend_roots.data() + first;
  const uint32_t* prefs = b.pend_refs.data();
  if (warp_kernels(b.ctx)) {
    // A warp per root: faces compared across lanes instead of insertion sorts in local memory.
    parallel_for_lanes(b.ctx, "kd small: count candidates", R, [=] BT_HD(uint64_t r, uint32_t lane) {
      const KdTask t = roots[r];
      const uint32_t n = t.ref_count < kKdSmallMaxRefs ? t.ref_count : kKdSmallMaxRefs;
      auto box = [&](uint32_t k) { return slots[prefs[t.ref_off + k]].box; };
      uint32_t total = 0;
      for (int a = 0; a < 3; ++a)
        total = kd_axis_candidates_lanes(box, n, a, t.cell.lo[a], t.cell.hi[a], nullptr, total, false, lane);
      if (lane == 0) out[r] = total;
    });
    return;
  }
  parallel_for(b.ctx, "kd small: count candidates", R, [=] BT_HD(uint64_t r) {
    KdTask t = roots[r];
    float cs[2 * kKdSmallMaxRefs];
    const uint32_t n = t.ref_count < kKdSmallMaxRefs ? t.ref_count : kKdSmallMaxRefs;
    auto box = [&](uint32_t k) { return slots[prefs[t.ref_off + k]].box; };
    uint32_t total = 0;
    for (int a = 0; a < 3; ++a) total += kd_axis_candidates_of(box, n, a, t.cell.lo[a], t.cell.hi[a], cs, 0);
    out[r] = total;
  });
}

// BFS over the R small roots whose level-0 nodes are `first` (consecutive roots of the stage).
void kd_small_bfs_group(KdBuild& b, KdSmallNode* first, uint64_t R, const KdTask* roots, const uint32_t* refs,
                        uint32_t rbase, const uint64_t* coff, const float* cpos, const KdCandMask* cmask,
                        const KdCandEnds* cend) {
  Context& c = b.ctx;
  const KdSlotView slots = b.slots;
  const uint32_t maxd = b.max_depth;
  const float ct = b.opt.traversal_cost, ci = b.opt.intersection_cost;
  const bool exact = b.opt.exact_leaf_references;
  const TriangleArrays tris = b.tris;
  Buffer<KdSmallNode> level;
  bool at_first = true;
  uint64_t N = R;
  while (N > 0) {
    KdSmallNode* cur = at_first ? first : level.data();
    // Per node its split flag (high 32 bits) and leaf size (low 32 bits) in one word, so one
    // scan and one read give both prefixes: fewer than 2^26 nodes of at most 64 refs keep the
    // leaf sizes' sum below 2^32 (groups of at most 2^22 refs keep a level far narrower).
    if (N >= (1ull << 26)) throw Error("kd-tree small stage: a BFS level of more than 2^26 nodes in one group");
    Buffer<int32_t> choice_b(c, N, "kd small: choices");
    Buffer<uint64_t> pre_b(c, N + 1, "kd small: split flags and leaf sizes");
    int32_t* choice = choice_b.data();
    uint64_t* pre = pre_b.data();
    // The refs whose triangle touches the cell: the node's mask keeps only those, so its SAH,
    // its children and, for a leaf, its refs count what the cell really holds.
    if (exact) {
      // One thread per node, also on the GPU: below a small root only the few refs that
      // straddle the parent's plane are tested, so a warp per node left most lanes idle (H100,
      // instances 8M: 53 ms for the warp version against 15 ms for this one; 2M: 13.7 vs 9.1).
      parallel_for(c, "kd small: exact refs", N, [=] BT_HD(uint64_t j) {
        KdSmallNode& nd = cur[j];
        const uint32_t* node_refs = refs + (roots[nd.root].ref_off - rbase);
        const uint64_t test = kd_refs_to_test(nd, coff, cmask);
        nd.mask = kd_refs_touching_cell(tris, slots, node_refs, nd.mask, test, nd.cell);
      });
    }
    // One item per node; on the GPU its candidates are spread over a warp's lanes (the
    // candidate arrays of a root are read coalesced) and the lanes agree on the lowest
    // (cost, index), the choice one thread makes scanning all of them in order. Levels of more
    // than 64K nodes take a thread per node (warp_kernels_for; H100 SAH totals: instances 8M
    // 42 ms all warp, 19 all one-thread, 16.8 split at 64K; 2M 11.4, 13.0 and 7.6).
    const bool warp = warp_kernels_for(c, N, 1u << 16);
    const uint32_t lanes = warp ? item_lanes(c) : 1u;
    parallel_for_items(c, "kd small: SAH", N + 1, warp, [=] BT_HD(uint64_t j, uint32_t lane) {
      if (j == N) {
        if (lane == 0) pre[N] = 0;
        return;
      }
      int32_t best;
      float best_cost;
      kd_small_node_sah(cur[j], coff, cpos, cmask, cend, ct, ci, maxd, lane, lanes, best_cost, best);
      if (lanes > 1) lanes_argmin(best_cost, best);
      if (lane != 0) return;
      choice[j] = best;
      pre[j] = best >= 0 ? (1ull << 32) : uint64_t(bt_popc64(cur[j].mask));
    });
    exclusive_scan(c, "kd small: scan", pre, pre, N + 1, uint64_t(0));
    const uint64_t total = read_value(c, pre + N);
    const uint64_t nsplit = total >> 32, nleaf = total & 0xFFFFFFFFull;
    kd_ensure_nodes(b, b.node_count + 2 * nsplit);
    kd_ensure_leaves(b, b.leaf_count + nleaf);
    Buffer<KdSmallNode> next(c, 2 * nsplit, "kd small: nodes");
    KdSmallNode* nx = next.data();
    const KdOutView out = b.out_view();
    const uint64_t node_base = b.node_count, leaf_base = b.leaf_count;
    parallel_for(c, "kd small: emit", N, [=] BT_HD(uint64_t j) {
      KdSmallNode nd = cur[j];
      KdTask t = roots[nd.root];
      uint32_t base = t.ref_off - rbase;
      int32_t q = choice[j];
      const uint64_t split_rank = pre[j] >> 32;
      if (q < 0) {
        uint64_t first = leaf_base + (pre[j] & 0xFFFFFFFFull);
        uint64_t mk = nd.mask, k = 0;
        while (mk) {
          int i = bt_ctz64(mk);
          out.leaf(first + k++) = slots[refs[base + i]].tri;
          mk &= mk - 1;
        }
        out.node(nd.node) = KdNode::leaf(uint32_t(first), uint32_t(k));
        return;
      }
      const uint64_t cq = coff[nd.root] + uint64_t(q);
      const KdCandEnds e = cend[nd.root];
      int a = uint32_t(q) < e.end[0] ? 0 : (uint32_t(q) < e.end[1] ? 1 : 2);
      const float s = cpos[cq];
      const KdCandMask cm = cmask[cq];
      uint64_t left = node_base + 2 * split_rank;
      out.node(nd.node) = KdNode::inner(a, s, uint32_t(left));
      KdSmallNode l = nd, r = nd;
      l.cell.hi[a] = s;
      r.cell.lo[a] = s;
      l.mask = nd.mask & cm.left;
      r.mask = nd.mask & cm.right;
      l.depth = r.depth = nd.depth + 1;
      l.parent_cand = r.parent_cand = uint32_t(q) + 1;
      l.node = uint32_t(left);
      r.node = uint32_t(left + 1);
      nx[2 * split_rank] = l;
      nx[2 * split_rank + 1] = r;
    });
    const double inv_root = b.inv_root_area;
    b.measures = b.measures + transform_reduce(c, "kd small: measures", N, [=] BT_HD(uint64_t j) {
      const KdSmallNode& nd = cur[j];
      return KdMeasureSums::node(nd.cell, nd.depth, choice[j] < 0, uint32_t(bt_popc64(nd.mask)), inv_root);
    }, KdMeasureSums{}, thrust::plus<KdMeasureSums>());
    b.node_count += 2 * nsplit;
    b.leaf_count += nleaf;
    level = std::move(next);
    at_first = false;
    N = 2 * nsplit;
  }

}

// Precomputation and BFS of the R consecutive pending roots from queue position r0 of the stage
// (MR refs, the first at p0 of the stage's refs); everything it allocates is freed on return.
void kd_small_group(KdBuild& b, uint64_t r0, uint64_t R, uint64_t p0, uint64_t MR) {
  Context& c = b.ctx;
  const KdSlotView slots = b.slots;
  const KdTask* roots = b.pend_roots.data() + b.pend_head + r0;
  const uint32_t* refs = b.pend_refs.data() + b.pref_head + p0;
  const uint32_t rbase = uint32_t(b.pref_head + p0);

  // ---- precomputation (exact size per root) --------------------------------------------
  // Candidate offsets: exclusive scan of the queued counts (host mirror; on the device R entries).
  std::vector<uint64_t> hoff(R + 1);
  {
    uint64_t acc = 0;
    for (uint64_t i = 0; i < R; ++i) {
      hoff[i] = acc;
      acc += b.pend_cands[r0 + i];
    }
    hoff[R] = acc;
  }
  const uint64_t NC = hoff[R];
  Buffer<uint64_t> coff_b(c, R, "kd small: candidate offsets");
  copy_to_device(c, coff_b.data(), hoff.data(), R * sizeof(uint64_t));
  Buffer<float> cpos_b(c, NC, "kd small: candidate positions");
  Buffer<KdCandMask> cmask_b(c, NC, "kd small: candidate masks");
  Buffer<KdCandEnds> cend_b(c, R, "kd small: candidate ends");
  // Ref boxes, gathered once (the candidate kernels read each many times); freed before the BFS,
  // allocated last so that its room is on top, where the BFS levels take it again.
  Buffer<Aabb> rbox_b(c, MR, "kd small: ref boxes");
  Aabb* rbox = rbox_b.data();
  parallel_for(c, "kd small: gather refs", MR, [=] BT_HD(uint64_t p) { rbox[p] = slots[refs[p]].box; });
  const uint64_t* coff = coff_b.data();
  float* cpos = cpos_b.data();
  KdCandMask* cmask = cmask_b.data();
  KdCandEnds* cend = cend_b.data();
  // Per root and axis a sorted, duplicate-free list (<= 128 positions per axis), written at the
  // root's offset (exactly its queued count): a warp per root on the GPU, else (and for groups
  // of more than 16K roots: warp_kernels_for) one thread's insertions (H100: instances 8M, about
  // 40K roots a group, 22 ms warp against 14 one-thread; 2M, about 10K a group, 6.9 against 13).
  if (warp_kernels_for(c, R, 1u << 14)) {
    parallel_for_lanes(c, "kd small: sort candidates", R, [=] BT_HD(uint64_t r, uint32_t lane) {
      const KdTask t = roots[r];
      const Aabb* rb = rbox + (t.ref_off - rbase);
      auto box = [rb](uint32_t k) { return rb[k]; };
      float* cs = cpos + coff[r];
      uint32_t n = 0;
      KdCandEnds e;
      for (int a = 0; a < 3; ++a) {
        n = kd_axis_candidates_lanes(box, t.ref_count, a, t.cell.lo[a], t.cell.hi[a], cs, n, true, lane);
        e.end[a] = n;
      }
      e.pad = 0;
      if (lane == 0) cend[r] = e;
    });
  } else {
    parallel_for(c, "kd small: sort candidates", R, [=] BT_HD(uint64_t r) {
      KdTask t = roots[r];
      const Aabb* rb = rbox + (t.ref_off - rbase);
      float* cs = cpos + coff[r];
      uint32_t n = 0;
      KdCandEnds e;
      for (int a = 0; a < 3; ++a) {
        n = kd_axis_candidates(rb, t.ref_count, a, t.cell.lo[a], t.cell.hi[a], cs, n);
        e.end[a] = n;
      }
      e.pad = 0;
      cend[r] = e;
    });
  }
  parallel_for(c, "kd small: candidates", NC, [=] BT_HD(uint64_t q) {
    // The root owning candidate q: the last r < R with coff[r] <= q (roots without candidates
    // share their offset with the next root and are skipped).
    uint64_t lo = 0, hi = R;
    while (hi - lo > 1) {
      uint64_t m = (lo + hi) / 2;
      if (coff[m] <= q) lo = m; else hi = m;
    }
    const uint64_t r = lo;
    KdTask t = roots[r];
    const Aabb* rb = rbox + (t.ref_off - rbase);
    KdCandEnds e = cend[r];
    uint64_t i = q - coff[r];
    int a = i < e.end[0] ? 0 : (i < e.end[1] ? 1 : 2);
    float s = cpos[q];
    KdCandMask cm;
    cm.left = cm.right = 0;
    for (uint32_t k = 0; k < t.ref_count; ++k) {
      float lo_k = rb[k].lo[a], hi_k = rb[k].hi[a];
      if (lo_k < s || (lo_k == s && hi_k == s)) cm.left |= 1ull << k;
      if (hi_k > s) cm.right |= 1ull << k;
    }
    cmask[q] = cm;
  });

  rbox_b.reset();

  // ---- BFS over small nodes ------------------------------------------------------------
  // Level 0 of every root (part of the exact size).
  Buffer<KdSmallNode> level0(c, R, "kd small: nodes");
  {
    KdSmallNode* L0 = level0.data();
    parallel_for(c, "kd small: roots", R, [=] BT_HD(uint64_t r) {
      KdTask t = roots[r];
      KdSmallNode nd;
      nd.cell = t.cell;
      nd.mask = t.ref_count >= 64 ? ~0ull : ((1ull << t.ref_count) - 1);
      nd.root = uint32_t(r);
      nd.depth = t.depth;
      nd.node = t.node;
      nd.parent_cand = 0;
      L0[r] = nd;
    });
  }
  kd_small_bfs_group(b, level0.data(), R, roots, refs, rbase, coff, cpos, cmask, cend);
}

// The fewest refs a group of a small node stage takes (below it, a stage is one group). Each
// group is a BFS of its own, so a stage of few refs cut in eight pays eight rounds of per-level
// launches and host reads; a larger group holds more candidates and a wider BFS level at once.
// Under a bound the scheduler keeps that within the bound, so bounded builds take groups of at
// least 256K refs. Measured on an H200, instances 1M under 0.9x of its unbounded peak (5 small
// node stages): groups of 16K refs at least (eight a stage) 111.7 ms, 256K 62.3 ms (peak 144.0
// -> 150.3 MiB, same stages; the unbounded build takes 60), 1M 55.3 ms (6 stages, 172.9 MiB);
// Table 2 at the minimum bound: lucy x9 2.38x (H100, the day before) -> 1.42x (H200) the
// unbounded time, turbineblade x9 2.15x -> 1.24x. Unbounded builds keep 16K, the lowest peak
// (with 256K, lucy x9's unbounded peak rose from 159.1 to 175.5 MiB, 185 to 205 bytes per
// triangle; from 1M triangles on MR / 8 is larger anyway).
// BOUNDTREE_KD_GROUP_MIN_REFS=N sets it for both, so that one GPU run can compare group sizes
// (their peaks and times); the trees are the same either way.
inline uint64_t kd_group_min_refs(bool bounded) {  // read per stage: a profile switches it between builds
  return env_count("BOUNDTREE_KD_GROUP_MIN_REFS", bounded ? uint64_t(1) << 18 : uint64_t(1) << 14);
}

void kd_small_stage(KdBuild& b, uint64_t R, uint64_t MR) {
  Context& c = b.ctx;
  const uint32_t* refs = b.pend_refs.data() + b.pref_head;
  // The stage runs over consecutive groups of its roots, one group's precomputation and BFS
  // after another: the candidates and the widest BFS level of a group are only its share
  // (about 1/8 of the stage, at least kd_group_min_refs and at most 2^22 refs) and its room is
  // free again for the next group.
  // Each group is a BFS of its own (a round of launches and one host read per level on the
  // GPU); 1/16 gave no smaller peak on the shared scans (turbineblade 155 B/tri both, igea 155
  // vs 158). Every subtree depends only on its root, so the tree does not depend on the
  // grouping (only the order the nodes are stored in does, as with any PBFS schedule); the
  // scheduler's exact size (all of the stage's precomputed data at once) stays an upper bound
  // of what it allocates.
  const uint64_t group_refs = std::min<uint64_t>(std::max<uint64_t>(MR / 8, kd_group_min_refs(b.opt.memory_limit != 0)), 1ull << 22);
  for (uint64_t r0 = 0, p0 = 0; r0 < R;) {
    uint64_t r1 = r0, grefs = 0;
    while (r1 < R && (r1 == r0 || grefs + b.pend_counts[r1] <= group_refs)) grefs += b.pend_counts[r1++];
    kd_small_group(b, r0, r1 - r0, p0, grefs);
    r0 = r1;
    p0 += grefs;
  }
  // ---- success: free the roots' slots and pop them from the queue ------------------------
  copy_on_device(c, b.free_stack.data() + b.free_top, refs, MR * sizeof(uint32_t));
  c.synchronize();
  b.free_top += MR;
  b.pend_head += R;
  b.pref_head += MR;
  for (uint64_t i = 0; i < R; ++i) b.pend_pop();
}

}  // namespace BT_BACKEND
}  // namespace boundtree
