// Per-node decisions of the BVH builders, shared by every pass (in-core, out-of-core phase 1
// on the backend or on the host, phase 2 batches) and by both backends.
//
// The out-of-core build equals the in-core build because a node's split is a pure function
// of its own ordered primitives (their AABBs and Morton codes), its depth and the options:
// binning uses the node's own centroid bounds, bin bounds are exact min/max, counts are
// integers, and ties go to the lower axis / lower bin. Batching only changes the order in
// which nodes are visited.
#pragma once

#include <cstdint>

#include "boundtree/bvh.h"
#include "boundtree/math.h"
#include "core/bits.h"
#include "core/morton.h"

namespace boundtree {

// Largest bin count the builder supports: per-thread bin arrays are fixed-size local memory.
constexpr uint32_t kBvhMaxBins = 64;
// Nodes above this many primitives use the LBVH (Morton) split while depth < morton_levels.
constexpr uint32_t kBvhMortonMinCount = 256;
constexpr uint32_t kBvhLeafMarker = 0xffffffffu;

struct BvhParams {
  float ct = 1.f, ci = 1.f;
  uint32_t bins = 32, max_leaf = 8, morton_levels = 0;
};

struct BvhBin {
  Aabb box;
  uint32_t count;
};

// Automatic LBVH depth: the coarse levels are split by Morton prefixes until nodes hold
// about 64K primitives (at most 10 levels: 1024 nodes), which gives the backend enough
// parallel nodes; below that binned SAH decides. Scenes under 128K primitives skip it (measured: deeper LBVH costs SAH quality).
inline uint32_t bvh_auto_morton_levels(uint64_t n) {
  uint32_t levels = 0;
  while (levels < 10 && (n >> (levels + 1)) >= (64u << 10)) ++levels;
  return levels;
}

BT_INLINE Vec3 bvh_centroid(const Aabb& b) { return (b.lo + b.hi) * 0.5f; }

// Bin of centroid coordinate c on an axis with lower bound lo and scale = bins / extent.
// Clamped in float before the conversion: float-to-int of an out-of-range value (inf, when
// bins / extent overflows) is undefined and differs between the CPU and the GPU.
BT_INLINE uint32_t bvh_bin_of(float c, float lo, float scale, uint32_t bins) {
  float f = (c - lo) * scale;
  if (!(f > 0.f)) return 0u;
  if (f >= float(bins - 1)) return bins - 1;
  return uint32_t(f);
}

BT_INLINE float bvh_axis_scale(const Aabb& cbox, int axis, uint32_t bins) {
  float e = cbox.hi[axis] - cbox.lo[axis];
  return e > 0.f ? float(bins) / e : 0.f;
}

// The binning of a centroid box on its three axes; an axis of zero extent has scale 0 (its
// bins stay empty). Callers index lo/scale in loops unrolled on the device (BT_UNROLL), so
// the frame lives in registers.
struct BvhBinFrame {
  float lo[3], scale[3];
  uint32_t bins;
  BT_INLINE bool binned(int axis) const { return scale[axis] != 0.f; }
  BT_INLINE uint32_t bin(const Vec3& c, int axis) const { return bvh_bin_of(c[axis], lo[axis], scale[axis], bins); }
};
BT_INLINE BvhBinFrame bvh_bin_frame(const Aabb& cbox, uint32_t bins) {
  BvhBinFrame f;
  BT_UNROLL
  for (int axis = 0; axis < 3; ++axis) {
    f.lo[axis] = cbox.lo[axis];
    f.scale[axis] = bvh_axis_scale(cbox, axis, bins);
  }
  f.bins = bins;
  return f;
}

// A node's chosen partition (axis << 16 | bin, as the sweep stores it) with the binning of its
// centroid box, so that every pass that counts or moves a node's primitives (small, tiny and
// large nodes) classifies them alike.
struct BvhPartitionPlane {
  int axis;
  uint32_t bin, bins;
  float lo, scale;
  BT_INLINE bool left(const Aabb& a) const { return bvh_bin_of(bvh_centroid(a)[axis], lo, scale, bins) <= bin; }
};
BT_INLINE BvhPartitionPlane bvh_partition_plane(uint32_t code, const Aabb& cbox, uint32_t bins) {
  int axis = int(code >> 16);
  return {axis, code & 0xffffu, bins, cbox.lo[axis], bvh_axis_scale(cbox, axis, bins)};
}

// SAH of a split relative to its node: ct + ci * (aL*nL + aR*nR) / a.
BT_INLINE float bvh_split_cost(const BvhParams& p, float a, float al, uint32_t nl, float ar, uint32_t nr) {
  float s = al * float(nl) + ar * float(nr);
  return p.ct + p.ci * (a > 0.f ? s / a : 0.f);
}

// Best split so far of one node (axis -1: none found).
struct BvhSplit {
  int axis;
  uint32_t bin;   // left side = bins 0..bin
  uint32_t left;  // primitives on the left side
  float cost;
  BT_INLINE static BvhSplit none() { return {-1, 0u, 0u, INFINITY}; }
  BT_INLINE void offer(int ax, uint32_t b, uint32_t nl, float c) {
    if (c < cost || (c == cost && (axis < 0 || ax < axis || (ax == axis && b < bin)))) {
      axis = ax; bin = b; left = nl; cost = c;
    }
  }
};

// Sweeps one axis's bins (already reduced over the node) and offers every split between
// occupied bins; `occupied` has bit k set for every bin k holding a primitive, and only those
// bins are read. Skipping empty bins changes nothing: a split after an empty bin has the same
// sides, boxes and cost as the split after the occupied bin before it, which has the smaller
// bin index that BvhSplit::offer prefers on ties, and growing a box by an empty bin leaves its
// bits unchanged. Small nodes (far fewer primitives than bins) touch only their few bins.
BT_INLINE void bvh_sweep_axis(const BvhParams& p, float node_area, int axis, const BvhBin* bins, uint64_t occupied,
                              BvhSplit& best) {
  uint8_t order[kBvhMaxBins];
  uint32_t m = 0;
  for (uint64_t rest = occupied; rest; rest &= rest - 1) order[m++] = uint8_t(bt_ctz64(rest));
  float right_area[kBvhMaxBins];
  uint32_t right_count[kBvhMaxBins];
  Aabb acc = Aabb::empty();
  uint32_t cnt = 0;
  for (uint32_t t = m; t-- > 1;) {
    acc.grow(bins[order[t]].box);
    cnt += bins[order[t]].count;
    right_area[t] = acc.half_area();
    right_count[t] = cnt;
  }
  acc = Aabb::empty();
  cnt = 0;
  for (uint32_t t = 0; t + 1 < m; ++t) {
    acc.grow(bins[order[t]].box);
    cnt += bins[order[t]].count;
    best.offer(axis, order[t], cnt,
               bvh_split_cost(p, node_area, acc.half_area(), cnt, right_area[t + 1], right_count[t + 1]));
  }
}

// The occupancy mask of bvh_sweep_axis for a dense array of `nb` bins.
BT_INLINE uint64_t bvh_occupied_bins(const BvhBin* bins, uint32_t nb) {
  uint64_t occupied = 0;
  for (uint32_t k = 0; k < nb; ++k)
    if (bins[k].count) occupied |= 1ull << k;
  return occupied;
}

// Leaf rule shared with the reference builder: one primitive is a leaf; up to max_leaf a
// node stays a leaf unless a split is strictly cheaper than intersecting everything.
BT_INLINE bool bvh_make_leaf(const BvhParams& p, uint32_t count, bool has_split, float split_cost) {
  if (count <= 1) return true;
  if (count > p.max_leaf) return false;
  if (!has_split) return true;
  return !(split_cost < p.ci * float(count));
}

// LBVH split of a Morton-sorted range [b, e): the first index whose code has the highest
// bit in which the range's first and last code differ; returns 0 when all codes are equal.
BT_INLINE uint32_t bvh_morton_split(const uint64_t* codes, uint32_t b, uint32_t e) {
  uint64_t first = codes[b], last = codes[e - 1];
  if (first == last) return 0;
  int bit = 63 - morton_clz64(first ^ last);
  uint64_t mask = 1ull << bit;
  // codes in [b, e) share the bits above `bit`; find the first with `bit` set.
  uint32_t lo = b, hi = e - 1;  // codes[hi] has the bit, codes[lo] does not
  while (hi - lo > 1) {
    uint32_t mid = lo + (hi - lo) / 2;
    if (codes[mid] & mask) hi = mid; else lo = mid;
  }
  return hi;
}

// Where a level's nodes put their primitives once decided: their own arrays (in place) or
// the other pair of arrays of a ping-pong (bvh_build_levels), at the same positions.
struct BvhPrimsOut {
  Aabb* aabb;
  uint32_t* ids;
};

// A node that moves no primitive (a leaf, or a middle split), [b, e) of P, where `to` is the
// other pair: an unsplit node's primitives are copied there, a leaf's ids only. Both pairs
// then hold every leaf's ids (later levels never write a leaf's range), so the caller's ids
// are complete whichever pair the last level wrote; a leaf's boxes are read no more. By the
// lanes of a warp: lane `lane` of `step` takes b + lane, b + lane + step, ...
template <class Prims>
BT_INLINE void bvh_copy_unsplit(const Prims& P, const BvhPrimsOut& to, uint32_t b, uint32_t e, bool leaf,
                                uint32_t lane = 0, uint32_t step = 1) {
  if (to.ids == P.ids) return;
  for (uint32_t i = b + lane; i < e; i += step) {
    if (!leaf) to.aabb[i] = P.aabb[i];
    to.ids[i] = P.ids[i];
  }
}

// A node of `c` primitives at [b, b+c) decided by one thread, `best` its best split: true when
// it does not split by SAH (a leaf by the leaf rule, or the middle where all centroids are
// equal), its primitives then copied where `to` asks (bvh_copy_unsplit) and *split_pos set
// (kBvhLeafMarker, or b + c / 2); false when `best` is to be partitioned.
template <class Prims>
BT_INLINE bool bvh_decide_unsplit(const BvhParams& p, const Prims& P, const BvhPrimsOut& to, uint32_t b, uint32_t c,
                                  const BvhSplit& best, uint32_t* split_pos) {
  const bool leaf = bvh_make_leaf(p, c, best.axis >= 0, best.cost);
  if (!leaf && best.axis >= 0) return false;
  bvh_copy_unsplit(P, to, b, b + c, leaf);
  *split_pos = leaf ? kBvhLeafMarker : b + c / 2;
  return true;
}

BT_INLINE bool bvh_use_morton(const BvhParams& p, uint32_t depth, uint32_t count) {
  return depth < p.morton_levels && count > kBvhMortonMinCount;
}

}  // namespace boundtree
