// Self-test of the exec layer and the memory pool, compiled into each backend. It is how a
// GPU machine checks that the CUDA pool and primitives pass the same tests as the CPU ones:
// every primitive on edge sizes (0, 1, 2, 2^k - 1, 2^k, 2^k + 1 up to 2^20 + 1) with random
// data, inside a bounded pool on the backend's memory, against sequential host references.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace boundtree {

struct ExecSelftestReport {
  std::string backend;                    // "cpu" or "cuda"
  uint64_t checks = 0;                    // comparisons made
  uint64_t failures = 0;                  // comparisons that failed
  std::string first_failure;              // description of the first failure ("" if none)
  std::vector<std::string> failure_list;  // the first few failures
  uint64_t pool_capacity = 0;             // bound of the primitives' pool
  uint64_t pool_high_water = 0;           // its high-water mark (<= capacity)
  uint64_t pool_allocations = 0;          // allocations it served (buffers + library scratch)
  uint64_t scratch_allocations = 0;       // of which made inside sorts/scans (library scratch)
  uint64_t live_allocations_after = 0;    // over every pool of the test, after it: must be 0
  uint64_t blocks_after = 0;              // node blocks left over: must be 0
  double ms = 0;
  bool passed() const {
    return checks > 0 && failures == 0 && live_allocations_after == 0 && blocks_after == 0;
  }
};

namespace cpu {
ExecSelftestReport run_exec_selftest(uint64_t seed);
}
namespace cuda {
ExecSelftestReport run_exec_selftest(uint64_t seed);
}

}  // namespace boundtree
