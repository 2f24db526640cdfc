// Bit counts of 64-bit masks on both backends (the kd-tree's small-node masks, the BVH's
// occupied bins).
#pragma once

#include <cstdint>

#include "boundtree/config.h"

namespace boundtree {

BT_INLINE int bt_popc64(uint64_t x) {
#if defined(__CUDA_ARCH__)
  return __popcll(x);
#elif defined(__POPCNT__)
  return __builtin_popcountll(x);
#else
  // Inline SWAR count: without -mpopcnt the builtin is a libgcc call, hot in the small stage.
  x = x - ((x >> 1) & 0x5555555555555555ull);
  x = (x & 0x3333333333333333ull) + ((x >> 2) & 0x3333333333333333ull);
  x = (x + (x >> 4)) & 0x0f0f0f0f0f0f0f0full;
  return int((x * 0x0101010101010101ull) >> 56);
#endif
}
BT_INLINE int bt_ctz64(uint64_t x) {
#if defined(__CUDA_ARCH__)
  return __ffsll((long long)x) - 1;
#else
  return __builtin_ctzll(x);
#endif
}

}  // namespace boundtree
