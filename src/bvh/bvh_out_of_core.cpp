// Out-of-core BVH construction (paper Sec. 4). Phase 1 (bvh_phase1.cpp, bvh_phase1_chunked.cpp)
// sorts the primitives, builds the LBVH levels and leaves the splitting nodes, with the
// sorted AABBs in host memory; phase 2 copies contiguous runs of splitting nodes (batches
// sized to the bound) to the device, builds their subtrees with the in-core passes and copies
// them back. Batches are built in order and numbered in order, so the tree is the in-core tree.
#include <algorithm>
#include <future>
#include <memory>
#include <mutex>
#include <utility>
#include <vector>
#if defined(BOUNDTREE_CUDA_BACKEND)
#include <atomic>
#include <exception>
#include <thread>
#endif

#include "api/backend_api.h"
#include "boundtree/errors.h"
#include "bvh/bvh_budget.h"
#include "bvh/bvh_host.h"
#include "bvh/bvh_levels.h"
#include "bvh/bvh_out_of_core.h"
#include "bvh/bvh_prepare.h"
#include "core/host_pages.h"
#include "core/triangle.h"
#include "exec/exec.h"
#include "exec/serial_worker.h"
#include "exec/staged_copy.h"

namespace boundtree {
namespace BT_BACKEND {

namespace {

struct BvhBatch {
  uint64_t j0, j1;  // splitting nodes [j0, j1) of the phase 1 list
  uint64_t rb, re;  // primitive range, gaps of earlier leaves included
};

struct BvhBatchResult {
  // Local ids: 0..k-1 = the batch's splitting nodes. Left uninitialised (a download fills it):
  // zeroing 64 bytes per primitive costs about as much as the copy. Null where the overlapped
  // phase 2 placed the nodes in the tree itself.
  std::unique_ptr<BvhNode[]> nodes;
  uint64_t size = 0;
  BvhTreeMeasures measures;  // the batch's share of the stats
  BvhNode* resize(uint64_t n) {
    nodes.reset(new BvhNode[n]);
    host_prefault(nodes.get(), n * sizeof(BvhNode));
    size = n;
    return nodes.get();
  }
};

// One phase 2 worker. All workers of one device share its pool and run one after another;
// the scheduler gives batches out in order and results are placed by batch index, so the
// tree does not depend on the number of workers.
struct BvhWorker {
  MemoryPool* pool;
  bool profile;
};

// The stats' measures of a finished batch on the device: each node's depth from its splitting
// node's (ph.split_depth), pushed down level by level (`levels`: each level's first local id and
// size; its tiny subtrees' nodes lie between its end and the next level's first id, a parent
// before its children, and are pushed by their root's thread), then one reduction of the sums
// and the deepest node with the tree's unit area.
BvhTreeMeasures bvh_batch_measures(Context& c, const BvhPhase1& ph, const BvhBatch& bt, const BvhNode* nodes,
                                   uint64_t num, const std::vector<std::pair<uint64_t, uint64_t>>& levels) {
  Buffer<uint32_t> depth(c, num, "bvh batch: node depths");
  uint32_t* dp = depth.data();
  copy_to_device(c, dp, ph.split_depth.data() + bt.j0, (bt.j1 - bt.j0) * 4);
  for (size_t l = 0; l < levels.size(); ++l) {
    const uint64_t first = levels[l].first;
    const uint64_t next_first = l + 1 < levels.size() ? levels[l + 1].first : num;
    parallel_for(c, "bvh/batch_depths", levels[l].second, [=] BT_HD(uint64_t i) {
      const BvhNode& n = nodes[first + i];
      if (n.is_leaf()) return;
      dp[n.first] = dp[n.first + 1] = dp[first + i] + 1;
      if (n.first >= next_first) return;  // children in the next level
      for (uint64_t j = n.first, end = n.first + 2; j < end; ++j) {  // a tiny subtree's nodes, in id order
        const BvhNode& m = nodes[j];
        if (m.is_leaf()) continue;
        dp[m.first] = dp[m.first + 1] = dp[j] + 1;
        end += 2;
      }
    });
  }
  const double inv_root = bvh_inv_root_area(ph.root_box);
  return transform_reduce(c, "bvh/batch_measures", num, [=] BT_HD(uint64_t i) {
    BvhTreeMeasures m;
    m.sums = BvhMeasureSums::node(nodes[i], inv_root);
    m.depth = dp[i];
    return m;
  }, BvhTreeMeasures{}, thrust::plus<BvhTreeMeasures>());
}

// Builds the subtrees of batch `bt` whose AABBs and ids are already in `aabb`/`ids` (device);
// `nodes` holds k + 2R nodes. Returns the number of nodes written (local ids); `measures` gets
// the batch's share of the stats.
uint64_t bvh_build_batch_levels(Context& c, const BvhParams& p, const BvhPhase1& ph, const BvhBatch& bt, Aabb* aabb,
                                uint32_t* ids, Aabb* tmp_aabb, uint32_t* tmp_ids, BvhNode* nodes,
                                BvhTreeMeasures& measures) {
  const uint64_t k = bt.j1 - bt.j0;
  BvhLevel lv;
  lv.begin = Buffer<uint32_t>(c, k, "bvh level: node begins");
  lv.count = Buffer<uint32_t>(c, k, "bvh level: node counts");
  std::vector<uint32_t> lb(k);
  for (uint64_t j = 0; j < k; ++j) lb[j] = uint32_t(ph.split_begin[bt.j0 + j] - bt.rb);
  copy_to_device(c, lv.begin.data(), lb.data(), k * 4);
  copy_to_device(c, lv.count.data(), ph.split_count.data() + bt.j0, k * 4);
  lv.size = k;
  lv.depth = p.morton_levels;  // below the LBVH levels (phase 2 has no Morton codes)
  lv.first_id = 0;
  BvhPrims P{aabb, ids, nullptr, tmp_aabb, tmp_ids};
  std::vector<std::pair<uint64_t, uint64_t>> levels;
  const uint64_t num_nodes = bvh_build_levels(c, p, P, std::move(lv), nodes, nullptr, [&](const BvhLevel& l, BvhPrims&) {
    levels.push_back({l.first_id, l.size});
  });
  measures = bvh_batch_measures(c, ph, bt, nodes, num_nodes, levels);
  return num_nodes;
}

void bvh_run_batch(BvhWorker& w, const BvhParams& p, BvhPhase1& ph, const BvhBatch& bt, BvhBatchResult& res,
                   Stats& st) {
  Context c;
  c.pool = w.pool;
  c.profile = w.profile;
  const uint64_t R = bt.re - bt.rb, k = bt.j1 - bt.j0;
  auto t0 = bvh_clock::now();
  Buffer<Aabb> aabb(c, R, "bvh batch: AABBs");
  Buffer<uint32_t> ids(c, R, "bvh batch: ids");
  Buffer<Aabb> tmp_aabb(c, R, "bvh batch: partition scratch AABBs");
  Buffer<uint32_t> tmp_ids(c, R, "bvh batch: partition scratch ids");
  Buffer<BvhNode> nodes(c, k + 2 * R, "bvh batch: nodes");
  copy_to_device(c, aabb.data(), ph.aabb.data() + bt.rb, R * sizeof(Aabb));
  copy_to_device(c, ids.data(), ph.ids.data() + bt.rb, R * 4);
  st.add("bytes_to_device", double(R * (sizeof(Aabb) + 4) + 8 * k));
  st.add("transfer_ms", bvh_ms_since(t0));
  uint64_t num = bvh_build_batch_levels(c, p, ph, bt, aabb.data(), ids.data(), tmp_aabb.data(), tmp_ids.data(),
                                        nodes.data(), res.measures);
  auto t1 = bvh_clock::now();
  copy_to_host(c, res.resize(num), nodes.data(), num * sizeof(BvhNode));
  copy_to_host(c, ph.ids.data() + bt.rb, ids.data(), R * 4);
  st.add("bytes_to_host", double(num * sizeof(BvhNode) + R * 4));
  st.add("transfer_ms", bvh_ms_since(t1));
}

// Greedy contiguous runs of splitting nodes whose primitive range fits `max_prims`.
std::vector<BvhBatch> bvh_plan_batches(const BvhPhase1& ph, uint64_t max_prims) {
  std::vector<BvhBatch> out;
  const uint64_t S = ph.split_begin.size();
  uint64_t j = 0;
  while (j < S) {
    BvhBatch b{j, j + 1, ph.split_begin[j], uint64_t(ph.split_begin[j]) + ph.split_count[j]};
    while (b.j1 < S && uint64_t(ph.split_begin[b.j1]) + ph.split_count[b.j1] - b.rb <= max_prims) {
      b.re = uint64_t(ph.split_begin[b.j1]) + ph.split_count[b.j1];
      ++b.j1;
    }
    out.push_back(b);
    j = b.j1;
  }
  return out;
}

// Rollback of batch b: its two halves (by splitting nodes) go to the front of `work`, in order.
void bvh_push_halves(const BvhPhase1& ph, const BvhBatch& b, std::vector<BvhBatch>& work) {
  const uint64_t mid = (b.j0 + b.j1) / 2;
  const BvhBatch lo{b.j0, mid, b.rb, uint64_t(ph.split_begin[mid - 1]) + ph.split_count[mid - 1]};
  const BvhBatch hi{mid, b.j1, ph.split_begin[mid], b.re};
  work.insert(work.begin(), {lo, hi});
}

// The paper's rollback for batches: try_batch(b) builds b and returns true, or false when it
// did not fit after all (the estimate is exact up to library scratch); such a batch is split
// in two and the halves tried in its place, so batches finish in primitive order.
template <class TryBatch>
void bvh_rollback_loop(const BvhPhase1& ph, std::vector<BvhBatch> work, Stats& st, TryBatch try_batch) {
  while (!work.empty()) {
    const BvhBatch b = work.front();
    work.erase(work.begin());
    if (try_batch(b)) continue;
    st.add("rollbacks", 1);
    bvh_push_halves(ph, b, work);
  }
}

// One planned batch on one worker, rolled back into halves where it does not fit; the parts
// are appended to `batches`/`results` in primitive order.
void bvh_run_planned(BvhWorker& w, const BvhParams& p, BvhPhase1& ph, const BvhBatch& planned,
                     std::vector<BvhBatch>& batches, std::vector<BvhBatchResult>& results, Stats& st) {
  bvh_rollback_loop(ph, {planned}, st, [&](const BvhBatch& b) {
    BvhBatchResult part;
    try {
      bvh_run_batch(w, p, ph, b, part, st);
    } catch (const PoolExhausted& e) {
      if (e.injected || b.j1 - b.j0 < 2) throw;
      return false;
    }
    batches.push_back(b);
    results.push_back(std::move(part));
    return true;
  });
}

// Spans of an out-of-core build; the transfer thread adds to it too.
class BvhTimelineRecorder {
 public:
  explicit BvhTimelineRecorder(bvh_clock::time_point t0) : t0_(t0) {}
  double now_ms() const { return bvh_ms_since(t0_); }
  void add(const char* what, int64_t batch, double start_ms, double bytes) {
    double end = now_ms();
    std::lock_guard<std::mutex> lock(mu_);
    events_.push_back({what, batch, start_ms, end, bytes});
  }
  // Forgets every span recorded after the last one named `what`.
  void drop_after(const char* what) {
    std::lock_guard<std::mutex> lock(mu_);
    for (size_t k = events_.size(); k-- > 0;)
      if (events_[k].what == what) { events_.resize(k + 1); return; }
  }
  std::vector<BvhTimelineEvent> take() {
    std::lock_guard<std::mutex> lock(mu_);
    return std::move(events_);
  }
 private:
  bvh_clock::time_point t0_;
  std::mutex mu_;
  std::vector<BvhTimelineEvent> events_;
};

// Phase 2 on one device with transfers beside building: while batch i builds, a transfer
// thread downloads batch i-1's ids, then its nodes, and batch i+1's primitives go up as soon
// as the ids have left their slot (on a thread of their own where the device's second staging
// can be had, else queued between the two downloads), through
// pinned chunks on streams of their own. Two input slots and two node buffers of the largest
// batch's size alternate; partition scratch is shared (one batch builds at a time). The nodes
// are the largest copy (64 bytes per primitive against 28 up), so they too leave beside the
// next build. Same batches and per-batch work as the serial loop, so the same tree. Pool
// allocations stay on this thread.
void bvh_phase2_pipelined(const BvhParams& p, BvhPhase1& ph, MemoryPool& pool, const BvhOptions& o,
                          const std::vector<BvhBatch>& planned, std::vector<BvhBatch>& batches,
                          std::vector<BvhBatchResult>& results, Stats& st, BvhTimelineRecorder& tl) {
  const double t_setup = tl.now_ms();
  Context c;
  c.pool = &pool;
  c.profile = o.profile;
  // The transfer thread's stream does not wait for the default one: work of a phase 1 attempt
  // given up on pool exhaustion may still write to memory that the slots below reuse.
  c.synchronize();
  const size_t nb = planned.size();
  uint64_t rmax = 0, kmax = 0;
  for (const BvhBatch& b : planned) {
    rmax = std::max(rmax, b.re - b.rb);
    kmax = std::max(kmax, b.j1 - b.j0);
  }
  struct Slot {
    Buffer<Aabb> aabb;
    Buffer<uint32_t> ids;
    Buffer<BvhNode> nodes;
  } slot[2];
  for (size_t s = 0; s < std::min<size_t>(nb, 2); ++s) {
    slot[s].aabb = Buffer<Aabb>(c, rmax, "bvh phase 2: slot AABBs");
    slot[s].ids = Buffer<uint32_t>(c, rmax, "bvh phase 2: slot ids");
    slot[s].nodes = Buffer<BvhNode>(c, kmax + 2 * rmax, "bvh phase 2: slot nodes");
  }
  Buffer<Aabb> tmp_aabb(c, rmax, "bvh batch: partition scratch AABBs");
  Buffer<uint32_t> tmp_ids(c, rmax, "bvh batch: partition scratch ids");
  // The transfer thread copies through the process's staging where it can have it (its pinned
  // chunks outlive the build), else through its own; rollback halves, rare, through a copier
  // of this thread's made when first needed.
  StagingLease lease;
  std::unique_ptr<StagedCopier> own_far(lease.copier() ? nullptr : new StagedCopier());
  StagedCopier& far = lease.copier() ? *lease.copier() : *own_far;
  // Uploads go through the device's second staging on a thread of their own, beside the
  // downloads (the link is full duplex); where it cannot be had they queue with the downloads
  // (on the CPU backend, where a copier costs nothing, they always have their own).
  // BOUNDTREE_DUPLEX_TRANSFERS=0 queues them with the downloads, for profiles to compare.
  const bool duplex = env_count("BOUNDTREE_DUPLEX_TRANSFERS", 1) != 0;
  std::unique_ptr<StagingLease> up_lease(duplex ? new StagingLease(StagingRole::kUploads) : nullptr);
#if defined(BOUNDTREE_CUDA_BACKEND)
  StagedCopier* up = up_lease ? up_lease->copier() : nullptr;
  std::unique_ptr<StagedCopier> own_up;
#else
  std::unique_ptr<StagedCopier> own_up(duplex ? new StagedCopier() : nullptr);
  StagedCopier* up = own_up.get();
#endif
  std::unique_ptr<StagedCopier> own_near;
  auto near = [&]() -> StagedCopier& {
    if (!own_near) own_near.reset(new StagedCopier());
    return *own_near;
  };
  st.set("pinned_staging", far.pinned() ? 1 : 0);
  // The tree's node array (the phase 1 nodes first), filled in batch order as batches finish:
  // a batch's nodes after its splitting nodes go to [next, next + num - k), its splitting
  // nodes to their phase 1 ids, with their links made global on the device before they
  // leave, so no assembly pass runs afterwards. Sized for the most nodes a tree has (2n - 1):
  // address space only (the downloads touch the pages they write; huge pages advised), cut to
  // size on the way out; the capacity stays with the tree's array.
  HostVector<BvhNode>& tree = ph.nodes;
  uint64_t next = tree.size();
  struct CutToSize {
    HostVector<BvhNode>& tree;
    const uint64_t& size;
    ~CutToSize() { tree.resize(size); }
  } cut_to_size{tree, next};
  tree.resize(std::max<uint64_t>(next, 2 * ph.n));
  host_advise_huge_pages(tree.data() + next, (tree.size() - next) * sizeof(BvhNode));
  // The pages the next two batches' nodes will fill are faulted in on a quarter of the host
  // cores while the GPU builds, so that their downloads copy at the DMA's pace rather than
  // the page faults'. A batch's node count is guessed from the nodes per primitive so far
  // (one to start with: 1.02 on terrain 8M), with a tenth more. Pages populated past the
  // tree's end (up to a tenth of two batches' nodes, more where the first guess is high) stay
  // with its array's capacity.
  HostPopulateAhead tree_ahead(host_helper_threads(4));
  const uint64_t first_placed = next;
  uint64_t populated = next, placed_prims = 0;
  auto populate_ahead = [&](size_t i) {
    uint64_t prims = 0;
    for (size_t j = i; j < std::min(nb, i + 2); ++j) prims += planned[j].re - planned[j].rb;
    const double per_prim = placed_prims ? double(next - first_placed) / double(placed_prims) : 1.0;
    const uint64_t want = std::min<uint64_t>(tree.size(), next + uint64_t(1.1 * per_prim * double(prims)) + 1024);
    if (want <= populated) return;
    tree_ahead.add(tree.data() + populated, (want - populated) * sizeof(BvhNode));
    populated = want;
  };
  // Makes the links of batch b's `num` nodes in slot i global (leaves: + the batch's first
  // primitive; inner nodes: the placement above, as no node's children are splitting nodes)
  // and returns where its nodes after the splitting ones go.
  auto place = [&](size_t i, const BvhBatch& b, uint64_t num) -> uint64_t {
    const uint64_t k = b.j1 - b.j0, base = next;
    if (base + (num - k) > tree.size()) throw Error("out-of-core BVH: batch nodes overflow the tree's node array");
    BvhNode* nd = slot[i & 1].nodes.data();
    const uint32_t first_prim = uint32_t(b.rb);
    parallel_for(c, "bvh/batch_links", num, [=] BT_HD(uint64_t l) {
      BvhNode& n = nd[l];
      if (n.is_leaf()) n.first += first_prim;
      else n.first = uint32_t(base + n.first - k);
    });
    c.synchronize();  // the transfer thread's stream does not wait for this one
    next += num - k;
    placed_prims += b.re - b.rb;
    return base;
  };
  // Batch b's primitives into slot i & 1, and its ids back, through `copier`, as timeline spans.
  auto copy_in = [&](StagedCopier& copier, size_t i, const BvhBatch& b) {
    const uint64_t R = b.re - b.rb;
    double t = tl.now_ms();
    copier.to_device(slot[i & 1].aabb.data(), ph.aabb.data() + b.rb, R * sizeof(Aabb));
    copier.to_device(slot[i & 1].ids.data(), ph.ids.data() + b.rb, R * 4);
    tl.add("upload", int64_t(i), t, double(R * (sizeof(Aabb) + 4) + 8 * (b.j1 - b.j0)));
  };
  // Batch b's ids (built in slot i & 1) back to the host.
  auto copy_out_ids = [&](StagedCopier& copier, size_t i, const BvhBatch& b) {
    const double t = tl.now_ms();
    copier.to_host(ph.ids.data() + b.rb, slot[i & 1].ids.data(), (b.re - b.rb) * 4);
    tl.add("download ids", int64_t(i), t, double((b.re - b.rb) * 4));
  };
  // Batch b's placed nodes (built in slot i & 1) into the tree.
  auto copy_out_nodes = [&](StagedCopier& copier, size_t i, const BvhBatch& b, uint64_t num, uint64_t base) {
    const uint64_t k = b.j1 - b.j0;
    const double t = tl.now_ms();
    std::vector<BvhNode> roots(k);
    const BvhNode* nodes = slot[i & 1].nodes.data();
    const CopySegment segs[2] = {{tree.data() + base, nodes + k, (num - k) * sizeof(BvhNode)},
                                 {roots.data(), nodes, k * sizeof(BvhNode)}};
    copier.to_host(segs, 2);
    for (uint64_t l = 0; l < k; ++l) tree[ph.split_ids[b.j0 + l]] = roots[l];
    tl.add("download nodes", int64_t(i), t, double(num * sizeof(BvhNode)));
  };
  // Declared after the buffers and the copy lambdas its tasks call: destroyed first, so
  // tasks still queued (when a build throws) finish before what they use.
  SerialWorker transfers;
  SerialWorker up_worker;  // idle where uploads queue with the downloads
  st.set("duplex_transfers", up ? 1 : 0);
  std::vector<std::shared_future<void>> ids_out(nb);
  // Batch i's primitives into slot i & 1; `slot_free` (batch i - 2's ids download, if any) is
  // awaited first, as the slot's inputs still hold those ids until then.
  auto upload = [&](size_t i, std::shared_future<void> slot_free = {}) {
    if (!up) return transfers.submit([&, i] { copy_in(far, i, planned[i]); });
    return up_worker.submit([&, i, slot_free] {
      if (slot_free.valid()) slot_free.get();  // rethrows that download's failure
      copy_in(*up, i, planned[i]);
    });
  };
  // Builds batch b from slot i & 1 into that slot's nodes; 0 when the pool ran out.
  auto build = [&](size_t i, const BvhBatch& b, BvhTreeMeasures& measures) -> uint64_t {
    double t = tl.now_ms();
    uint64_t num = 0;
    try {
      num = bvh_build_batch_levels(c, p, ph, b, slot[i & 1].aabb.data(), slot[i & 1].ids.data(), tmp_aabb.data(),
                                   tmp_ids.data(), slot[i & 1].nodes.data(), measures);
    } catch (const PoolExhausted& e) {
      // Kernels launched before the failed allocation may still write this slot: let them
      // finish before the slot is refilled from another stream.
      try { c.synchronize(); } catch (...) {}
      if (e.injected || b.j1 - b.j0 < 2) throw;
      tl.add("build (rolled back)", int64_t(i), t, 0);
      return 0;
    }
    tl.add("build", int64_t(i), t, 0);
    return num;
  };
  // A built batch b (`num` nodes in slot i & 1) placed in the tree and recorded; returns where
  // its nodes after the splitting ones go, for its download.
  auto keep = [&](size_t i, const BvhBatch& b, uint64_t num, BvhBatchResult&& res) -> uint64_t {
    const uint64_t base = place(i, b, num);
    res.size = num;  // placed: no node buffer of its own
    batches.push_back(b);
    results.push_back(std::move(res));
    return base;
  };
  std::vector<std::future<void>> uploaded(nb), downloaded(nb);
  st.set("phase2_setup_ms", tl.now_ms() - t_setup);  // slots, staging and the tree's array, before the first upload
  for (size_t i = 0; i < std::min<size_t>(nb, 2); ++i) uploaded[i] = upload(i);
  populate_ahead(0);
  uint64_t done = 0;
  for (size_t i = 0; i < nb; ++i) {
    uploaded[i].get();  // rethrows a failed copy
    // Slot i & 1's ids and nodes (batch i - 2) have left before batch i builds into it: its
    // upload waited for the ids only, so this waits for the nodes; a failed copy is rethrown.
    if (i >= 2 && ids_out[i - 2].valid()) ids_out[i - 2].get();
    if (i >= 2 && downloaded[i - 2].valid()) downloaded[i - 2].get();
    BvhBatchResult res;
    if (uint64_t num = build(i, planned[i], res.measures)) {
      const uint64_t base = keep(i, planned[i], num, std::move(res));
      // The ids leave first: then the slot's inputs can take batch i + 2's primitives while
      // the nodes (a buffer the upload does not write) leave after it. Batch i + 2 then waits
      // for no node download of batch i before its upload, only before its build.
      ids_out[i] = transfers.submit([&, i] { copy_out_ids(far, i, planned[i]); }).share();
      if (i + 2 < nb) uploaded[i + 2] = upload(i + 2, ids_out[i]);
      downloaded[i] = transfers.submit([&, i, num, base] { copy_out_nodes(far, i, planned[i], num, base); });
    } else {
      // Rollback: halves, one after another in the same slot, copied on this thread. The host
      // ids of this batch are still the inputs.
      st.add("rollbacks", 1);
      std::vector<BvhBatch> halves;
      bvh_push_halves(ph, planned[i], halves);
      bvh_rollback_loop(ph, std::move(halves), st, [&](const BvhBatch& b) {
        copy_in(near(), i, b);
        BvhBatchResult part;
        const uint64_t num = build(i, b, part.measures);  // throws when b is one splitting node
        if (!num) return false;
        const uint64_t base = keep(i, b, num, std::move(part));
        copy_out_ids(near(), i, b);
        copy_out_nodes(near(), i, b, num, base);
        return true;
      });
      if (i + 2 < nb) uploaded[i + 2] = upload(i + 2);  // the halves' ids have left the slot
    }
    if (i + 1 < nb) populate_ahead(i + 1);
    done += planned[i].re - planned[i].rb;
    if (o.progress) o.progress("bvh", double(done) / double(std::max<uint64_t>(ph.n, 1)));
  }
  for (size_t i = 0; i < nb; ++i) {
    if (ids_out[i].valid()) ids_out[i].get();
    if (downloaded[i].valid()) downloaded[i].get();
  }
}

#if defined(BOUNDTREE_CUDA_BACKEND)
// Phase 2 on several GPUs (not run: no multi-GPU machine was available; see docs/multi-gpu.md).
// Worker w runs on device w and takes the planned batches i with i % workers == w, as the
// one-device scheduler hands them out; the worker on the calling thread's device uses the
// build's pool, the others reserve a pool of the same bound on their own device. Workers
// read the phase 1 arrays and write disjoint ranges of `ph.ids`; their results are stored
// per planned batch and concatenated in batch order, so the tree is the one-device tree.
void bvh_phase2_multi_gpu(const BvhParams& p, BvhPhase1& ph, MemoryPool& pool, const BvhOptions& o,
                          const std::vector<BvhBatch>& planned, std::vector<BvhBatch>& batches,
                          std::vector<BvhBatchResult>& results, Stats& st) {
  const size_t nw = size_t(std::max(1, o.workers));
  int home = 0;
  BT_CUDA_CHECK(cudaGetDevice(&home));
  std::vector<std::vector<BvhBatch>> part_b(planned.size());
  std::vector<std::vector<BvhBatchResult>> part_r(planned.size());
  std::vector<Stats> wst(nw);
  std::vector<uint64_t> wpeak(nw, 0);
  std::vector<std::exception_ptr> errors(nw);
  std::atomic<bool> failed{false};
  std::mutex progress_mu;
  uint64_t done = 0;
  std::vector<std::thread> threads;
  threads.reserve(nw);
  for (size_t w = 0; w < nw; ++w) {
    threads.emplace_back([&, w] {
      try {
        BT_CUDA_CHECK(cudaSetDevice(int(w)));
        std::unique_ptr<MemoryPool> own;
        MemoryPool* wp = &pool;
        if (int(w) != home) {
          own.reset(new MemoryPool(reserve_backend_memory(pool.capacity())));
          wp = own.get();
        }
        BvhWorker wk{wp, o.profile};
        for (size_t i = w; i < planned.size() && !failed.load(); i += nw) {
          bvh_run_planned(wk, p, ph, planned[i], part_b[i], part_r[i], wst[w]);
          if (o.progress) {
            std::lock_guard<std::mutex> lock(progress_mu);
            done += planned[i].re - planned[i].rb;
            o.progress("bvh", double(done) / double(std::max<uint64_t>(ph.n, 1)));
          }
        }
        if (own) wpeak[w] = own->high_water();
      } catch (...) {
        errors[w] = std::current_exception();
        failed.store(true);
      }
    });
  }
  for (auto& t : threads) t.join();
  BT_CUDA_CHECK(cudaSetDevice(home));
  for (auto& e : errors)
    if (e) std::rethrow_exception(e);
  for (size_t i = 0; i < planned.size(); ++i) {
    for (auto& b : part_b[i]) batches.push_back(b);
    for (auto& r : part_r[i]) results.push_back(std::move(r));
  }
  for (const Stats& s : wst)
    for (const auto& kv : s.values) st.add(kv.first, kv.second);
  st.set("phase2_devices", double(nw));
  st.set("phase2_other_devices_peak_bytes", double(*std::max_element(wpeak.begin(), wpeak.end())));
}
#endif

// Transfer totals of the overlapped schedule, and how much transfer time ran beside builds.
void bvh_timeline_stats(const std::vector<BvhTimelineEvent>& ev, Stats& st) {
  double hidden = 0, busy = 0, built = 0;
  for (const BvhTimelineEvent& e : ev) {
    const bool up = e.what == "upload", down = e.what.rfind("download", 0) == 0;
    if (up) st.add("bytes_to_device", e.bytes);
    if (down) st.add("bytes_to_host", e.bytes);
    if (e.what.rfind("build", 0) == 0) built += e.end_ms - e.start_ms;
    if (!up && !down) continue;
    busy += e.end_ms - e.start_ms;
    for (const BvhTimelineEvent& b : ev)
      if (b.what.rfind("build", 0) == 0)
        hidden += std::max(0.0, std::min(e.end_ms, b.end_ms) - std::max(e.start_ms, b.start_ms));
  }
  st.add("transfer_ms", busy);
  st.set("transfer_hidden_ms", hidden);
  st.set("phase2_build_ms", built);
}

}  // namespace

Bvh bvh_build_out_of_core(const MeshView& mesh, const BvhParams& p, MemoryPool& pool, const BvhOptions& o,
                          Timings* timings, Stats& st) {
  const uint64_t bound = pool.capacity();
  const uint64_t nt = mesh.num_triangles;
  const uint64_t min_batch = std::min<uint64_t>(std::max<uint64_t>(nt, 1), 4096);
  int nw = std::max(1, o.workers);
  bool multi_gpu = false;
#if defined(BOUNDTREE_CUDA_BACKEND)
  // Several GPUs: one host thread per worker, worker w on device w with a pool of its own.
  // Only where every worker has a device; otherwise the workers share this device below.
  multi_gpu = nw > 1 && device_count() >= nw;
#endif
  // Overlap needs a second input slot and node buffer: smaller batches, so only where they stay useful.
  bool pipelined = o.overlap_transfers && nw == 1 && bvh_max_batch_prims(bound, p.bins, true) >= min_batch;
  uint64_t max_prims = bvh_max_batch_prims(bound, p.bins, pipelined);
  // Testing knob: batches planned larger than the estimate allows, to exercise the rollbacks.
  if (o.phase2_max_prims) max_prims = o.phase2_max_prims;
  if (max_prims < min_batch) {
    const uint64_t need = MemoryPool::bound_for(bvh_batch_bytes(min_batch, min_batch, p.bins));
    throw MemoryLimitError("memory_limit of " + format_bytes(o.memory_limit ? o.memory_limit : bound) +
                               " is too small for an out-of-core BVH build: " +
                               "a batch of " + std::to_string(min_batch) + " primitives needs " + format_bytes(need),
                           need);
  }
  auto t0 = bvh_clock::now();
  BvhTimelineRecorder tl(t0);
  BvhPhase1 ph;
  const uint64_t sn = o.splitting_nodes;
  // All primitives at once where the estimate says they fit, else a chunk at a time; what
  // does not fit after all (library scratch beyond the estimate) falls to half the chunk.
  auto attempt = [&](auto&& run) {
    try {
      ph = run();
      return true;
    } catch (const PoolExhausted& e) {
      if (e.injected) throw;
      st.add("phase1_retries", 1);
      return false;
    }
  };
  bool phase1_done =
      bvh_phase1_bytes(nt) <= bound && attempt([&] { return bvh_phase1(mesh, p, pool, sn, max_prims, timings); });
  uint64_t chunk = o.phase1_chunk_tris ? o.phase1_chunk_tris : bvh_phase1_chunk_tris(bound, mesh);
  for (chunk = std::min(chunk, nt); !phase1_done && chunk >= std::min(nt, kBvhPhase1MinChunk); chunk /= 2)
    phase1_done = attempt([&] { return bvh_phase1_chunked(mesh, p, pool, chunk, sn, max_prims, timings, o.progress); });
  uint64_t host_pool_peak = 0;
  if (!phase1_done) {
    // Not even a chunk fits the bound: phase 1 runs on the host, in host memory outside the
    // bound, with the CPU backend's passes (same code, same tree). A device mesh is copied
    // to host memory for it.
    Mesh host_copy;
    MeshView host_mesh = mesh;
    if (mesh.on_device) {
#if !defined(BOUNDTREE_CUDA_BACKEND)
      require_host_mesh(mesh, "the CPU backend");
#endif
      host_copy.vertices.resize(mesh.num_vertices * 3);
      host_copy.indices.resize(mesh.num_triangles * 3);
      Context c;
      copy_to_host(c, host_copy.vertices.data(), mesh.vertices, host_copy.vertices.size() * sizeof(float));
      copy_to_host(c, host_copy.indices.data(), mesh.indices, host_copy.indices.size() * sizeof(uint32_t));
      host_mesh = host_copy.view();
      st.add("bytes_to_host", double((host_copy.vertices.size() + host_copy.indices.size()) * 4));
    }
    MemoryPool host_pool(reserve_host_memory(cpu::unbounded_bytes()));
    ph = cpu::bvh_phase1(host_mesh, p, host_pool, sn, max_prims, timings);
    host_pool_peak = host_pool.high_water();
  }
  st.set("phase1_on_host", phase1_done ? 0 : 1);
  st.set("host_peak_bytes", double(std::max<uint64_t>(host_pool_peak, ph.host_scratch_bytes)));
  tl.add("phase1", -1, 0.0, ph.bytes_to_host);
  st.add("bytes_to_host", ph.bytes_to_host);
  st.set("scene_upload_bytes", ph.scene_upload_bytes);
  bvh_phase1_depths(ph);
  st.set("phase1_ms", bvh_ms_since(t0));
  st.set("splitting_nodes", double(ph.split_begin.size()));
  st.set("phase1_chunks", double(ph.phase1_chunks));
  auto t1 = bvh_clock::now();
  const uint64_t top_nodes = ph.nodes.size();  // phase 2 may append to ph.nodes
  const std::vector<BvhBatch> planned = bvh_plan_batches(ph, max_prims);
  std::vector<BvhBatch> batches;
  std::vector<BvhBatchResult> results;
  st.set("overlap_transfers", pipelined && !multi_gpu ? 1 : 0);
#if defined(BOUNDTREE_CUDA_BACKEND)
  if (multi_gpu) bvh_phase2_multi_gpu(p, ph, pool, o, planned, batches, results, st);
#endif
  if (!multi_gpu && pipelined) {
    const Stats before = st;
    try {
      bvh_phase2_pipelined(p, ph, pool, o, planned, batches, results, st, tl);
    } catch (const PoolExhausted& e) {
      // The two input slots and node buffers did not fit (only with batches planned past the estimate): the
      // in-line schedule, whose per-batch rollback splits what does not fit. Nothing was
      // written back yet (no batch finished); its stats and spans are dropped.
      if (e.injected || !batches.empty()) throw;
      pipelined = false;
      st = before;
      st.set("overlap_transfers", 0);
      tl.drop_after("phase1");
    }
  }
  if (!multi_gpu && !pipelined) {
    std::vector<BvhWorker> workers(size_t(nw), BvhWorker{&pool, o.profile});
    uint64_t done = 0;
    for (size_t i = 0; i < planned.size(); ++i) {
      BvhWorker& w = workers[i % size_t(nw)];
      double t = tl.now_ms();
      bvh_run_planned(w, p, ph, planned[i], batches, results, st);
      tl.add("upload, build, download", int64_t(i), t, 0);
      done += planned[i].re - planned[i].rb;
      if (o.progress) o.progress("bvh", double(done) / double(std::max<uint64_t>(ph.n, 1)));
    }
  }
  st.set("workers", double(nw));
  st.set("batches", double(batches.size()));
  // Assemble: phase 1 nodes keep their ids; each batch's new nodes are appended in batch order
  // (the overlapped schedule placed them already).
  const auto t_assemble = bvh_clock::now();
  Bvh t;
  BvhArrays& out = t.edit();
  out.nodes = std::move(ph.nodes);
  std::vector<BvhBatchNodes> parts;
  for (size_t i = 0; i < batches.size(); ++i)
    if (results[i].nodes)
      parts.push_back({results[i].nodes.get(), results[i].size, batches[i].j0, batches[i].j1 - batches[i].j0, batches[i].rb});
  bvh_assemble_batches(out.nodes, ph.split_ids, parts);
  bvh_fill_lbvh_boxes(ph, out.nodes);
  out.prim_indices = std::move(ph.ids);
  free_in_background(std::move(ph.aabb));  // the primitives' boxes, done with
  // The serial schedules' join of the batches' nodes, or (overlapped schedule, nodes placed
  // already) only the LBVH boxes and the arrays' moves.
  st.set("assemble_ms", bvh_ms_since(t_assemble));
  // The stats: the batches' shares, summed on the device, and the top's (no walk of the tree).
  const auto t_measures = bvh_clock::now();
  BvhTreeMeasures m = bvh_phase1_measures(ph, top_nodes, out.nodes, bvh_inv_root_area(ph.root_box));
  for (const BvhBatchResult& r : results) m = m + r.measures;
  bvh_set_tree_stats(st, m.sums, out.nodes.size(), m.depth, mesh.num_triangles - ph.n, o);
  st.set("measures_ms", bvh_ms_since(t_measures));
  st.set("phase2_ms", bvh_ms_since(t1));
  t.timeline = tl.take();
  if (pipelined && !multi_gpu) bvh_timeline_stats(t.timeline, st);
  return t;
}

}  // namespace BT_BACKEND
}  // namespace boundtree
