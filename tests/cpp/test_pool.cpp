// The memory pool: layout, reuse, coalescing, exact high-water, exhaustion, fault injection,
// and the byte-size parser. Expectations are computed by hand from the layout rules in pool.h.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstring>
#include <map>
#include <random>
#include <vector>

#include "boundtree/errors.h"
#include "exec/exec.h"
#include "memory/pool.h"

using namespace boundtree;

namespace {

constexpr uint64_t MiB = 1ull << 20;
constexpr uint64_t A = MemoryPool::kAlignment;  // 256

uint64_t aligned(uint64_t b) { return (std::max<uint64_t>(b, 1) + A - 1) / A * A; }

struct PoolFixture : ::testing::Test {
  MemoryPool pool{reserve_host_memory(64 * MiB)};
  cpu::Context ctx;
  void SetUp() override { ctx.pool = &pool; }
  uint64_t off(const void* p) const { return pool.offset_of(p); }
};

}  // namespace

TEST_F(PoolFixture, StaticBuffersArePackedAtTheLowEnd) {
  void* a = pool.allocate(1000);  // 1024
  void* b = pool.allocate(256);   // 256
  void* c = pool.allocate(1);     // 256
  void* d = pool.allocate(0);     // zero bytes still take one aligned slot
  EXPECT_EQ(off(a), 0u);
  EXPECT_EQ(off(b), 1024u);
  EXPECT_EQ(off(c), 1280u);
  EXPECT_EQ(off(d), 1536u);
  EXPECT_EQ(pool.footprint(), 1792u);
  EXPECT_EQ(pool.bytes_in_use(), 1792u);
  EXPECT_EQ(pool.high_water(), 1792u);
  EXPECT_EQ(pool.live_allocations(), 4u);
  for (void* p : {a, b, c, d}) EXPECT_EQ(reinterpret_cast<uintptr_t>(p) % A, 0u);
  for (void* p : {d, c, b, a}) pool.deallocate(p);
  EXPECT_EQ(pool.footprint(), 0u);
  EXPECT_EQ(pool.high_water(), 1792u);
}

TEST_F(PoolFixture, NodeBlocksGrowDownFromTheTopAndAreAdjacent) {
  const uint64_t bb = pool.block_bytes();
  EXPECT_EQ(bb, 4 * MiB);
  void* low = pool.allocate(3000);  // 3072
  std::vector<void*> blocks;
  for (int i = 0; i < 5; ++i) blocks.push_back(pool.allocate_block());
  for (int i = 0; i < 5; ++i) {
    EXPECT_EQ(off(blocks[i]), 64 * MiB - (i + 1) * bb) << "block " << i;
    EXPECT_EQ(pool.block(i), blocks[i]);
    if (i) EXPECT_EQ(static_cast<char*>(blocks[i]) + bb, static_cast<char*>(blocks[i - 1]));  // adjacent
  }
  EXPECT_EQ(pool.block_count(), 5u);
  EXPECT_EQ(pool.footprint(), 3072 + 5 * bb);
  EXPECT_EQ(pool.bytes_in_use(), 3072 + 5 * bb);
  // Writing the whole of every block must not disturb the low end.
  std::memset(low, 0xab, 3000);
  for (void* b : blocks) std::memset(b, 0x11, bb);
  EXPECT_EQ(static_cast<unsigned char*>(low)[2999], 0xab);
  // Rollback frees the most recent blocks; new ones take the same places.
  pool.release_blocks_to(2);
  EXPECT_EQ(pool.block_count(), 2u);
  EXPECT_EQ(pool.footprint(), 3072 + 2 * bb);
  EXPECT_EQ(pool.allocate_block(), blocks[2]);
  pool.release_blocks_to(0);
  pool.release_blocks_to(7);  // no-op when fewer remain
  EXPECT_EQ(pool.block_count(), 0u);
  EXPECT_EQ(pool.high_water(), 3072 + 5 * bb);
  pool.deallocate(low);
}

