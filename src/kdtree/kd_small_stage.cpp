// Small node stage (Zhou et al. 2008): SAH splits over bit masks relative to small roots.
//
// Per small root (<= 64 refs): candidate planes are the 6 AABB faces of each ref, kept when
// strictly inside the root's cell, sorted by (axis, position) with exact duplicates (same axis
// and position, hence identical masks) removed; -0 is canonicalised to +0 so the set does not
// depend on which face came first. Per axis the root stores where its candidates end, so a node
// binary-searches each axis and scans only the candidates strictly inside its own cell. Left/
// right ref sets are precomputed as 64-bit masks. Room is 6 candidates per ref (the exact size
// known before the stage; see kKdSmallBytesPerRef). Then BFS over small nodes, one thread per
// node: SAH = C_t + C_i (|L| A_L + |R| A_R) / A, lowest sorted candidate index on ties, leaf
// when no candidate beats C_i |node|. No clipping here.
#include "kdtree/kd_build_state.h"

namespace boundtree {
namespace BT_BACKEND {

struct KdCandMask {
  uint64_t left, right;
};
static_assert(sizeof(KdCandMask) + sizeof(float) == 20, "candidate size is part of the exact precomputed size");

// End (exclusive, relative to the root's first candidate) of each axis' sorted candidates.
struct KdCandEnds {
  uint32_t end[3], pad;
};
static_assert(sizeof(KdCandEnds) == 16, "per-root candidate ends are part of the exact size");

struct KdSmallNode {
  Aabb cell;
  uint64_t mask;
  uint32_t root, depth, node, pad;
};
static_assert(sizeof(KdSmallNode) + sizeof(KdCandEnds) == kKdSmallBytesPerRoot, "per-root data is part of the exact size");
static_assert(6 * (sizeof(float) + sizeof(KdCandMask)) + sizeof(Aabb) + 8 == kKdSmallBytesPerRef, "per-ref data is part of the exact size");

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
  Buffer<float> cpos_b(c, 6 * MR, "kd small: candidate positions");
  Buffer<KdCandMask> cmask_b(c, 6 * MR, "kd small: candidate masks");
  Buffer<KdCandEnds> cend_b(c, R, "kd small: candidate ends");
  float* cpos = cpos_b.data();
  KdCandMask* cmask = cmask_b.data();
  KdCandEnds* cend = cend_b.data();
  // One thread per root: per axis an insertion into a sorted, duplicate-free list (<= 128
  // positions per axis). The result is the set of distinct positions in ascending order, so it
  // does not depend on the insertion order or the backend.
  parallel_for(c, "kd small: sort candidates", R, [=] BT_HD(uint64_t r) {
    KdTask t = roots[r];
    uint32_t base = t.ref_off - rbase;
    float* cs = cpos + 6 * uint64_t(base);
    uint32_t n = 0;
    KdCandEnds e;
    for (int a = 0; a < 3; ++a) {
      const uint32_t start = n;
      const float clo = t.cell.lo[a], chi = t.cell.hi[a];
      for (uint32_t i = 0; i < 2 * t.ref_count; ++i) {
        float s = (i & 1) ? rbox[base + i / 2].hi[a] : rbox[base + i / 2].lo[a];
        if (!(clo < s && s < chi)) continue;
        if (s == 0.f) s = 0.f;  // -0 -> +0
        uint32_t lo = start, hi = n;  // first position >= s
        while (lo < hi) {
          uint32_t m = (lo + hi) / 2;
          if (cs[m] < s) lo = m + 1; else hi = m;
        }
        if (lo < n && cs[lo] == s) continue;  // duplicate
        for (uint32_t k = n; k > lo; --k) cs[k] = cs[k - 1];
        cs[lo] = s;
        ++n;
      }
      e.end[a] = n;
    }
    e.pad = 0;
    cend[r] = e;
  });
  parallel_for(c, "kd small: candidates", 6 * MR, [=] BT_HD(uint64_t q) {
    uint64_t p = q / 6;
    uint32_t r = rroot[p];
    KdTask t = roots[r];
    uint32_t base = t.ref_off - rbase;
    KdCandEnds e = cend[r];
    uint64_t i = q - 6 * uint64_t(base);
    if (i >= e.end[2]) return;  // unused room
    int a = i < e.end[0] ? 0 : (i < e.end[1] ? 1 : 2);
    float s = cpos[q];
    KdCandMask cm;
    cm.left = cm.right = 0;
    for (uint32_t k = 0; k < t.ref_count; ++k) {
      float lo = rbox[base + k].lo[a], hi = rbox[base + k].hi[a];
      if (lo < s || (lo == s && hi == s)) cm.left |= 1ull << k;
      if (hi > s) cm.right |= 1ull << k;
    }
    cmask[q] = cm;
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
        const uint64_t cb = 6 * uint64_t(t.ref_off - rbase);
        const float* cs = cpos + cb;
        const KdCandMask* cm = cmask + cb;
        const KdCandEnds e = cend[nd.root];
        uint32_t begin = 0;
        for (int a = 0; a < 3; ++a) {
          const uint32_t end = e.end[a];
          const float lo_a = nd.cell.lo[a], hi_a = nd.cell.hi[a];
          uint32_t lo = begin, hi = end;  // first candidate > the cell's low side
          while (lo < hi) {
            uint32_t m = (lo + hi) / 2;
            if (cs[m] <= lo_a) lo = m + 1; else hi = m;
          }
          for (uint32_t q = lo; q < end; ++q) {
            const float s = cs[q];
            if (!(s < hi_a)) break;
            Aabb lc = nd.cell, rc = nd.cell;
            lc.hi[a] = s;
            rc.lo[a] = s;
            KdCandMask m = cm[q];
            float nl = float(kd_popc(nd.mask & m.left)), nr = float(kd_popc(nd.mask & m.right));
            float cost = ct + ci * (nl * lc.half_area() + nr * rc.half_area()) / area;
            if (cost < best_cost) { best_cost = cost; best = int32_t(q); }
          }
          begin = end;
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
      const uint64_t cq = 6 * uint64_t(base) + uint64_t(q);
      const KdCandEnds e = cend[nd.root];
      int a = uint32_t(q) < e.end[0] ? 0 : (uint32_t(q) < e.end[1] ? 1 : 2);
      const float s = cpos[cq];
      const KdCandMask cm = cmask[cq];
      uint64_t left = node_base + 2 * uint64_t(fsp[j]);
      out.node(nd.node) = KdNode::inner(a, s, uint32_t(left));
      KdSmallNode l = nd, r = nd;
      l.cell.hi[a] = s;
      r.cell.lo[a] = s;
      l.mask = nd.mask & cm.left;
      r.mask = nd.mask & cm.right;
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
