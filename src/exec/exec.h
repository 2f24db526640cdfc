// The portability layer: one kernel body, two backends.
//
// Algorithm sources are compiled twice: by g++ into boundtree::cpu, where these calls run on
// Thrust's OpenMP system, and by nvcc into boundtree::cuda, where they run on Thrust/CUB on a
// stream. Kernel bodies are BT_HD lambdas or functors. Every temporary buffer Thrust or CUB
// needs is drawn from the build's MemoryPool through PoolAllocator, so library scratch counts
// in the pool's high-water mark like everything else.
//
// Determinism: scans, sorts (stable radix), reductions with exact operators (integer sums,
// min/max) and compactions give the same result at any thread count and on either backend.
#pragma once

#include <array>
#include <chrono>
#include <cstdlib>
#include <cstring>
#include <map>
#include <string>
#include <utility>

#include <thrust/copy.h>
#include <thrust/fill.h>
#include <thrust/for_each.h>
#include <thrust/functional.h>
#include <thrust/iterator/counting_iterator.h>
#include <thrust/reduce.h>
#include <thrust/transform_reduce.h>
#include <thrust/scan.h>
#include <thrust/sort.h>

#include "boundtree/config.h"
#include "boundtree/errors.h"
#include "boundtree/mesh.h"
#include "core/host_pages.h"
#include "exec/warp_shared.h"
#include "memory/pool.h"

#if defined(BOUNDTREE_CUDA_BACKEND)
#include <cuda_runtime.h>
#include <thrust/system/cuda/execution_policy.h>
#define BT_CUDA_CHECK(expr)                                                                         \
  do {                                                                                              \
    cudaError_t bt_err_ = (expr);                                                                   \
    if (bt_err_ != cudaSuccess)                                                                     \
      throw ::boundtree::BackendError(std::string("CUDA error: ") + cudaGetErrorString(bt_err_) + \
                                      " at " + __FILE__ + ":" + std::to_string(__LINE__));          \
  } while (0)
#else
#include <thrust/system/omp/execution_policy.h>
#endif

