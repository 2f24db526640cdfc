// A tiny BVH node (at most kBvhTiny primitives, or kBvhThreadNode), decided by one thread with
// its boxes in registers: the same box, split and stable partition as bvh_small_node
// (bvh_levels.h), which is what the tests in test_warp_lanes.cpp check bit for bit.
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
// Nodes of kBvhTiny + 1 to kBvhThreadNode primitives are decided by one thread too
// (bvh_tiny_node<kBvhThreadNode>), each alone: their children join the next level. The
// warp-per-node pass spends most of a node's instructions on its bins' scans by shuffles,
// whatever its count, and these nodes are nearly half of those above kBvhTiny (terrain: 0.067
// inner nodes per primitive of 0.151).
constexpr uint32_t kBvhThreadNode = 16;

// Writes the node's box and split position (kBvhLeafMarker for a leaf) and partitions
// [b, b+c) into the same range of `to` (P's own arrays: in place), left side first, each side
// in its original order; where `to` is another pair of arrays a leaf's ids and an unsplit
// node's primitives are copied there. 1 <= c <= N (the registers' capacity: kBvhTiny or
// kBvhThreadNode).
template <uint32_t N = kBvhTiny, class Prims>
BT_INLINE void bvh_tiny_node(const BvhParams& p, const Prims& P, const BvhPrimsOut& to, uint32_t b, uint32_t c,
                             BvhNode* out, uint32_t* split_pos) {
  Aabb a[N];
  Aabb box = Aabb::empty(), cbox = Aabb::empty();
  BT_UNROLL
  for (uint32_t i = 0; i < N; ++i) {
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
      uint32_t k[N];
      BT_UNROLL
      for (uint32_t i = 0; i < N; ++i) k[i] = i < c ? frame.bin(bvh_centroid(a[i]), axis) : 0u;
      BT_UNROLL
      for (uint32_t i = 0; i < N; ++i) {
        if (i >= c) continue;
        bool first_of_bin = true;  // each occupied bin is tried once
        BT_UNROLL
        for (uint32_t j = 0; j < i; ++j) first_of_bin = first_of_bin && k[j] != k[i];
        if (!first_of_bin) continue;
        Aabb left = Aabb::empty(), right = Aabb::empty();
        uint32_t nl = 0;
        BT_UNROLL
        for (uint32_t j = 0; j < N; ++j) {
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
  uint32_t id[N];
  BT_UNROLL
  for (uint32_t i = 0; i < N; ++i) id[i] = i < c ? P.ids[b + i] : 0u;
  // The partition plane of bvh_small_node.
  const BvhPartitionPlane plane = bvh_partition_plane((uint32_t(best.axis) << 16) | best.bin, cbox, p.bins);
  uint32_t li = b, ri = b + best.left;
  BT_UNROLL
  for (uint32_t i = 0; i < N; ++i) {
    if (i >= c) continue;
    const uint32_t d = plane.left(a[i]) ? li++ : ri++;
    to.aabb[d] = a[i];
    to.ids[d] = id[i];
  }
  *split_pos = b + best.left;
}

// The whole subtree of a tiny node by one thread: bvh_tiny_node on the node, then on its
// descendants in pre-order, in place in `to`. Its shape comes back as a code, from which
// bvh_tiny_emit writes the descendants' records once the level has placed them: each node in
// pre-order is one bit 0 (a leaf) or bit 1 and 3 bits of its left child's primitive count (an
// inner node); at most 7 inner nodes and 8 leaves, 36 bits. Bits 56..59 hold the descendant
// count (two per inner node), bits 60..63 the height (0: the node is a leaf). Why: a tiny
// node's descendants would otherwise take every later level (a thread each, a pass per level
// for nodes that fit in registers); here they cost one thread once. Same decisions as the
// level by level build, so the same tree. Where `to` is the other pair of arrays, the final
// ids are copied back too, so that both pairs hold the leaves' ids (bvh_copy_unsplit's rule).
constexpr uint32_t kBvhTinyCountShift = 56, kBvhTinyHeightShift = 60;

template <class Prims>
BT_INLINE uint64_t bvh_tiny_subtree(const BvhParams& p, const Prims& P, const BvhPrimsOut& to, uint32_t b, uint32_t c,
                                    BvhNode* out, uint32_t* split_pos) {
  bvh_tiny_node(p, P, to, b, c, out, split_pos);
  struct Range {
    uint32_t b, c, depth;
  };
  Range stack[kBvhTiny];
  uint32_t top = 0, bits = 0, inner = 0, height = 0;
  uint64_t code = 0;
  Range cur{b, c, 0};
  uint32_t sp = *split_pos;
  for (;;) {
    if (sp == kBvhLeafMarker) {
      bits += 1;
    } else {
      const uint32_t left = sp - cur.b;  // 1..7
      code |= uint64_t(1u | (left << 1)) << bits;
      bits += 4;
      ++inner;
      if (cur.depth + 1 > height) height = cur.depth + 1;
      stack[top++] = {sp, cur.b + cur.c - sp, cur.depth + 1};  // the right child, after the left's subtree
      stack[top++] = {cur.b, left, cur.depth + 1};
    }
    if (top == 0) break;
    cur = stack[--top];
    BvhNode child;
    bvh_tiny_node(p, to, to, cur.b, cur.c, &child, &sp);
  }
  if (inner && to.ids != P.ids)
    for (uint32_t i = b; i < b + c; ++i) P.ids[i] = to.ids[i];
  return code | uint64_t(2 * inner) << kBvhTinyCountShift | uint64_t(height) << kBvhTinyHeightShift;
}

// The code kept in a tiny node's record between the level's passes (first: low word, count:
// high word) until bvh_tiny_emit writes the record itself.
BT_INLINE void bvh_tiny_keep_code(BvhNode& n, uint64_t code) {
  n.first = uint32_t(code);
  n.count = uint32_t(code >> 32);
}
BT_INLINE uint64_t bvh_tiny_kept_code(const BvhNode& n) { return uint64_t(n.first) | uint64_t(n.count) << 32; }

BT_INLINE uint32_t bvh_tiny_descendants(uint64_t code) { return uint32_t(code >> kBvhTinyCountShift) & 15u; }
BT_INLINE uint32_t bvh_tiny_height(uint64_t code) { return uint32_t(code >> kBvhTinyHeightShift); }

// The records of a tiny node (`root`, its box already written) and of its descendants, from
// bvh_tiny_subtree's code: the descendants at block[0..), whose first id is block_id, children
// in pairs in the order the pre-order walk reaches their parents (a parent before its
// children); leaves' `first` is their first primitive, as in the level's records. A node's box
// is the union of its primitives' boxes (`aabb`, in their final order): the min/max
// bvh_tiny_node took, bit for bit.
BT_INLINE void bvh_tiny_emit(uint64_t code, const Aabb* aabb, uint32_t b, uint32_t c, BvhNode* root, BvhNode* block,
                             uint32_t block_id) {
  struct Item {
    uint32_t b, c;
    BvhNode* node;
  };
  Item stack[kBvhTiny];
  uint32_t top = 0, bits = 0, next = 0;
  Item cur{b, c, root};
  for (;;) {
    if (cur.node != root) {
      Aabb box = Aabb::empty();
      for (uint32_t i = cur.b; i < cur.b + cur.c; ++i) box.grow(aabb[i]);
      cur.node->box = box;
    }
    if ((code >> bits) & 1u) {
      const uint32_t left = uint32_t(code >> (bits + 1)) & 7u;
      bits += 4;
      cur.node->first = block_id + next;
      cur.node->count = 0;
      stack[top++] = {cur.b + left, cur.c - left, block + next + 1};
      stack[top++] = {cur.b, left, block + next};
      next += 2;
    } else {
      bits += 1;
      cur.node->first = cur.b;
      cur.node->count = cur.c;
    }
    if (top == 0) break;
    cur = stack[--top];
  }
}

}  // namespace boundtree
