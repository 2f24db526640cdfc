// The small node stage's per-node SAH choice (Zhou et al. 2008), shared by the stage's kernel
// and the warp-emulation test: candidates are the root's sorted, de-duplicated AABB faces with
// precomputed 64-bit left/right masks; a node scans the candidates strictly inside its cell.
#pragma once

#include <cstdint>

#include "boundtree/math.h"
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
  uint32_t root, depth, node, pad;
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
  uint32_t begin = 0;
  for (int a = 0; a < 3; ++a) {
    const uint32_t end = e.end[a];
    const float lo_a = nd.cell.lo[a], hi_a = nd.cell.hi[a];
    uint32_t lo = begin, hi = end;  // first candidate > the cell's low side
    while (lo < hi) {
      uint32_t m = (lo + hi) / 2;
      if (cs[m] <= lo_a) lo = m + 1; else hi = m;
    }
    for (uint32_t q = lo + lane; q < end; q += lanes) {
      const float s = cs[q];
      if (!(s < hi_a)) break;
      Aabb lc = nd.cell, rc = nd.cell;
      lc.hi[a] = s;
      rc.lo[a] = s;
      KdCandMask m = cm[q];
      float nl = float(bt_popc64(nd.mask & m.left)), nr = float(bt_popc64(nd.mask & m.right));
      float cost = ct + ci * (nl * lc.half_area() + nr * rc.half_area()) / area;
      if (cost < best_cost) { best_cost = cost; best = int32_t(q); }
    }
    begin = end;
  }
}

}  // namespace BT_BACKEND
}  // namespace boundtree