namespace boundtree {

// Per-label wall time in milliseconds (synchronised when Context::profile is set). Outside the backend
// namespaces: the CUDA backend's out-of-core build hands it to the CPU backend's phase 1.
struct Timings {
  std::map<std::string, double> ms;
  std::map<std::string, uint64_t> calls;
};

namespace BT_BACKEND {

// The name of this backend, as Stats::backend reports it.
inline const char* backend_label() {
#if defined(BOUNDTREE_CUDA_BACKEND)
  return "cuda";
#else
  return "cpu";
#endif
}

// Whether the GPU runs its warp-cooperative kernels (the default) or their one-thread twins,
// which the CPU backend always runs: BOUNDTREE_WARP_KERNELS=0 selects the twins, so that one
// GPU run can compare both (same trees, their speeds). Read once per Context (a build's), so
// that a body told it has lanes is always launched with them even if a test switches the
// variable while another thread builds.
inline bool warp_kernels_setting() {
#if defined(BOUNDTREE_CUDA_BACKEND)
  const char* e = std::getenv("BOUNDTREE_WARP_KERNELS");
  return !(e && e[0] == '0');
#elif defined(BOUNDTREE_WARP_EMULATION)
  return true;
#else
  return false;
#endif
}

// A count from the environment variable `name` (for the tuning switches profiles compare), or
// `unset` where it is not set.
inline uint64_t env_count(const char* name, uint64_t unset) {
  const char* e = std::getenv(name);
  return e && *e ? std::strtoull(e, nullptr, 10) : unset;
}
// Above how many items a pass that has both forms runs its one-thread twin even where warp
// kernels are on (warp_kernels_for): a warp per item pays for its shuffles and idle lanes,
// which a wide level's threads avoid while still filling the GPU. Each pass names its own
// threshold, measured (H100/H200 profiles, instances 2M and 8M); BOUNDTREE_WARP_ITEMS_MAX=N
// replaces them all, so that one GPU run can compare thresholds. The trees are the same
// either way.
inline uint64_t warp_items_max_setting() {
  return env_count("BOUNDTREE_WARP_ITEMS_MAX", 0);  // 0: each pass's own threshold
}

struct Context {
  MemoryPool* pool = nullptr;
  Timings* timings = nullptr;
  bool profile = false;
  bool warp_kernels = warp_kernels_setting();
  uint64_t warp_items_max = warp_items_max_setting();
#if defined(BOUNDTREE_CUDA_BACKEND)
  cudaStream_t stream = 0;
#endif
  void synchronize() const {
#if defined(BOUNDTREE_CUDA_BACKEND)
    BT_CUDA_CHECK(cudaStreamSynchronize(stream));
#endif
  }
};

// Thrust's allocator concept over the pool.
struct PoolAllocator {
  typedef char value_type;
  MemoryPool* pool;
  char* allocate(std::ptrdiff_t n) { return static_cast<char*>(pool->allocate(uint64_t(n), "thrust/cub scratch")); }
  void deallocate(char* p, size_t) { pool->deallocate(p); }
};

inline auto policy(Context& c) {
#if defined(BOUNDTREE_CUDA_BACKEND)
  return thrust::cuda::par_nosync(PoolAllocator{c.pool}).on(c.stream);
#else
  return thrust::omp::par(PoolAllocator{c.pool});
#endif
}

// Records time under `label` when profiling; cheap otherwise.
class ScopedLabel {
 public:
  ScopedLabel(Context& c, const char* label) : c_(c), label_(label) {
    if (c_.profile && c_.timings) {
      c_.synchronize();
      t0_ = std::chrono::steady_clock::now();
    }
  }
  ~ScopedLabel() {
    if (c_.profile && c_.timings) {
      try { c_.synchronize(); } catch (...) {}
      double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0_).count();
      c_.timings->ms[label_] += ms;
      c_.timings->calls[label_] += 1;
    }
  }
 private:
  Context& c_;
  const char* label_;
  std::chrono::steady_clock::time_point t0_;
};

template <class F>
void parallel_for(Context& c, const char* label, uint64_t n, F body) {
  if (n == 0) return;
  ScopedLabel l(c, label);
  thrust::for_each_n(policy(c), thrust::counting_iterator<uint64_t>(0), n, body);
}

// Cooperative lanes: body(i, lane) runs for every lane of work item i. On CUDA an item is one
// warp (kLanes = 32 lanes that run together and may combine results with lanes_argmin: use it
// where one item loops over many independent pieces of work, such as candidate planes); on the
// CPU an item is one lane. A body that returns early must do so for all lanes of its item.
#if defined(BOUNDTREE_CUDA_BACKEND)
constexpr uint32_t kLanes = 32;
template <class F>
__global__ void bt_lanes_kernel(uint64_t n, F body) {
  const uint64_t i = (uint64_t(blockIdx.x) * blockDim.x + threadIdx.x) / kLanes;
  if (i < n) body(i, threadIdx.x % kLanes);  // blockDim is a multiple of kLanes: whole warps exit
}
// bt_lanes_kernel with at least MinBlocks blocks of kLanesBlock threads resident per SM: the
// compiler caps the registers to fit them (spilling if it must).
template <uint32_t MinBlocks, class F>
__global__ void __launch_bounds__(kLanesBlock, MinBlocks) bt_lanes_kernel_resident(uint64_t n, F body) {
  const uint64_t i = (uint64_t(blockIdx.x) * blockDim.x + threadIdx.x) / kLanes;
  if (i < n) body(i, threadIdx.x % kLanes);
}
#elif defined(BOUNDTREE_WARP_EMULATION)
constexpr uint32_t kLanes = 32;  // tests: an item's lanes are 32 host threads (warp_emulation.h)
#else
constexpr uint32_t kLanes = 1;
#endif

// Whether this context's kernels are warp-cooperative (Context::warp_kernels): kLanes lanes per
// item of parallel_for_lanes, or 1 with the one-thread twins.
inline bool warp_kernels(const Context& c) { return c.warp_kernels; }
inline uint32_t item_lanes(const Context& c) { return c.warp_kernels ? kLanes : 1u; }
// Whether a pass of `items` items that has both forms runs warp-cooperatively: at most
// `items_max` items (the pass's measured threshold; Context::warp_items_max overrides it).
inline bool warp_kernels_for(const Context& c, uint64_t items, uint64_t items_max) {
  return c.warp_kernels && items <= (c.warp_items_max ? c.warp_items_max : items_max);
}

// MinBlocks (CUDA): at least that many blocks resident per SM (0: the compiler's choice), for
// passes whose occupancy their registers limit.
template <uint32_t MinBlocks = 0, class F>
void parallel_for_lanes(Context& c, const char* label, uint64_t n, F body) {
  if (n == 0) return;
  ScopedLabel l(c, label);
#if defined(BOUNDTREE_CUDA_BACKEND)
  if (c.warp_kernels) {
    constexpr uint32_t block = kLanesBlock;  // warp_shared_words() has a slice per warp of it
    const uint64_t blocks = (n * kLanes + block - 1) / block;
    if constexpr (MinBlocks > 0) bt_lanes_kernel_resident<MinBlocks><<<unsigned(blocks), block, 0, c.stream>>>(n, body);
    else bt_lanes_kernel<<<unsigned(blocks), block, 0, c.stream>>>(n, body);
    BT_CUDA_CHECK(cudaGetLastError());
    return;
  }
#elif defined(BOUNDTREE_WARP_EMULATION)
  // One warp of 32 threads takes the items in order, all lanes together.
  run_warp([&](uint32_t lane) {
    for (uint64_t i = 0; i < n; ++i) body(i, lane);
  });
  return;
#endif
  thrust::for_each_n(policy(c), thrust::counting_iterator<uint64_t>(0), n, [=] BT_HD(uint64_t i) { body(i, 0u); });
}

// parallel_for_lanes where `warp`, else one thread per item (body(i, 0)): for passes that pick
// their form per call (warp_kernels_for).
template <class F>
void parallel_for_items(Context& c, const char* label, uint64_t n, bool warp, F body) {
  if (warp) {
    parallel_for_lanes(c, label, n, body);
    return;
  }
  parallel_for(c, label, n, [=] BT_HD(uint64_t i) { body(i, 0u); });
}

// The lanes' lowest (cost, index) pair, lexicographically (lowest index on equal costs), in
// every lane: the same choice a single lane makes scanning all indices in increasing order and
// keeping strict improvements. NaN costs must not be passed in (a lane never keeps one).
BT_INLINE void lanes_argmin(float& cost, int32_t& index) {
#if BT_WARP_CODE
  for (uint32_t off = 16; off > 0; off >>= 1) {
    const float oc = __shfl_xor_sync(0xffffffffu, cost, off);
    const int32_t oi = __shfl_xor_sync(0xffffffffu, index, off);
    if (oc < cost || (oc == cost && oi < index)) {
      cost = oc;
      index = oi;
    }
  }
#else
  (void)cost;
  (void)index;
#endif
}

template <class T>
void exclusive_scan(Context& c, const char* label, const T* in, T* out, uint64_t n, T init = T(0)) {
  if (n == 0) return;
  ScopedLabel l(c, label);
  thrust::exclusive_scan(policy(c), in, in + n, out, init);
}

template <class T>
void inclusive_scan(Context& c, const char* label, const T* in, T* out, uint64_t n) {
  if (n == 0) return;
  ScopedLabel l(c, label);
  thrust::inclusive_scan(policy(c), in, in + n, out);
}

template <class T>
class Buffer;

#if !defined(BOUNDTREE_CUDA_BACKEND)
namespace exec_detail {
// CPU sorts do not go through thrust::omp: its stable_sort allocates merge scratch from the
// allocator *inside* an OpenMP parallel region, from several threads at once (a data race
// on the pool) and where a PoolExhausted cannot propagate (std::terminate). This bottom-up
// merge sort takes its scratch (n keys + n values, like CUB's double buffer) from the pool
// once, before any parallel region, and compares with operator< only (stable; -0.0 == +0.0
// as in CUB's radix sort).
template <class K, class V>
void merge_sort_host(K* keys, V* values, K* tk, V* tv, uint64_t n) {
  const int64_t run = 32;
  const int64_t nn = int64_t(n);
#pragma omp parallel for schedule(static)
  for (int64_t lo = 0; lo < nn; lo += run) {
    int64_t hi = lo + run < nn ? lo + run : nn;
    for (int64_t i = lo + 1; i < hi; ++i) {  // insertion sort: stable
      K k = keys[i];
      V v{};
      if (values) v = values[i];
      int64_t j = i;
      for (; j > lo && k < keys[j - 1]; --j) {
        keys[j] = keys[j - 1];
        if (values) values[j] = values[j - 1];
      }
      keys[j] = k;
      if (values) values[j] = v;
    }
  }
  K *sk = keys, *dk = tk;
  V *sv = values, *dv = tv;
  for (int64_t w = run; w < nn; w *= 2) {
#pragma omp parallel for schedule(static)
    for (int64_t lo = 0; lo < nn; lo += 2 * w) {
      int64_t mid = lo + w < nn ? lo + w : nn, hi = lo + 2 * w < nn ? lo + 2 * w : nn;
      int64_t a = lo, b = mid, o = lo;
      while (a < mid && b < hi) {
        bool right = sk[b] < sk[a];  // ties take the left run: stable
        int64_t s = right ? b++ : a++;
        dk[o] = sk[s];
        if (sv) dv[o] = sv[s];
        ++o;
      }
      for (; a < mid; ++a, ++o) { dk[o] = sk[a]; if (sv) dv[o] = sv[a]; }
      for (; b < hi; ++b, ++o) { dk[o] = sk[b]; if (sv) dv[o] = sv[b]; }
    }
    std::swap(sk, dk);
    std::swap(sv, dv);
  }
  if (sk != keys) {
#pragma omp parallel for schedule(static)
    for (int64_t i = 0; i < nn; ++i) {
      keys[i] = sk[i];
      if (values) values[i] = sv[i];
    }
  }
}
}  // namespace exec_detail
#endif

// Stable sort of (key, value) pairs by key: a radix sort for integer keys on CUDA.
template <class K, class V>
void sort_pairs(Context& c, const char* label, K* keys, V* values, uint64_t n) {
  if (n <= 1) return;
  ScopedLabel l(c, label);
#if defined(BOUNDTREE_CUDA_BACKEND)
  thrust::stable_sort_by_key(policy(c), keys, keys + n, values);
#else
  Buffer<K> tk(c, n, "sort scratch (keys)");
  Buffer<V> tv(c, n, "sort scratch (values)");
  exec_detail::merge_sort_host(keys, values, tk.data(), tv.data(), n);
#endif
}

template <class K>
void sort_keys(Context& c, const char* label, K* keys, uint64_t n) {
  if (n <= 1) return;
  ScopedLabel l(c, label);
#if defined(BOUNDTREE_CUDA_BACKEND)
  thrust::stable_sort(policy(c), keys, keys + n);
#else
  Buffer<K> tk(c, n, "sort scratch (keys)");
  exec_detail::merge_sort_host(keys, static_cast<char*>(nullptr), tk.data(), static_cast<char*>(nullptr), n);
#endif
}

// Segmented reduce over runs of equal keys; returns the number of segments written.
template <class K, class V, class Op>
uint64_t reduce_by_key(Context& c, const char* label, const K* keys, const V* values, uint64_t n, K* keys_out,
                       V* values_out, Op op) {
  if (n == 0) return 0;
  ScopedLabel l(c, label);
  auto ends = thrust::reduce_by_key(policy(c), keys, keys + n, values, keys_out, values_out,
                                    thrust::equal_to<K>(), op);
  return uint64_t(ends.first - keys_out);
}

template <class T, class Op>
T reduce(Context& c, const char* label, const T* in, uint64_t n, T init, Op op) {
  ScopedLabel l(c, label);
  if (n == 0) return init;
  return thrust::reduce(policy(c), in, in + n, init, op);
}

// Reduces map(i) for i in [0, n) with op (associative and commutative; exact for determinism).
template <class T, class Map, class Op>
T transform_reduce(Context& c, const char* label, uint64_t n, Map map, T init, Op op) {
  ScopedLabel l(c, label);
  if (n == 0) return init;
  return thrust::transform_reduce(policy(c), thrust::counting_iterator<uint64_t>(0),
                                  thrust::counting_iterator<uint64_t>(n), map, init, op);
}

// Stream compaction: keeps in[i] where flags[i] != 0, in order; returns the count.
template <class T, class F>
uint64_t compact(Context& c, const char* label, const T* in, const F* flags, uint64_t n, T* out) {
  if (n == 0) return 0;
  ScopedLabel l(c, label);
  T* end = thrust::copy_if(policy(c), in, in + n, flags, out, [] BT_HD(const F& f) { return f != F(0); });
  return uint64_t(end - out);
}

// Stream compaction of indices: writes every i in [0, n) with keep(i), in order; returns the
// count (a host sync).
template <class Keep>
uint64_t compact_indices(Context& c, const char* label, uint64_t n, Keep keep, uint32_t* out) {
  if (n == 0) return 0;
  ScopedLabel l(c, label);
  uint32_t* end = thrust::copy_if(policy(c), thrust::counting_iterator<uint32_t>(0),
                                  thrust::counting_iterator<uint32_t>(uint32_t(n)), out, keep);
  return uint64_t(end - out);
}

template <class T>
void fill(Context& c, T* p, uint64_t n, T value) {
  if (n == 0) return;
  thrust::fill_n(policy(c), p, n, value);
}

// One range of a gathered copy (copy_segments_to_host).
struct CopySegment {
  void* dst;
  const void* src;
  uint64_t bytes;
};

#if defined(BOUNDTREE_CUDA_BACKEND)
// Copies of at least this many bytes between pageable host memory and the GPU go through the
// process's pinned staging chunks (staged_copy, backend_memory.cpp): the DMA runs at pinned
// speed and the host side of each chunk on all host cores, where a pageable cudaMemcpy stages
// through the driver's buffers with one thread. Below it, a plain copy costs less than the hops.
constexpr uint64_t kStagedCopyMinBytes = 16ull << 20;
// Returns false, having copied nothing, when the staging is off (BOUNDTREE_STAGED_COPIES=0,
// for comparisons), busy on another thread, cannot be pinned, or the host side is pinned
// already; the caller then copies directly.
bool staged_copy(Context& c, void* dst, const void* src, uint64_t bytes, bool to_host);
// The same for several device ranges into host memory, counted together against the threshold.
bool staged_copy_to_host(Context& c, const CopySegment* segs, size_t count);
#endif

// Copies between host memory and the backend's memory (plain memcpy on the CPU backend).
// Copies are labelled (profile: their count is the build's count of host round trips).
inline void copy_to_device(Context& c, void* dst, const void* src, uint64_t bytes) {
  if (!bytes) return;
  ScopedLabel l(c, "exec: copy to device");
#if defined(BOUNDTREE_CUDA_BACKEND)
  if (bytes >= kStagedCopyMinBytes && staged_copy(c, dst, src, bytes, false)) return;
  BT_CUDA_CHECK(cudaMemcpyAsync(dst, src, bytes, cudaMemcpyHostToDevice, c.stream));
  BT_CUDA_CHECK(cudaStreamSynchronize(c.stream));
#else
  (void)c;
  host_copy(dst, src, bytes);
#endif
}
inline void copy_to_host(Context& c, void* dst, const void* src, uint64_t bytes) {
  if (!bytes) return;
  ScopedLabel l(c, "exec: copy to host");
#if defined(BOUNDTREE_CUDA_BACKEND)
  if (bytes >= kStagedCopyMinBytes && staged_copy(c, dst, src, bytes, true)) return;
  BT_CUDA_CHECK(cudaMemcpyAsync(dst, src, bytes, cudaMemcpyDeviceToHost, c.stream));
  BT_CUDA_CHECK(cudaStreamSynchronize(c.stream));
#else
  (void)c;
  host_copy(dst, src, bytes);
#endif
}
// Several device ranges (say, a tree's blocks) into host memory.
inline void copy_segments_to_host(Context& c, const CopySegment* segs, size_t count) {
#if defined(BOUNDTREE_CUDA_BACKEND)
  uint64_t total = 0;
  for (size_t i = 0; i < count; ++i) total += segs[i].bytes;
  if (total >= kStagedCopyMinBytes && staged_copy_to_host(c, segs, count)) return;
#endif
  for (size_t i = 0; i < count; ++i) copy_to_host(c, segs[i].dst, segs[i].src, segs[i].bytes);
}
inline void copy_on_device(Context& c, void* dst, const void* src, uint64_t bytes) {
  if (!bytes) return;
#if defined(BOUNDTREE_CUDA_BACKEND)
  BT_CUDA_CHECK(cudaMemcpyAsync(dst, src, bytes, cudaMemcpyDeviceToDevice, c.stream));
#else
  (void)c;
  std::memmove(dst, src, bytes);
#endif
}
template <class T>
T read_value(Context& c, const T* p) {
  T v;
  copy_to_host(c, &v, p, sizeof(T));
  return v;
}
template <class T>
void write_value(Context& c, T* p, const T& v) {
  copy_to_device(c, p, &v, sizeof(T));
}

// A typed pool allocation, freed back to the pool when it goes out of scope.
template <class T>
class Buffer {
 public:
  Buffer() = default;
  Buffer(Context& c, uint64_t n, const char* what) : pool_(c.pool), n_(n) {
    // An overflowing n * sizeof(T) asks for "everything" (PoolExhausted), not a wrapped size.
    uint64_t bytes = n > ~uint64_t(0) / sizeof(T) ? ~uint64_t(0) : n * sizeof(T);
    p_ = static_cast<T*>(pool_->allocate(bytes, what));
  }
  ~Buffer() { reset(); }
  Buffer(Buffer&& o) noexcept : pool_(o.pool_), p_(o.p_), n_(o.n_) { o.p_ = nullptr; o.n_ = 0; }
  Buffer& operator=(Buffer&& o) noexcept {
    if (this != &o) { reset(); pool_ = o.pool_; p_ = o.p_; n_ = o.n_; o.p_ = nullptr; o.n_ = 0; }
    return *this;
  }
  Buffer(const Buffer&) = delete;
  Buffer& operator=(const Buffer&) = delete;
  void reset() { if (p_ && pool_) pool_->deallocate(p_); p_ = nullptr; n_ = 0; }
  T* data() const { return p_; }
  uint64_t size() const { return n_; }
  uint64_t bytes() const { return n_ * sizeof(T); }
 private:
  MemoryPool* pool_ = nullptr;
  T* p_ = nullptr;
  uint64_t n_ = 0;
};

// Several device scalars of one type, read together: one gather kernel and one copy (one host
// sync) instead of a read_value each.
template <class T, size_t N>
struct ScalarPtrs {
  const T* p[N];
};
template <class T, size_t N>
std::array<T, N> read_values(Context& c, const ScalarPtrs<T, N>& where) {
  Buffer<T> gathered(c, N, "exec: scalars read together");
  T* g = gathered.data();
  const ScalarPtrs<T, N> w = where;
  parallel_for(c, "exec: gather scalars", N, [=] BT_HD(uint64_t i) { g[i] = *w.p[i]; });
  std::array<T, N> out;
  copy_to_host(c, out.data(), g, N * sizeof(T));
  return out;
}

// Memory the backend gives a pool: device memory on CUDA, lazily committed host memory on
// the CPU. bytes == 0 asks for "unbounded": all the device (or host) can give.
Reservation reserve_backend_memory(uint64_t bytes);
// What "unbounded" means on this backend right now.
uint64_t unbounded_bytes();
// CUDA: the visible GPUs (0 when none or no driver); CPU: 1, the host.
int device_count();

// Whether this backend's kernels read the mesh's arrays where they are (SceneArrays copies
// the others): a device mesh on CUDA, a host mesh on the CPU.
inline bool scene_read_in_place(const MeshView& mesh) {
#if defined(BOUNDTREE_CUDA_BACKEND)
  return mesh.on_device;
#else
  return !mesh.on_device;
#endif
}

// Bytes SceneArrays allocates (outside any pool) for this mesh: 0 when it is read in place.
inline uint64_t scene_upload_bytes(const MeshView& mesh) {
  return scene_read_in_place(mesh) ? 0 : (mesh.num_vertices * 3 + mesh.num_triangles * 3) * 4;
}

// Scene data live outside the pool (the paper's Mpeak counts the tree, not the scene): on
// CUDA a host mesh is uploaded once per build and a device mesh (MeshView::on_device) is read
// in place; on the CPU a host mesh is used in place and a device mesh is refused.
class SceneArrays {
 public:
  SceneArrays(Context& c, const MeshView& mesh);
  ~SceneArrays();
  SceneArrays(const SceneArrays&) = delete;
  SceneArrays& operator=(const SceneArrays&) = delete;
  const float* vertices() const { return v_; }
  const uint32_t* indices() const { return i_; }
  uint64_t bytes() const { return bytes_; }
  uint64_t uploaded_bytes() const { return owned_ ? bytes_ : 0; }  // 0 when read in place
 private:
  const float* v_ = nullptr;
  const uint32_t* i_ = nullptr;
  void* owned_ = nullptr;
  uint64_t bytes_ = 0;
};

// Throws Error unless p (when not null) is memory this backend's kernels can read: on CUDA,
// device or managed memory of the current device; `what` names the array in the message.
void check_backend_pointer(const void* p, const char* what);

}  // namespace BT_BACKEND
}  // namespace boundtree

