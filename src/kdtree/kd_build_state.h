// State shared by the stages of the GPU kd-tree builder (Zhou et al. 2008 + PBFS).
//
// Everything a build holds on the device lives in the build's MemoryPool:
//   static, low end:  clipped-triangle slots (KdRef, 32 B) + free-slot stack, block tables
//   high end:         constructed nodes and leaf indices in fixed blocks (allocate_block)
//   low end, dynamic: active large nodes, pending small roots, per-stage temporaries.
// Host-side bookkeeping is O(1) per block / per pending small root (their ref counts, for
// the scheduler's fit computation).
#pragma once

#include <deque>
#include <string>
#include <vector>

#include "boundtree/errors.h"
#include "boundtree/kdtree.h"
#include "core/bits.h"
#include "core/clip.h"
#include "core/triangle.h"
#include "exec/exec.h"
#include "kdtree/kd_measures.h"

namespace boundtree {
namespace BT_BACKEND {

// A node waiting to be split: an active large node or a pending small root.
struct KdTask {
  Aabb cell;
  uint32_t node;       // its index in the output (already reserved by its parent)
  uint32_t depth;
  uint32_t ref_off;    // first ref in the owning ref array
  uint32_t ref_count;
  // Large nodes: bit a set when a median split on axis a, since the last median split that
  // separated any ref, sent every ref to both children (kd_large_stage.cpp, kd_large_median_axis).
  uint32_t stalled_axes;
};

// Clipped-triangle slots: a static chunk of factor*n slots, plus chunks grown from the pool's
// dynamic region when it is not enough. Slot ids are global; chunks are few.
constexpr int kKdMaxSlotChunks = 24;

// A grown chunk: its slots and the id of its first.
struct KdSlotChunk {
  KdRef* refs;
  uint64_t base;
};

// What kernels capture to reach a slot. The grown chunks' table lives in device memory (a
// pool buffer), not in the view: a kernel argument indexed at run time is copied into every
// thread's local memory (some 300 bytes a thread for a table of 24 chunks, in every kernel that
// touches a slot), and most slots are in the static chunk anyway.
struct KdSlotView {
  KdRef* first = nullptr;              // the static chunk: slots [0, first_end)
  const KdSlotChunk* grown = nullptr;  // grown chunks, in order of their first ids
  uint32_t first_end = 0;
  uint32_t grown_count = 0;
  BT_INLINE KdRef& operator[](uint32_t id) const {
    if (id < first_end) return first[id];
    uint32_t c = grown_count - 1;
    while (c > 0 && id < grown[c].base) --c;
    return grown[c].refs[id - grown[c].base];
  }
};

// Output in blocks: element k lives in block k / per_block.
// Blocks hold a power of two of entries (kd_block_bytes): a shift and a mask find an entry,
// not a 64-bit division (a long software routine on the GPU) per node and leaf index written.
struct KdOutView {
  KdNode* const* node_table;
  uint32_t* const* leaf_table;
  uint32_t node_shift, leaf_shift;
  BT_INLINE KdNode& node(uint64_t k) const {
    return node_table[k >> node_shift][k & ((uint64_t(1) << node_shift) - 1)];
  }
  BT_INLINE uint32_t& leaf(uint64_t k) const {
    return leaf_table[k >> leaf_shift][k & ((uint64_t(1) << leaf_shift) - 1)];
  }
};

// Bytes of a small root's precomputed data, known before the stage from its ref count and its
// distinct inside-cell candidate count (counted when the root is queued, see
// kd_count_small_candidates): per candidate its position (4 B) and left/right masks (16 B),
// exactly that many are allocated; per root its level-0 node (48 B), its per-axis candidate
// ends (16 B) and its first candidate's offset (8 B); per ref a copy of its box (24 B, freed
// before the BFS; triangles are read from the slots).
constexpr uint64_t kKdSmallBytesPerCand = 4 + 16;
constexpr uint64_t kKdSmallBytesPerRef = 24;
constexpr uint64_t kKdSmallBytesPerRoot = 48 + 16 + 8;
constexpr uint32_t kKdSmallMaxRefs = 64;  // refs of a small root (64-bit masks)
// Refs per piece of the large stage's per-node reductions (tight boxes, SAH bins).
#if defined(BOUNDTREE_CUDA_BACKEND)
constexpr uint32_t kKdBoxPiece = 128;
#else
constexpr uint32_t kKdBoxPiece = 2048;
#endif

// Appends the distinct candidate positions of axis `a` strictly inside (clo, chi) of the ref
// boxes box(0..count) to the ascending, duplicate-free list cs[start..n) and returns the new n
// (at most start + 2 * count). -0 is canonicalised to +0. The resulting set does not depend on
// the insertion order or the backend; the count kernel and the small stage share this code, so
// the count known at queue time is exactly what the stage stores. Boxes are read where they
// are (not copied: a GPU thread's copy of 64 boxes would be 1.5 KB of local memory).
template <class Boxes>
BT_INLINE uint32_t kd_axis_candidates_of(const Boxes& box, uint32_t count, int a, float clo, float chi, float* cs,
                                         uint32_t start) {
  uint32_t n = start;
  for (uint32_t i = 0; i < 2 * count; ++i) {
    const Aabb b = box(i / 2);
    float s = (i & 1) ? b.hi[a] : b.lo[a];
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
  return n;
}

BT_INLINE uint32_t kd_axis_candidates(const Aabb* boxes, uint32_t count, int a, float clo, float chi, float* cs,
                                      uint32_t start) {
  return kd_axis_candidates_of([boxes](uint32_t k) { return boxes[k]; }, count, a, clo, chi, cs, start);
}

// kd_axis_candidates spread over the 32 lanes of a warp: the same list (without BT_WARP_CODE,
// one thread computes it with kd_axis_candidates).
// Face i (lo, hi of box i/2 alternately) is kept when strictly inside (clo, chi) and no earlier
// face has its value (ballots, one bit per face); a kept face goes to position start + (number of
// kept faces with a smaller value). Returns start + the number kept; writes cs only if `write`.
// box(k) gives ref k's box (k < count <= kKdSmallMaxRefs).
template <class Boxes>
BT_INLINE uint32_t kd_axis_candidates_lanes(const Boxes& box, uint32_t count, int a, float clo, float chi, float* cs,
                                            uint32_t start, bool write, uint32_t lane) {
#if BT_WARP_CODE
  const uint32_t m = 2 * (count < kKdSmallMaxRefs ? count : kKdSmallMaxRefs);
  auto face = [&](uint32_t i) {
    const Aabb b = box(i / 2);
    const float s = (i & 1) ? b.hi[a] : b.lo[a];
    return s == 0.f ? 0.f : s;  // -0 -> +0
  };
  uint32_t keep[2 * kKdSmallMaxRefs / 32];
  uint32_t total = 0;
  for (uint32_t r = 0; r < 2 * kKdSmallMaxRefs / 32; ++r) {
    keep[r] = 0;
    if (r * 32 >= m) continue;  // the same for every lane
    const uint32_t i = r * 32 + lane;
    bool kept = false;
    if (i < m) {
      const float s = face(i);
      kept = clo < s && s < chi;
      for (uint32_t j = 0; kept && j < i; ++j) kept = face(j) != s;
    }
    keep[r] = __ballot_sync(0xffffffffu, kept);
    total += uint32_t(__popc(keep[r]));
  }
  if (write)
    for (uint32_t r = 0; r * 32 < m; ++r) {
      if (!((keep[r] >> lane) & 1u)) continue;
      const float s = face(r * 32 + lane);
      uint32_t rank = 0;
      for (uint32_t j = 0; j < m; ++j) rank += ((keep[j / 32] >> (j % 32)) & 1u) && face(j) < s;
      cs[start + rank] = s;
    }
  return start + total;
#else
  // One thread (lane 0 of a one-lane item): kd_axis_candidates.
  (void)lane;
  const uint32_t n = count < kKdSmallMaxRefs ? count : kKdSmallMaxRefs;
  float list[2 * kKdSmallMaxRefs];
  const uint32_t kept = kd_axis_candidates_of(box, n, a, clo, chi, list, 0);
  if (write)
    for (uint32_t k = 0; k < kept; ++k) cs[start + k] = list[k];
  return start + kept;
#endif
}

// Exact bytes of a root's precomputed small-stage data: its distinct candidates, counted when
// it was queued, are what the stage allocates.
inline uint64_t kd_root_exact(uint32_t refs, uint32_t cands) {
  return uint64_t(cands) * kKdSmallBytesPerCand + uint64_t(refs) * kKdSmallBytesPerRef + kKdSmallBytesPerRoot;
}

struct KdBuild {
  Context& ctx;
  MemoryPool& pool;
  const KdTreeOptions& opt;
  TriangleArrays tris;
  uint32_t threshold = 64, max_depth = 60;
  bool frugal = false;  // small stages only below the high-water mark so far, flushed after every large iteration

  // Clipped-triangle slots and free stack.
  std::vector<Buffer<KdRef>> slot_chunks;
  Buffer<KdSlotChunk> slot_table;  // the grown chunks (KdSlotView::grown)
  KdSlotView slots{};
  uint64_t slot_capacity = 0;
  Buffer<uint32_t> free_stack;
  uint64_t free_top = 0;

  // Output blocks.
  Buffer<KdNode*> node_table;
  Buffer<uint32_t*> leaf_table;
  std::vector<void*> node_blocks, leaf_blocks;
  std::vector<void*> low_blocks;  // output blocks that had to come from low-end holes
  uint64_t nodes_per_block = 0, leaves_per_block = 0;
  uint32_t node_block_shift = 0, leaf_block_shift = 0;  // log2 of the two above
  uint64_t node_count = 0, leaf_count = 0;

  // Active large nodes.
  uint64_t large_count = 0, large_ref_count = 0;
  Buffer<KdTask> large_tasks;
  Buffer<uint32_t> large_slots, large_owner;

  // Pending small roots (FIFO, creation order) and their refs (slot ids).
  Buffer<KdTask> pend_roots;
  Buffer<uint32_t> pend_refs;
  uint64_t pend_head = 0, pend_tail = 0, pref_head = 0, pref_tail = 0;
  std::deque<uint32_t> pend_counts;  // ref count of each pending root (host mirror)
  std::deque<uint32_t> pend_cands;   // distinct candidate count of each pending root (host mirror)
  uint64_t pend_exact = 0;           // sum of kd_root_exact over the pending roots
  void pend_push(uint32_t refs, uint32_t cands) {
    pend_counts.push_back(refs);
    pend_cands.push_back(cands);
    pend_exact += kd_root_exact(refs, cands);
  }
  void pend_pop() {
    pend_exact -= kd_root_exact(pend_counts.front(), pend_cands.front());
    pend_counts.pop_front();
    pend_cands.pop_front();
  }

  // Estimator (bytes per small root beyond its exact data).
  double factor = 0;

  // Stats.
  uint64_t peak_seen = 0;  // high water before per-stage resets
  uint64_t small_stages = 0, rollbacks = 0, small_roots = 0, large_iterations = 0, forced_leaves = 0;
  uint64_t clipped = 0, slots_peak = 0, slot_grows = 0;
  uint64_t slot_stages = 0;  // small node stages run because the slots ran out and more did not fit
  double large_ms = 0, small_ms = 0;
  KdMeasureSums measures;    // of the nodes finished so far (kd_measures.h)
  double inv_root_area = 0;  // 1 / the root cell's half area (0 when flat)

  KdBuild(Context& c, MemoryPool& p, const KdTreeOptions& o) : ctx(c), pool(p), opt(o) {}

  KdOutView out_view() const { return {node_table.data(), leaf_table.data(), node_block_shift, leaf_block_shift}; }
  // Output blocks hold a power of two of entries so that writers find an entry by shift and mask.
  void set_output_block_entries(uint64_t nodes, uint64_t leaves) {
    for (uint64_t n : {nodes, leaves})
      if (n == 0 || (n & (n - 1)) != 0)
        throw Error("kd-tree output blocks of " + std::to_string(n) + " entries: a power of two is required");
    nodes_per_block = nodes;
    leaves_per_block = leaves;
    node_block_shift = uint32_t(bt_ctz64(nodes));
    leaf_block_shift = uint32_t(bt_ctz64(leaves));
  }
  uint64_t pending() const { return pend_tail - pend_head; }
  uint64_t pool_peak() const { return peak_seen > pool.high_water() ? peak_seen : pool.high_water(); }
};

// Output blocks: make room for `count` nodes / leaf indices (allocates blocks).
void kd_ensure_nodes(KdBuild& b, uint64_t count);
void kd_ensure_leaves(KdBuild& b, uint64_t count);

// One BFS iteration over the active large nodes. Returns false (nothing changed) when it
// needs more free clipped-triangle slots than there are; `slots_needed` then says how many.
// Throws PoolExhausted with nothing changed but the output blocks' capacity.
bool kd_large_iteration(KdBuild& b, uint64_t& slots_needed);

// Small node stage on the first `roots` pending small roots (holding `refs` refs). On
// PoolExhausted the caller rolls back the output (its counts and blocks); the pending queue
// and the slots are only changed on success.
void kd_small_stage(KdBuild& b, uint64_t roots, uint64_t refs);

// Distinct inside-cell candidates (all axes) of the pending roots at queue positions
// [first, first + R) (absolute indices into pend_roots; their refs in pend_refs, their slots
// final): out[r] for r < R. Kernels only, no allocation.
void kd_count_small_candidates(KdBuild& b, uint64_t first, uint64_t R, uint32_t* out);

// Makes room in the pending queue for `roots` more roots and `refs` more refs.
void kd_pending_reserve(KdBuild& b, uint64_t roots, uint64_t refs);

}  // namespace BT_BACKEND
}  // namespace boundtree
