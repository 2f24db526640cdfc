// The hybrid BVH builder (Lauterbach et al. 2009) inside a memory bound: the in-core build and
// the entry point that picks it or the out-of-core build (bvh_out_of_core.cpp). Both run the
// same per-level passes of bvh_levels.h, so they build the same tree; only node numbering
// differs (the digest is canonical).
#include <algorithm>
#include <cstring>
#include <memory>
#include <vector>

#include "api/backend_api.h"
#include "boundtree/errors.h"
#include "bvh/bvh_budget.h"
#include "bvh/bvh_host.h"
#include "bvh/bvh_levels.h"
#include "bvh/bvh_measures.h"
#include "bvh/bvh_on_backend.h"
#include "bvh/bvh_out_of_core.h"
#include "bvh/bvh_prepare.h"
#include "core/host_pages.h"
#include "core/triangle.h"
#include "trace/ray_arrays.h"
#include "trace/resident_tree.h"
#include "exec/exec.h"

namespace boundtree {
namespace BT_BACKEND {

namespace {

BvhParams bvh_params(const BvhOptions& o, uint64_t nt) {
  BvhParams p;
  p.ct = o.traversal_cost;
  p.ci = o.intersection_cost;
  p.bins = o.bins;
  p.max_leaf = o.max_leaf_size;
  p.morton_levels = o.morton_levels ? o.morton_levels : bvh_auto_morton_levels(nt);
  return p;
}

// The finished tree's arrays, allocated beside the pool from the same bound (bvh_output_bytes)
// so that they outlive it: on CUDA they stay on the GPU as the tree's traversal copy.
struct BvhOutput {
  UnpooledArray<BvhNode> nodes;  // 2n - 1, the most a tree of n primitives has
  UnpooledArray<uint32_t> ids;
  uint64_t num_nodes = 0, num_prims = 0;
  explicit BvhOutput(uint64_t nt) : nodes(nt ? 2 * nt - 1 : 0), ids(nt) {}
};

void bvh_build_incore(const MeshView& mesh, const BvhParams& p, MemoryPool& pool, BvhOutput& out,
                      const BvhOptions& o, Timings* timings, Stats& st) {
  Context c;
  c.pool = &pool;
  c.profile = o.profile;
  c.timings = timings;
  const auto t_upload = bvh_clock::now();
  SceneArrays scene(c, mesh);
  st.set("upload_ms", bvh_ms_since(t_upload));  // the mesh onto the device (0 for a mesh already there)
  st.set("scene_upload_bytes", double(scene.uploaded_bytes()));
  TriangleArrays tris{scene.vertices(), scene.indices(), mesh.num_triangles};
  BvhSorted s;
  bvh_prepare(c, tris, s);
  const uint64_t n = s.n;
  if (n == 0) {
    bvh_set_tree_stats(st, BvhMeasureSums{}, 0, 0, mesh.num_triangles, o);
    return;
  }
  BvhNode* nodes = out.nodes.data();
  Buffer<Aabb> tmp_aabb(c, n, "bvh: partition scratch AABBs");
  Buffer<uint32_t> tmp_ids(c, n, "bvh: partition scratch ids");
  BvhPrims P{s.aabb.data(), s.ids.data(), s.morton.data(), tmp_aabb.data(), tmp_ids.data()};
  uint32_t levels = 0;
  Buffer<uint32_t> deepest(c, 1, "bvh: deepest tiny subtree node");
  fill(c, deepest.data(), 1, 0u);
  const uint64_t num_nodes = bvh_build_levels(c, p, P, bvh_root_level(c, n), nodes, deepest.data(),
                                              [&](const BvhLevel& lv, BvhPrims& prims) {
    if (lv.depth >= p.morton_levels && s.morton.data()) {
      prims.morton = nullptr;
      s.morton.reset();  // the LBVH levels are done
    }
    ++levels;
  });
  // The stats' sums over the node array while it is on the device; the depth is the number of
  // levels or the deepest tiny subtree's node, the left-out (degenerate) triangles those
  // bvh_prepare dropped.
  levels = std::max(levels, read_value(c, deepest.data()));
  const double inv_root = bvh_inv_root_area(read_value(c, nodes).box);
  const BvhNode* nd = nodes;
  const BvhMeasureSums sums = transform_reduce(c, "bvh/measures", num_nodes, [=] BT_HD(uint64_t i) {
    return BvhMeasureSums::node(nd[i], inv_root);
  }, BvhMeasureSums{}, thrust::plus<BvhMeasureSums>());
  bvh_set_tree_stats(st, sums, num_nodes, levels, mesh.num_triangles - n, o);
  copy_on_device(c, out.ids.data(), s.ids.data(), n * 4);
  c.synchronize();
  out.num_nodes = num_nodes;
  out.num_prims = n;
}

// Host arrays of nn nodes and np ids, copied from the backend.
void bvh_copy_to_host_arrays(Context& c, BvhArrays& h, const BvhNode* nodes, const uint32_t* ids, uint64_t nn,
                             uint64_t np) {
  resize_for_copy(h.nodes, nn);
  resize_for_copy(h.prim_indices, np);
  copy_to_host(c, h.nodes.data(), nodes, nn * sizeof(BvhNode));
  copy_to_host(c, h.prim_indices.data(), ids, np * 4);
}

// The output into the tree, once the pool is gone. CUDA: the node array shrunk to the tree's
// size (a device copy, while the pool's bytes are free again) becomes the tree's GPU copy, and
// the host arrays are fetched from it on first use. CPU: copied into the host arrays.
void bvh_finish_output(BvhOutput&& out, Bvh& t, uint64_t pool_bytes, Stats& st) {
  const auto t_copy = bvh_clock::now();
  const uint64_t nn = out.num_nodes, np = out.num_prims;
  Context c;
  if (nn == 0) return;
#if defined(BOUNDTREE_CUDA_BACKEND)
  if (nn * sizeof(BvhNode) <= pool_bytes) {  // always, but the bound is what says so
    try {
      UnpooledArray<BvhNode> exact(nn);
      copy_on_device(c, exact.data(), out.nodes.data(), nn * sizeof(BvhNode));
      c.synchronize();
      out.nodes = std::move(exact);
    } catch (const MemoryLimitError&) {
      // Another user took the pool's bytes meanwhile: the tree keeps its 2n - 1 node array.
    }
  }
  auto copy = std::make_shared<const BvhOnBackend>(std::move(out.nodes), std::move(out.ids), nn);
  adopt_resident_copy(t, copy);
  int device = 0;
  BT_CUDA_CHECK(cudaGetDevice(&device));
  t.defer_host_arrays(nn, np, [copy, device, nn, np](BvhArrays& h) {
    struct OnDevice {  // the fetch may run on any thread, current on any device
      int previous = 0;
      explicit OnDevice(int d) { BT_CUDA_CHECK(cudaGetDevice(&previous)); BT_CUDA_CHECK(cudaSetDevice(d)); }
      ~OnDevice() { cudaSetDevice(previous); }
    } on_device(device);
    Context fc;
    bvh_copy_to_host_arrays(fc, h, copy->view().nodes, copy->view().prim_indices, nn, np);
  });
  st.set("tree_on_device", 1);
  st.set("output_shrink_ms", bvh_ms_since(t_copy));  // the node array cut to size, on the device
#else
  (void)pool_bytes;
  bvh_copy_to_host_arrays(c, t.edit(), out.nodes.data(), out.ids.data(), nn, np);
  st.set("tree_on_device", 0);
  st.set("copy_out_ms", bvh_ms_since(t_copy));  // the finished tree into host memory
#endif
}

}  // namespace

Bvh build_bvh(const MeshView& mesh, const BvhOptions& o) {
  auto t0 = bvh_clock::now();
  // The API checks every option for the user (src/api/api.cpp); this one stays because the
  // kernels' bin arrays are sized kBvhMaxBins.
  if (o.bins > kBvhMaxBins)
    throw Error("bins must be at most " + std::to_string(kBvhMaxBins) + " for the BVH builder, got " +
                std::to_string(o.bins));
  if (mesh.num_triangles >= (1ull << 31)) throw Error("the BVH builder supports fewer than 2^31 triangles");
  const uint64_t nt = mesh.num_triangles;
  BvhParams p = bvh_params(o, nt);
  // Unbounded: reserve what the in-core build can need (it is bounded before the build
  // starts) rather than the whole GPU, whose cudaMalloc alone costs more than a small build.
  // The scene's upload comes after the pool is reserved: "all" leaves room for it.
  uint64_t reserve = o.memory_limit;
  if (reserve == 0) {
    const uint64_t free_bytes = unbounded_bytes(), scene = scene_upload_bytes(mesh);
    if (free_bytes <= scene + (64ull << 20))
      throw MemoryLimitError("the GPU has " + format_bytes(free_bytes) + " to spare, and uploading the mesh alone needs " +
                                 format_bytes(scene) + "; pass the mesh as GPU arrays, or free GPU memory",
                             scene + (64ull << 20));
    uint64_t all = free_bytes - scene, need = bvh_incore_bytes(nt, p.bins) + bvh_incore_bytes(nt, p.bins) / 4 + (64ull << 20);
    reserve = need < all ? need : all;
  }
  bool ooc = o.out_of_core == OutOfCore::On ||
             (o.out_of_core == OutOfCore::Auto && o.memory_limit && bvh_incore_bytes(nt, p.bins) > o.memory_limit);
  const auto incore_error = [&](const std::string& why) {
    return MemoryLimitError("in-core BVH build does not fit the memory limit (" + why +
                                "); use out_of_core='auto' or True, or a bound of at least " +
                                format_bytes(bvh_incore_bytes(nt, p.bins)),
                            bvh_incore_bytes(nt, p.bins));
  };
  if (!ooc && nt && bvh_output_bytes(nt) >= reserve) {
    if (o.out_of_core != OutOfCore::Auto) throw incore_error("its output alone needs " + format_bytes(bvh_output_bytes(nt)));
    ooc = true;
  }
  Stats st;
  Timings timings;
  Bvh t;
  uint64_t peak = 0;
  double reserve_ms = 0;
  bool fell_back = false;  // an in-core build was tried and could not finish: out of core instead
  // The pool's reservation back to the device (host, on the CPU backend) before the build
  // returns, as the bound promises, timed: 7-10 ms for a 64 MB host pool on the 2-core VM.
  const auto release_pool = [&](std::unique_ptr<MemoryPool>& pool) {
    const auto t_release = bvh_clock::now();
    pool.reset();
    st.set("pool_release_ms", bvh_ms_since(t_release));
  };
  // In core: the output first, then the pool from the rest of the bound; the pool goes before
  // the output is finished, so the device never holds more than the bound.
  std::unique_ptr<BvhOutput> out;
  if (!ooc) {
    try {
      out.reset(new BvhOutput(nt));
    } catch (const MemoryLimitError&) {  // the device cannot hold it beside what it holds already
      if (o.out_of_core != OutOfCore::Auto) throw;
      ooc = fell_back = true;
    }
  }
  if (!ooc) {
    const uint64_t pool_bytes = reserve - bvh_output_bytes(nt);
    std::unique_ptr<MemoryPool> pool(new MemoryPool(reserve_backend_memory(pool_bytes)));
    reserve_ms = bvh_ms_since(t0);
    // fail_incore_allocation (the fallback's test) takes the in-core pool's injection.
    if (o.fail_allocation >= 0) pool->fail_allocation(o.fail_allocation);
    if (o.fail_incore_allocation >= 0) pool->fail_allocation(o.fail_incore_allocation);
    try {
      bvh_build_incore(mesh, p, *pool, *out, o, &timings, st);
      peak = pool->high_water() + bvh_output_bytes(nt);
      release_pool(pool);
      bvh_finish_output(std::move(*out), t, pool_bytes, st);
    } catch (const PoolExhausted& e) {
      if (e.injected && o.fail_incore_allocation < 0) throw;
      if (o.out_of_core != OutOfCore::Auto) throw incore_error(e.what());
      ooc = fell_back = true;  // estimate was short: fall back (same tree)
      out.reset();  // its bytes are the out-of-core pool's now
      st = Stats();
      timings = Timings();  // the profile describes the build that finished
    }
  }
  if (ooc) {
    std::unique_ptr<MemoryPool> pool(new MemoryPool(reserve_backend_memory(reserve)));
    if (reserve_ms == 0) reserve_ms = bvh_ms_since(t0);
    if (o.fail_allocation >= 0) pool->fail_allocation(o.fail_allocation);
    t = bvh_build_out_of_core(mesh, p, *pool, o, o.profile ? &timings : nullptr, st);
    peak = pool->high_water();
    release_pool(pool);
  }
  t.num_triangles = nt;
  t.options = o;
  t.options.progress = nullptr;
  t.stats = st;
  t.stats.backend = backend_label();
  t.stats.set("triangles", double(nt));
  t.set_built_depth(uint32_t(t.stats.get("depth")));
  t.stats.set("peak_bytes", double(peak));
  t.stats.set("memory_limit", double(o.memory_limit));
  t.stats.set("out_of_core", ooc ? 1 : 0);
  t.stats.set("incore_fallback", fell_back ? 1 : 0);
  if (!ooc) t.stats.set("batches", 0);
  for (const char* k : {"bytes_to_device", "bytes_to_host", "phase1_ms", "phase2_ms", "transfer_ms", "copy_out_ms", "upload_ms", "rollbacks", "pool_release_ms",
                        "phase1_chunks", "phase1_retries", "tree_on_device"})
    if (!t.stats.has(k)) t.stats.set(k, 0);
  t.stats.set("morton_levels", p.morton_levels);
  t.stats.set("reserve_ms", reserve_ms);
  t.stats.set("build_ms", bvh_ms_since(t0));
  if (o.profile)
    for (auto& kv : timings.ms) t.stats.set("ms." + kv.first, kv.second);
  if (o.profile)
    for (auto& kv : timings.calls) t.stats.set("calls." + kv.first, double(kv.second));
  if (o.progress) o.progress("bvh", 1.0);
  return t;
}

}  // namespace BT_BACKEND
}  // namespace boundtree
