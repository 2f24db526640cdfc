// Page faults of fresh host memory on all host cores (host code, OpenMP).
#pragma once

#include <cstdint>

namespace boundtree {

// Writes one byte in every page of [p, p + bytes) from all host cores, so that a copy into
// it (a DMA's pageable staging, or a memcpy) no longer takes its page faults one at a time.
// The bytes written are zero; the memory's contents are otherwise unspecified before and after.
void host_prefault(void* p, uint64_t bytes);

}  // namespace boundtree
