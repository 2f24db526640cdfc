// One BFS level of the hybrid BVH builder (LBVH bootstrap + binned SAH), as flat passes.
//
// A level is a contiguous run of node ids whose primitive ranges [begin, begin+count) are
// disjoint and increasing. Every node is decided by the rules of bvh_common.h from its own
// primitives only. Nodes of at most kBvhThreadNode primitives are handled whole by one thread
// in registers (bvh_tiny_node.h; those of at most kBvhTiny with their whole subtrees), nodes of
// at most kBvhChunk by one warp on the GPU, one thread otherwise (bounds, bins, sweep, stable
// partition). Larger nodes are cut into chunks of kBvhChunk
// primitives: per-chunk bounds and bins, the bins gathered per (node, axis, bin) exactly (by
// atomics into the node's bins on the GPU, by a reduction over the chunks on the CPU), one sweep
// per node, then a stable partition by an exclusive scan of per-chunk left counts. The chunk
// size only changes how work is spread, never the tree.
#pragma once

#include <cfloat>
#include <utility>

#include <thrust/functional.h>
#include <thrust/scan.h>

#include "bvh/bvh_common.h"
#include "bvh/bvh_tiny_node.h"
#include "exec/exec.h"

namespace boundtree {
namespace BT_BACKEND {

constexpr uint32_t kBvhChunk = 256;
// Small nodes (at most kBvhChunk primitives) never take an LBVH split (bvh_use_morton), so
// their kernels have no Morton branch.
static_assert(kBvhChunk <= kBvhMortonMinCount, "small BVH nodes would need the Morton split");
constexpr uint32_t kBvhPending = 0xfffffffeu;  // split position not decided yet (large SAH node)
constexpr uint32_t kBvhNoPartition = 0xffffffffu;

struct BvhPrims {
  Aabb* aabb = nullptr;
  uint32_t* ids = nullptr;
  const uint64_t* morton = nullptr;  // null once below the LBVH levels (or not available)
  Aabb* tmp_aabb = nullptr;
  uint32_t* tmp_ids = nullptr;
};

struct BvhLevel {
  Buffer<uint32_t> begin, count;
  uint64_t size = 0;
  uint32_t depth = 0;
  uint64_t first_id = 0;
};

// The first level of a build: one node holding all n primitives.
inline BvhLevel bvh_root_level(Context& c, uint64_t n) {
  BvhLevel lv;
  lv.begin = Buffer<uint32_t>(c, 1, "bvh level: node begins");
  lv.count = Buffer<uint32_t>(c, 1, "bvh level: node counts");
  write_value(c, lv.begin.data(), 0u);
  write_value(c, lv.count.data(), uint32_t(n));
  lv.size = 1;
  return lv;
}

// A large node's box and centroid box, as the chunk bounds pass stores them (cb[2k], cb[2k+1]).
struct BvhBoxPair {
  Aabb box, cbox;
};
struct BvhBoxPairMerge {
  BT_INLINE BvhBoxPair operator()(const BvhBoxPair& a, const BvhBoxPair& b) const {
    BvhBoxPair r = a;
    r.box.grow(b.box);
    r.cbox.grow(b.cbox);
    return r;
  }
};
static_assert(sizeof(BvhBoxPair) == 2 * sizeof(Aabb), "a chunk's two boxes are one BvhBoxPair");

// Bytes per chunk of large nodes (for memory estimates): its boxes, owner, left count and
// offset, bins (the CPU's per-chunk bins; the GPU's per-node bins take half at most), and half
// a large node's reduced bounds (a large node has two chunks or more).
inline uint64_t bvh_chunk_bytes(uint32_t bins) {
  return 2 * sizeof(Aabb) + 3 * 4 + 3ull * bins * sizeof(BvhBin) + (sizeof(BvhBoxPair) + 4 + 1) / 2;
}

// The primitives [begin, end) of chunk k of a large node whose first chunk is first_chunk.
struct BvhChunkRange {
  uint32_t begin, end;
};
BT_INLINE BvhChunkRange bvh_chunk_range(uint32_t node_begin, uint32_t node_count, uint32_t first_chunk, uint64_t k) {
  uint32_t cs = node_begin + uint32_t(k - first_chunk) * kBvhChunk, e = node_begin + node_count;
  return {cs, cs + kBvhChunk < e ? cs + kBvhChunk : e};
}

// The bins of primitives [b, e) on all three axes of centroid box cbox, into out[axis * nb + j]
// (empty bins on an axis of zero extent). One thread, one pass over the primitives: each box
// is read once for the three axes.
BT_INLINE void bvh_chunk_bins(const Aabb* aabb, uint32_t b, uint32_t e, const Aabb& cbox, uint32_t nb, BvhBin* out) {
  const BvhBinFrame frame = bvh_bin_frame(cbox, nb);
  for (uint32_t j = 0; j < 3 * nb; ++j) {
    out[j].box = Aabb::empty();
    out[j].count = 0;
  }
  for (uint32_t i = b; i < e; ++i) {
    const Aabb a = aabb[i];
    const Vec3 c = bvh_centroid(a);
    for (int axis = 0; axis < 3; ++axis) {
      if (!frame.binned(axis)) continue;
      BvhBin& bin = out[axis * nb + frame.bin(c, axis)];
      bin.box.grow(a);
      bin.count++;
    }
  }
}

// Bins as 32-bit words (exec/warp_shared.h's order-preserving floats), so that warps can merge
// into them with exact atomics: word w of slot s at words[w * stride + s] (lo.xyz, hi.xyz, then
// the count), so that lanes merging into neighbouring slots hit different banks. Slot
// axis * nb + j is bin j of that axis.
BT_INLINE void bvh_bin_words_clear(uint32_t* words, uint32_t stride, uint32_t s) {
  const uint32_t empty_lo = ordered_bits(FLT_MAX), empty_hi = ordered_bits(-FLT_MAX);
  words[0 * stride + s] = words[1 * stride + s] = words[2 * stride + s] = empty_lo;
  words[3 * stride + s] = words[4 * stride + s] = words[5 * stride + s] = empty_hi;
  words[6 * stride + s] = 0;
}
BT_INLINE BvhBin bvh_bin_from_words(const uint32_t* words, uint32_t stride, uint32_t s) {
  BvhBin r;
  r.box.lo = {ordered_float(words[0 * stride + s]), ordered_float(words[1 * stride + s]),
              ordered_float(words[2 * stride + s])};
  r.box.hi = {ordered_float(words[3 * stride + s]), ordered_float(words[4 * stride + s]),
              ordered_float(words[5 * stride + s])};
  r.count = words[6 * stride + s];
  return r;
}
// Merges `count` primitives whose boxes' union is `box` into slot s.
BT_INLINE void bvh_bin_words_merge(uint32_t* words, uint32_t stride, uint32_t s, const Aabb& box, uint32_t count) {
  atomic_word_min(words + 0 * stride + s, ordered_bits(box.lo.x));
  atomic_word_min(words + 1 * stride + s, ordered_bits(box.lo.y));
  atomic_word_min(words + 2 * stride + s, ordered_bits(box.lo.z));
  atomic_word_max(words + 3 * stride + s, ordered_bits(box.hi.x));
  atomic_word_max(words + 4 * stride + s, ordered_bits(box.hi.y));
  atomic_word_max(words + 5 * stride + s, ordered_bits(box.hi.z));
  atomic_word_add(words + 6 * stride + s, count);
}
// The 7 * 3 * nb words of one node's bins (stride 3 * nb).
BT_INLINE uint64_t bvh_node_bin_words(uint32_t nb) { return 7ull * 3 * nb; }

// A node's bins as words (stride: its slot count), slot s read as a BvhBin.
struct BvhBinWords {
  const uint32_t* words;
  uint32_t stride;
  BT_INLINE BvhBin operator()(uint32_t s) const { return bvh_bin_from_words(words, stride, s); }
};

#if BT_WARP_CODE
// A warp's bins in its shared memory, as words of stride kBvhSharedBinSlots.
constexpr uint32_t kBvhSharedBinSlots = 3 * kBvhMaxBins;
static_assert(7 * kBvhSharedBinSlots <= kWarpSharedWords, "a warp's bins fit its shared memory");

// The bins of primitives [b, e) on the three axes of `frame` (bvh_chunk_bins' bins) in the
// warp's shared memory, by the lanes together: each lane takes a contiguous run of the
// primitives and merges each axis's runs of one bin before one atomic merge (primitives in
// build order are spatially coherent: most neighbours share their bins). Exact min/max and
// integer counts, in any order of arrival: the one-thread bins, for boxes without NaN or -0
// (validate_mesh and TriangleArrays see to both). Empty bins (and every bin of an axis of
// zero extent) stay Aabb::empty() with count 0.
BT_INLINE void bvh_bins_shared_lanes(const Aabb* aabb, uint32_t b, uint32_t e, const BvhBinFrame& frame,
                                     uint32_t* sh, uint32_t lane) {
  constexpr uint32_t K = kBvhSharedBinSlots;
  const uint32_t nb = frame.bins;
  for (uint32_t s = lane; s < 3 * nb; s += 32) bvh_bin_words_clear(sh, K, s);
  __syncwarp();
  const uint32_t per = (e - b + 31) / 32;
  const uint32_t rb = b + lane * per < e ? b + lane * per : e, re = rb + per < e ? rb + per : e;
  uint32_t run_bin[3] = {0, 0, 0}, run_count[3] = {0, 0, 0};
  Aabb run_box[3];
  for (uint32_t i = rb; i < re; ++i) {
    const Aabb a = aabb[i];
    const Vec3 cen = bvh_centroid(a);
    BT_UNROLL
    for (int axis = 0; axis < 3; ++axis) {
      if (!frame.binned(axis)) continue;
      const uint32_t k = frame.bin(cen, axis);
      if (run_count[axis] && k != run_bin[axis]) {
        bvh_bin_words_merge(sh, K, uint32_t(axis) * nb + run_bin[axis], run_box[axis], run_count[axis]);
        run_count[axis] = 0;
      }
      if (run_count[axis] == 0) {
        run_bin[axis] = k;
        run_box[axis] = a;
      } else {
        run_box[axis].grow(a);
      }
      ++run_count[axis];
    }
  }
  BT_UNROLL
  for (int axis = 0; axis < 3; ++axis)
    if (run_count[axis]) bvh_bin_words_merge(sh, K, uint32_t(axis) * nb + run_bin[axis], run_box[axis], run_count[axis]);
  __syncwarp();
}
#endif

// The bins of a large node's chunk [b, e) merged into the node's bins (`node_words`,
// bvh_node_bin_words(nb) words of stride 3 * nb), by the warp's lanes: the chunk's bins are
// gathered in shared memory (bvh_bins_shared_lanes), then each occupied one merged with exact
// atomics. The node's bins are then those of all its chunks in any order of arrival, which the
// one-thread build gets by reducing per-chunk bins (bvh/bin_reduce); the words are cleared
// before. One thread (lane 0) where there is no warp code.
BT_INLINE void bvh_chunk_bins_merge_lanes(const Aabb* aabb, uint32_t b, uint32_t e, const BvhBinFrame& frame,
                                          uint32_t* node_words, uint32_t lane) {
  const uint32_t slots = 3 * frame.bins;
#if BT_WARP_CODE
  uint32_t* sh = warp_shared_words();
  bvh_bins_shared_lanes(aabb, b, e, frame, sh, lane);
  for (uint32_t s = lane; s < slots; s += 32) {
    const BvhBin bin = bvh_bin_from_words(sh, kBvhSharedBinSlots, s);
    if (bin.count) bvh_bin_words_merge(node_words, slots, s, bin.box, bin.count);
  }
  __syncwarp();  // every lane has read before the warp's next item reuses the bins
#else
  if (lane != 0) return;
  for (uint32_t i = b; i < e; ++i) {
    const Vec3 cen = bvh_centroid(aabb[i]);
    for (int axis = 0; axis < 3; ++axis)
      if (frame.binned(axis)) bvh_bin_words_merge(node_words, slots, uint32_t(axis) * frame.bins + frame.bin(cen, axis), aabb[i], 1);
  }
#endif
}

// A box through a warp shuffle, one coordinate at a time (the warp helpers below).
template <class Shuffle>
BT_INLINE Aabb bvh_shuffle_box(const Aabb& b, Shuffle shuffle) {
  Aabb r;
  r.lo.x = shuffle(b.lo.x); r.lo.y = shuffle(b.lo.y); r.lo.z = shuffle(b.lo.z);
  r.hi.x = shuffle(b.hi.x); r.hi.y = shuffle(b.hi.y); r.hi.z = shuffle(b.hi.z);
  return r;
}

#if BT_WARP_CODE
// Bounds and centroid bounds of primitives [b, e) by the warp's lanes, in every lane.
BT_INLINE void bvh_bounds_lanes(const Aabb* aabb, uint32_t b, uint32_t e, Aabb& box, Aabb& cbox, uint32_t lane) {
  box = Aabb::empty();
  cbox = Aabb::empty();
  for (uint32_t i = b + lane; i < e; i += 32) {
    box.grow(aabb[i]);
    cbox.grow(bvh_centroid(aabb[i]));
  }
  for (int m = 16; m > 0; m >>= 1) {
    auto across = [m](float v) { return __shfl_xor_sync(0xffffffffu, v, m); };
    box.grow(bvh_shuffle_box(box, across));
    cbox.grow(bvh_shuffle_box(cbox, across));
  }
}

// How many primitives of [b, e) go left, in every lane.
template <class Left>
BT_INLINE uint32_t bvh_count_left_lanes(const Aabb* aabb, uint32_t b, uint32_t e, Left left, uint32_t lane) {
  uint32_t n = 0;
  for (uint32_t i = b + lane; i < e; i += 32) n += left(aabb[i]) ? 1u : 0u;
  for (int m = 16; m > 0; m >>= 1) n += __shfl_xor_sync(0xffffffffu, n, m);
  return n;
}

// Stable partition of [b, e) into the tmp arrays, the left ones from li on, the right ones
// from ri on, 32 primitives a round (ballot ranks within the round): the one-thread order.
template <class Left>
BT_INLINE void bvh_partition_lanes(const BvhPrims& P, uint32_t b, uint32_t e, uint32_t li, uint32_t ri, Left left_of,
                                   uint32_t lane) {
  const uint32_t below = (1u << lane) - 1u;
  for (uint32_t r = b; r < e; r += 32) {
    const uint32_t i = r + lane;
    const bool valid = i < e;
    Aabb a;
    uint32_t id = 0;
    bool left = false;
    if (valid) {
      a = P.aabb[i];
      id = P.ids[i];
      left = left_of(a);
    }
    const uint32_t lmask = __ballot_sync(0xffffffffu, valid && left);
    const uint32_t rmask = __ballot_sync(0xffffffffu, valid && !left);
    if (valid) {
      const uint32_t d = left ? li + __popc(lmask & below) : ri + __popc(rmask & below);
      P.tmp_aabb[d] = a;
      P.tmp_ids[d] = id;
    }
    li += __popc(lmask);
    ri += __popc(rmask);
  }
}

// Stable partition of a small node's [b, b+c) into the same range of `to` (in place, or the
// ping-pong's other arrays) (c <= kBvhChunk): every lane holds its primitives (b + lane + 32k)
// in registers, the warp's ballots give the left count and the ranks, and once every lane has
// read (__syncwarp) each writes its primitives to their final places. One read and one write
// of the range instead of a count pass, the partition into the tmp arrays and the copy back;
// the same order as the one-thread partition. Returns the left count, in every lane. (sm_90:
// the small-node kernel keeps 102 registers and no stack frame.)
constexpr uint32_t kBvhStagedRounds = kBvhChunk / 32;
static_assert(kBvhStagedRounds * 32 == kBvhChunk, "a small node's primitives fill whole rounds of the warp");
template <class Left>
BT_INLINE uint32_t bvh_partition_staged_lanes(const BvhPrims& P, const BvhPrimsOut& to, uint32_t b, uint32_t c,
                                               Left left_of, uint32_t lane) {
  const uint32_t below = (1u << lane) - 1u;
  Aabb a[kBvhStagedRounds];
  uint32_t id[kBvhStagedRounds], lmask[kBvhStagedRounds];
  uint32_t nl = 0;
  BT_UNROLL
  for (uint32_t k = 0; k < kBvhStagedRounds; ++k) {
    const bool valid = 32 * k + lane < c;
    bool left = false;
    if (valid) {
      a[k] = P.aabb[b + 32 * k + lane];
      id[k] = P.ids[b + 32 * k + lane];
      left = left_of(a[k]);
    }
    lmask[k] = __ballot_sync(0xffffffffu, valid && left);
    nl += __popc(lmask[k]);
  }
  __syncwarp();  // the whole range is read before any lane writes into it
  uint32_t lefts = 0;  // left primitives of the earlier rounds
  BT_UNROLL
  for (uint32_t k = 0; k < kBvhStagedRounds; ++k) {
    const uint32_t i = 32 * k + lane;  // position in the node
    if (i < c) {
      // Of the i primitives before this one, lefts_before go left, the rest right.
      const uint32_t lefts_before = lefts + __popc(lmask[k] & below);
      const uint32_t d = (lmask[k] >> lane) & 1u ? b + lefts_before : b + nl + (i - lefts_before);
      to.aabb[d] = a[k];
      to.ids[d] = id[k];
    }
    lefts += __popc(lmask[k]);
  }
  return nl;
}

// [b, e) back from the tmp arrays, strided over the lanes.
BT_INLINE void bvh_copy_back_lanes(const BvhPrims& P, uint32_t b, uint32_t e, uint32_t lane) {
  for (uint32_t i = b + lane; i < e; i += 32) {
    P.aabb[i] = P.tmp_aabb[i];
    P.ids[i] = P.tmp_ids[i];
  }
}
#endif

// A run of primitives [b, e) (a small node, or a large node's chunk in the per-chunk passes):
// by the warp's lanes when `lanes` (on the GPU), else by one thread (lane 0); the same result
// either way. (The branch lives here, not in the kernels' lambdas: nvcc needs a lambda's
// captures equal in its host and device passes.)
BT_INLINE void bvh_range_bounds(const Aabb* aabb, uint32_t b, uint32_t e, Aabb& box, Aabb& cbox, bool lanes,
                                uint32_t lane) {
#if BT_WARP_CODE
  if (lanes) { bvh_bounds_lanes(aabb, b, e, box, cbox, lane); return; }
#endif
  (void)lanes;
  (void)lane;
  box = Aabb::empty();
  cbox = Aabb::empty();
  for (uint32_t i = b; i < e; ++i) {
    box.grow(aabb[i]);
    cbox.grow(bvh_centroid(aabb[i]));
  }
}
BT_INLINE uint32_t bvh_range_count_left(const Aabb* aabb, uint32_t b, uint32_t e, const BvhPartitionPlane& plane,
                                        bool lanes, uint32_t lane) {
#if BT_WARP_CODE
  if (lanes) return bvh_count_left_lanes(aabb, b, e, [&plane](const Aabb& a) { return plane.left(a); }, lane);
#endif
  (void)lanes;
  (void)lane;
  uint32_t n = 0;
  for (uint32_t i = b; i < e; ++i) n += plane.left(aabb[i]) ? 1u : 0u;
  return n;
}
// Stable partition of the run into the tmp arrays: left ones from li on, right ones from ri on.
BT_INLINE void bvh_range_partition(const BvhPrims& P, uint32_t b, uint32_t e, uint32_t li, uint32_t ri,
                                   const BvhPartitionPlane& plane, bool lanes, uint32_t lane) {
#if BT_WARP_CODE
  if (lanes) { bvh_partition_lanes(P, b, e, li, ri, [&plane](const Aabb& a) { return plane.left(a); }, lane); return; }
#endif
  (void)lanes;
  (void)lane;
  for (uint32_t i = b; i < e; ++i) {
    const uint32_t d = plane.left(P.aabb[i]) ? li++ : ri++;
    P.tmp_aabb[d] = P.aabb[i];
    P.tmp_ids[d] = P.ids[i];
  }
}
BT_INLINE void bvh_range_copy_back(const BvhPrims& P, uint32_t b, uint32_t e, bool lanes, uint32_t lane) {
#if BT_WARP_CODE
  if (lanes) { bvh_copy_back_lanes(P, b, e, lane); return; }
#endif
  (void)lanes;
  (void)lane;
  for (uint32_t i = b; i < e; ++i) {
    P.aabb[i] = P.tmp_aabb[i];
    P.ids[i] = P.tmp_ids[i];
  }
}

// Whole small node in one thread. Writes the node's box and its split position
// (kBvhLeafMarker for a leaf); partitions [b, b+c) stably into `to`: straight there where `to`
// is another pair of arrays (a ping-pong level), through P's tmp arrays where it is P's own.
BT_INLINE void bvh_small_node(const BvhParams& p, const BvhPrims& P, const BvhPrimsOut& to, uint32_t b, uint32_t c,
                              BvhNode* out, uint32_t* split_pos) {
  Aabb box, cbox;
  bvh_range_bounds(P.aabb, b, b + c, box, cbox, false, 0);
  out->box = box;
  BvhSplit best = BvhSplit::none();
  float area = box.half_area();
  if (c > 1) {
    // One pass over the primitives for the three axes; only bins a primitive falls in are
    // touched (bins <= 64: a bit each).
    BvhBin bins[3][kBvhMaxBins];
    uint64_t occupied[3] = {0, 0, 0};
    const BvhBinFrame frame = bvh_bin_frame(cbox, p.bins);
    for (uint32_t i = b; i < b + c; ++i) {
      const Aabb a = P.aabb[i];
      const Vec3 cen = bvh_centroid(a);
      for (int axis = 0; axis < 3; ++axis) {
        if (!frame.binned(axis)) continue;
        const uint32_t k = frame.bin(cen, axis);
        BvhBin& bin = bins[axis][k];
        if (!((occupied[axis] >> k) & 1u)) {
          occupied[axis] |= 1ull << k;
          bin.box = Aabb::empty();
          bin.count = 0;
        }
        bin.box.grow(a);
        bin.count++;
      }
    }
    for (int axis = 0; axis < 3; ++axis)
      if (frame.binned(axis)) bvh_sweep_axis(p, area, axis, bins[axis], occupied[axis], best);
  }
  if (bvh_decide_unsplit(p, P, to, b, c, best, split_pos)) return;
  const BvhPartitionPlane plane = bvh_partition_plane((uint32_t(best.axis) << 16) | best.bin, cbox, p.bins);
  const bool in_place = to.ids == P.ids;
  BvhPrims Q = P;  // the partition's target as its tmp arrays
  if (!in_place) {
    Q.tmp_aabb = to.aabb;
    Q.tmp_ids = to.ids;
  }
  bvh_range_partition(Q, b, b + c, b, b + best.left, plane, false, 0);
  if (in_place) bvh_range_copy_back(P, b, b + c, false, 0);
  *split_pos = b + best.left;
}

// Inclusive scans of a bin (box, count) over the lanes: `left` gets lanes 0..lane, `right`
// lanes lane..31.
BT_INLINE void bvh_bin_scans_lanes(const Aabb& box, uint32_t cnt, Aabb& left, uint32_t& lc, Aabb& right, uint32_t& rc,
                                   uint32_t lane) {
#if BT_WARP_CODE
  left = right = box;
  lc = rc = cnt;
  for (unsigned d = 1; d < 32; d <<= 1) {
    Aabb ol = bvh_shuffle_box(left, [d](float v) { return __shfl_up_sync(0xffffffffu, v, d); });
    Aabb orr = bvh_shuffle_box(right, [d](float v) { return __shfl_down_sync(0xffffffffu, v, d); });
    uint32_t olc = __shfl_up_sync(0xffffffffu, lc, d), orc = __shfl_down_sync(0xffffffffu, rc, d);
    if (lane >= d) { left.grow(ol); lc += olc; }
    if (lane + d < 32) { right.grow(orr); rc += orc; }
  }
#else
  (void)box; (void)cnt; (void)left; (void)lc; (void)right; (void)rc; (void)lane;
#endif
}

// One axis of a binned sweep by the 32 lanes of a warp, lane j holding the axis's bins j (`mine`,
// `cnt`) and 32 + j (`mine2`, `cnt2`; empty where nb <= 32): prefix/suffix scans of the bins
// by shuffles and the (cost, axis, bin) minimum by lanes_argmin, folded into (best_cost,
// best_index = axis * kBvhMaxBins + bin; -1: none yet) in every lane. The splits offered are
// bvh_sweep_axis' (between occupied bins), with the same costs and tie order.
BT_INLINE void bvh_sweep_axis_lanes(const BvhParams& p, float area, uint32_t nb, int axis, const Aabb& mine,
                                    uint32_t cnt, const Aabb& mine2, uint32_t cnt2, float& best_cost,
                                    int32_t& best_index, uint32_t lane) {
#if BT_WARP_CODE
  const bool two = nb > 32;  // the same in every lane
  Aabb left, right, left2 = Aabb::empty(), right2 = Aabb::empty();
  uint32_t lc, rc, lc2 = 0, rc2 = 0;
  bvh_bin_scans_lanes(mine, cnt, left, lc, right, rc, lane);
  if (two) bvh_bin_scans_lanes(mine2, cnt2, left2, lc2, right2, rc2, lane);
  // Split after bin `lane`: left = bins 0..lane, right = bins lane+1..nb-1 (the upper half's
  // bins all right of it: right2 of lane 0 holds them all).
  Aabb r1 = bvh_shuffle_box(right, [](float v) { return __shfl_down_sync(0xffffffffu, v, 1); });
  uint32_t rc1 = __shfl_down_sync(0xffffffffu, rc, 1);
  if (lane == 31) { r1 = Aabb::empty(); rc1 = 0; }
  const Aabb upper = bvh_shuffle_box(right2, [](float v) { return __shfl_sync(0xffffffffu, v, 0); });
  const uint32_t upper_count = __shfl_sync(0xffffffffu, rc2, 0);
  r1.grow(upper);
  rc1 += upper_count;
  // No split here: (inf, kNone), so that a real split of infinite cost still wins, as
  // BvhSplit::offer takes one when nothing better exists; NaN is never offered.
  constexpr int32_t kNone = 1 << 30;
  float cost = INFINITY;
  int32_t index = kNone;
  if (lane + 1 < nb && lc != 0 && rc1 != 0) {
    float sc = bvh_split_cost(p, area, left.half_area(), lc, r1.half_area(), rc1);
    if (sc == sc) { cost = sc; index = axis * int32_t(kBvhMaxBins) + int32_t(lane); }
  }
  if (two) {
    // Split after bin 32 + lane: left = the lower half and bins 32..32+lane.
    const Aabb lower = bvh_shuffle_box(left, [](float v) { return __shfl_sync(0xffffffffu, v, 31); });
    const uint32_t lower_count = __shfl_sync(0xffffffffu, lc, 31);
    Aabb l2 = left2;
    l2.grow(lower);
    const uint32_t l2c = lc2 + lower_count;
    Aabb r2 = bvh_shuffle_box(right2, [](float v) { return __shfl_down_sync(0xffffffffu, v, 1); });
    uint32_t r2c = __shfl_down_sync(0xffffffffu, rc2, 1);
    if (lane == 31) { r2 = Aabb::empty(); r2c = 0; }
    if (lane + 33 < nb && l2c != 0 && r2c != 0) {
      float sc = bvh_split_cost(p, area, l2.half_area(), l2c, r2.half_area(), r2c);
      if (sc == sc && sc < cost) { cost = sc; index = axis * int32_t(kBvhMaxBins) + int32_t(lane + 32); }
    }
  }
  lanes_argmin(cost, index);
  if (index != kNone && (cost < best_cost || best_index < 0)) { best_cost = cost; best_index = index; }
#else
  (void)p; (void)area; (void)nb; (void)axis; (void)mine; (void)cnt; (void)mine2; (void)cnt2; (void)best_cost;
  (void)best_index; (void)lane;
#endif
}

// What a warp's best (cost, index = axis * kBvhMaxBins + bin; -1: none) from
// bvh_sweep_axis_lanes decides for a node of `count` primitives, by the leaf rule: a leaf, the
// middle (no split: all centroids equal), or the SAH split whose partition code
// (axis << 16 | bin, bvh_partition_plane's) goes to `code`.
enum class BvhLanesChoice { kLeaf, kMiddle, kSplit };
BT_INLINE BvhLanesChoice bvh_lanes_choice(const BvhParams& p, uint32_t count, float best_cost, int32_t best_index,
                                          uint32_t& code) {
  const bool has_split = best_index >= 0;
  if (bvh_make_leaf(p, count, has_split, best_cost)) return BvhLanesChoice::kLeaf;
  if (!has_split) return BvhLanesChoice::kMiddle;
  code = (uint32_t(best_index / int32_t(kBvhMaxBins)) << 16) | uint32_t(best_index % int32_t(kBvhMaxBins));
  return BvhLanesChoice::kSplit;
}

// The large-node sweep (bvh/large_sweep) of one node by one thread: its bins reduced over its
// chunks (`bins`: 3 * nb, axis-major) swept by bvh_sweep_axis, then the leaf rule. Writes the
// split position (kBvhLeafMarker for a leaf) and the partition code (axis << 16 | bin, or
// kBvhNoPartition where no primitive moves).
BT_INLINE void bvh_large_sweep(const BvhParams& p, const BvhBin* bins, uint32_t nb, float area, uint32_t begin,
                               uint32_t count, uint32_t* split_pos, uint32_t* partition) {
  BvhSplit best = BvhSplit::none();
  for (int axis = 0; axis < 3; ++axis) {
    const BvhBin* axis_bins = bins + uint32_t(axis) * nb;
    bvh_sweep_axis(p, area, axis, axis_bins, bvh_occupied_bins(axis_bins, nb), best);
  }
  *partition = kBvhNoPartition;
  if (bvh_make_leaf(p, count, best.axis >= 0, best.cost)) { *split_pos = kBvhLeafMarker; return; }
  if (best.axis < 0) { *split_pos = begin + count / 2; return; }
  *split_pos = begin + best.left;
  *partition = (uint32_t(best.axis) << 16) | best.bin;
}

// The large-node sweep (bvh/large_sweep) of one node by the lanes of a warp: its bins over all
// its chunks (as words, the chunks' atomic merges) swept by bvh_sweep_axis_lanes, then the leaf
// rule and the split's left count. Writes, from lane 0, the split position (kBvhLeafMarker for
// a leaf) and the partition code: bvh_large_sweep's.
BT_INLINE void bvh_large_sweep_lanes(const BvhParams& p, const BvhBinWords& bins, uint32_t nb, float area,
                                     uint32_t begin, uint32_t count, uint32_t* split_pos, uint32_t* partition,
                                     uint32_t lane) {
#if BT_WARP_CODE
  float best_cost = INFINITY;
  int32_t best_index = -1;
  BvhBin lo[3], hi[3];
  BT_UNROLL
  for (int axis = 0; axis < 3; ++axis) {
    lo[axis] = lane < nb ? bins(uint32_t(axis) * nb + lane) : BvhBin{Aabb::empty(), 0};
    hi[axis] = lane + 32 < nb ? bins(uint32_t(axis) * nb + lane + 32) : BvhBin{Aabb::empty(), 0};
    bvh_sweep_axis_lanes(p, area, nb, axis, lo[axis].box, lo[axis].count, hi[axis].box, hi[axis].count, best_cost,
                         best_index, lane);
  }
  uint32_t code = kBvhNoPartition, pos;
  const BvhLanesChoice choice = bvh_lanes_choice(p, count, best_cost, best_index, code);
  if (choice == BvhLanesChoice::kLeaf) {
    pos = kBvhLeafMarker;
  } else if (choice == BvhLanesChoice::kMiddle) {
    pos = begin + count / 2;
  } else {
    const int axis = int(code >> 16);
    const uint32_t bin = code & 0xffffu;
    uint32_t left = 0;
    BT_UNROLL
    for (int a = 0; a < 3; ++a) {  // constant indices: lo and hi stay in registers
      if (a != axis) continue;
      left = (lane <= bin ? lo[a].count : 0u) + (lane + 32 <= bin ? hi[a].count : 0u);
    }
    for (int m = 16; m > 0; m >>= 1) left += __shfl_xor_sync(0xffffffffu, left, m);
    pos = begin + left;
  }
  if (lane == 0) {
    *split_pos = pos;
    *partition = code;
  }
#else
  if (lane != 0) return;
  BvhBin all[3 * kBvhMaxBins];  // host code only (no warp code)
  for (uint32_t s = 0; s < 3 * nb; ++s) all[s] = bins(s);
  bvh_large_sweep(p, all, nb, area, begin, count, split_pos, partition);
#endif
}

// bvh_small_node (c <= kBvhChunk) with the node's work spread over the 32 lanes of a warp
// (lane j owns bins j and 32 + j): strided bounds, bins gathered in the warp's shared memory
// (bvh_bins_shared_lanes), prefix/suffix scans of the bins by shuffles, the (cost, axis, bin)
// minimum by lanes_argmin and a stable ballot partition into `to` (bvh_partition_staged_lanes). Bounds are exact min/max and counts integers, so every
// choice equals the one-thread version's.
BT_INLINE void bvh_small_node_lanes(const BvhParams& p, const BvhPrims& P, const BvhPrimsOut& to, uint32_t b,
                                    uint32_t c, BvhNode* out, uint32_t* split_pos, uint32_t lane) {
#if BT_WARP_CODE
  Aabb box, cbox;
  bvh_range_bounds(P.aabb, b, b + c, box, cbox, true, lane);
  if (lane == 0) out->box = box;
  const float area = box.half_area();
  const uint32_t nb = p.bins;
  float best_cost = INFINITY;
  int32_t best_index = -1;  // axis * kBvhMaxBins + bin
  if (c > 1) {
    // Bins lane and 32 + lane of each axis, gathered in the warp's shared memory.
    const BvhBinFrame frame = bvh_bin_frame(cbox, nb);
    uint32_t* sh = warp_shared_words();
    bvh_bins_shared_lanes(P.aabb, b, b + c, frame, sh, lane);
    Aabb mine[3], mine2[3];
    uint32_t cnt[3], cnt2[3];
    BT_UNROLL
    for (int axis = 0; axis < 3; ++axis) {
      const BvhBin lo = lane < nb ? bvh_bin_from_words(sh, kBvhSharedBinSlots, uint32_t(axis) * nb + lane) : BvhBin{Aabb::empty(), 0};
      const BvhBin hi = lane + 32 < nb ? bvh_bin_from_words(sh, kBvhSharedBinSlots, uint32_t(axis) * nb + lane + 32) : BvhBin{Aabb::empty(), 0};
      mine[axis] = lo.box;
      cnt[axis] = lo.count;
      mine2[axis] = hi.box;
      cnt2[axis] = hi.count;
    }
    __syncwarp();  // every lane has read before the warp's next item reuses the bins
    BT_UNROLL
    for (int axis = 0; axis < 3; ++axis) {
      if (!frame.binned(axis)) continue;
      bvh_sweep_axis_lanes(p, area, nb, axis, mine[axis], cnt[axis], mine2[axis], cnt2[axis], best_cost, best_index,
                           lane);
    }
  }
  uint32_t code = kBvhNoPartition;
  const BvhLanesChoice choice = bvh_lanes_choice(p, c, best_cost, best_index, code);
  if (choice != BvhLanesChoice::kSplit) {
    const bool leaf = choice == BvhLanesChoice::kLeaf;
    bvh_copy_unsplit(P, to, b, b + c, leaf, lane, 32);
    if (lane == 0) *split_pos = leaf ? kBvhLeafMarker : b + c / 2;
    return;
  }
  const BvhPartitionPlane plane = bvh_partition_plane(code, cbox, nb);
  const uint32_t nl = bvh_partition_staged_lanes(P, to, b, c, [&plane](const Aabb& a) { return plane.left(a); }, lane);
  if (lane == 0) *split_pos = b + nl;
#else
  if (lane == 0) bvh_small_node(p, P, to, b, c, out, split_pos);
#endif
}

inline void bvh_max_scan(Context& c, const uint32_t* in, uint32_t* out, uint64_t n) {
  if (n == 0) return;
  ScopedLabel l(c, "bvh/chunk_owner");
  thrust::inclusive_scan(policy(c), in, in + n, out, thrust::maximum<uint32_t>());
}

// How a level takes its tiny nodes: each one's whole subtree at once (bvh_tiny_subtree), the
// descendants' records right after the level's own, and the deepest of them raised into
// *deepest (the root at depth 1; may be null). Without it (phase 1's host levels) a tiny node
// is decided alone and its children join the next level.
struct BvhTinySubtrees {
  uint32_t* deepest = nullptr;
};

// Processes level `lv`: writes its lv.size node records to out_nodes[0..), then (with `tiny`)
// its tiny nodes' descendants; the next level's nodes get the ids after those
// (next.first_id). Reorders primitives and fills `next`. The primitives of the next level end
// in P's own arrays, or with `to_tmp` in its tmp arrays (a ping-pong level: no copy back;
// leaves' ids go to both, bvh_copy_unsplit).
inline void bvh_process_level(Context& c, const BvhParams& p, const BvhPrims& P, BvhLevel& lv, BvhNode* out_nodes,
                              BvhLevel& next, bool to_tmp = false, const BvhTinySubtrees* tiny = nullptr) {
  const uint64_t S = lv.size;
  const uint32_t depth = lv.depth;
  const uint32_t* nb = lv.begin.data();
  const uint32_t* nc = lv.count.data();
  Buffer<uint32_t> split_pos(c, S, "bvh level: split positions");
  // One entry past the level, 0: a scan of S + 1 entries ends with the total, so one read (one
  // host sync) gives it.
  Buffer<uint32_t> nchunk(c, S + 1, "bvh level: chunk counts");
  uint32_t* sp = split_pos.data();
  uint32_t* nch = nchunk.data();
  fill(c, nch + S, 1, 0u);  // asynchronous: no host sync
  const BvhParams prm = p;
  const BvhPrims PP = P;
  const BvhPrimsOut to = to_tmp ? BvhPrimsOut{P.tmp_aabb, P.tmp_ids} : BvhPrimsOut{P.aabb, P.ids};
  BvhNode* on = out_nodes;
  const bool subtrees = tiny != nullptr;

  // Small nodes. Tiny ones (at most kBvhTiny primitives, most nodes of the deep levels) take a
  // thread each, in registers (with `tiny`, their whole subtrees: the shape's code waits in
  // the node's first/count for the records below), and so do those of at most kBvhThreadNode
  // (alone); the other small ones a warp each on the GPU (one thread on the CPU), gathered
  // first so that no warp is spent on a tiny or a large node. BOUNDTREE_BVH_THREAD_NODES=0
  // gives the nodes above kBvhTiny to the warps, for profiles to compare (the same tree). The
  // one-thread twins (the CPU) keep the binned pass there, which visits only occupied bins:
  // terrain 1M on 2 cores, 351 ms against 377 with the thread-node pass (medians of 5).
  {
    const uint32_t thread_max =
        warp_kernels(c) && env_count("BOUNDTREE_BVH_THREAD_NODES", 1) != 0 ? kBvhThreadNode : kBvhTiny;
    Buffer<uint32_t> small_ids(c, S, "bvh level: small node ids");  // freed before the large nodes
    uint32_t* sid = small_ids.data();
    parallel_for(c, "bvh/tiny_nodes", S, [=] BT_HD(uint64_t s) {
      const uint32_t cnt = nc[s];
      nch[s] = cnt > kBvhChunk ? (cnt + kBvhChunk - 1) / kBvhChunk : 0u;
      if (cnt > kBvhChunk) sp[s] = kBvhPending;
      else if (cnt <= kBvhTiny && subtrees) {
        bvh_tiny_keep_code(on[s], bvh_tiny_subtree(prm, PP, to, nb[s], cnt, &on[s], &sp[s]));
      } else if (cnt <= kBvhTiny) {
        bvh_tiny_node(prm, PP, to, nb[s], cnt, &on[s], &sp[s]);
      }
    });
    // A pass of its own: its registers (twice the tiny pass's boxes) would lower the tiny
    // pass's occupancy.
    if (thread_max > kBvhTiny) {
      parallel_for(c, "bvh/thread_nodes", S, [=] BT_HD(uint64_t s) {
        const uint32_t cnt = nc[s];
        if (cnt > kBvhTiny && cnt <= kBvhThreadNode) bvh_tiny_node<kBvhThreadNode>(prm, PP, to, nb[s], cnt, &on[s], &sp[s]);
      });
    }
    const uint64_t m = compact_indices(c, "bvh/small_select", S, [=] BT_HD(uint32_t s) {
      return nc[s] > thread_max && nc[s] <= kBvhChunk;
    }, sid);
    if (warp_kernels(c)) {
      auto small_node = [=] BT_HD(uint64_t i, uint32_t lane) {
        const uint32_t s = sid[i];
        bvh_small_node_lanes(prm, PP, to, nb[s], nc[s], &on[s], &sp[s], lane);
      };
      // Its registers (about 100) bound its warps per SM; BOUNDTREE_BVH_SMALL_BLOCKS=8 caps
      // them for 8 resident blocks of 4 warps (64 registers, spilling), for profiles to
      // compare; any other value is the default.
      if (env_count("BOUNDTREE_BVH_SMALL_BLOCKS", 0) == 8) parallel_for_lanes<8>(c, "bvh/small_nodes", m, small_node);
      else parallel_for_lanes(c, "bvh/small_nodes", m, small_node);
    } else {
      parallel_for(c, "bvh/small_nodes", m, [=] BT_HD(uint64_t i) {
        const uint32_t s = sid[i];
        bvh_small_node(prm, PP, to, nb[s], nc[s], &on[s], &sp[s]);
      });
    }
  }

  // Large nodes, chunk by chunk.
  {
    Buffer<uint32_t> choff(c, S + 1, "bvh level: chunk offsets");
    uint32_t* off = choff.data();
    exclusive_scan(c, "bvh/chunk_scan", nch, off, S + 1, uint32_t(0));
    const uint64_t K = read_value(c, off + S);
    if (K > 0) {
      Buffer<uint32_t> owner(c, K, "bvh level: chunk owners");
      uint32_t* own = owner.data();
      fill(c, own, K, uint32_t(0));
      parallel_for(c, "bvh/chunk_heads", S, [=] BT_HD(uint64_t s) {
        if (nch[s]) own[off[s]] = uint32_t(s);
      });
      bvh_max_scan(c, own, own, K);
      Buffer<Aabb> chbox(c, 2 * K, "bvh level: chunk bounds");
      Aabb* cb = chbox.data();
      // On the GPU a warp takes each chunk in the per-chunk passes below (coalesced reads, 32
      // times the threads); the one-thread twins do the same work in the same order.
      const bool lanes = warp_kernels(c);
      parallel_for_lanes(c, "bvh/chunk_bounds", K, [=] BT_HD(uint64_t k, uint32_t lane) {
        uint32_t s = own[k];
        const BvhChunkRange r = bvh_chunk_range(nb[s], nc[s], off[s], k);
        Aabb box, cbox;
        bvh_range_bounds(PP.aabb, r.begin, r.end, box, cbox, lanes, lane);
        if (lane == 0) {
          cb[2 * k] = box;
          cb[2 * k + 1] = cbox;
        }
      });
      // Node bounds: the chunks' boxes reduced per node (exact min/max, a segmented reduction:
      // the chunks of a node are contiguous), into the node and its first chunk's slot; LBVH
      // split where it applies. Every large node has at least two chunks. The node ids stay
      // for the sweep.
      const uint64_t L_max = (K + 1) / 2;
      Buffer<uint32_t> large_ids(c, L_max, "bvh level: large node ids");
      // s -> its index in large_ids, for the GPU's per-node bins (none on the CPU: null)
      Buffer<uint32_t> large_rank;
      if (warp_kernels(c)) large_rank = Buffer<uint32_t>(c, S, "bvh level: large node ranks");
      uint32_t* lid = large_ids.data();
      uint32_t* lrk = large_rank.data();
      uint64_t L = 0;
      {
        Buffer<BvhBoxPair> large_box(c, L_max, "bvh level: large node bounds");
        BvhBoxPair* lbox = large_box.data();
        L = reduce_by_key(c, "bvh/large_bounds_reduce", own, reinterpret_cast<const BvhBoxPair*>(cb), K,
                                         lid, lbox, BvhBoxPairMerge());
        parallel_for(c, "bvh/large_bounds", L, [=] BT_HD(uint64_t i) {
          const uint32_t s = lid[i];
          const uint32_t k0 = off[s];
          if (lrk) lrk[s] = uint32_t(i);
          cb[2 * k0] = lbox[i].box;
          cb[2 * k0 + 1] = lbox[i].cbox;
          on[s].box = lbox[i].box;
          if (PP.morton && bvh_use_morton(prm, depth, nc[s])) {
            uint32_t m = bvh_morton_split(PP.morton, nb[s], nb[s] + nc[s]);
            if (m) sp[s] = m;
          }
        });
      }
      const uint32_t NB = prm.bins;
      Buffer<uint32_t> splitab(c, S, "bvh level: split planes");
      uint32_t* sab = splitab.data();
      if (warp_kernels(c)) {
        // A warp per chunk gathers its bins in shared memory and merges them into its node's
        // bins with exact atomics (no per-chunk bins, no reduction over them); then a warp per
        // large node sweeps (the bins' scans by shuffles), over the large nodes only.
        const uint64_t W = bvh_node_bin_words(NB);
        Buffer<uint32_t> node_bins(c, L * W, "bvh level: large node bins");
        uint32_t* nbw = node_bins.data();
        parallel_for(c, "bvh/node_bins_clear", L * 3 * NB, [=] BT_HD(uint64_t t) {
          const uint64_t i = t / (3 * NB);
          bvh_bin_words_clear(nbw + i * W, 3 * NB, uint32_t(t - i * 3 * NB));
        });
        parallel_for_lanes(c, "bvh/chunk_bins", K, [=] BT_HD(uint64_t k, uint32_t lane) {
          const uint32_t s = own[k];
          if (sp[s] != kBvhPending) return;
          const BvhChunkRange r = bvh_chunk_range(nb[s], nc[s], off[s], k);
          bvh_chunk_bins_merge_lanes(PP.aabb, r.begin, r.end, bvh_bin_frame(cb[2 * off[s] + 1], NB),
                                     nbw + uint64_t(lrk[s]) * W, lane);
        });
        fill(c, sab, S, kBvhNoPartition);
        parallel_for_lanes(c, "bvh/large_sweep", L, [=] BT_HD(uint64_t i, uint32_t lane) {
          const uint32_t s = lid[i];
          if (sp[s] != kBvhPending) return;
          bvh_large_sweep_lanes(prm, BvhBinWords{nbw + i * W, 3 * NB}, NB, cb[2 * off[s]].half_area(), nb[s], nc[s],
                                &sp[s], &sab[s], lane);
        });
      } else {
        // One thread per chunk bins it, one thread per (node, axis, bin) reduces over the
        // node's chunks (exact), one thread per node sweeps.
        Buffer<BvhBin> chbins(c, K * 3 * NB, "bvh level: chunk bins");
        BvhBin* bins = chbins.data();
        parallel_for(c, "bvh/chunk_bins", K, [=] BT_HD(uint64_t k) {
          const uint32_t s = own[k];
          if (sp[s] != kBvhPending) return;
          const BvhChunkRange r = bvh_chunk_range(nb[s], nc[s], off[s], k);
          bvh_chunk_bins(PP.aabb, r.begin, r.end, cb[2 * off[s] + 1], NB, bins + k * 3 * NB);
        });
        parallel_for(c, "bvh/bin_reduce", K * 3 * NB, [=] BT_HD(uint64_t t) {
          uint64_t k0 = t / (3 * NB);
          uint32_t s = own[k0];
          if (off[s] != k0 || sp[s] != kBvhPending) return;
          uint64_t r = t - k0 * 3 * NB;
          BvhBin acc = bins[t];
          for (uint64_t k = k0 + 1; k < k0 + nch[s]; ++k) {
            const BvhBin& o = bins[k * 3 * NB + r];
            acc.box.grow(o.box);
            acc.count += o.count;
          }
          bins[t] = acc;
        });
        parallel_for(c, "bvh/large_sweep", S, [=] BT_HD(uint64_t s) {
          sab[s] = kBvhNoPartition;
          if (!nch[s] || sp[s] != kBvhPending) return;
          const uint32_t k0 = off[s];
          bvh_large_sweep(prm, bins + uint64_t(k0) * 3 * NB, NB, cb[2 * k0].half_area(), nb[s], nc[s], &sp[s], &sab[s]);
        });
      }
      Buffer<uint32_t> chleft(c, K, "bvh level: chunk left counts");
      Buffer<uint32_t> chloff(c, K, "bvh level: chunk left offsets");
      uint32_t* cl = chleft.data();
      uint32_t* clo = chloff.data();
      parallel_for_lanes(c, "bvh/chunk_left", K, [=] BT_HD(uint64_t k, uint32_t lane) {
        uint32_t s = own[k];
        if (sab[s] == kBvhNoPartition) {
          if (lane == 0) cl[k] = 0;
          return;
        }
        const BvhPartitionPlane plane = bvh_partition_plane(sab[s], cb[2 * off[s] + 1], NB);
        const BvhChunkRange r = bvh_chunk_range(nb[s], nc[s], off[s], k);
        const uint32_t n = bvh_range_count_left(PP.aabb, r.begin, r.end, plane, lanes, lane);
        if (lane == 0) cl[k] = n;
      });
      exclusive_scan(c, "bvh/left_scan", cl, clo, K, uint32_t(0));
      parallel_for_lanes(c, "bvh/chunk_scatter", K, [=] BT_HD(uint64_t k, uint32_t lane) {
        uint32_t s = own[k];
        const BvhChunkRange r = bvh_chunk_range(nb[s], nc[s], off[s], k);
        if (sab[s] == kBvhNoPartition) {  // nothing moves (into the other arrays of a ping-pong level)
          bvh_copy_unsplit(PP, to, r.begin, r.end, sp[s] == kBvhLeafMarker, lane, lanes ? 32u : 1u);
          return;
        }
        const BvhPartitionPlane plane = bvh_partition_plane(sab[s], cb[2 * off[s] + 1], NB);
        uint32_t left_before = clo[k] - clo[off[s]];
        uint32_t b = nb[s], nl = sp[s] - b;  // the left child's size: [b, b+nl) | [b+nl, end)
        uint32_t li = b + left_before, ri = b + nl + (r.begin - b - left_before);
        bvh_range_partition(PP, r.begin, r.end, li, ri, plane, lanes, lane);
      });
      if (!to_tmp) {
        parallel_for_lanes(c, "bvh/chunk_copy_back", K, [=] BT_HD(uint64_t k, uint32_t lane) {
          uint32_t s = own[k];
          if (sab[s] == kBvhNoPartition) return;
          const BvhChunkRange r = bvh_chunk_range(nb[s], nc[s], off[s], k);
          bvh_range_copy_back(PP, r.begin, r.end, lanes, lane);
        });
      }
    }
  }

  // Node records and the next level: the split nodes' children (not a tiny subtree's) are
  // the next level, after the level's tiny subtrees' descendants (ranked by a second scan).
  Buffer<uint32_t> rank(c, S + 1, "bvh level: split ranks");
  uint32_t* rk = rank.data();
  Buffer<uint32_t> tiny_count, tiny_offset;
  if (subtrees) {
    tiny_count = Buffer<uint32_t>(c, S + 1, "bvh level: tiny subtree descendants");
    tiny_offset = Buffer<uint32_t>(c, S + 1, "bvh level: tiny subtree offsets");
    fill(c, tiny_count.data() + S, 1, 0u);
  }
  uint32_t* tcn = tiny_count.data();
  uint32_t* tof = tiny_offset.data();
  parallel_for(c, "bvh/split_flags", S, [=] BT_HD(uint64_t s) {
    const bool in_subtree = subtrees && nc[s] <= kBvhTiny;
    nch[s] = sp[s] != kBvhLeafMarker && !in_subtree ? 1u : 0u;
    if (subtrees) tcn[s] = in_subtree ? bvh_tiny_descendants(bvh_tiny_kept_code(on[s])) : 0u;
  });
  exclusive_scan(c, "bvh/split_scan", nch, rk, S + 1, uint32_t(0));
  uint64_t D = 0, T = 0;
  if (subtrees) {
    exclusive_scan(c, "bvh/tiny_scan", tcn, tof, S + 1, uint32_t(0));
    const auto totals = read_values<uint32_t, 2>(c, {{rk + S, tof + S}});  // one host sync for both
    T = totals[0];
    D = totals[1];
  } else {
    T = read_value(c, rk + S);
  }
  next.size = 2 * T;
  next.depth = depth + 1;
  next.first_id = lv.first_id + S + D;
  next.begin = Buffer<uint32_t>();
  next.count = Buffer<uint32_t>();
  if (T) {
    next.begin = Buffer<uint32_t>(c, 2 * T, "bvh level: node begins");
    next.count = Buffer<uint32_t>(c, 2 * T, "bvh level: node counts");
  }
  uint32_t* xb = next.begin.data();
  uint32_t* xc = next.count.data();
  const uint32_t child0 = uint32_t(next.first_id), tiny0 = uint32_t(lv.first_id + S);
  uint32_t* deep = subtrees ? tiny->deepest : nullptr;
  const Aabb* final_aabb = to.aabb;
  parallel_for(c, "bvh/emit_nodes", S, [=] BT_HD(uint64_t s) {
    uint32_t b = nb[s], cnt = nc[s], m = sp[s];
    if (subtrees && cnt <= kBvhTiny) {
      const uint64_t code = bvh_tiny_kept_code(on[s]);
      bvh_tiny_emit(code, final_aabb, b, cnt, &on[s], on + S + tof[s], tiny0 + tof[s]);
      if (deep) atomic_word_raise(deep, depth + 1 + bvh_tiny_height(code));
      return;
    }
    if (m == kBvhLeafMarker) {
      on[s].first = b;
      on[s].count = cnt;
      return;
    }
    uint32_t r = rk[s];
    on[s].first = child0 + 2 * r;
    on[s].count = 0;
    xb[2 * r] = b;
    xc[2 * r] = m - b;
    xb[2 * r + 1] = m;
    xc[2 * r + 1] = b + cnt - m;
  });
  c.synchronize();
}

// Processes the levels from `lv` on until none is left, level nodes written at nodes +
// first_id, each tiny node's subtree at once (BvhTinySubtrees: `deepest`, a device word or
// null, gets the depth of the deepest tiny subtree node); on_level(level, P) runs before each
// (it may drop P.morton). Returns the node count.
// Below the LBVH levels (no Morton codes) the levels ping-pong between P's arrays and its tmp
// arrays: each level writes its partitions into the other pair, so no level copies them back
// (the LBVH levels, whose Morton splits move nothing, stay in place). P's own ids end complete either
// way (bvh_copy_unsplit, and bvh_tiny_subtree's copy of its final ids); the boxes of finished
// leaves are left in either pair.
template <class OnLevel>
inline uint64_t bvh_build_levels(Context& c, const BvhParams& p, BvhPrims& P, BvhLevel lv, BvhNode* nodes,
                                 uint32_t* deepest, OnLevel on_level) {
  BvhTinySubtrees tiny;
  tiny.deepest = deepest;
  struct Restore {  // P as given, also when a level throws
    BvhPrims& P;
    const BvhPrims given;
    ~Restore() { P = given; }
  } restore{P, P};
  while (lv.size) {
    on_level(lv, P);
    const bool ping_pong = P.morton == nullptr;
    BvhLevel next;
    bvh_process_level(c, p, P, lv, nodes + lv.first_id, next, ping_pong, &tiny);
    if (ping_pong) {
      std::swap(P.aabb, P.tmp_aabb);
      std::swap(P.ids, P.tmp_ids);
    }
    lv = std::move(next);
  }
  return lv.first_id;
}

}  // namespace BT_BACKEND
}  // namespace boundtree
