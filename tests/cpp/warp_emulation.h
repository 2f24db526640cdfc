// Runs warp-cooperative code (the BT_WARP_CODE branches) on the host: 32 threads are the 32
// lanes of one warp, and every shuffle, ballot or __syncwarp is a rendezvous of all 32. The
// library's sources see BOUNDTREE_WARP_EMULATION and compile into boundtree::warp_emulation,
// apart from the CPU backend. Lanes that stop meeting at the same collectives (divergent
// control flow around a shuffle, which hangs or corrupts a real warp) fail the test instead.
#pragma once

#define BOUNDTREE_WARP_EMULATION 1

#include <atomic>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <thread>
#include <vector>

namespace warp_emulation_detail {

struct Warp {
  std::atomic<int> arrived{0};
  std::atomic<uint64_t> generation{0};
  uint64_t slot[32] = {};
  uint32_t shared[2048] = {};  // the warp's shared memory (src/exec/warp_shared.h)

  // Yielding spin: 32 threads on a few cores meet far faster than by blocking on a mutex.
  void barrier() {
    const uint64_t g = generation.load(std::memory_order_acquire);
    if (arrived.fetch_add(1, std::memory_order_acq_rel) == 31) {
      arrived.store(0, std::memory_order_relaxed);
      generation.fetch_add(1, std::memory_order_release);
      return;
    }
    const auto t0 = std::chrono::steady_clock::now();
    for (uint64_t spins = 1; generation.load(std::memory_order_acquire) == g; ++spins) {
      std::this_thread::yield();
      if (spins % 4096 == 0 && std::chrono::steady_clock::now() - t0 > std::chrono::seconds(20)) {
        std::fprintf(stderr, "warp emulation: lanes diverged (a collective was not reached by all 32)\n");
        std::abort();
      }
    }
  }
};

inline Warp*& current_warp() {
  static thread_local Warp* w = nullptr;
  return w;
}
inline uint32_t& current_lane() {
  static thread_local uint32_t lane = 0;
  return lane;
}

// Every lane publishes `v`, then reads the value of lane `src`.
template <class T>
T exchange(T v, uint32_t src) {
  static_assert(sizeof(T) <= 8, "shuffled values are at most 8 bytes");
  Warp& w = *current_warp();
  uint64_t bits = 0;
  std::memcpy(&bits, &v, sizeof(T));
  w.slot[current_lane()] = bits;
  w.barrier();
  const uint64_t got = w.slot[src & 31u];
  w.barrier();  // nobody overwrites a slot before every lane has read
  T r;
  std::memcpy(&r, &got, sizeof(T));
  return r;
}

}  // namespace warp_emulation_detail

// The calling warp's shared memory: `words` 32-bit words, one buffer per emulated warp.
inline uint32_t* warp_emulation_shared_words(uint32_t words) {
  warp_emulation_detail::Warp& w = *warp_emulation_detail::current_warp();
  if (words > sizeof w.shared / sizeof w.shared[0]) {
    std::fprintf(stderr, "warp emulation: %u shared words asked, %zu held\n", words, sizeof w.shared / sizeof w.shared[0]);
    std::abort();
  }
  return w.shared;
}

// The CUDA intrinsics the warp code uses, with CUDA's semantics for out-of-range sources.
template <class T>
T __shfl_sync(unsigned, T v, int src) {
  return warp_emulation_detail::exchange(v, uint32_t(src));
}
template <class T>
T __shfl_xor_sync(unsigned, T v, int mask) {
  return warp_emulation_detail::exchange(v, warp_emulation_detail::current_lane() ^ uint32_t(mask));
}
template <class T>
T __shfl_up_sync(unsigned, T v, unsigned delta) {
  const uint32_t l = warp_emulation_detail::current_lane();
  return warp_emulation_detail::exchange(v, l >= delta ? l - delta : l);
}
template <class T>
T __shfl_down_sync(unsigned, T v, unsigned delta) {
  const uint32_t l = warp_emulation_detail::current_lane();
  return warp_emulation_detail::exchange(v, l + delta < 32 ? l + delta : l);
}
inline unsigned __ballot_sync(unsigned, int predicate) {
  using namespace warp_emulation_detail;
  Warp& w = *current_warp();
  w.slot[current_lane()] = predicate ? 1 : 0;
  w.barrier();
  unsigned bits = 0;
  for (uint32_t k = 0; k < 32; ++k) bits |= unsigned(w.slot[k] != 0) << k;
  w.barrier();
  return bits;
}
inline int __popc(unsigned x) { return __builtin_popcount(x); }
inline void __syncwarp(unsigned = 0xffffffffu) { warp_emulation_detail::current_warp()->barrier(); }

// Calls body(lane) on 32 threads that form one warp; returns when all have finished.
template <class Body>
void run_warp(Body body) {
  warp_emulation_detail::Warp warp;
  std::vector<std::thread> lanes;
  lanes.reserve(32);
  for (uint32_t lane = 0; lane < 32; ++lane)
    lanes.emplace_back([&warp, &body, lane] {
      warp_emulation_detail::current_warp() = &warp;
      warp_emulation_detail::current_lane() = lane;
      body(lane);
    });
  for (auto& t : lanes) t.join();
}
