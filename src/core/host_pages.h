// Page faults and copies of host memory on all host cores (host code, OpenMP).
#pragma once

#include <cstdint>

#include "boundtree/host_vector.h"

namespace boundtree {

// Writes one byte in every page of [p, p + bytes) from all host cores, so that a copy into
// it (a DMA's pageable staging, or a memcpy) no longer takes its page faults one at a time.
// The bytes written are zero; the memory's contents are otherwise unspecified before and after.
void host_prefault(void* p, uint64_t bytes);

// memcpy on all host cores (one thread below a few MB): a copy into fresh memory takes its
// page faults in parallel, and a copy into or out of pinned staging keeps up with the DMA.
void host_copy(void* dst, const void* src, uint64_t bytes);

// Grows a host array to n elements that a copy is about to fill: the new elements are not
// zeroed (HostVector), and their pages are faulted in on all host cores.
template <class T>
void resize_for_copy(HostVector<T>& v, uint64_t n) {
  const uint64_t old = v.size();
  v.resize(n);
  if (n > old) host_prefault(v.data() + old, (n - old) * sizeof(T));
}

}  // namespace boundtree
