// Host page population (src/core/host_pages.h): pages faulted in without their contents
// changing, also while another thread copies into them.
#include <gtest/gtest.h>

#include <sys/mman.h>
#include <unistd.h>

#include <cstring>
#include <vector>

#include "core/host_pages.h"

using namespace boundtree;

namespace {

// Fresh anonymous pages (none resident until touched), unmapped on destruction.
struct FreshPages {
  size_t bytes;
  char* p;
  explicit FreshPages(size_t n) : bytes(n) {
    void* m = mmap(nullptr, n, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
    p = m == MAP_FAILED ? nullptr : static_cast<char*>(m);
  }
  ~FreshPages() {
    if (p) munmap(p, bytes);
  }
  // Pages of [off, off + len) the kernel holds in memory.
  size_t resident(size_t off, size_t len) const {
    const size_t page = size_t(sysconf(_SC_PAGESIZE));
    std::vector<unsigned char> in((len + page - 1) / page);
    if (mincore(p + off, len, in.data()) != 0) return 0;
    size_t r = 0;
    for (unsigned char c : in) r += c & 1;
    return r;
  }
};

uint32_t pattern(size_t i) { return uint32_t(i * 2654435761u) ^ 0x5bd1e995u; }

}  // namespace

TEST(HostPages, PopulateFaultsPagesInAndKeepsContents) {
  const size_t n = 24u << 20, page = size_t(sysconf(_SC_PAGESIZE));
  FreshPages m(n);
  ASSERT_NE(m.p, nullptr);
  // The first half written, the second half never touched.
  uint32_t* w = reinterpret_cast<uint32_t*>(m.p);
  for (size_t i = 0; i < n / 8; ++i) w[i] = pattern(i);
  // (2 MB left out: a huge page of the written half may reach past its end)
  ASSERT_EQ(m.resident(n / 2 + (2u << 20), n / 2 - (2u << 20)), 0u);
  // An unaligned range: the pages holding its first and last bytes count too.
  if (!host_populate(m.p + 100, n - 200)) GTEST_SKIP() << "this kernel has no MADV_POPULATE_WRITE";
  EXPECT_EQ(m.resident(0, n), n / page);
  for (size_t i = 0; i < n / 8; ++i) ASSERT_EQ(w[i], pattern(i)) << "word " << i;
  for (size_t i = n / 8; i < n / 4; ++i) ASSERT_EQ(w[i], 0u) << "word " << i;  // fresh pages read zero
}

TEST(HostPages, PopulateAheadBesideCopiesLosesNothing) {
  // A copier fills the array front to back in pieces while the populator faults in ranges of
  // it (the out-of-core build's node downloads): every copied word must survive.
  const size_t n = 64u << 20, piece = 1u << 20;
  FreshPages m(n);
  ASSERT_NE(m.p, nullptr);
  std::vector<uint32_t> src(piece / 4);
  HostPopulateAhead ahead(2);
  ahead.add(m.p, n / 2);
  ahead.add(m.p + n / 2, n / 2);
  for (size_t off = 0; off < n; off += piece) {
    for (size_t i = 0; i < src.size(); ++i) src[i] = pattern(off / 4 + i);
    std::memcpy(m.p + off, src.data(), piece);
  }
  const bool populated = ahead.finish();
  const uint32_t* w = reinterpret_cast<const uint32_t*>(m.p);
  for (size_t i = 0; i < n / 4; ++i) ASSERT_EQ(w[i], pattern(i)) << "word " << i;
  if (populated) EXPECT_EQ(m.resident(0, n), n / size_t(sysconf(_SC_PAGESIZE)));
}

TEST(HostPages, PrefaultFaultsPagesIn) {
  const size_t n = 16u << 20;
  FreshPages m(n);
  ASSERT_NE(m.p, nullptr);
  host_prefault(m.p, n);
  EXPECT_EQ(m.resident(0, n), n / size_t(sysconf(_SC_PAGESIZE)));
}