TEST_F(PoolFixture, FirstFitReusesHolesByAddress) {
  void* a = pool.allocate(1024);
  void* b = pool.allocate(2048);
  void* c = pool.allocate(512);
  void* d = pool.allocate(4096);
  void* e = pool.allocate(256);
  EXPECT_EQ(off(e), 1024u + 2048 + 512 + 4096);
  pool.deallocate(b);  // hole [1024, 3072)
  pool.deallocate(d);  // hole [3584, 7680)
  EXPECT_EQ(pool.footprint(), 7936u);
  EXPECT_EQ(pool.free_bytes(), 64 * MiB - 7936 + 2048 + 4096);
  EXPECT_EQ(pool.largest_free_range(), 64 * MiB - 7936);
  void* f = pool.allocate(3000);  // 3072 does not fit the first hole: goes to the second
  EXPECT_EQ(off(f), 3584u);
  void* g = pool.allocate(1000);  // first hole, at its start
  EXPECT_EQ(off(g), 1024u);
  void* h = pool.allocate(1024);  // the rest of the first hole
  EXPECT_EQ(off(h), 2048u);
  void* i = pool.allocate(1024);  // the rest of the second hole: [6656, 7680)
  EXPECT_EQ(off(i), 3584u + 3072);
  void* j = pool.allocate(1);  // no hole left: top
  EXPECT_EQ(off(j), 7936u);
  EXPECT_EQ(pool.footprint(), 8192u);
  EXPECT_EQ(pool.high_water(), 8192u);
  for (void* p : {a, c, e, f, g, h, i, j}) pool.deallocate(p);
  EXPECT_EQ(pool.footprint(), 0u);
  EXPECT_EQ(pool.live_allocations(), 0u);
}

TEST_F(PoolFixture, FreedNeighboursCoalesce) {
  void* a = pool.allocate(1024);  // [0, 1024)
  void* b = pool.allocate(1024);  // [1024, 2048)
  void* c = pool.allocate(1024);  // [2048, 3072)
  void* d = pool.allocate(1024);  // [3072, 4096)
  void* e = pool.allocate(1024);  // [4096, 5120)
  pool.deallocate(b);
  pool.deallocate(d);
  pool.deallocate(c);  // joins both neighbours: one hole [1024, 4096)
  EXPECT_EQ(pool.free_bytes(), 64 * MiB - 5120 + 3072);
  void* big = pool.allocate(3072);  // fits only if coalesced
  EXPECT_EQ(off(big), 1024u);
  pool.deallocate(big);
  // Freeing the top allocation lowers the top through the adjacent hole.
  pool.deallocate(e);
  EXPECT_EQ(pool.footprint(), 1024u);
  pool.deallocate(a);
  EXPECT_EQ(pool.footprint(), 0u);
  void* again = pool.allocate(10);
  EXPECT_EQ(off(again), 0u);
  pool.deallocate(again);
  EXPECT_EQ(pool.high_water(), 5120u);
}

TEST_F(PoolFixture, HighWaterIsTheLargestFootprintEver) {
  // Hand-computed sequence: footprints 4096, 12288, 12288 + 4 MiB (peak), then lower.
  void* a = pool.allocate(4096);
  EXPECT_EQ(pool.high_water(), 4096u);
  void* b = pool.allocate(8192);
  EXPECT_EQ(pool.high_water(), 12288u);
  void* blk = pool.allocate_block();
  EXPECT_EQ(pool.high_water(), 12288u + 4 * MiB);
  pool.deallocate(b);
  pool.release_blocks_to(0);
  EXPECT_EQ(pool.footprint(), 4096u);
  void* c = pool.allocate(8192);  // footprint back to 12288: below the peak
  EXPECT_EQ(pool.high_water(), 12288u + 4 * MiB);
  pool.reset_high_water();
  EXPECT_EQ(pool.high_water(), 12288u);
  (void)blk;
  pool.deallocate(a);  // a hole below c: footprint unchanged
  EXPECT_EQ(pool.footprint(), 12288u);
  pool.deallocate(c);
  EXPECT_EQ(pool.footprint(), 0u);
}

