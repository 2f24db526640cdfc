#include "memory/pool.h"

#include <sys/mman.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstdlib>

#include "boundtree/errors.h"

namespace boundtree {

namespace {
uint64_t align_up(uint64_t v, uint64_t a) { return (v + a - 1) / a * a; }
void release_host(void* base, uint64_t bytes) {
  if (base) munmap(base, bytes);
}
}  // namespace

Reservation reserve_host_memory(uint64_t bytes) {
  Reservation r;
  r.bytes = bytes;
  if (bytes == 0) return r;
  // MAP_NORESERVE: pages are committed on first touch, so an "unbounded" pool reserves
  // address space, not RAM; the pool's footprint is what the build really touched.
  void* p = mmap(nullptr, bytes, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS | MAP_NORESERVE, -1, 0);
  if (p == MAP_FAILED)
    throw MemoryLimitError("cannot reserve " + format_bytes(bytes) + " of host memory for the pool", bytes);
  r.base = p;
  r.release = release_host;
  return r;
}

MemoryPool::MemoryPool(Reservation reservation, uint64_t block_bytes)
    : reservation_(reservation),
      capacity_(reservation.bytes / kAlignment * kAlignment),
      block_bytes_(align_up(std::max<uint64_t>(block_bytes, kAlignment), kAlignment)) {}

MemoryPool::~MemoryPool() {
  if (reservation_.release) reservation_.release(reservation_.base, reservation_.bytes);
}

uint64_t MemoryPool::free_bytes() const {
  uint64_t f = capacity() - footprint();
  for (auto& h : holes_) f += h.second;
  return f;
}

uint64_t MemoryPool::largest_free_range() const {
  uint64_t best = capacity() - footprint();
  for (auto& h : holes_) best = std::max(best, h.second);
  return best;
}

void MemoryPool::check_injection(uint64_t bytes, const char* what) {
  uint64_t index = allocation_count_++;
  if (fail_at_ >= 0 && int64_t(index) == fail_at_) {
    fail_at_ = -1;
    throw PoolExhausted(std::string("injected allocation failure at allocation #") + std::to_string(index) +
                            " (" + what + ", " + format_bytes(bytes) + ")",
                        bytes, footprint(), true);
  }
}

void MemoryPool::exhausted(uint64_t bytes, const char* what) {
  throw PoolExhausted(std::string("memory pool exhausted: ") + what + " needs " + format_bytes(bytes) +
                          ", pool of " + format_bytes(capacity()) + " has " + format_bytes(free_bytes()) +
                          " free (largest range " + format_bytes(largest_free_range()) + ")",
                      bytes, footprint(), false);
}

void MemoryPool::touch_high_water() { high_water_ = std::max(high_water_, footprint()); }

void* MemoryPool::allocate(uint64_t bytes, const char* what) {
  check_injection(bytes, what);
  // Checked before rounding: a huge request (an underflowed size) must not wrap to a small one.
  if (bytes > capacity()) exhausted(bytes, what);
  uint64_t size = align_up(std::max<uint64_t>(bytes, 1), kAlignment);
  // First fit by address among the holes keeps live data packed toward the low end.
  for (auto it = holes_.begin(); it != holes_.end(); ++it) {
    if (it->second >= size) {
      uint64_t off = it->first, rest = it->second - size;
      holes_.erase(it);
      if (rest) holes_.emplace(off + size, rest);
      live_.emplace(off, size);
      live_bytes_ += size;
      return base() + off;
    }
  }
  uint64_t limit = capacity() - blocks_.size() * block_bytes_;
  if (size > limit - low_top_) exhausted(size, what);  // low_top_ <= limit always; no overflow
  uint64_t off = low_top_;
  low_top_ += size;
  live_.emplace(off, size);
  live_bytes_ += size;
  touch_high_water();
  return base() + off;
}

void MemoryPool::deallocate(void* p) {
  if (!p) return;
  uint64_t off = uint64_t(static_cast<char*>(p) - base());
  auto it = live_.find(off);
  if (it == live_.end()) {
    std::fprintf(stderr, "boundtree: pool deallocate of unknown pointer (offset %llu)\n", (unsigned long long)off);
    std::abort();
  }
  uint64_t size = it->second;
  live_.erase(it);
  live_bytes_ -= size;
  // Coalesce with neighbouring holes; a hole touching low_top_ lowers it instead.
  auto next = holes_.lower_bound(off);
  if (next != holes_.end() && next->first == off + size) {
    size += next->second;
    next = holes_.erase(next);
  }
  if (next != holes_.begin()) {
    auto prev = std::prev(next);
    if (prev->first + prev->second == off) {
      off = prev->first;
      size += prev->second;
      holes_.erase(prev);
    }
  }
  if (off + size == low_top_) {
    low_top_ = off;
  } else {
    holes_.emplace(off, size);
  }
}

void* MemoryPool::allocate_block(const char* what) {
  check_injection(block_bytes_, what);
  uint64_t new_bottom = capacity() - (blocks_.size() + 1) * block_bytes_;
  if (capacity() < (blocks_.size() + 1) * block_bytes_ || new_bottom < low_top_) exhausted(block_bytes_, what);
  void* p = base() + new_bottom;
  blocks_.push_back(p);
  touch_high_water();
  return p;
}

void MemoryPool::release_blocks_to(size_t count) {
  if (blocks_.size() > count) blocks_.resize(count);
}

uint64_t MemoryPool::offset_of(const void* p) const { return uint64_t(static_cast<const char*>(p) - base()); }

uint64_t parse_bytes(const std::string& text) {
  std::string s;
  for (char c : text)
    if (!std::isspace((unsigned char)c)) s += char(std::tolower((unsigned char)c));
  if (s.empty() || s == "none" || s == "unbounded" || s == "0") return 0;
  size_t pos = 0;
  double value = 0;
  try {
    value = std::stod(s, &pos);
  } catch (...) {
    throw Error("cannot read a memory size from '" + text + "' (examples: 512MB, 1.5GiB, 1000000)");
  }
  std::string unit = s.substr(pos);
  double mult = 1;
  if (unit == "" || unit == "b") mult = 1;
  else if (unit == "k" || unit == "kb" || unit == "kib") mult = 1024.0;
  else if (unit == "m" || unit == "mb" || unit == "mib") mult = 1024.0 * 1024;
  else if (unit == "g" || unit == "gb" || unit == "gib") mult = 1024.0 * 1024 * 1024;
  else if (unit == "t" || unit == "tb" || unit == "tib") mult = 1024.0 * 1024 * 1024 * 1024;
  else throw Error("unknown memory unit '" + unit + "' in '" + text + "' (use B, KB, MB, GB, TB)");
  if (!(value >= 0) || !std::isfinite(value)) throw Error("memory size must be a non-negative number: '" + text + "'");
  // llround is undefined past 2^63: refuse sizes no machine has.
  if (value * mult >= 9.0e18) throw Error("memory size is too large: '" + text + "'");
  return uint64_t(std::llround(value * mult));
}

std::string format_bytes(uint64_t bytes) {
  char buf[64];
  if (bytes >= (1ull << 30)) std::snprintf(buf, sizeof buf, "%.2f GiB", bytes / double(1ull << 30));
  else if (bytes >= (1ull << 20)) std::snprintf(buf, sizeof buf, "%.2f MiB", bytes / double(1ull << 20));
  else if (bytes >= 1024) std::snprintf(buf, sizeof buf, "%.1f KiB", bytes / 1024.0);
  else std::snprintf(buf, sizeof buf, "%llu B", (unsigned long long)bytes);
  return buf;
}

}  // namespace boundtree
