// PBFS scheduler (paper Sec. 3.2) and the kd-tree build entry point.
//
// Large and small node stages alternate. A small node stage runs on the oldest pending small
// roots whenever (a) their estimated need plus the next large iteration's would not fit the
// pool, (b) a large iteration ran out of pool memory, or of clipped-triangle slots when the
// pool cannot also afford growing them (an unbounded build grows them and keeps its roots for
// one wide stage), or (c) the large stage is done. The number of roots per stage comes from
// their exact precomputed size plus `factor` bytes per root, a factor that starts
// conservative and is set from the measured pool usage after each stage. A stage that exhausts the pool is rolled back and
// retried with half the roots. PBFS only reorders work: every node's decision depends on its
// own refs (in canonical parent order) and cell, so the tree is the one unbounded BFS builds.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <string>
#include <vector>

#include "api/backend_api.h"
#include "core/host_pages.h"
#include "kdtree/kd_build_state.h"
#include "kdtree/kd_depth_limit.h"

namespace boundtree {
namespace BT_BACKEND {

namespace {
using kd_clock = std::chrono::steady_clock;
double kd_ms_since(kd_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(kd_clock::now() - t0).count();
}
constexpr double kKdDefaultRootOverhead = 16384;  // bytes per small root: conservative start
}  // namespace

// The block tables grow by doubling (they are tiny next to the blocks themselves).
template <class T>
void kd_table_grow(Context& c, Buffer<T*>& table, size_t used) {
  if (used < table.size()) return;
  Buffer<T*> t(c, std::max<uint64_t>(64, 2 * table.size()), "kd block table");
  copy_on_device(c, t.data(), table.data(), used * sizeof(T*));
  c.synchronize();
  table = std::move(t);
}

// One output block: from the high end (paper Sec. 3.3); when the gap below the blocks is
// too small but a hole at the low end fits, from that hole instead. Blocks are reached through
// the block tables, so their addresses need not be contiguous, and a build never fails for
// fragmentation while the pool has a hole of one block.
void* kd_take_block(KdBuild& b, const char* what) {
  try {
    return b.pool.allocate_block(what);
  } catch (const PoolExhausted& e) {
    if (e.injected) throw;
    void* p = b.pool.allocate(b.pool.block_bytes(), what);
    b.low_blocks.push_back(p);
    return p;
  }
}

void kd_ensure_nodes(KdBuild& b, uint64_t count) {
  if (count > kKdMaxNodes)
    throw Error("kd-tree needs " + std::to_string(count) + " nodes, more than the node format's 2^30 (" +
                std::to_string(b.tris.count) + " triangles); build a BVH for a scene this large");
  while (b.node_blocks.size() * b.nodes_per_block < count) {
    kd_table_grow(b.ctx, b.node_table, b.node_blocks.size());
    void* p = kd_take_block(b, "kd-tree nodes");
    b.node_blocks.push_back(p);
    write_value(b.ctx, b.node_table.data() + (b.node_blocks.size() - 1), static_cast<KdNode*>(p));
  }
}

void kd_ensure_leaves(KdBuild& b, uint64_t count) {
  if (count > kKdMaxLeafIndices)
    throw Error("kd-tree needs " + std::to_string(count) + " leaf references, more than the node format's 2^32 (" +
                std::to_string(b.tris.count) + " triangles); build a BVH for a scene this large");
  while (b.leaf_blocks.size() * b.leaves_per_block < count) {
    kd_table_grow(b.ctx, b.leaf_table, b.leaf_blocks.size());
    void* p = kd_take_block(b, "kd-tree leaf indices");
    b.leaf_blocks.push_back(p);
    write_value(b.ctx, b.leaf_table.data() + (b.leaf_blocks.size() - 1), static_cast<uint32_t*>(p));
  }
}

// Slots a growth for `needed` clipped triangles adds: at least half the capacity, so that
// growths stay few.
uint64_t kd_slot_growth(const KdBuild& b, uint64_t needed) {
  return std::max<uint64_t>(needed > b.free_top ? needed - b.free_top : 0, b.slot_capacity / 2 + 1);
}

// Pool bytes a growth takes while it runs: the new chunk, and the new free stack beside the old.
uint64_t kd_slot_growth_bytes(const KdBuild& b, uint64_t needed) {
  const uint64_t add = kd_slot_growth(b, needed);
  return add * sizeof(KdRef) + (b.slot_capacity + add) * sizeof(uint32_t) + 2 * MemoryPool::kAlignment;
}

// Adds a chunk of clipped-triangle slots from the pool's dynamic region.
void kd_grow_slots(KdBuild& b, uint64_t needed) {
  if (b.slot_chunks.size() >= size_t(kKdMaxSlotChunks)) throw Error("kd-tree: too many clipped-slot chunks");
  uint64_t add = kd_slot_growth(b, needed);
  if (b.slot_capacity + add > 0xFFFFFFF0ull) throw Error("kd-tree: more than 2^32 clipped triangles");
  Context& c = b.ctx;
  Buffer<KdRef> chunk(c, add, "kd clipped slots (grown)");
  Buffer<uint32_t> stack(c, b.slot_capacity + add, "kd free-slot stack");
  copy_on_device(c, stack.data(), b.free_stack.data(), b.free_top * sizeof(uint32_t));
  uint32_t* st = stack.data();
  uint64_t top = b.free_top, first = b.slot_capacity;
  parallel_for(c, "kd slots: push grown", add, [=] BT_HD(uint64_t i) { st[top + i] = uint32_t(first + i); });
  c.synchronize();
  write_value(c, b.slot_table.data() + b.slots.grown_count, KdSlotChunk{chunk.data(), first});
  b.slots.grown_count++;
  b.slot_chunks.push_back(std::move(chunk));
  b.free_stack = std::move(stack);
  b.free_top += add;
  b.slot_capacity += add;
  b.slot_grows++;
}

namespace {

uint64_t kd_avail(const KdBuild& b) { return b.pool.capacity() - b.pool.footprint(); }


// Rough need of the next large iteration: per ref its four flags, child ref lists and pending
// refs (boxes are read from the slots in place), per node the split and child records, plus
// room for new pending roots; with binned SAH also the bin counts of every piece of refs and
// of every node.
uint64_t kd_large_need(const KdBuild& b) {
  const uint64_t hist_bytes = 6ull * b.opt.large_node_sah_bins * sizeof(uint32_t);
  const uint64_t pieces = b.large_ref_count / kKdBoxPiece + b.large_count;
  return b.large_ref_count * (16 + 2 * 8 + 2 * 4 + 4) + b.large_count * (12 + 8 + 2 * 16 + 8 + 2 * sizeof(KdTask)) +
         (pieces + b.large_count) * hist_bytes + 65536;
}

// Small node stage workers (KdTreeOptions::workers). A stage's batch is cut into contiguous
// shares, one per worker; on one device (or the CPU backend) the workers run one after
// another in share order, each through kd_small_stage on the front of the pending queue, so
// the pool is shared and the shares are simply consecutive calls. The tree does not depend
// on the cut: every root's subtree depends only on the root (see the file comment).
struct KdWorkers {
  uint64_t count = 1;
  uint64_t shares = 0;           // shares run (successfully)
  uint64_t max_share_roots = 0;  // the largest share, in roots
  uint64_t stopped_shares = 0;   // later shares left for the next stage after a rollback
};

// Runs one share: the first R pending roots (MR refs). On PoolExhausted the share is rolled
// back and halved. Returns the roots it processed; fewer than R after a rollback (the rest
// stays pending). A one-root share that does not fit throws, unless `may_stop` (an earlier
// share of the stage made progress): then it is rolled back and 0 is returned.
uint64_t kd_run_share(KdBuild& b, KdWorkers& w, uint64_t R, uint64_t MR, bool may_stop) {
  const uint64_t asked = R;
  while (true) {
    const uint64_t nodes0 = b.node_count, leaves0 = b.leaf_count;
    const KdMeasureSums measures0 = b.measures;
    const size_t nb0 = b.node_blocks.size(), lb0 = b.leaf_blocks.size(), pb0 = b.pool.block_count();
    const size_t lowb0 = b.low_blocks.size();
    const uint64_t fp0 = b.pool.footprint();
    b.peak_seen = b.pool_peak();
    b.pool.reset_high_water();
    uint64_t exact = 0;  // before the stage pops the roots from the queue
    for (uint64_t i = 0; i < R; ++i) exact += kd_root_exact(b.pend_counts[i], b.pend_cands[i]);
    auto t0 = kd_clock::now();
    try {
      kd_small_stage(b, R, MR);
    } catch (const PoolExhausted& e) {
      b.small_ms += kd_ms_since(t0);
      b.peak_seen = b.pool_peak();
      b.node_count = nodes0;
      b.leaf_count = leaves0;
      b.measures = measures0;
      b.node_blocks.resize(nb0);
      b.leaf_blocks.resize(lb0);
      b.pool.release_blocks_to(pb0);
      for (size_t k = lowb0; k < b.low_blocks.size(); ++k) b.pool.deallocate(b.low_blocks[k]);
      b.low_blocks.resize(lowb0);
      if (e.injected) throw;
      if (R == 1) {
        if (!may_stop) throw;
        b.rollbacks++;
        return 0;
      }
      b.rollbacks++;
      // Retry with the first half of the share's roots.
      uint64_t R2 = R / 2, MR2 = 0;
      for (uint64_t i = 0; i < R2; ++i) MR2 += b.pend_counts[i];
      R = R2;
      MR = MR2;
      continue;
    }
    b.small_ms += kd_ms_since(t0);
    w.shares++;
    w.max_share_roots = std::max(w.max_share_roots, R);
    uint64_t used = b.pool.high_water() - fp0;
    b.peak_seen = b.pool_peak();
    if (!b.opt.freeze_estimator) {
      double per_root = used > exact ? double(used - exact) / double(R) : 0.0;
      b.factor = per_root * 1.25 + 256;  // margin for stages whose roots differ
    }
    return R < asked ? R : asked;
  }
}

// Runs one small node stage: takes as many pending roots (oldest first, at least one) as
// `workers` pools of the current free size could hold, cuts them into at most `workers`
// contiguous shares of about equal estimated need, each within one pool's free size, and
// runs the shares in order. After a share had to be halved the stage ends there: the queue
// is consumed from its front, so the rest of the stage waits for the next one.
//
// Frugal (the rerun that measures the smallest bound): the roots that fit below the pool's
// high-water mark so far, or within 1/kKdFrugalSlack of it, at least one. The peak is then what
// one root per stage would give (a stage that fits under the mark cannot raise it, bar the
// estimate's error, which the caller's verification absorbs), or at most that much more, in far
// fewer stages. One root per stage ran a round of launches and host reads per small root; with
// the mark alone, a build whose output keeps the footprint at the mark still ran one root a
// stage (19,235 stages for 20k slivers).
constexpr uint64_t kKdFrugalSlack = 64;

void kd_run_small_stage(KdBuild& b, KdWorkers& w) {
  const uint64_t W = b.frugal ? 1 : std::max<uint64_t>(1, w.count);
  const uint64_t peak = b.pool_peak();  // the pool's own mark restarts with every share
  const uint64_t headroom =
      std::max(peak > b.pool.footprint() ? peak - b.pool.footprint() : 0, peak / kKdFrugalSlack);
  const double avail = double(b.frugal ? headroom : kd_avail(b));
  uint64_t R = 0;
  double need = 0;
  for (uint64_t i = 0; i < b.pend_counts.size(); ++i) {
    double add = double(kd_root_exact(b.pend_counts[i], b.pend_cands[i])) + b.factor;
    if (R > 0 && need + add > double(W) * avail) break;
    need += add;
    ++R;
  }
  std::vector<uint64_t> share_roots, share_refs;
  {
    const double target = need / double(W);
    double cur = 0;
    uint64_t cnt = 0, refs = 0;
    for (uint64_t i = 0; i < R; ++i) {
      const uint32_t n = b.pend_counts[i];
      const double add = double(kd_root_exact(n, b.pend_cands[i])) + b.factor;
      if (cnt > 0 && (cur + add > avail || cur >= target)) {
        share_roots.push_back(cnt);
        share_refs.push_back(refs);
        cur = 0;
        cnt = refs = 0;
        if (share_roots.size() == W) break;  // the remaining roots wait for the next stage
      }
      cur += add;
      ++cnt;
      refs += n;
    }
    if (cnt > 0) {
      share_roots.push_back(cnt);
      share_refs.push_back(refs);
    }
  }
  b.small_stages++;
  for (size_t k = 0; k < share_roots.size(); ++k) {
    const uint64_t done = kd_run_share(b, w, share_roots[k], share_refs[k], k > 0);
    if (done < share_roots[k]) {
      w.stopped_shares += share_roots.size() - k - 1;
      break;
    }
  }
}

void kd_progress(const KdBuild& b, uint64_t total_refs) {
  if (!b.opt.progress || total_refs == 0) return;
  double remaining = double(b.large_ref_count + (b.pref_tail - b.pref_head));
  double f = 1.0 - remaining / std::max(remaining, double(total_refs));
  b.opt.progress("kd-tree", std::min(1.0, std::max(0.0, f)));
}

// The pending roots' estimated need: their exact precomputed size plus `factor` per root.
double kd_pending_estimate(const KdBuild& b) {
  return double(b.pend_exact) + b.factor * double(b.pend_counts.size());
}

// Whether growing the slots for `needed` clipped triangles leaves room for the pending roots'
// estimated need and the next large iteration's.
bool kd_slots_affordable(const KdBuild& b, uint64_t needed) {
  return kd_pending_estimate(b) + double(kd_large_need(b)) + double(kd_slot_growth_bytes(b, needed)) <=
         double(kd_avail(b));
}

void kd_schedule(KdBuild& b, KdWorkers& w, uint64_t total_refs) {
  while (true) {
    if (b.large_count > 0) {
      if (b.pending() > 0) {
        if (b.frugal) {
          while (b.pending() > 0) kd_run_small_stage(b, w);
        } else if (kd_pending_estimate(b) + double(kd_large_need(b)) > double(kd_avail(b))) {
          kd_run_small_stage(b, w);
        }
      }
      uint64_t needed = 0;
      bool done;
      auto t0 = kd_clock::now();
      try {
        done = kd_large_iteration(b, needed);
      } catch (const PoolExhausted& e) {
        b.large_ms += kd_ms_since(t0);
        if (e.injected || b.pending() == 0) throw;
        kd_run_small_stage(b, w);  // frees slots and memory; then retry the iteration
        continue;
      }
      b.large_ms += kd_ms_since(t0);
      if (!done) {
        // Out of slots: a small node stage frees some, unless the pool can afford more slots
        // beside the pending roots and the retried iteration (as an unbounded build can),
        // which keeps the roots together for one wide stage.
        if (b.pending() > 0 && !kd_slots_affordable(b, needed)) {
          ++b.slot_stages;
          kd_run_small_stage(b, w);
        } else {
          kd_grow_slots(b, needed);
        }
        continue;
      }
      kd_progress(b, total_refs);
    } else if (b.pending() > 0) {
      kd_run_small_stage(b, w);
      kd_progress(b, total_refs);
    } else {
      break;
    }
  }
}

// Block size: 4 MB as in the paper, smaller for small scenes so that one block is not most
// of the footprint (at least 64 KB, about 4 bytes per triangle).
uint64_t kd_block_bytes(uint64_t n) {
  uint64_t b = 64 << 10;
  while (b < (4ull << 20) && b < n * 4) b <<= 1;
  return b;
}

// "Unbounded" means all the backend can give, but reserving all of a GPU's memory costs more
// than a small build itself (cudaMalloc of tens of GB). An unbounded build therefore first
// reserves a generous size (1 KiB per triangle + 256 MiB, about twice the peaks measured) and
// only on exhaustion retries with everything; the tree is the same either way.
uint64_t kd_unbounded_first_try(uint64_t n) {
  uint64_t all = unbounded_bytes();  // after the scene's upload
  uint64_t sized = n * 1024 + (256ull << 20);
  return sized < all ? sized : all;
}

// The pool of one build: `limit` bytes (0: all the backend can give), or an unbounded build's
// first try (kd_unbounded_first_try, sized once the scene is uploaded).
struct KdPoolSize {
  uint64_t limit = 0;
  bool sized_first_try = false;
};

// One build in a pool of that size; frugal: small node stages kept within 1/64 of the peak, peak_out: the pool's
// high-water.
KdTree kd_build_once(const MeshView& mesh, const KdTreeOptions& opt, KdPoolSize size, bool frugal, uint64_t* peak_out) {
  auto t_start = kd_clock::now();
  Context ctx;
  Timings timings;
  ctx.timings = &timings;
  ctx.profile = opt.profile;
  const uint64_t n = mesh.num_triangles;
  // The scene is uploaded before the pool is reserved: an unbounded pool takes what the device
  // has free, which must not include the room the upload needs.
  SceneArrays scene(ctx, mesh);
  const double upload_ms = kd_ms_since(t_start);
  const auto t_reserve = kd_clock::now();
  const uint64_t limit = size.sized_first_try ? kd_unbounded_first_try(n) : size.limit;
  MemoryPool pool(reserve_backend_memory(limit), kd_block_bytes(n));
  const double reserve_ms = kd_ms_since(t_reserve);
  ctx.pool = &pool;
  if (opt.fail_allocation >= 0) pool.fail_allocation(opt.fail_allocation);
  KdBuild b(ctx, pool, opt);
  b.tris = TriangleArrays{scene.vertices(), scene.indices(), n};
  b.threshold = opt.large_node_threshold;
  b.frugal = frugal;
  b.factor = opt.small_root_overhead_bytes > 0 ? opt.small_root_overhead_bytes : kKdDefaultRootOverhead;
  const TriangleArrays tris = b.tris;
  KdWorkers workers;
  workers.count = std::max<uint32_t>(1, opt.workers);

  // Valid (non-degenerate) triangles, in id order.
  uint64_t nv = 0;
  {
    Buffer<uint32_t> flags(ctx, n + 1, "kd init: valid flags");
    uint32_t* fl = flags.data();
    parallel_for(ctx, "kd init: degenerate", n + 1, [=] BT_HD(uint64_t i) {
      if (i == n) { fl[i] = 0; return; }
      Vec3 a, bb, cc;
      tris.get(i, a, bb, cc);
      fl[i] = triangle_is_degenerate(a, bb, cc) ? 0u : 1u;
    });
    exclusive_scan(ctx, "kd init: scan", fl, fl, n + 1, 0u);
    nv = read_value(ctx, fl + n);
    b.max_depth = kd_depth_limit(opt.max_depth, nv);

    // Static buffers at the low end: slots, free stack, block tables.
    double f = std::max(1.0, opt.clipped_slot_factor);
    uint64_t cap = std::max<uint64_t>(uint64_t(std::ceil(f * double(nv))), nv + 1);
    if (cap > 0xFFFFFFF0ull) throw Error("kd-tree: scene too large for 32-bit slot ids");
    b.slot_chunks.emplace_back(ctx, cap, "kd clipped slots (static)");
    b.slot_table = Buffer<KdSlotChunk>(ctx, kKdMaxSlotChunks - 1, "kd grown slot table");
    b.slots.first = b.slot_chunks[0].data();
    b.slots.first_end = uint32_t(cap);
    b.slots.grown = b.slot_table.data();
    b.slot_capacity = cap;
    b.free_stack = Buffer<uint32_t>(ctx, cap, "kd free-slot stack");
    b.node_table = Buffer<KdNode*>(ctx, 64, "kd node block table");
    b.leaf_table = Buffer<uint32_t*>(ctx, 64, "kd leaf block table");
    b.set_output_block_entries(pool.block_bytes() / sizeof(KdNode), pool.block_bytes() / sizeof(uint32_t));

    // Initial refs: slot j holds the j-th valid triangle, unclipped.
    const KdSlotView slots = b.slots;
    const uint32_t code = triangle_code();
    parallel_for(ctx, "kd init: refs", n, [=] BT_HD(uint64_t i) {
      if (fl[i + 1] == fl[i]) return;
      Vec3 v[3];
      tris.get(i, v[0], v[1], v[2]);
      KdRef r;
      r.box = Aabb::empty();
      for (int q = 0; q < 3; ++q) {
        Vec3 p{canon0(v[q].x), canon0(v[q].y), canon0(v[q].z)};
        r.box.grow(p);
      }
      r.tri = uint32_t(i);
      r.code = code;
      slots[fl[i]] = r;
    });
    uint32_t* fs = b.free_stack.data();
    const uint64_t nfree = cap - nv;
    parallel_for(ctx, "kd init: free slots", nfree, [=] BT_HD(uint64_t i) { fs[i] = uint32_t(cap - 1 - i); });
    b.free_top = nfree;
    b.slots_peak = nv;
  }

  KdTree tree;
  tree.num_triangles = n;
  tree.options = opt;
  tree.options.progress = nullptr;
  Aabb root = Aabb::empty();
  if (nv > 0) {
    Buffer<Aabb> boxes(ctx, nv, "kd init: boxes");
    Aabb* bx = boxes.data();
    const KdSlotView slots = b.slots;
    parallel_for(ctx, "kd init: gather boxes", nv, [=] BT_HD(uint64_t i) { bx[i] = slots[uint32_t(i)].box; });
    root = reduce(ctx, "kd init: root box", bx, nv, Aabb::empty(), AabbMerge());
  }
  tree.bounds = root;
  const double root_area = half_area_double(root);
  b.inv_root_area = root_area > 0 ? 1.0 / root_area : 0.0;
  kd_ensure_nodes(b, 1);
  if (nv == 0) {
    write_value(ctx, static_cast<KdNode*>(b.node_blocks[0]), KdNode::leaf(0, 0));
    b.node_count = 1;
    b.measures = KdMeasureSums::node(root, 0, true, 0, 0.0);
  } else {
    b.node_count = 1;
    KdTask t;
    t.cell = root;
    t.node = 0;
    t.depth = 0;
    t.ref_off = 0;
    t.ref_count = uint32_t(nv);
    t.stalled_axes = 0;
    if (nv > b.threshold) {
      b.large_tasks = Buffer<KdTask>(ctx, 1, "kd large: active nodes");
      b.large_slots = Buffer<uint32_t>(ctx, nv, "kd large: active refs");
      b.large_owner = Buffer<uint32_t>(ctx, nv, "kd large: active ref owners");
      write_value(ctx, b.large_tasks.data(), t);
      uint32_t* s = b.large_slots.data();
      uint32_t* o = b.large_owner.data();
      parallel_for(ctx, "kd init: root refs", nv, [=] BT_HD(uint64_t i) { s[i] = uint32_t(i); o[i] = 0; });
      b.large_count = 1;
      b.large_ref_count = nv;
    } else {
      kd_pending_reserve(b, 1, nv);
      write_value(ctx, b.pend_roots.data(), t);
      uint32_t* s = b.pend_refs.data();
      parallel_for(ctx, "kd init: root refs", nv, [=] BT_HD(uint64_t i) { s[i] = uint32_t(i); });
      b.pend_tail = 1;
      b.pref_tail = nv;
      Buffer<uint32_t> cands(ctx, 1, "kd init: root candidates");
      kd_count_small_candidates(b, 0, 1, cands.data());
      b.pend_push(uint32_t(nv), read_value(ctx, cands.data()));
      b.small_roots = 1;
    }
    ctx.synchronize();
  }
  const double setup_ms = kd_ms_since(t_start);
  if (nv > 0) kd_schedule(b, workers, nv);
  const auto t_copy = kd_clock::now();

  // The tree is complete in the pool (its peak includes it): copy it out of the blocks.
  resize_for_copy(tree.nodes, b.node_count);
  resize_for_copy(tree.leaf_indices, b.leaf_count);
  std::vector<CopySegment> blocks;  // all blocks in one pipelined download
  for (size_t i = 0; i < b.node_blocks.size(); ++i) {
    uint64_t first = i * b.nodes_per_block;
    if (first >= b.node_count) break;
    uint64_t cnt = std::min(b.nodes_per_block, b.node_count - first);
    blocks.push_back({tree.nodes.data() + first, b.node_blocks[i], cnt * sizeof(KdNode)});
  }
  for (size_t i = 0; i < b.leaf_blocks.size(); ++i) {
    uint64_t first = i * b.leaves_per_block;
    if (first >= b.leaf_count) break;
    uint64_t cnt = std::min(b.leaves_per_block, b.leaf_count - first);
    blocks.push_back({tree.leaf_indices.data() + first, b.leaf_blocks[i], cnt * sizeof(uint32_t)});
  }
  copy_segments_to_host(ctx, blocks.data(), blocks.size());
  const double copy_out_ms = kd_ms_since(t_copy);
  uint64_t peak = b.pool_peak();
  if (peak_out) *peak_out = peak;

  const KdMeasureSums& tm = b.measures;
  Stats& st = tree.stats;
  st.backend = backend_label();
  st.set("triangles", double(n));
  st.set("degenerate", double(n - nv));
  st.set("nodes", double(tree.nodes.size()));
  st.set("leaves", double(tm.leaves));
  st.set("empty_leaves", double(tm.empty_leaves));
  st.set("depth", double(tm.depth));
  st.set("max_depth", double(b.max_depth));
  st.set("references", double(tree.leaf_indices.size()));
  st.set("sah_cost", tm.sah(opt.traversal_cost, opt.intersection_cost));
  st.set("build_ms", kd_ms_since(t_start));
  st.set("large_stage_ms", b.large_ms);
  st.set("small_stage_ms", b.small_ms);
  st.set("reserve_ms", reserve_ms);   // the pool's one device reservation
  st.set("setup_ms", setup_ms);       // reservation, scene upload, initial references
  st.set("upload_ms", upload_ms);     // the mesh onto the device (0 for a mesh already there)
  st.set("scene_upload_bytes", double(scene.uploaded_bytes()));
  st.set("copy_out_ms", copy_out_ms);
  st.set("peak_bytes", double(peak));
  st.set("memory_limit", double(opt.memory_limit));  // as asked; 0 = unbounded
  st.set("reserved_bytes", double(pool.capacity()));  // the pool actually reserved (the bound, or the unbounded try)
  st.set("small_node_stages", double(b.small_stages));
  st.set("rollbacks", double(b.rollbacks));
  st.set("workers", double(workers.count));
  st.set("small_node_shares", double(workers.shares));
  st.set("max_share_roots", double(workers.max_share_roots));
  st.set("stopped_shares", double(workers.stopped_shares));  // shares left for a later stage by a rollback
  st.set("small_roots", double(b.small_roots));
  st.set("large_iterations", double(b.large_iterations));
  st.set("large_node_sah_bins", double(opt.large_node_sah_bins));  // 0: spatial median splits
  st.set("exact_leaf_references", opt.exact_leaf_references ? 1.0 : 0.0);
  st.set("forced_leaves", double(b.forced_leaves));
  st.set("clipped_slots", double(b.clipped));
  st.set("clipped_slots_used", double(nv + b.clipped));
  st.set("clipped_slots_peak", double(b.slots_peak));
  st.set("clipped_slot_capacity", double(b.slot_capacity));
  st.set("clipped_slot_grows", double(b.slot_grows));
  st.set("clipped_slot_stages", double(b.slot_stages));  // stages that freed slots instead of growing them
  st.set("estimator_factor", b.factor);
  st.set("block_bytes", double(pool.block_bytes()));
  st.set("pool_allocations", double(pool.allocation_count()));
  if (opt.profile)
    for (auto& kv : timings.ms) st.set("ms." + kv.first, kv.second);
  if (opt.profile)
    for (auto& kv : timings.calls) st.set("calls." + kv.first, double(kv.second));
  if (opt.progress) opt.progress("kd-tree", 1.0);
  return tree;
}

}  // namespace

KdTree build_kdtree(const MeshView& mesh, const KdTreeOptions& options) {
  // A leaf holds each triangle at most once, so this bounds every leaf's count.
  if (mesh.num_triangles >= kKdMaxLeafRefs)
    throw Error("mesh has " + std::to_string(mesh.num_triangles) +
                " triangles; kd-tree leaves count them in 30 bits (at most 2^30 - 1); build a BVH for a scene this large");
  try {
    if (options.memory_limit == 0) {
      try {
        return kd_build_once(mesh, options, {0, true}, false, nullptr);
      } catch (const PoolExhausted& e) {
        if (e.injected) throw;
      }
    }
    return kd_build_once(mesh, options, {options.memory_limit, false}, false, nullptr);
  } catch (const PoolExhausted& e) {
    if (e.injected) throw;
    // Not recoverable by rollback: find the smallest bound this schedule can justify by
    // rerunning in its most frugal mode (kd_run_small_stage) with an unlimited pool.
    uint64_t need = 0;
    std::string how;
    try {
      KdTreeOptions o = options;
      o.fail_allocation = -1;
      o.progress = nullptr;
      kd_build_once(mesh, o, {0, false}, true, &need);
      // The unlimited pool of that rerun never fragments; verify the figure the way the
      // caller will use it (a normal build under that bound) and grow it until it builds.
      bool verified = false;
      for (int attempt = 0; attempt < 8 && !verified; ++attempt) {
        try {
          kd_build_once(mesh, o, {need, false}, false, nullptr);
          verified = true;
        } catch (const PoolExhausted&) {
          need = MemoryPool::bound_for(need + need / 16);
        }
      }
      how = verified ? "measured by a frugal rerun (small node stages kept within 1/64 of the peak) and verified: a bound of that size "
                       "builds, the true minimum may be slightly lower"
                     : "estimated by a frugal rerun (small node stages kept within 1/64 of the peak); not verified";
    } catch (const Error&) {
      need = 0;
      how = "the frugal rerun failed too, so no bound is known";
    }
    std::string limit = options.memory_limit ? format_bytes(options.memory_limit) : std::string("unbounded");
    throw MemoryLimitError("kd-tree build does not fit a memory bound of " + limit + " (" + e.what() +
                               "); it needs " + format_bytes(need) + ", " + how,
                           need);
  }
}

}  // namespace BT_BACKEND
}  // namespace boundtree