TEST(Pool, RandomWorkloadKeepsInvariantsAndExactHighWater) {
  const uint64_t cap = 8 * MiB, bb = 256 * 1024;
  MemoryPool pool(reserve_host_memory(cap), bb);
  std::mt19937_64 rng(42);
  std::map<uint64_t, std::pair<uint64_t, uint8_t>> live;  // offset -> (aligned size, fill byte)
  uint64_t max_fp = 0;
  int exhausted = 0;
  for (int step = 0; step < 20000; ++step) {
    int op = int(rng() % 10);
    try {
      if (op < 5) {
        uint64_t bytes = (rng() % 4 == 0) ? rng() % (512 * 1024) : rng() % 4096;
        char* p = static_cast<char*>(pool.allocate(bytes));
        uint64_t o = pool.offset_of(p);
        uint8_t fill = uint8_t(rng());
        std::memset(p, fill, aligned(bytes));
        live[o] = {aligned(bytes), fill};
      } else if (op < 8 && !live.empty()) {
        auto it = live.begin();
        std::advance(it, rng() % live.size());
        const unsigned char* p = reinterpret_cast<unsigned char*>(pool.base() + it->first);
        // The data survived every other allocation (no overlap).
        ASSERT_EQ(p[0], it->second.second);
        ASSERT_EQ(p[it->second.first - 1], it->second.second);
        pool.deallocate(pool.base() + it->first);
        live.erase(it);
      } else if (op == 8) {
        pool.allocate_block();
      } else if (pool.block_count()) {
        pool.release_blocks_to(rng() % pool.block_count());
      }
    } catch (const PoolExhausted& e) {
      ++exhausted;
      EXPECT_FALSE(e.injected);
    }
    max_fp = std::max(max_fp, pool.footprint());
    ASSERT_LE(pool.footprint(), cap);
    ASSERT_EQ(pool.high_water(), max_fp) << "step " << step;
    ASSERT_EQ(pool.live_allocations(), live.size());
    // Live ranges stay below the lowest block and never overlap.
    uint64_t end = 0, limit = cap - pool.block_count() * bb;
    for (auto& kv : live) {
      ASSERT_GE(kv.first, end);
      end = kv.first + kv.second.first;
    }
    ASSERT_LE(end, limit);
  }
  EXPECT_GT(exhausted, 0);  // the workload does reach the bound
  EXPECT_LE(pool.high_water(), cap);
  for (auto& kv : live) pool.deallocate(pool.base() + kv.first);
  pool.release_blocks_to(0);
  EXPECT_EQ(pool.footprint(), 0u);
}

TEST(Pool, ExhaustionIsPoolExhaustedWithAMessage) {
  MemoryPool pool(reserve_host_memory(16 * MiB));
  void* a = pool.allocate(10 * MiB, "clipped triangles");
  try {
    pool.allocate(7 * MiB, "split candidates");
    FAIL() << "expected PoolExhausted";
  } catch (const PoolExhausted& e) {
    std::string msg = e.what();
    EXPECT_FALSE(e.injected);
    EXPECT_EQ(e.requested, 7 * MiB);
    EXPECT_EQ(e.footprint, 10 * MiB);
    EXPECT_NE(msg.find("split candidates"), std::string::npos) << msg;
    EXPECT_NE(msg.find("16.00 MiB"), std::string::npos) << msg;
  }
  // The failed request changed nothing; what fits exactly still fits.
  EXPECT_EQ(pool.live_allocations(), 1u);
  EXPECT_EQ(pool.footprint(), 10 * MiB);
  pool.allocate_block();
  EXPECT_THROW(pool.allocate(2 * MiB + 1), PoolExhausted);
  void* b = pool.allocate(2 * MiB);
  EXPECT_EQ(pool.footprint(), 16 * MiB);
  EXPECT_EQ(pool.high_water(), 16 * MiB);
  EXPECT_THROW(pool.allocate_block(), PoolExhausted);
  EXPECT_THROW(pool.allocate(1), PoolExhausted);
  pool.deallocate(b);
  pool.deallocate(a);
  pool.release_blocks_to(0);
  // A pool smaller than one block cannot hold a block.
  MemoryPool tiny(reserve_host_memory(1 * MiB));
  EXPECT_THROW(tiny.allocate_block(), PoolExhausted);
  EXPECT_EQ(tiny.footprint(), 0u);
}

