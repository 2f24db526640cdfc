// Page faults and copies of host memory on all host cores (host code, OpenMP).
#pragma once

#include <atomic>
#include <cstdint>
#include <future>
#include <memory>
#include <system_error>
#include <thread>
#include <utility>
#include <vector>

#include "boundtree/host_vector.h"
#include "exec/serial_worker.h"

namespace boundtree {

// Asks the kernel to back the whole 2 MB pages inside [p, p + bytes) with huge pages (Linux
// transparent huge pages, where enabled for madvise or always): a large array then takes one
// page fault per 2 MB instead of 512, and is given back as fast (512 MB on a 2-core VM:
// 62-72 ms to fault in against 400, 2 ms to free against 100). A hint: no effect elsewhere.
void host_advise_huge_pages(void* p, uint64_t bytes);

// Writes one byte in every page of [p, p + bytes) from all host cores (huge pages advised
// first), so that a copy into it (a DMA's pageable staging, or a memcpy) no longer takes its
// page faults one at a time.
// The bytes written are zero; the memory's contents are otherwise unspecified before and after.
void host_prefault(void* p, uint64_t bytes);

// Faults [p, p + bytes) in writable without writing to it (Linux MADV_POPULATE_WRITE, kernel
// 5.14 on), huge pages advised first, on up to `threads` host cores (0: all). Unlike
// host_prefault it leaves the contents as they are, so it may run beside copies into the same
// memory. Returns false where the kernel cannot (some pages may then be in, the rest not).
bool host_populate(void* p, uint64_t bytes, int threads = 0);

// Populates host ranges on a thread of its own while the caller goes on (a GPU build, the
// copies of earlier ranges): a copy from the GPU into fresh pageable memory otherwise takes
// its page faults as it goes (5 GB/s for a batch's nodes, terrain 8M on an H200's host,
// 2026-12-21). Ranges are done in the order given. The memory must stay mapped until
// finish() or the destructor, which wait.
class HostPopulateAhead {
 public:
  explicit HostPopulateAhead(int threads = 0) : threads_(threads) {}
  ~HostPopulateAhead() {
    try {
      finish();
    } catch (...) {  // a task cannot throw (host_populate reports by its result); never from here
    }
  }
  HostPopulateAhead(const HostPopulateAhead&) = delete;
  HostPopulateAhead& operator=(const HostPopulateAhead&) = delete;
  void add(void* p, uint64_t bytes);
  // Waits for every range added; false where the kernel could not populate one (the caller
  // may then fault them in itself, host_prefault).
  bool finish();

 private:
  int threads_;
  std::atomic<bool> failed_{false};
  std::vector<std::future<void>> pending_;
  std::unique_ptr<SerialWorker> worker_;  // started by the first add
};

// A share of the host's cores for work beside the caller's: hardware threads / divisor, at
// least one.
inline int host_helper_threads(int divisor) {
  const unsigned hw = std::thread::hardware_concurrency();
  return hw / unsigned(divisor) > 0 ? int(hw / unsigned(divisor)) : 1;
}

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

// Frees a large host array on a thread of its own, so that the caller does not wait for it:
// giving 192 MB of touched pages back to the kernel took 14 ms on a 2-core VM (it unmaps them
// page by page), at the end of every out-of-core BVH build. Small arrays are freed here.
template <class T>
void free_in_background(HostVector<T>&& v) {
  HostVector<T> mine(std::move(v));
  v = HostVector<T>();
  if (mine.capacity() * sizeof(T) < (16ull << 20)) return;
  try {
    std::thread([a = std::move(mine)]() mutable { HostVector<T>().swap(a); }).detach();
  } catch (const std::system_error&) {
    // No thread to be had: the array is freed here, and the finished build stands.
  }
}

}  // namespace boundtree
