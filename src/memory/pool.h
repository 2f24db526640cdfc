// The build's memory pool (paper Sec. 3.3).
//
// One reservation of the whole bound at the start of a build. Static buffers and every other
// dynamic buffer are placed first-fit from the low end (so static ones, allocated first, sit
// compactly at the bottom); the constructed-node buffer grows in fixed blocks (4 MB) downward
// from the high end, so appending nodes never fragments the low end. The high-water mark is
// the largest footprint ever reached: (end of the highest low-end allocation) + (high-end
// blocks). It is exact and never exceeds the reservation.
//
// The pool is bookkeeping only; where the bytes live (host memory for the CPU backend,
// device memory for CUDA) is decided by the Reservation it is given.
#pragma once

#include <cstddef>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace boundtree {

// A raw memory range obtained once per build; release() is called by the pool's destructor.
struct Reservation {
  void* base = nullptr;
  uint64_t bytes = 0;
  void (*release)(void* base, uint64_t bytes) = nullptr;
};

Reservation reserve_host_memory(uint64_t bytes);  // lazily committed mmap on the host

class MemoryPool {
 public:
  static constexpr uint64_t kAlignment = 256;
  static constexpr uint64_t kDefaultBlockBytes = 4ull << 20;

  explicit MemoryPool(Reservation reservation, uint64_t block_bytes = kDefaultBlockBytes);
  ~MemoryPool();
  MemoryPool(const MemoryPool&) = delete;
  MemoryPool& operator=(const MemoryPool&) = delete;

  // Low-end allocation, first fit by address. Throws PoolExhausted when nothing fits.
  void* allocate(uint64_t bytes, const char* what = "buffer");
  void deallocate(void* p);

  // One block of the constructed-node buffer, placed just below the previous block.
  void* allocate_block(const char* what = "node block");
  // Frees the most recently allocated blocks until `count` remain (rollback, end of build).
  void release_blocks_to(size_t count);
  size_t block_count() const { return blocks_.size(); }
  uint64_t block_bytes() const { return block_bytes_; }
  void* block(size_t i) const { return blocks_[i]; }

  // The reservation rounded down to kAlignment, so that blocks placed from the top stay aligned.
  uint64_t capacity() const { return capacity_; }
  // The smallest bound whose pool holds `bytes` (what an error names as a bound that works).
  static constexpr uint64_t bound_for(uint64_t bytes) { return (bytes + kAlignment - 1) / kAlignment * kAlignment; }
  uint64_t footprint() const { return low_top_ + blocks_.size() * block_bytes_; }
  uint64_t high_water() const { return high_water_; }
  uint64_t bytes_in_use() const { return live_bytes_ + blocks_.size() * block_bytes_; }
  uint64_t live_allocations() const { return live_.size(); }
  // Bytes still available at the low end (holes plus the gap below the blocks).
  uint64_t free_bytes() const;
  // The largest single allocation that would succeed now.
  uint64_t largest_free_range() const;
  void reset_high_water() { high_water_ = footprint(); }

  // Fault injection: the k-th allocation from now (0-based, counting both kinds) throws.
  void fail_allocation(int64_t k) { fail_at_ = k < 0 ? -1 : int64_t(allocation_count_) + k; }
  uint64_t allocation_count() const { return allocation_count_; }

  // Offsets of live allocations, for layout tests.
  uint64_t offset_of(const void* p) const;
  char* base() const { return static_cast<char*>(reservation_.base); }

 private:
  void check_injection(uint64_t bytes, const char* what);
  void touch_high_water();
  [[noreturn]] void exhausted(uint64_t bytes, const char* what);

  Reservation reservation_;
  uint64_t capacity_;
  uint64_t block_bytes_;
  std::map<uint64_t, uint64_t> holes_;  // offset -> size, below low_top_
  std::map<uint64_t, uint64_t> live_;   // offset -> size
  std::vector<void*> blocks_;
  uint64_t low_top_ = 0, live_bytes_ = 0, high_water_ = 0;
  uint64_t allocation_count_ = 0;
  int64_t fail_at_ = -1;
};

// Parses "512MB", "1.5 GiB", "1000000" (bytes), "unbounded"/"none"/"" (-> 0).
uint64_t parse_bytes(const std::string& text);
std::string format_bytes(uint64_t bytes);

}  // namespace boundtree
