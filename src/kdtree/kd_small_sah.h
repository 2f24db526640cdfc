// The small node stage's per-node work shared by the stage's kernels and the warp-emulation
// test: the exact-reference filter (which of a node's refs touch its cell) and the SAH choice
// (Zhou et al. 2008): candidates are the root's sorted, de-duplicated AABB faces with
// precomputed 64-bit left/right masks; a node scans the candidates strictly inside its cell.
#pragma once

#include <cstdint>

#include "boundtree/math.h"
#include "core/tri_box_overlap.h"
#include "core/triangle.h"
#include "kdtree/kd_build_state.h"

namespace boundtree {
namespace BT_BACKEND {

struct KdCandMask {
  uint64_t left, right;
};

// End (exclusive, relative to the root's first candidate) of each axis' sorted candidates.
struct KdCandEnds {
  uint32_t end[3], pad;
};

struct KdSmallNode {
  Aabb cell;
  uint64_t mask;
  uint32_t root, depth, node;
  uint32_t parent_cand;  // the parent's split: its candidate index (in the root's list) + 1; 0 at a small root
};

// This lane's best candidate of node `nd` (index into the root's candidates, -1: none beats
// the leaf cost ci * |refs|) and its cost, over candidates lane, lane + lanes, ... of each
// axis: SAH = ct + ci (|L| A_L + |R| A_R) / A, strict improvements only, so with one lane it
// is the lowest index among the cheapest; lanes_argmin then gives every lane that choice.
BT_INLINE void kd_small_node_sah(const KdSmallNode& nd, const uint64_t* coff, const float* cpos,
                                 const KdCandMask* cmask, const KdCandEnds* cend, float ct, float ci, uint32_t maxd,
                                 uint32_t lane, uint32_t lanes, float& best_cost, int32_t& best) {
  const int n = bt_popc64(nd.mask);
  best = -1;
  best_cost = ci * float(n);
  const float area = nd.cell.half_area();
  if (!(nd.depth < maxd && n > 0 && area > 0.f)) return;
  const uint64_t cb = coff[nd.root];
  const float* cs = cpos + cb;
  const KdCandMask* cm = cmask + cb;
  const KdCandEnds e = cend[nd.root];
  const Vec3 ext = nd.cell.extent();
  uint32_t begin = 0;
  for (int a = 0; a < 3; ++a) {
    const uint32_t end = e.end[a];
    const float lo_a = nd.cell.lo[a], hi_a = nd.cell.hi[a];
    // A child's half area is w (eb + ec) + eb ec for its width w along a: two products a
    // candidate instead of two whole boxes.
    const float eb = ext[a == 2 ? 0 : a + 1], ec = ext[a == 0 ? 2 : a - 1];
    const float around = eb + ec, face = eb * ec;
    uint32_t lo = begin, hi = end;  // first candidate > the cell's low side
    while (lo < hi) {
      uint32_t m = (lo + hi) / 2;
      if (cs[m] <= lo_a) lo = m + 1; else hi = m;
    }
    for (uint32_t q = lo + lane; q < end; q += lanes) {
      const float s = cs[q];
      if (!(s < hi_a)) break;
      const float al = (s - lo_a) * around + face, ar = (hi_a - s) * around + face;
      KdCandMask m = cm[q];
      float nl = float(bt_popc64(nd.mask & m.left)), nr = float(bt_popc64(nd.mask & m.right));
      float cost = ct + ci * (nl * al + nr * ar) / area;
      if (cost < best_cost) { best_cost = cost; best = int32_t(q); }
    }
    begin = end;
  }
}

// The bits of `mask` whose ref's triangle touches `cell` (core/tri_box_overlap.h): bit i is
// ref refs[i]; only the bits of `test` are tested, the others of `mask` are known to touch.
BT_INLINE uint64_t kd_refs_touching_cell(const TriangleArrays& tris, const KdSlotView& slots, const uint32_t* refs,
                                         uint64_t mask, uint64_t test, const Aabb& cell) {
  auto touches = [&](int i) {
    const KdRef r = slots[refs[i]];
    // A ref box inside the closed cell holds the ref's clipped polygon, part of the triangle:
    // it touches the cell, and the mesh is not read. (A half whose polygon rounded away keeps
    // a flat box at its cut, clipped_half_box: such a ref is kept, conservatively.) This
    // settles a small root's refs (clipped to its cell); below it only straddlers of the
    // parent's plane are tested, and their boxes cross the cell's side at that plane.
    if (cell.contains(r.box)) return true;
    Vec3 v0, v1, v2;
    tris.get(r.tri, v0, v1, v2);
    return tri_touches_cell(v0, v1, v2, cell);
  };
  test &= mask;
  const uint64_t known = mask & ~test;
  uint64_t kept = known;
  for (uint64_t rest = test; rest; rest &= rest - 1) {
    const int i = bt_ctz64(rest);
    if (touches(i)) kept |= 1ull << i;
  }
  return kept;
}

// The refs of small node `nd` whose triangle may miss its cell, so its exact filter tests them:
// at a small root all; below, only the refs on both sides of the parent's plane. A ref that was
// kept by the parent and lies (by its box) on one side only has its clipped polygon, which
// holds the triangle's part in the parent's cell, on this side: it touches this cell as well.
BT_INLINE uint64_t kd_refs_to_test(const KdSmallNode& nd, const uint64_t* coff, const KdCandMask* cmask) {
  if (nd.parent_cand == 0) return ~0ull;
  const KdCandMask m = cmask[coff[nd.root] + (nd.parent_cand - 1)];
  return m.left & m.right;
}

}  // namespace BT_BACKEND
}  // namespace boundtree
