// Trace entry points upload their tree outside any pool: refuse, before uploading, a tree
// larger than the device's free memory (MemoryLimitError with the bytes it needs) rather than
// fail inside the upload. Nothing to check on the CPU, where the host arrays are used in place.
#pragma once

#include <cstdint>
#include <string>

#include "boundtree/errors.h"
#include "exec/exec.h"

namespace boundtree {
namespace BT_BACKEND {

// `what` names the tree in the message ("the BVH", "the kd-tree").
inline void require_device_room(const char* what, uint64_t bytes) {
#if defined(BOUNDTREE_CUDA_BACKEND)
  size_t free_b = 0, total_b = 0;
  if (cudaMemGetInfo(&free_b, &total_b) != cudaSuccess) {
    (void)cudaGetLastError();  // unknown free memory: let the upload itself report a failure
    return;
  }
  if (bytes > free_b)
    throw MemoryLimitError(std::string(what) + " (" + format_bytes(bytes) + ") does not fit the device's free memory (" +
                               format_bytes(free_b) + ")",
                           bytes);
#else
  (void)what;
  (void)bytes;
#endif
}

}  // namespace BT_BACKEND
}  // namespace boundtree