TEST(Pool, HugeRequestsDoNotWrapAround) {
  // An underflowed size (e.g. n - 1 with n = 0) must be an error, not a tiny allocation.
  MemoryPool pool(reserve_host_memory(1 * MiB));
  void* a = pool.allocate(512);
  EXPECT_THROW(pool.allocate(~uint64_t(0)), PoolExhausted);
  EXPECT_THROW(pool.allocate(~uint64_t(0) - 300), PoolExhausted);
  EXPECT_THROW(pool.allocate(uint64_t(0) - 256), PoolExhausted);
  EXPECT_EQ(pool.footprint(), 512u);
  EXPECT_EQ(pool.live_allocations(), 1u);
  cpu::Context c;
  c.pool = &pool;
  EXPECT_THROW(cpu::Buffer<uint64_t>(c, (~uint64_t(0)) / 4, "overflowing count"), PoolExhausted);
  pool.deallocate(a);
  EXPECT_EQ(pool.live_allocations(), 0u);
}

TEST(Pool, UnboundedReservationIsLazy) {
  MemoryPool pool(cpu::reserve_backend_memory(0));  // "unbounded": address space only
  EXPECT_GT(pool.capacity(), 64 * MiB);
  void* p = pool.allocate(1 * MiB);
  EXPECT_EQ(pool.high_water(), 1 * MiB);
  pool.deallocate(p);
}

namespace {
// A build-like sequence: RAII buffers, node blocks released by a guard, sorts whose scratch
// comes from the pool, a scan. Returns a checksum of its results.
struct BlockGuard {
  MemoryPool& pool;
  size_t keep;
  ~BlockGuard() { pool.release_blocks_to(keep); }
};
uint64_t workload(cpu::Context& c) {
  BlockGuard guard{*c.pool, c.pool->block_count()};
  const uint64_t n = 3000;
  cpu::Buffer<uint32_t> keys(c, n, "keys");
  cpu::Buffer<uint64_t> keys64(c, n, "keys64");
  cpu::Buffer<uint32_t> vals(c, n, "values");
  for (uint64_t i = 0; i < n; ++i) {
    keys.data()[i] = uint32_t((i * 2654435761u) % 97);
    keys64.data()[i] = (uint64_t(keys.data()[i]) << 40) | (i % 5);
    vals.data()[i] = uint32_t(i);
  }
  auto* blk = static_cast<uint32_t*>(c.pool->allocate_block());
  cpu::sort_pairs(c, "sort32", keys.data(), vals.data(), n);
  cpu::Buffer<uint32_t> scan(c, n, "scan");
  cpu::exclusive_scan(c, "scan", keys.data(), scan.data(), n);
  cpu::sort_pairs(c, "sort64", keys64.data(), vals.data(), n);
  cpu::sort_keys(c, "sortk", keys.data(), n);
  auto* blk2 = static_cast<uint32_t*>(c.pool->allocate_block());
  blk[0] = 1;
  blk2[0] = 2;
  cpu::Buffer<char> tail(c, 1, "tail");
  uint64_t h = blk[0] + blk2[0];
  for (uint64_t i = 0; i < n; ++i) h = h * 1000003u + scan.data()[i] + 7u * vals.data()[i] + keys64.data()[i];
  return h;
}
}  // namespace

TEST(Pool, FaultInjectionAtEveryAllocationLeavesNoLeak) {
  MemoryPool pool(reserve_host_memory(32 * MiB));
  cpu::Context c;
  c.pool = &pool;
  uint64_t before = pool.allocation_count();
  uint64_t want = workload(c);
  uint64_t total = pool.allocation_count() - before;
  // 3 buffers + 2 blocks + scan + tail + scratch of three sorts.
  ASSERT_GE(total, 10u);
  EXPECT_EQ(pool.live_allocations(), 0u);
  for (uint64_t k = 0; k < total; ++k) {
    pool.fail_allocation(int64_t(k));
    try {
      workload(c);
      ADD_FAILURE() << "no failure injected at allocation " << k;
    } catch (const PoolExhausted& e) {
      EXPECT_TRUE(e.injected) << k;
      EXPECT_NE(std::string(e.what()).find("injected"), std::string::npos);
    } catch (const std::exception& e) {
      ADD_FAILURE() << "allocation " << k << ": untyped exception " << e.what();
    }
    EXPECT_EQ(pool.live_allocations(), 0u) << "leak after a failure at allocation " << k;
    EXPECT_EQ(pool.block_count(), 0u) << k;
    EXPECT_EQ(pool.footprint(), 0u) << k;
  }
  // Past the end nothing fails; an injection fires once only.
  pool.fail_allocation(int64_t(total));
  EXPECT_EQ(workload(c), want);
  pool.fail_allocation(-1);
  EXPECT_EQ(workload(c), want);
  EXPECT_LE(pool.high_water(), pool.capacity());
}

