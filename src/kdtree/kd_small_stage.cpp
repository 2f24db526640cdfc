// Small node stage (Zhou et al. 2008): SAH splits over bit masks relative to small roots.
//
// Per small root (<= 64 refs): candidate planes are the 6 AABB faces of each ref, kept when
// strictly inside the root's cell, with their left/right ref sets precomputed as 64-bit masks
// (exactly 6 * refs candidates per root). Then BFS over small nodes, one thread per node over
// its root's candidates: SAH = C_t + C_i (|L| A_L + |R| A_R) / A, lowest candidate index on
// ties, leaf when no candidate beats C_i |node|. No clipping here.
#include "kdtree/kd_build_state.h"

namespace boundtree {
namespace BT_BACKEND {

struct KdCand {
  float s;
  uint32_t axis;  // 3: not a candidate (not strictly inside the root's cell)
  uint64_t left, right;
};
static_assert(sizeof(KdCand) == 24, "candidate size is part of the exact precomputed size");

struct KdSmallNode {
  Aabb cell;
  uint64_t mask;
  uint32_t root, depth, node, pad;
};
static_assert(sizeof(KdSmallNode) == kKdSmallBytesPerRoot, "level-0 node size is part of the exact size");

void kd_small_stage(KdBuild& b, uint64_t R, uint64_t MR) {
  Context& c = b.ctx;
  const KdSlotView slots = b.slots;
  const KdTask* roots = b.pend_roots.data() + b.pend_head;
  const uint32_t* refs = b.pend_refs.data() + b.pref_head;
  const uint32_t rbase = uint32_t(b.pref_head);
  const uint32_t maxd = b.max_depth;
  const float ct = b.opt.traversal_cost, ci = b.opt.intersection_cost;

  // ---- precomputation (exact size per root) --------------------------------------------
  Buffer<Aabb> rbox_b(c, MR, "kd small: ref boxes");
  Buffer<uint32_t> rtri_b(c, MR, "kd small: ref triangles");
  Buffer<uint32_t> rroot_b(c, MR, "kd small: ref roots");
  Aabb* rbox = rbox_b.data();
  uint32_t* rtri = rtri_b.data();
  uint32_t* rroot = rroot_b.data();
  parallel_for(c, "kd small: ref owners", R, [=] BT_HD(uint64_t r) {
    KdTask t = roots[r];
    for (uint32_t i = 0; i < t.ref_count; ++i) rroot[t.ref_off - rbase + i] = uint32_t(r);
  });
  parallel_for(c, "kd small: gather refs", MR, [=] BT_HD(uint64_t p) {
    KdRef ref = slots[refs[p]];
    rbox[p] = ref.box;
    rtri[p] = ref.tri;
  });
  Buffer<KdCand> cand_b(c, 6 * MR, "kd small: candidates");
  KdCand* cand = cand_b.data();
  parallel_for(c, "kd small: candidates", 6 * MR, [=] BT_HD(uint64_t q) {
    uint64_t p = q / 6;
    KdTask t = roots[rroot[p]];
    uint32_t base = t.ref_off - rbase;
    int a = int((q % 6) / 2);
    float s = (q & 1) ? rbox[p].hi[a] : rbox[p].lo[a];
    KdCand cd;
    cd.s = s;
    cd.axis = 3;
    cd.left = cd.right = 0;
    if (t.cell.lo[a] < s && s < t.cell.hi[a]) {
      cd.axis = uint32_t(a);
      for (uint32_t i = 0; i < t.ref_count; ++i) {
        float lo = rbox[base + i].lo[a], hi = rbox[base + i].hi[a];
        if (lo < s || (lo == s && hi == s)) cd.left |= 1ull << i;
        if (hi > s) cd.right |= 1ull << i;
      }
    }
    cand[q] = cd;
  });

  // ---- BFS over small nodes ------------------------------------------------------------
  Buffer<KdSmallNode> level(c, R, "kd small: nodes");
  {
    KdSmallNode* L0 = level.data();
    parallel_for(c, "kd small: roots", R, [=] BT_HD(uint64_t r) {
      KdTask t = roots[r];
      KdSmallNode nd;
      nd.cell = t.cell;
      nd.mask = t.ref_count >= 64 ? ~0ull : ((1ull << t.ref_count) - 1);
      nd.root = uint32_t(r);
      nd.depth = t.depth;
      nd.node = t.node;
      nd.pad = 0;
      L0[r] = nd;
    });
  }
  uint64_t N = R;
  while (N > 0) {
    const KdSmallNode* cur = level.data();
    Buffer<int32_t> choice_b(c, N, "kd small: choices");
    Buffer<uint32_t> fsp_b(c, N + 1, "kd small: split flags"), flf_b(c, N + 1, "kd small: leaf sizes");
    int32_t* choice = choice_b.data();
    uint32_t *fsp = fsp_b.data(), *flf = flf_b.data();
    parallel_for(c, "kd small: SAH", N + 1, [=] BT_HD(uint64_t j) {
      if (j == N) { fsp[N] = flf[N] = 0; return; }
      KdSmallNode nd = cur[j];
      int n = kd_popc(nd.mask);
      int32_t best = -1;
      float area = nd.cell.half_area();
      if (nd.depth < maxd && n > 0 && area > 0.f) {
        float best_cost = ci * float(n);
        KdTask t = roots[nd.root];
        uint64_t cb = 6 * uint64_t(t.ref_off - rbase), cn = 6 * uint64_t(t.ref_count);
        for (uint64_t q = 0; q < cn; ++q) {
          KdCand cd = cand[cb + q];
          if (cd.axis == 3) continue;
          int a = int(cd.axis);
          if (!(nd.cell.lo[a] < cd.s && cd.s < nd.cell.hi[a])) continue;
          Aabb lc = nd.cell, rc = nd.cell;
          lc.hi[a] = cd.s;
          rc.lo[a] = cd.s;
          float nl = float(kd_popc(nd.mask & cd.left)), nr = float(kd_popc(nd.mask & cd.right));
          float cost = ct + ci * (nl * lc.half_area() + nr * rc.half_area()) / area;
          if (cost < best_cost) { best_cost = cost; best = int32_t(q); }
        }
      }
      choice[j] = best;
      fsp[j] = best >= 0 ? 1u : 0u;
      flf[j] = best >= 0 ? 0u : uint32_t(n);
    });
    exclusive_scan(c, "kd small: scan", fsp, fsp, N + 1, 0u);
    exclusive_scan(c, "kd small: scan", flf, flf, N + 1, 0u);
    const uint64_t nsplit = read_value(c, fsp + N), nleaf = read_value(c, flf + N);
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
      if (q < 0) {
        uint64_t first = leaf_base + flf[j];
        uint64_t mk = nd.mask, k = 0;
        while (mk) {
          int i = kd_ctz(mk);
          out.leaf(first + k++) = rtri[base + i];
          mk &= mk - 1;
        }
        out.node(nd.node) = KdNode::leaf(uint32_t(first), uint32_t(k));
        return;
      }
      KdCand cd = cand[6 * uint64_t(base) + uint64_t(q)];
      int a = int(cd.axis);
      uint64_t left = node_base + 2 * uint64_t(fsp[j]);
      out.node(nd.node) = KdNode::inner(a, cd.s, uint32_t(left));
      KdSmallNode l = nd, r = nd;
      l.cell.hi[a] = cd.s;
      r.cell.lo[a] = cd.s;
      l.mask = nd.mask & cd.left;
      r.mask = nd.mask & cd.right;
      l.depth = r.depth = nd.depth + 1;
      l.node = uint32_t(left);
      r.node = uint32_t(left + 1);
      nx[2 * fsp[j]] = l;
      nx[2 * fsp[j] + 1] = r;
    });
    c.synchronize();
    b.node_count += 2 * nsplit;
    b.leaf_count += nleaf;
    level = std::move(next);
    N = 2 * nsplit;
  }

  // ---- success: free the roots' slots and pop them from the queue ------------------------
  copy_on_device(c, b.free_stack.data() + b.free_top, refs, MR * sizeof(uint32_t));
  c.synchronize();
  b.free_top += MR;
  b.pend_head += R;
  b.pref_head += MR;
  for (uint64_t i = 0; i < R; ++i) b.pend_counts.pop_front();
}

}  // namespace BT_BACKEND
}  // namespace boundtree