namespace boundtree {
namespace BT_BACKEND {

// Backend memory outside any build pool: trees uploaded for tracing, ray and hit arrays.
// cudaMalloc on CUDA, the heap on the CPU.
void* backend_malloc(uint64_t bytes);
void backend_free(void* p);

template <class T>
class UnpooledArray {
 public:
  UnpooledArray() = default;
  explicit UnpooledArray(uint64_t n) : n_(n) { p_ = static_cast<T*>(n ? backend_malloc(n * sizeof(T)) : nullptr); }
  UnpooledArray(Context& c, const T* host, uint64_t n) : UnpooledArray(n) { copy_to_device(c, p_, host, n * sizeof(T)); }
  ~UnpooledArray() { if (p_) backend_free(p_); }
  UnpooledArray(UnpooledArray&& o) noexcept : p_(o.p_), n_(o.n_) { o.p_ = nullptr; o.n_ = 0; }
  UnpooledArray& operator=(UnpooledArray&& o) noexcept {
    if (this != &o) { if (p_) backend_free(p_); p_ = o.p_; n_ = o.n_; o.p_ = nullptr; o.n_ = 0; }
    return *this;
  }
  UnpooledArray(const UnpooledArray&) = delete;
  UnpooledArray& operator=(const UnpooledArray&) = delete;
  T* data() const { return p_; }
  uint64_t size() const { return n_; }
 private:
  T* p_ = nullptr;
  uint64_t n_ = 0;
};

}  // namespace BT_BACKEND
}  // namespace boundtree