TEST(Pool, FaultInjectionCountsBothKinds) {
  MemoryPool pool(reserve_host_memory(16 * MiB));
  pool.fail_allocation(2);
  void* a = pool.allocate(10);
  void* b = pool.allocate_block();
  EXPECT_THROW(pool.allocate(10), PoolExhausted);
  void* c = pool.allocate(10);  // fires once
  EXPECT_EQ(pool.allocation_count(), 4u);
  pool.fail_allocation(0);
  EXPECT_THROW(pool.allocate_block(), PoolExhausted);
  EXPECT_EQ(pool.block_count(), 1u);
  (void)b;
  pool.deallocate(a);
  pool.deallocate(c);
  pool.release_blocks_to(0);
}

TEST(Pool, SortScratchIsCountedInTheHighWaterMark) {
  MemoryPool pool(reserve_host_memory(64 * MiB));
  cpu::Context c;
  c.pool = &pool;
  const uint64_t n = 100000;
  {
    cpu::Buffer<uint64_t> k(c, n, "k");
    cpu::Buffer<uint32_t> v(c, n, "v");
    for (uint64_t i = 0; i < n; ++i) { k.data()[i] = (i * 0x9e3779b97f4a7c15ull); v.data()[i] = uint32_t(i); }
    uint64_t own = pool.footprint();
    cpu::sort_pairs(c, "sort", k.data(), v.data(), n);
    EXPECT_GE(pool.high_water(), own + n * (8 + 4));  // scratch of n keys + n values
    for (uint64_t i = 1; i < n; ++i) ASSERT_LE(k.data()[i - 1], k.data()[i]);
  }
  EXPECT_EQ(pool.live_allocations(), 0u);
}

TEST(ParseBytes, Units) {
  EXPECT_EQ(parse_bytes("512MB"), 512 * MiB);
  EXPECT_EQ(parse_bytes("512mb"), 512 * MiB);
  EXPECT_EQ(parse_bytes("1.5GiB"), 3ull << 29);
  EXPECT_EQ(parse_bytes("1.5 GiB"), 3ull << 29);
  EXPECT_EQ(parse_bytes("12 kb"), 12288u);
  EXPECT_EQ(parse_bytes("1000000"), 1000000u);
  EXPECT_EQ(parse_bytes("64B"), 64u);
  EXPECT_EQ(parse_bytes("2T"), 2ull << 40);
  EXPECT_EQ(parse_bytes("  4 G "), 4ull << 30);
  EXPECT_EQ(parse_bytes("0"), 0u);
  EXPECT_EQ(parse_bytes(""), 0u);
  EXPECT_EQ(parse_bytes("unbounded"), 0u);
  EXPECT_EQ(parse_bytes("None"), 0u);
}

TEST(ParseBytes, BadInputIsAnError) {
  for (const char* bad : {"12 parsecs", "MB", "abc", "-5MB", "nan", "inf", "1.5.3GB", "10 MiBs", "1e30TB"}) {
    EXPECT_THROW(parse_bytes(bad), Error) << bad;
  }
  try {
    parse_bytes("12 parsecs");
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("parsecs"), std::string::npos) << e.what();
  }
}

TEST(FormatBytes, Cases) {
  EXPECT_EQ(format_bytes(0), "0 B");
  EXPECT_EQ(format_bytes(1023), "1023 B");
  EXPECT_EQ(format_bytes(1024), "1.0 KiB");
  EXPECT_EQ(format_bytes(1536), "1.5 KiB");
  EXPECT_EQ(format_bytes(MiB), "1.00 MiB");
  EXPECT_EQ(format_bytes(3ull << 29), "1.50 GiB");
  // What format_bytes prints, parse_bytes reads back (to the printed precision).
  for (uint64_t v : std::vector<uint64_t>{1, 1000, 4096, 5 * MiB, 3ull << 29, 7ull << 40}) {
    double back = double(parse_bytes(format_bytes(v)));
    EXPECT_NEAR(back, double(v), double(v) * 0.01) << format_bytes(v);
  }
}
