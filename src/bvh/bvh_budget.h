// Memory sizes of the BVH builds (pool bytes, upper bounds used to plan before building) and
// the builders' clock. Shared by the in-core build and the out-of-core phases.
#pragma once

#include <chrono>
#include <cstdint>

#include "bvh/bvh_levels.h"
#include "bvh/bvh_prepare.h"

namespace boundtree {
namespace BT_BACKEND {

using bvh_clock = std::chrono::steady_clock;
inline double bvh_ms_since(bvh_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(bvh_clock::now() - t0).count();
}

constexpr uint64_t kBvhSlack = 1ull << 20;  // thrust/cub scratch and alignment

// Worst-case bytes of one level's scratch over levels holding `n` primitives.
inline uint64_t bvh_level_bytes(uint64_t n, uint32_t bins) {
  uint64_t chunks = 2 * n / kBvhChunk + 1;
  return bvh_align256(36 * n) + 12 * 256 + chunks * (bvh_chunk_bytes(bins) + 12);
}

// The in-core build's output, allocated beside its pool from the same bound so that the
// finished tree can outlive the pool (on a GPU it stays there as the traversal copy): the
// node array (2n - 1 nodes at most) and the primitive ids.
inline uint64_t bvh_output_bytes(uint64_t nt) {
  return nt ? bvh_align256(sizeof(BvhNode) * (2 * nt - 1)) + bvh_align256(4 * nt) : 0;
}

// Upper bound of the pool bytes of an in-core build of nt triangles, its output not included.
inline uint64_t bvh_incore_pool_bytes(uint64_t nt, uint32_t bins) {
  uint64_t n = nt;
  uint64_t build = bvh_align256(4 * n) + bvh_align256(24 * n) + bvh_align256(8 * n) + bvh_align256(24 * n) +
                   bvh_align256(4 * n) + bvh_level_bytes(n, bins);
  return std::max(bvh_prepare_bytes(nt), build) + kBvhSlack;
}

// Upper bound of the bytes of an in-core build (pool and output): decides out_of_core=auto.
inline uint64_t bvh_incore_bytes(uint64_t nt, uint32_t bins) {
  return bvh_incore_pool_bytes(nt, bins) + bvh_output_bytes(nt);
}

// Pool bytes of phase 1 on the backend: the sorted primitives (the top of the tree is built
// on the host).
inline uint64_t bvh_phase1_bytes(uint64_t nt) { return bvh_prepare_bytes(nt) + kBvhSlack; }
// Smallest chunk (triangles) worth a chunked phase 1; below it phase 1 runs on the host.
constexpr uint64_t kBvhPhase1MinChunk = 4096;

// Exact-size estimate of one phase 2 batch: R primitives (gaps included), k splitting nodes.
inline uint64_t bvh_batch_bytes(uint64_t R, uint64_t k, uint32_t bins) {
  return bvh_align256(24 * R) + bvh_align256(4 * R) + bvh_align256(24 * R) + bvh_align256(4 * R) +
         bvh_align256(32 * (k + 2 * R)) + bvh_align256(8 * k) + bvh_level_bytes(R, bins) + kBvhSlack;
}
constexpr uint64_t kBvhPerPrimBatchBytes = 24 + 4 + 24 + 4 + 32 * 3 + 8 + 36;

// The largest batch (in primitives) whose phase 2 memory fits `bound`; `pipelined` adds the
// second input slot and node buffer of the overlapped schedule.
inline uint64_t bvh_max_batch_prims(uint64_t bound, uint32_t bins, bool pipelined) {
  auto bytes = [&](uint64_t R) {
    return bvh_batch_bytes(R, R, bins) +
           (pipelined ? bvh_align256(24 * R) + bvh_align256(4 * R) + bvh_align256(32 * (3 * R)) : 0);
  };
  // bytes(R) grows with R and is at least per_prim * R + kBvhSlack: bisect below that bound for
  // the largest R that fits, so that a bound of exactly bytes(R) (what an error names as the
  // smallest that works) gives R back.
  const uint64_t per_prim = kBvhPerPrimBatchBytes + (pipelined ? 28 + 96 : 0);
  uint64_t lo = 0, hi = bound > kBvhSlack ? (bound - kBvhSlack) / per_prim : 0;
  while (lo < hi) {
    const uint64_t mid = hi - (hi - lo) / 2;
    if (bytes(mid) <= bound) lo = mid; else hi = mid - 1;
  }
  return lo;
}

}  // namespace BT_BACKEND
}  // namespace boundtree
