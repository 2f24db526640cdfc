// Portability macros shared by host and device code.
#pragma once

#include <cstddef>
#include <cstdint>

// BT_HD marks code compiled for both the CPU and the CUDA backend (cf. pbrt's PBRT_CPU_GPU).
#if defined(__CUDACC__)
#define BT_HD __host__ __device__
#define BT_INLINE __host__ __device__ __forceinline__
#else
#define BT_HD
#define BT_INLINE inline
#endif

// Each backend compiles the same algorithm sources into its own namespace:
// boundtree::cpu (g++ + Thrust's OpenMP system) or boundtree::cuda (nvcc + Thrust/CUB).
#if defined(BOUNDTREE_CUDA_BACKEND)
#define BT_BACKEND cuda
#elif defined(BOUNDTREE_WARP_EMULATION)
#define BT_BACKEND warp_emulation  // tests/cpp/warp_emulation.h: warp code run by 32 host threads
#else
#define BT_BACKEND cpu
#endif

// BT_WARP_CODE: the warp-cooperative branches (shuffles, ballots) are compiled, on the GPU or
// under the host warp emulation of the tests.
#if defined(__CUDA_ARCH__) || defined(BOUNDTREE_WARP_EMULATION)
#define BT_WARP_CODE 1
#else
#define BT_WARP_CODE 0
#endif

// BT_UNROLL before a loop of constant trip count: unrolled in device code, so that arrays it
// indexes by the loop variable stay in registers instead of a thread's local memory.
#if defined(__CUDA_ARCH__)
#define BT_UNROLL _Pragma("unroll")
#else
#define BT_UNROLL
#endif

#include <cstring>

namespace boundtree {
// Bit casts usable on host and device.
BT_INLINE uint32_t float_as_bits(float f) {
#if defined(__CUDA_ARCH__)
  return __float_as_uint(f);
#else
  uint32_t u;
  std::memcpy(&u, &f, 4);
  return u;
#endif
}
BT_INLINE float bits_as_float(uint32_t u) {
#if defined(__CUDA_ARCH__)
  return __uint_as_float(u);
#else
  float f;
  std::memcpy(&f, &u, 4);
  return f;
#endif
}
}  // namespace boundtree
