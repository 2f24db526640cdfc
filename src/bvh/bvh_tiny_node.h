// A tiny BVH node (at most kBvhTiny primitives), decided by one thread with its boxes in
// registers: the same box, split and stable partition as bvh_small_node (bvh_levels.h), which
// is what the test in test_warp_lanes.cpp checks bit for bit.
//
// Why it exists: most nodes of a BVH are tiny (a tree of n primitives has about n nodes of at
// most 8), and there the warp-per-node pass spends its time in shuffles, not on primitives;
// one thread per node, 32 nodes a warp, keeps the lanes busy. Instead of bins it tries the
// split after each primitive's bin directly (c^2 box grows per axis, unrolled): for binned SAH
// these are exactly the splits between occupied bins that bvh_sweep_axis offers, with the same
// sides, so the same boxes (exact min/max), costs and (cost, axis, bin) choice, whose order of
// offers does not matter (BvhSplit::offer breaks ties by axis and bin).
#pragma once

#include "bvh/bvh_common.h"

namespace boundtree {

constexpr uint32_t kBvhTiny = 8;

// Writes the node's box and split position (kBvhLeafMarker for a leaf) and partitions
// [b, b+c) into the same range of `to` (P's own arrays: in place), left side first, each side
// in its original order; where `to` is another pair of arrays a leaf's ids and an unsplit
// node's primitives are copied there. 1 <= c <= kBvhTiny.
template <class Prims>
BT_INLINE void bvh_tiny_node(const BvhParams& p, const Prims& P, const BvhPrimsOut& to, uint32_t b, uint32_t c,
                             BvhNode* out, uint32_t* split_pos) {
  Aabb a[kBvhTiny];
  Aabb box = Aabb::empty(), cbox = Aabb::empty();
  BT_UNROLL
  for (uint32_t i = 0; i < kBvhTiny; ++i) {
    a[i] = i < c ? P.aabb[b + i] : Aabb::empty();
    if (i < c) {
      box.grow(a[i]);
      cbox.grow(bvh_centroid(a[i]));
    }
  }
  out->box = box;
  BvhSplit best = BvhSplit::none();
  const float area = box.half_area();
  const BvhBinFrame frame = bvh_bin_frame(cbox, p.bins);
  if (c > 1) {
    BT_UNROLL
    for (int axis = 0; axis < 3; ++axis) {
      if (!frame.binned(axis)) continue;
      uint32_t k[kBvhTiny];
      BT_UNROLL
      for (uint32_t i = 0; i < kBvhTiny; ++i) k[i] = i < c ? frame.bin(bvh_centroid(a[i]), axis) : 0u;
      BT_UNROLL
      for (uint32_t i = 0; i < kBvhTiny; ++i) {
        if (i >= c) continue;
        bool first_of_bin = true;  // each occupied bin is tried once
        BT_UNROLL
        for (uint32_t j = 0; j < i; ++j) first_of_bin = first_of_bin && k[j] != k[i];
        if (!first_of_bin) continue;
        Aabb left = Aabb::empty(), right = Aabb::empty();
        uint32_t nl = 0;
        BT_UNROLL
        for (uint32_t j = 0; j < kBvhTiny; ++j) {
          if (j >= c) continue;
          if (k[j] <= k[i]) {
            left.grow(a[j]);
            ++nl;
          } else {
            right.grow(a[j]);
          }
        }
        if (nl == c) continue;  // the highest occupied bin: nothing on its right
        best.offer(axis, k[i], nl, bvh_split_cost(p, area, left.half_area(), nl, right.half_area(), c - nl));
      }
    }
  }
  if (bvh_decide_unsplit(p, P, to, b, c, best, split_pos)) return;
  uint32_t id[kBvhTiny];
  BT_UNROLL
  for (uint32_t i = 0; i < kBvhTiny; ++i) id[i] = i < c ? P.ids[b + i] : 0u;
  // The partition plane of bvh_small_node.
  const BvhPartitionPlane plane = bvh_partition_plane((uint32_t(best.axis) << 16) | best.bin, cbox, p.bins);
  uint32_t li = b, ri = b + best.left;
  BT_UNROLL
  for (uint32_t i = 0; i < kBvhTiny; ++i) {
    if (i >= c) continue;
    const uint32_t d = plane.left(a[i]) ? li++ : ri++;
    to.aabb[d] = a[i];
    to.ids[d] = id[i];
  }
  *split_pos = b + best.left;
}

}  // namespace boundtree
