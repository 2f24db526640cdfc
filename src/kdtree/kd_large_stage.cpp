// Large node stage (Zhou et al. 2008): one BFS iteration over all active large nodes.
//
// Per node: tight box of its refs (segmented min/max over the flat ref array, exact), then
// "empty space maximizing" (cut off an empty side wider than empty_space_ratio of the cell)
// or the spatial median of the cell's longest axis (one whose median split did not just copy
// every ref to both sides: kd_large_median_axis); with large_node_sah_bins = B > 0, the
// best of the B-1 equally spaced planes per axis by SAH instead of the median (counts of ref
// box ends per bin, summed exactly over pieces of refs). Straddling refs are clipped (their left
// half stays in the slot, the right half takes a free slot). Child ref lists keep parent
// order (scans), so every decision depends on the node's own refs and cell only.
//
// Phase A computes everything and allocates every buffer; phase B (plain kernels, no
// allocation) commits: a PoolExhausted thrown in phase A leaves the build unchanged.

#include "boundtree/errors.h"
#include "core/tri_box_overlap.h"
#include "kdtree/kd_build_state.h"

namespace boundtree {
namespace BT_BACKEND {

// kind: 0 median split, 1 empty low side (all refs right), 2 empty high side (all refs
// left), 3 leaf (depth limit or unsplittable cell).
struct KdLargeSplit {
  float s;
  uint32_t axis;
  uint32_t kind;
};

// Bins of a piece of refs [first, end) of a node with cell `cell`: per axis, how many ref
// boxes have their low end and their high end in each of `bins` equal slices of the cell.
BT_INLINE void kd_large_bin_piece(const KdSlotView& slots, const uint32_t* S, uint64_t first, uint64_t end,
                                  const Aabb& cell, uint32_t bins, uint32_t* hist) {
  for (uint32_t q = 0; q < 6 * bins; ++q) hist[q] = 0;
  float inv[3];
  for (int a = 0; a < 3; ++a) {
    float ext = cell.hi[a] - cell.lo[a];
    inv[a] = ext > 0.f ? float(bins) / ext : 0.f;
  }
  // Slice of a low end: floor(x), so a low end on plane i counts right of it only; of a high
  // end: ceil(x) - 1, so a high end on plane i counts left of it only. A box flat on plane i
  // takes the high end's slice for both, counting left of i only: as refs are classified
  // (planar refs go left).
  const float top = float(bins);
  for (uint64_t i = first; i < end; ++i) {
    const Aabb& box = slots[S[i]].box;
    for (int a = 0; a < 3; ++a) {
      const float xl = (box.lo[a] - cell.lo[a]) * inv[a], xh = (box.hi[a] - cell.lo[a]) * inv[a];
      const uint32_t bh = xh > 0.f ? (xh < top ? uint32_t(ceilf(xh)) - 1 : bins - 1) : 0u;
      const uint32_t bl = xl == xh ? bh : xl > 0.f ? (xl < top ? uint32_t(xl) : bins - 1) : 0u;
      hist[2 * a * bins + bl]++;
      hist[(2 * a + 1) * bins + bh]++;
    }
  }
}

// The cheapest of the bins - 1 inner slice planes of the cell by SAH, from the node's bin
// counts: left of plane i are the refs whose low end lies in a slice below it, right those
// whose high end lies in a slice at or above it (a ref in both straddles and is clipped).
// The constant terms (C_ts, 1 / A) do not change the order; ties keep the first plane in axis,
// then position, order. False when no plane lies strictly inside the cell.
BT_INLINE bool kd_large_sah_plane(const Aabb& cell, const uint32_t* hist, uint32_t bins, uint32_t n,
                                  KdLargeSplit& d) {
  double best = 0.0;
  bool found = false;
  for (int a = 0; a < 3; ++a) {
    const float lo = cell.lo[a], hi = cell.hi[a], ext = hi - lo;
    if (!(ext > 0.f)) continue;
    const uint32_t* lo_ends = hist + 2 * a * bins;
    const uint32_t* hi_ends = lo_ends + bins;
    uint32_t nl = 0, nr = n;
    for (uint32_t i = 1; i < bins; ++i) {
      nl += lo_ends[i - 1];
      nr -= hi_ends[i - 1];
      const float s = canon0(lo + ext * (float(i) / float(bins)));
      if (!(lo < s && s < hi)) continue;
      Aabb l = cell, r = cell;
      l.hi[a] = s;
      r.lo[a] = s;
      const double cost = double(nl) * half_area_double(l) + double(nr) * half_area_double(r);
      if (!found || cost < best) {
        best = cost;
        found = true;
        d.axis = uint32_t(a);
        d.kind = 0;
        d.s = s;
      }
    }
  }
  return found;
}

// The axis of a median split: the cell's longest, among the axes whose median split has not
// stalled (kd_large_iteration's children) since the last split that separated refs; -1 when
// every axis of positive extent has (the node becomes a leaf). Zhou et al.'s rule, the longest
// axis, never ends on coincident or nearly coincident triangles: every median split copies all
// refs to both children, so past 64 of them the tree doubles per level down to the depth limit
// (2^depth leaves of all refs). A split axis that made no progress is left aside instead (a
// bundle of long triangles that spans the cell along its longest axis is cut across on the
// next), and after at most three stalls in a row the node is a leaf: at most 8 copies of the
// refs (empty-space cuts and one-sided medians between them keep the set; a split that
// separates refs clears it).
// Scenes where no median split copies every ref build the same tree as without the rule.
BT_INLINE int kd_large_median_axis(const Aabb& cell, uint32_t stalled_axes) {
  const Vec3 e = cell.extent();
  int best = -1;
  for (int a = 0; a < 3; ++a)
    if (!((stalled_axes >> a) & 1u) && e[a] > 0.f && (best < 0 || e[a] > e[best])) best = a;
  return best;
}

// Exclusive prefix of the right flags at i from the left, straddle and leaf prefixes.
BT_INLINE uint32_t kd_large_right_prefix(const uint32_t* fl, const uint32_t* fs, const uint32_t* fo, uint64_t i) {
  return uint32_t(i) - fo[i] - fl[i] + fs[i];
}

void kd_pending_reserve(KdBuild& b, uint64_t roots, uint64_t refs) {
  Context& c = b.ctx;
  bool roots_ok = b.pend_tail + roots <= b.pend_roots.size();
  bool refs_ok = b.pref_tail + refs <= b.pend_refs.size();
  if (roots_ok && refs_ok) return;
  // Relocate the live part to the front of new, larger buffers (allocate first: a failure
  // leaves the queue as it was).
  uint64_t live_roots = b.pend_tail - b.pend_head, live_refs = b.pref_tail - b.pref_head;
  uint64_t cap_roots = std::max<uint64_t>(2 * (live_roots + roots), 256);
  // KdTask::ref_off is 32-bit: the queue never grows past 2^32 - 1 entries.
  const uint64_t cap_refs = std::min<uint64_t>(std::max<uint64_t>(2 * (live_refs + refs), 4096), 0xffffffffull);
  if (live_refs + refs > cap_refs)
    throw Error("kd-tree build has " + std::to_string(live_refs + refs) +
                " small-root references pending, more than 32-bit offsets hold; build a BVH for a scene this large");
  Buffer<KdTask> nr(c, cap_roots, "kd pending small roots");
  Buffer<uint32_t> nf(c, cap_refs, "kd pending small-root refs");
  copy_on_device(c, nr.data(), b.pend_roots.data() + b.pend_head, live_roots * sizeof(KdTask));
  copy_on_device(c, nf.data(), b.pend_refs.data() + b.pref_head, live_refs * sizeof(uint32_t));
  KdTask* rp = nr.data();
  uint32_t shift = uint32_t(b.pref_head);
  parallel_for(c, "kd pending: rebase", live_roots, [=] BT_HD(uint64_t i) { rp[i].ref_off -= shift; });
  c.synchronize();
  b.pend_roots = std::move(nr);
  b.pend_refs = std::move(nf);
  b.pend_tail = live_roots;
  b.pend_head = 0;
  b.pref_tail = live_refs;
  b.pref_head = 0;
}

bool kd_large_iteration(KdBuild& b, uint64_t& slots_needed) {
  Context& c = b.ctx;
  const uint64_t k = b.large_count, m = b.large_ref_count;
  const KdSlotView slots = b.slots;
  const TriangleArrays tris = b.tris;
  const uint32_t* S = b.large_slots.data();
  const uint32_t* O = b.large_owner.data();
  const KdTask* T = b.large_tasks.data();
  const uint32_t maxd = b.max_depth, thr = b.threshold;
  const float ratio = b.opt.empty_space_ratio;
  const uint32_t nbins = b.opt.large_node_sah_bins;  // 0: spatial median
  const uint32_t hist_len = 6 * nbins;                // per node or piece: axis-major, ref lo ends then hi ends

  // ---- phase A ---------------------------------------------------------------------------
  // Tight box of each node's refs (contiguous in the active ref array), read from the slots:
  // per piece of refs a partial box, then per node a reduction of its pieces (by key: at the
  // top levels one node has thousands of pieces). No per-ref copy or reduce-by-key scratch
  // over all refs (which on the CPU backend is several arrays of m entries). Boxes hold no -0
  // (canonicalised), so min/max give the same box in any order and any piece size: pieces are
  // short on the GPU (many threads) and long on the CPU (few).
  // kKdBoxPiece (kd_build_state.h): short on the GPU, long on the CPU.
  Buffer<uint32_t> pieces_b(c, k + 1, "kd large: box pieces");
  uint32_t* pc = pieces_b.data();
  parallel_for(c, "kd large: box pieces", k + 1, [=] BT_HD(uint64_t j) {
    pc[j] = j == k ? 0u : (T[j].ref_count + kKdBoxPiece - 1) / kKdBoxPiece;
  });
  exclusive_scan(c, "kd large: scan", pc, pc, k + 1, 0u);
  const uint64_t npieces = read_value(c, pc + k);
  Buffer<Aabb> tight(c, k, "kd large: tight boxes");
  Buffer<uint32_t> node_hist_b;  // only with the option: the default build allocates as before
  if (nbins) node_hist_b = Buffer<uint32_t>(c, k * hist_len, "kd large: SAH bin counts");
  uint32_t* NH = node_hist_b.data();
  {
    Buffer<Aabb> partial_b(c, npieces, "kd large: partial boxes");
    Buffer<uint32_t> owner_b(c, npieces, "kd large: partial box owners");
    Buffer<uint32_t> keys_out(c, k, "kd large: tight box keys");
    Buffer<uint32_t> piece_hist_b;
    if (nbins) piece_hist_b = Buffer<uint32_t>(c, npieces * hist_len, "kd large: SAH bin counts per piece");
    Aabb* part = partial_b.data();
    uint32_t* pown = owner_b.data();
    uint32_t* PH = piece_hist_b.data();
    parallel_for(c, "kd large: partial boxes", npieces, [=] BT_HD(uint64_t p) {
      uint64_t lo = 0, hi = k;  // the node of piece p: the last j with pc[j] <= p (every node has one)
      while (hi - lo > 1) {
        uint64_t mid = (lo + hi) / 2;
        if (pc[mid] <= p) lo = mid; else hi = mid;
      }
      const KdTask t = T[lo];
      const uint64_t first = t.ref_off + (p - pc[lo]) * uint64_t(kKdBoxPiece);
      const uint64_t last = t.ref_off + uint64_t(t.ref_count);
      const uint64_t end = first + kKdBoxPiece < last ? first + kKdBoxPiece : last;
      Aabb a = Aabb::empty();
      for (uint64_t i = first; i < end; ++i) a = merge(a, slots[S[i]].box);
      part[p] = a;
      pown[p] = uint32_t(lo);
      if (nbins) kd_large_bin_piece(slots, S, first, end, t.cell, nbins, PH + p * hist_len);
    });
    reduce_by_key(c, "kd large: tight boxes", pown, part, npieces, keys_out.data(), tight.data(), AabbMerge());
    if (nbins) {
      // Exact sums over each node's pieces (contiguous, pc[j] .. pc[j+1]).
      parallel_for(c, "kd large: SAH bin sums", k * hist_len, [=] BT_HD(uint64_t q) {
        const uint64_t j = q / hist_len, r = q - j * hist_len;
        uint32_t sum = 0;
        for (uint64_t p = pc[j]; p < pc[j + 1]; ++p) sum += PH[p * hist_len + r];
        NH[q] = sum;
      });
    }
  }
  pieces_b.reset();

  Buffer<KdLargeSplit> split(c, k, "kd large: splits");
  KdLargeSplit* D = split.data();
  const Aabb* TB = tight.data();
  parallel_for(c, "kd large: choose split", k, [=] BT_HD(uint64_t j) {
    KdTask t = T[j];
    Aabb cell = t.cell;
    Aabb tb = intersect(TB[j], cell);
    KdLargeSplit d;
    d.s = 0.f;
    d.axis = 0;
    d.kind = 3;
    if (t.depth < maxd) {
      float best = 0.f;
      int bf = -1;
      for (int a = 0; a < 3; ++a) {
        float ext = cell.hi[a] - cell.lo[a];
        if (!(ext > 0.f)) continue;
        float gl = tb.lo[a] - cell.lo[a], gh = cell.hi[a] - tb.hi[a];
        if (gl > ratio * ext && gl / ext > best) { best = gl / ext; bf = 2 * a; }
        if (gh > ratio * ext && gh / ext > best) { best = gh / ext; bf = 2 * a + 1; }
      }
      if (bf >= 0) {
        int a = bf >> 1;
        d.axis = uint32_t(a);
        d.kind = (bf & 1) ? 2u : 1u;
        d.s = (bf & 1) ? tb.hi[a] : tb.lo[a];
      } else if (!(nbins && !t.stalled_axes && kd_large_sah_plane(cell, NH + j * hist_len, nbins, t.ref_count, d))) {
        const int a = kd_large_median_axis(cell, t.stalled_axes);
        if (a >= 0) {
          float lo = cell.lo[a], hi = cell.hi[a];
          float s = canon0(lo + (hi - lo) * 0.5f);
          if (lo < s && s < hi) {
            d.axis = uint32_t(a);
            d.kind = 0;
            d.s = s;
          }
        }
      }
    }
    D[j] = d;
  });
  node_hist_b.reset();

  c.synchronize();
  tight.reset();  // its room goes to the buffers below

  // Per-ref flags, scanned in place (m + 1 entries: the last gives the total). Right flags are
  // not stored: every ref not in a leaf goes left, right or both, so r = 1 - o - l + s and its
  // prefix is i - FO[i] - FL[i] + FS[i] (kd_large_right_prefix). A leaf's refs (o) free their
  // slots; those it keeps (f) are written out: with exact_leaf_references, the refs whose
  // triangle touches the leaf's cell, as in the small node stage.
  Buffer<uint32_t> fl_b(c, m + 1, "kd large: left flags");
  Buffer<uint32_t> fs_b(c, m + 1, "kd large: straddle flags"), fo_b(c, m + 1, "kd large: leaf flags");
  Buffer<uint32_t> fk_b(c, m + 1, "kd large: kept leaf ref flags");
  uint32_t *fl = fl_b.data(), *fs = fs_b.data(), *fo = fo_b.data(), *fk = fk_b.data();
  const bool exact = b.opt.exact_leaf_references;
  parallel_for(c, "kd large: classify", m + 1, [=] BT_HD(uint64_t i) {
    uint32_t l = 0, r = 0, o = 0, f = 0;
    if (i < m) {
      KdLargeSplit d = D[O[i]];
      if (d.kind == 3) {
        o = 1;
        f = 1;
        if (exact) {
          Vec3 v0, v1, v2;
          tris.get(slots[S[i]].tri, v0, v1, v2);
          f = tri_touches_cell(v0, v1, v2, T[O[i]].cell) ? 1u : 0u;
        }
      } else if (d.kind == 1) r = 1;
      else if (d.kind == 2) l = 1;
      else {
        const Aabb& box = slots[S[i]].box;
        float lo = box.lo[d.axis], hi = box.hi[d.axis];
        if (hi <= d.s) l = 1;        // planar refs at s go left
        else if (lo >= d.s) r = 1;
        else l = r = 1;              // straddles: clipped
      }
    }
    fl[i] = l; fs[i] = l & r; fo[i] = o; fk[i] = f;
  });
  exclusive_scan(c, "kd large: scan", fl, fl, m + 1, 0u);
  exclusive_scan(c, "kd large: scan", fs, fs, m + 1, 0u);
  exclusive_scan(c, "kd large: scan", fo, fo, m + 1, 0u);
  exclusive_scan(c, "kd large: scan", fk, fk, m + 1, 0u);
  const auto totals = read_values<uint32_t, 3>(c, {{fs + m, fo + m, fk + m}});
  const uint64_t K = totals[0], Lout = totals[1], Lkept = totals[2];
  if (K > b.free_top) {
    slots_needed = K;
    return false;
  }

  // Per child (2 per node, +1 for totals): large / small flags and their ref counts.
  const uint64_t nc = 2 * k;
  Buffer<uint32_t> cl_b(c, nc + 1, "kd large: child large"), cs_b(c, nc + 1, "kd large: child small");
  Buffer<uint32_t> crl_b(c, nc + 1, "kd large: child large refs"), crs_b(c, nc + 1, "kd large: child small refs");
  Buffer<uint32_t> sp_b(c, k + 1, "kd large: split flags");
  uint32_t *cl = cl_b.data(), *cs = cs_b.data(), *crl = crl_b.data(), *crs = crs_b.data(), *sp = sp_b.data();
  parallel_for(c, "kd large: children", k + 1, [=] BT_HD(uint64_t j) {
    if (j == k) {
      cl[nc] = cs[nc] = crl[nc] = crs[nc] = 0;
      sp[k] = 0;
      return;
    }
    KdTask t = T[j];
    uint32_t o = t.ref_off, e = t.ref_off + t.ref_count;
    bool splits = D[j].kind != 3;
    sp[j] = splits ? 1u : 0u;
    for (int side = 0; side < 2; ++side) {
      uint32_t n = splits ? (side ? kd_large_right_prefix(fl, fs, fo, e) - kd_large_right_prefix(fl, fs, fo, o)
                                  : fl[e] - fl[o])
                          : 0u;
      uint64_t ch = 2 * j + side;
      bool large = n > thr, small = n > 0 && n <= thr;
      cl[ch] = large ? 1u : 0u;
      cs[ch] = small ? 1u : 0u;
      crl[ch] = large ? n : 0u;
      crs[ch] = small ? n : 0u;
    }
  });
  exclusive_scan(c, "kd large: scan", cl, cl, nc + 1, 0u);
  exclusive_scan(c, "kd large: scan", cs, cs, nc + 1, 0u);
  exclusive_scan(c, "kd large: scan", crl, crl, nc + 1, 0u);
  exclusive_scan(c, "kd large: scan", crs, crs, nc + 1, 0u);
  exclusive_scan(c, "kd large: scan", sp, sp, k + 1, 0u);
  const auto child_totals = read_values<uint32_t, 5>(c, {{cl + nc, cs + nc, crl + nc, crs + nc, sp + k}});
  const uint64_t NL = child_totals[0], NS = child_totals[1], ML = child_totals[2], MS = child_totals[3];
  const uint64_t nsplit = child_totals[4];

  // The nodes this iteration finishes: its inner nodes, depth-limit leaves and empty children.
  // Still phase A: the reduction takes scratch from the pool.
  const double inv_root = b.inv_root_area;
  const KdMeasureSums finished = transform_reduce(c, "kd large: measures", k, [=] BT_HD(uint64_t j) {
    const KdTask t = T[j];
    const KdLargeSplit d = D[j];
    if (d.kind == 3)
      return KdMeasureSums::node(t.cell, t.depth, true, fk[t.ref_off + t.ref_count] - fk[t.ref_off], inv_root);
    KdMeasureSums m = KdMeasureSums::node(t.cell, t.depth, false, 0, inv_root);
    for (int side = 0; side < 2; ++side) {
      const uint64_t ch = 2 * j + side;
      if (cl[ch + 1] != cl[ch] || cs[ch + 1] != cs[ch]) continue;
      Aabb cell = t.cell;
      if (side == 0) cell.hi[d.axis] = d.s; else cell.lo[d.axis] = d.s;
      m = m + KdMeasureSums::node(cell, t.depth + 1, true, 0, inv_root);
    }
    return m;
  }, KdMeasureSums{}, thrust::plus<KdMeasureSums>());

  // Allocations for the commit.
  Buffer<KdTask> next_tasks(c, NL, "kd large: active nodes");
  Buffer<uint32_t> next_slots(c, ML, "kd large: active refs");
  Buffer<uint32_t> next_owner(c, ML, "kd large: active ref owners");
  kd_pending_reserve(b, NS, MS);
  kd_ensure_nodes(b, b.node_count + 2 * nsplit);
  kd_ensure_leaves(b, b.leaf_count + Lkept);
  std::vector<uint32_t> new_counts(NS), new_cands(NS);
  // Distinct candidate counts of the new small roots (filled after the commit, when their refs'
  // slots are final): the scheduler's exact per-root size.
  Buffer<uint32_t> cands(c, NS, "kd large: small root candidates");
  if (NS) {
    Buffer<uint32_t> counts(c, NS, "kd large: small root sizes");
    uint32_t* cnt = counts.data();
    parallel_for(c, "kd large: small root sizes", nc, [=] BT_HD(uint64_t ch) {
      if (cs[ch + 1] != cs[ch]) cnt[cs[ch]] = crs[ch + 1] - crs[ch];
    });
    copy_to_host(c, new_counts.data(), cnt, NS * sizeof(uint32_t));
  }

  // ---- phase B: commit (kernels only) ----------------------------------------------------
  const KdOutView out = b.out_view();
  uint32_t* FS = b.free_stack.data();
  const uint64_t pop_base = b.free_top - K;
  const uint64_t node_base = b.node_count, leaf_base = b.leaf_count;
  KdTask* NT = next_tasks.data();
  uint32_t* NSl = next_slots.data();
  uint32_t* NO = next_owner.data();
  KdTask* PR = b.pend_roots.data();
  uint32_t* PF = b.pend_refs.data();
  const uint64_t pend_tail = b.pend_tail, pref_tail = b.pref_tail;

  parallel_for(c, "kd large: clip and scatter", m, [=] BT_HD(uint64_t i) {
    uint32_t j = O[i];
    uint32_t slot = S[i];
    if (fo[i + 1] != fo[i]) {
      if (fk[i + 1] != fk[i]) out.leaf(leaf_base + fk[i]) = slots[slot].tri;
      return;
    }
    KdLargeSplit d = D[j];
    uint32_t start = T[j].ref_off;
    uint32_t rslot = slot;
    if (fs[i + 1] != fs[i]) {
      rslot = FS[pop_base + fs[i]];
      KdRef r = slots[slot], L, R;
      Vec3 tv[3];
      tris.get(r.tri, tv[0], tv[1], tv[2]);
      for (int q = 0; q < 3; ++q) {
        tv[q].x = canon0(tv[q].x); tv[q].y = canon0(tv[q].y); tv[q].z = canon0(tv[q].z);
      }
      clip_ref(tv, r, int(d.axis), d.s, L, R);
      slots[slot] = L;
      slots[rslot] = R;
    }
    for (int side = 0; side < 2; ++side) {
      const uint32_t fi = side ? kd_large_right_prefix(fl, fs, fo, i) : fl[i];
      const uint32_t fi1 = side ? kd_large_right_prefix(fl, fs, fo, i + 1) : fl[i + 1];
      if (fi1 == fi) continue;
      uint64_t ch = 2 * uint64_t(j) + side;
      uint32_t rank = fi - (side ? kd_large_right_prefix(fl, fs, fo, start) : fl[start]);
      uint32_t s = side ? rslot : slot;
      if (cl[ch + 1] != cl[ch]) {
        uint64_t p = crl[ch] + rank;
        NSl[p] = s;
        NO[p] = cl[ch];
      } else {
        PF[pref_tail + crs[ch] + rank] = s;
      }
    }
  });

  parallel_for(c, "kd large: nodes", k, [=] BT_HD(uint64_t j) {
    KdTask t = T[j];
    KdLargeSplit d = D[j];
    if (d.kind == 3) {
      const uint32_t kept = fk[t.ref_off + t.ref_count] - fk[t.ref_off];
      out.node(t.node) = kept ? KdNode::leaf(uint32_t(leaf_base + fk[t.ref_off]), kept) : KdNode::leaf(0, 0);
      return;
    }
    uint64_t left = node_base + 2 * uint64_t(sp[j]);
    out.node(t.node) = KdNode::inner(int(d.axis), d.s, uint32_t(left));
    // A median split that sent every ref to both sides (all straddle) separated nothing.
    const uint32_t nl = (cl[2 * j + 1] - cl[2 * j]) ? crl[2 * j + 1] - crl[2 * j] : crs[2 * j + 1] - crs[2 * j];
    const uint32_t nr = (cl[2 * j + 2] - cl[2 * j + 1]) ? crl[2 * j + 2] - crl[2 * j + 1] : crs[2 * j + 2] - crs[2 * j + 1];
    const bool stalled = d.kind == 0 && nl == t.ref_count && nr == t.ref_count;
    for (int side = 0; side < 2; ++side) {
      uint64_t ch = 2 * j + side;
      KdTask nt;
      nt.cell = t.cell;
      if (side == 0) nt.cell.hi[d.axis] = d.s; else nt.cell.lo[d.axis] = d.s;
      nt.node = uint32_t(left + side);
      nt.depth = t.depth + 1;
      // An empty-space cut, or a median with every ref on one side, moves no ref: the medians
      // that copied every ref still would. Only a split that separates refs clears the set.
      nt.stalled_axes = d.kind != 0 || nl == 0 || nr == 0 ? t.stalled_axes
                        : stalled                          ? t.stalled_axes | (1u << d.axis)
                                                           : 0u;
      if (cl[ch + 1] != cl[ch]) {
        nt.ref_off = crl[ch];
        nt.ref_count = crl[ch + 1] - crl[ch];
        NT[cl[ch]] = nt;
      } else if (cs[ch + 1] != cs[ch]) {
        nt.ref_off = uint32_t(pref_tail + crs[ch]);
        nt.ref_count = crs[ch + 1] - crs[ch];
        PR[pend_tail + cs[ch]] = nt;
      } else {
        out.node(left + side) = KdNode::leaf(0, 0);
      }
    }
  });

  // Slots of refs that went into depth-limit leaves are free again (after the pops above).
  if (Lout) {
    parallel_for(c, "kd large: free leaf slots", m, [=] BT_HD(uint64_t i) {
      if (fo[i + 1] != fo[i]) FS[pop_base + fo[i]] = S[i];
    });
  }
  c.synchronize();

  if (NS) {
    kd_count_small_candidates(b, pend_tail, NS, cands.data());
    copy_to_host(c, new_cands.data(), cands.data(), NS * sizeof(uint32_t));
  }

  // Host bookkeeping.
  uint64_t forced = 0;
  if (Lout) {
    std::vector<KdLargeSplit> hd(k);
    copy_to_host(c, hd.data(), D, k * sizeof(KdLargeSplit));
    for (auto& d : hd) forced += d.kind == 3;
  }
  b.forced_leaves += forced;
  b.measures = b.measures + finished;
  b.clipped += K;
  b.slots_peak = std::max<uint64_t>(b.slots_peak, b.slot_capacity - pop_base);
  b.free_top = pop_base + Lout;
  b.node_count += 2 * nsplit;
  b.leaf_count += Lkept;
  b.pend_tail += NS;
  b.pref_tail += MS;
  for (uint64_t i = 0; i < NS; ++i) b.pend_push(new_counts[i], new_cands[i]);
  b.small_roots += NS;
  b.large_tasks = std::move(next_tasks);
  b.large_slots = std::move(next_slots);
  b.large_owner = std::move(next_owner);
  b.large_count = NL;
  b.large_ref_count = ML;
  b.large_iterations++;
  return true;
}

}  // namespace BT_BACKEND
}  // namespace boundtree
