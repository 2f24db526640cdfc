// Shared memory of one warp of parallel_for_lanes, and the exact atomics that fill it (and
// global words, such as a BVH node's bins gathered over its chunks).
//
// Warp code that gathers many values into few slots (bins) does it here instead of making
// every lane walk every input: each lane takes its own inputs and merges them into the slots
// with atomic min / max / add on 32-bit words. Floats are stored as order-preserving words
// (bvh-style boxes: min and max are exact), so the result does not depend on the order in
// which lanes arrive: the same words as a one-thread loop, on the GPU and under the host
// warp emulation of the tests (tests/cpp/warp_emulation.h), which gives each warp its own
// buffer and implements the atomics with compare-exchange.
#pragma once

#include <cstdint>

#include "boundtree/config.h"

namespace boundtree {

// Threads per block of parallel_for_lanes on CUDA (kLanesBlock / 32 warps, each with its own
// slice of the shared words below).
constexpr uint32_t kLanesBlock = 128;
// Words of shared memory each warp may use (4 warps: 24 KB a block).
constexpr uint32_t kWarpSharedWords = 1536;

#if BT_WARP_CODE
#if defined(__CUDA_ARCH__)
__device__ __forceinline__ uint32_t* warp_shared_words() {
  __shared__ uint32_t words[kLanesBlock / 32][kWarpSharedWords];
  return words[threadIdx.x / 32];
}
#else
inline uint32_t* warp_shared_words() { return warp_emulation_shared_words(kWarpSharedWords); }
#endif
#endif

// Atomic min / max / add on a 32-bit word of shared or global memory (generic addresses on the
// GPU; compare-exchange on the host, where the warp emulation and any host thread may race).
#if defined(__CUDA_ARCH__)
__device__ __forceinline__ void atomic_word_min(uint32_t* p, uint32_t v) { atomicMin(p, v); }
__device__ __forceinline__ void atomic_word_max(uint32_t* p, uint32_t v) { atomicMax(p, v); }
__device__ __forceinline__ void atomic_word_add(uint32_t* p, uint32_t v) { atomicAdd(p, v); }
#else
inline void atomic_word_min(uint32_t* p, uint32_t v) {
  uint32_t cur = __atomic_load_n(p, __ATOMIC_RELAXED);
  while (v < cur && !__atomic_compare_exchange_n(p, &cur, v, true, __ATOMIC_RELAXED, __ATOMIC_RELAXED)) {
  }
}
inline void atomic_word_max(uint32_t* p, uint32_t v) {
  uint32_t cur = __atomic_load_n(p, __ATOMIC_RELAXED);
  while (v > cur && !__atomic_compare_exchange_n(p, &cur, v, true, __ATOMIC_RELAXED, __ATOMIC_RELAXED)) {
  }
}
inline void atomic_word_add(uint32_t* p, uint32_t v) { __atomic_fetch_add(p, v, __ATOMIC_RELAXED); }
#endif

// *p = max(*p, v), with the atomic only where v is larger than what p holds now: for many
// threads raising one word, of which few raise it.
BT_INLINE void atomic_word_raise(uint32_t* p, uint32_t v) {
#if defined(__CUDA_ARCH__)
  if (*static_cast<volatile uint32_t*>(p) < v) atomic_word_max(p, v);
#else
  atomic_word_max(p, v);  // reads first, and swaps only a larger value
#endif
}

// A float as a word whose unsigned order is the float order (-0 below +0, so callers pass no
// -0 where the one-thread code's fminf would keep either zero; no NaN), and back.
BT_INLINE uint32_t ordered_bits(float f) {
  const uint32_t u = float_as_bits(f);
  return (u & 0x80000000u) ? ~u : (u | 0x80000000u);
}
BT_INLINE float ordered_float(uint32_t w) { return bits_as_float((w & 0x80000000u) ? (w & 0x7fffffffu) : ~w); }

}  // namespace boundtree
