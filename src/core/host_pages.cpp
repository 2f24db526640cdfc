#include "core/host_pages.h"

#include <omp.h>
#include <sys/mman.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

#if defined(__linux__) && !defined(MADV_POPULATE_WRITE)
#define MADV_POPULATE_WRITE 23  // Linux 5.14; older C headers lack the name
#endif

namespace boundtree {

namespace {
// Below a few MB one thread is quicker than starting the others.
constexpr uint64_t kParallelBytes = 4ull << 20;
}  // namespace

void host_advise_huge_pages(void* p, uint64_t bytes) {
#if defined(MADV_HUGEPAGE)
  constexpr uintptr_t kHuge = uintptr_t(2) << 20;
  const uintptr_t b = (reinterpret_cast<uintptr_t>(p) + kHuge - 1) & ~(kHuge - 1);
  const uintptr_t e = (reinterpret_cast<uintptr_t>(p) + bytes) & ~(kHuge - 1);
  if (p && e > b) ::madvise(reinterpret_cast<void*>(b), e - b, MADV_HUGEPAGE);  // a hint: failure is harmless
#else
  (void)p;
  (void)bytes;
#endif
}

bool host_populate(void* p, uint64_t bytes, int threads) {
#if defined(MADV_POPULATE_WRITE)
  if (!p || !bytes) return true;
  host_advise_huge_pages(p, bytes);
  const long ps = sysconf(_SC_PAGESIZE);
  const uintptr_t page = ps > 0 ? uintptr_t(ps) : 4096;
  // Whole pages holding the range: the first and last belong to the same mapping.
  const uintptr_t b = reinterpret_cast<uintptr_t>(p) & ~(page - 1);
  const uintptr_t e = (reinterpret_cast<uintptr_t>(p) + bytes + page - 1) & ~(page - 1);
  constexpr uintptr_t kPiece = uintptr_t(8) << 20;  // a multiple of the 2 MB huge page
  const int64_t pieces = int64_t((e - b + kPiece - 1) / kPiece);
  std::atomic<bool> ok{true};
  const auto populate = [&](int64_t i) {
    const uintptr_t s = b + uintptr_t(i) * kPiece, len = e - s < kPiece ? e - s : kPiece;
    int rc;
    do rc = ::madvise(reinterpret_cast<void*>(s), len, MADV_POPULATE_WRITE);
    while (rc != 0 && (errno == EINTR || errno == EAGAIN));
    if (rc != 0) ok = false;
  };
  if (e - b < kParallelBytes || threads == 1) {
    for (int64_t i = 0; i < pieces && ok; ++i) populate(i);
  } else {
#pragma omp parallel for schedule(dynamic, 1) num_threads(threads > 0 ? threads : omp_get_max_threads())
    for (int64_t i = 0; i < pieces; ++i)
      if (ok) populate(i);
  }
  return ok;
#else
  (void)p;
  (void)bytes;
  (void)threads;
  return false;
#endif
}

void HostPopulateAhead::add(void* p, uint64_t bytes) {
  if (!p || !bytes || failed_) return;
  if (!worker_) worker_.reset(new SerialWorker());
  pending_.push_back(worker_->submit([this, p, bytes] {
    if (!failed_ && !host_populate(p, bytes, threads_)) failed_ = true;
  }));
}

bool HostPopulateAhead::finish() {
  for (auto& f : pending_) f.get();
  pending_.clear();
  return !failed_;
}

void host_prefault(void* p, uint64_t bytes) {
  if (!p || bytes < kParallelBytes) return;
  if (host_populate(p, bytes)) return;  // the kernel faults the pages in without our writes
  const long ps = sysconf(_SC_PAGESIZE);
  const int64_t page = ps > 0 ? int64_t(ps) : 4096;
  char* base = static_cast<char*>(p);
  const int64_t pages = int64_t((bytes + uint64_t(page) - 1) / uint64_t(page));
#pragma omp parallel for schedule(static, 256)
  for (int64_t i = 0; i < pages; ++i) base[i * page] = 0;
}

void host_copy(void* dst, const void* src, uint64_t bytes) {
  constexpr uint64_t kPiece = 1ull << 20;
  if (bytes < kParallelBytes) {
    if (bytes) std::memcpy(dst, src, bytes);
    return;
  }
  char* d = static_cast<char*>(dst);
  const char* s = static_cast<const char*>(src);
  const int64_t pieces = int64_t((bytes + kPiece - 1) / kPiece);
#pragma omp parallel for schedule(static)
  for (int64_t i = 0; i < pieces; ++i) {
    const uint64_t off = uint64_t(i) * kPiece;
    std::memcpy(d + off, s + off, bytes - off < kPiece ? bytes - off : kPiece);
  }
}

}  // namespace boundtree
