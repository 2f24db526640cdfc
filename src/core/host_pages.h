// Page faults and copies of host memory on all host cores (host code, OpenMP).
#pragma once

#include <cstdint>

namespace boundtree {

// Writes one byte in every page of [p, p + bytes) from all host cores, so that a copy into
// it (a DMA's pageable staging, or a memcpy) no longer takes its page faults one at a time.
// The bytes written are zero; the memory's contents are otherwise unspecified before and after.
void host_prefault(void* p, uint64_t bytes);

// memcpy on all host cores (one thread below a few MB): a copy into fresh memory takes its
// page faults in parallel, and a copy into or out of pinned staging keeps up with the DMA.
void host_copy(void* dst, const void* src, uint64_t bytes);

}  // namespace boundtree
