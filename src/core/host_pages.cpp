#include "core/host_pages.h"

#include <sys/mman.h>
#include <unistd.h>

#include <cstring>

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

void host_prefault(void* p, uint64_t bytes) {
  if (!p || bytes < kParallelBytes) return;
  host_advise_huge_pages(p, bytes);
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
