// The exec layer on the CPU backend: the backend self-test (the same one the GPU runs), direct
// checks of each primitive against std:: references on edge sizes, and determinism across
// OpenMP thread counts.
#include <gtest/gtest.h>
#include <omp.h>

#include <algorithm>
#include <numeric>
#include <random>
#include <vector>

#include "exec/exec.h"
#include "exec/selftest.h"
#include "boundtree/math.h"
#include <cstring>

using namespace boundtree;
using namespace boundtree::cpu;

namespace {

std::vector<uint64_t> edge_sizes() {
  std::vector<uint64_t> s = {0, 1, 2, 3};
  for (int k : {4, 9, 13, 16})
    for (int d : {-1, 0, 1}) s.push_back((1ull << k) + d);
  return s;
}

struct ExecFixture : ::testing::Test {
  MemoryPool pool{reserve_backend_memory(64ull << 20)};
  Context c;
  void SetUp() override { c.pool = &pool; }
  void TearDown() override {
    EXPECT_EQ(pool.live_allocations(), 0u);
    EXPECT_LE(pool.high_water(), pool.capacity());
  }
};

struct MergeBox {
  Aabb operator()(const Aabb& a, const Aabb& b) const {
    Aabb r = a;
    r.grow(b);
    return r;
  }
};

bool same_box(const Aabb& a, const Aabb& b) { return std::memcmp(&a, &b, sizeof(Aabb)) == 0; }

}  // namespace

TEST(ExecSelftest, CpuBackendPasses) {
  ExecSelftestReport r = cpu::run_exec_selftest(12345);
  EXPECT_EQ(r.backend, "cpu");
  EXPECT_EQ(r.failures, 0u) << r.first_failure;
  for (auto& f : r.failure_list) ADD_FAILURE() << f;
  EXPECT_GT(r.checks, 500u);
  EXPECT_EQ(r.live_allocations_after, 0u);
  EXPECT_EQ(r.blocks_after, 0u);
  EXPECT_GT(r.pool_high_water, 0u);
  EXPECT_LE(r.pool_high_water, r.pool_capacity);
  EXPECT_GT(r.scratch_allocations, 0u);
  EXPECT_TRUE(r.passed());
}

TEST_F(ExecFixture, ParallelForCoversEachIndexOnce) {
  for (uint64_t n : edge_sizes()) {
    Buffer<uint32_t> hits(c, n + 1, "hits");
    fill(c, hits.data(), n + 1, 0u);
    uint32_t* h = hits.data();
    parallel_for(c, "count", n, [=](uint64_t i) { h[i] += 1; });
    for (uint64_t i = 0; i < n; ++i) ASSERT_EQ(h[i], 1u) << "n=" << n << " i=" << i;
    EXPECT_EQ(h[n], 0u) << "n=" << n;  // nothing past the end
  }
}

TEST_F(ExecFixture, ScansMatchStd) {
  std::mt19937 rng(1);
  for (uint64_t n : edge_sizes()) {
    std::vector<uint32_t> in(n);
    for (auto& v : in) v = rng() % 100;
    Buffer<uint32_t> out(c, n, "out");
    std::vector<uint32_t> want(n);
    std::exclusive_scan(in.begin(), in.end(), want.begin(), 5u);
    exclusive_scan(c, "ex", in.data(), out.data(), n, 5u);
    EXPECT_TRUE(std::equal(want.begin(), want.end(), out.data())) << "exclusive n=" << n;
    std::inclusive_scan(in.begin(), in.end(), want.begin());
    inclusive_scan(c, "in", in.data(), out.data(), n);
    EXPECT_TRUE(std::equal(want.begin(), want.end(), out.data())) << "inclusive n=" << n;
  }
}

TEST_F(ExecFixture, SortsAreStableAndMatchStd) {
  std::mt19937_64 rng(2);
  for (uint64_t n : edge_sizes()) {
    std::vector<uint32_t> k(n), v(n);
    std::vector<uint64_t> k64(n);
    for (uint64_t i = 0; i < n; ++i) {
      k[i] = uint32_t(rng() % (n / 3 + 1));
      k64[i] = (rng() % 7) << 50 | (rng() % 3);
      v[i] = uint32_t(i);
    }
    std::vector<uint32_t> order(n);
    std::iota(order.begin(), order.end(), 0u);
    std::stable_sort(order.begin(), order.end(), [&](uint32_t a, uint32_t b) { return k[a] < k[b]; });
    std::vector<uint32_t> kk = k, vv = v;
    sort_pairs(c, "sp", kk.data(), vv.data(), n);
    for (uint64_t i = 0; i < n; ++i) {
      ASSERT_EQ(vv[i], order[i]) << "n=" << n << " i=" << i;
      ASSERT_EQ(kk[i], k[order[i]]);
    }
    std::iota(order.begin(), order.end(), 0u);
    std::stable_sort(order.begin(), order.end(), [&](uint32_t a, uint32_t b) { return k64[a] < k64[b]; });
    std::vector<uint64_t> kk64 = k64;
    vv = v;
    sort_pairs(c, "sp64", kk64.data(), vv.data(), n);
    EXPECT_TRUE(std::equal(order.begin(), order.end(), vv.begin())) << "64-bit n=" << n;
    std::vector<uint64_t> ks = k64;
    sort_keys(c, "sk", ks.data(), n);
    std::sort(k64.begin(), k64.end());
    EXPECT_EQ(ks, k64) << "sort_keys n=" << n;
  }
}

TEST_F(ExecFixture, FloatSortTreatsSignedZerosAsEqual) {
  // CUB's radix sort orders -0.0 and +0.0 as equal; a stable sort keeps them in input order.
  std::vector<float> k = {0.0f, -0.0f, 1.0f, -0.0f, 0.0f, -1.0f};
  std::vector<uint32_t> v = {0, 1, 2, 3, 4, 5};
  sort_pairs(c, "spf", k.data(), v.data(), k.size());
  EXPECT_EQ(v, (std::vector<uint32_t>{5, 0, 1, 3, 4, 2}));
}

TEST_F(ExecFixture, ReduceByKeyAndReduceMatchStd) {
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<float> u(-10.f, 10.f);
  for (uint64_t n : edge_sizes()) {
    std::vector<uint32_t> keys(n), vals(n);
    std::vector<Aabb> boxes(n);
    for (uint64_t i = 0; i < n; ++i) {
      keys[i] = uint32_t(i / (1 + rng() % 4)) % 3;  // runs, with repeats of the same key apart
      vals[i] = uint32_t(rng() % 1000);
      Vec3 p{u(rng), u(rng), u(rng)};
      boxes[i] = {p, p + Vec3{1, 2, 3}};
    }
    std::vector<uint32_t> wk, wv;
    std::vector<Aabb> wb;
    for (uint64_t i = 0; i < n; ++i) {
      if (i == 0 || keys[i] != keys[i - 1]) { wk.push_back(keys[i]); wv.push_back(vals[i]); wb.push_back(boxes[i]); }
      else { wv.back() += vals[i]; wb.back().grow(boxes[i]); }
    }
    std::vector<uint32_t> ko(n), vo(n);
    std::vector<Aabb> bo(n);
    uint64_t m = reduce_by_key(c, "rbk", keys.data(), vals.data(), n, ko.data(), vo.data(), std::plus<uint32_t>());
    ASSERT_EQ(m, wk.size()) << "n=" << n;
    EXPECT_TRUE(std::equal(wk.begin(), wk.end(), ko.begin()));
    EXPECT_TRUE(std::equal(wv.begin(), wv.end(), vo.begin()));
    m = reduce_by_key(c, "rbkb", keys.data(), boxes.data(), n, ko.data(), bo.data(), MergeBox());
    ASSERT_EQ(m, wb.size());
    for (uint64_t i = 0; i < m; ++i) ASSERT_TRUE(same_box(bo[i], wb[i])) << "n=" << n << " segment " << i;

    uint64_t sum = std::accumulate(vals.begin(), vals.end(), uint64_t(11));
    std::vector<uint64_t> v64(vals.begin(), vals.end());
    EXPECT_EQ(reduce(c, "sum", v64.data(), n, uint64_t(11), std::plus<uint64_t>()), sum);
    Aabb all = Aabb::empty();
    for (auto& b : boxes) all.grow(b);
    EXPECT_TRUE(same_box(reduce(c, "box", boxes.data(), n, Aabb::empty(), MergeBox()), all)) << "n=" << n;
  }
}

TEST_F(ExecFixture, CompactAndFillMatchStd) {
  std::mt19937 rng(4);
  for (uint64_t n : edge_sizes()) {
    std::vector<int32_t> in(n), want;
    std::vector<uint8_t> flags(n);
    for (uint64_t i = 0; i < n; ++i) {
      in[i] = int32_t(rng());
      flags[i] = uint8_t(rng() % 3 == 0);
    }
    for (uint64_t i = 0; i < n; ++i)
      if (flags[i]) want.push_back(in[i]);
    std::vector<int32_t> out(n + 1, 77);
    uint64_t m = compact(c, "compact", in.data(), flags.data(), n, out.data());
    ASSERT_EQ(m, want.size()) << "n=" << n;
    EXPECT_TRUE(std::equal(want.begin(), want.end(), out.begin()));
    EXPECT_EQ(out[m], 77);  // nothing written past the count
    fill(c, out.data(), n, int32_t(-3));
    EXPECT_EQ(std::count(out.begin(), out.begin() + n, -3), int64_t(n));
    EXPECT_EQ(out[n], 77);
  }
}

namespace {
// Everything a builder relies on being order-independent, at a given thread count.
struct Outputs {
  std::vector<uint32_t> sorted_keys, sorted_vals, scan, rbk_keys, rbk_vals, compacted;
  std::vector<uint64_t> sorted64;
  std::vector<Aabb> rbk_boxes;
  Aabb total;
  uint64_t sum;
};
Outputs run_all(Context& c, uint64_t n, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<float> u(-1e3f, 1e3f);
  std::vector<uint32_t> k(n), v(n), flags(n);
  std::vector<uint64_t> k64(n);
  std::vector<Aabb> boxes(n);
  for (uint64_t i = 0; i < n; ++i) {
    k[i] = uint32_t(rng() % 1000);
    v[i] = uint32_t(i);
    k64[i] = rng() % 5000;
    flags[i] = uint32_t(rng() % 2);
    Vec3 p{u(rng), u(rng), u(rng)};
    boxes[i] = {p, p + Vec3{0.5f, 0.25f, 1.f}};
  }
  Outputs o;
  o.sorted_keys = k;
  o.sorted_vals = v;
  sort_pairs(c, "sp", o.sorted_keys.data(), o.sorted_vals.data(), n);
  o.sorted64 = k64;
  std::vector<uint32_t> v2 = v;
  sort_pairs(c, "sp64", o.sorted64.data(), v2.data(), n);
  o.sorted_vals.insert(o.sorted_vals.end(), v2.begin(), v2.end());
  o.scan.resize(n);
  exclusive_scan(c, "scan", o.sorted_keys.data(), o.scan.data(), n);
  o.rbk_keys.resize(n);
  o.rbk_vals.resize(n);
  o.rbk_boxes.resize(n);
  uint64_t m = reduce_by_key(c, "rbk", o.sorted_keys.data(), v.data(), n, o.rbk_keys.data(), o.rbk_vals.data(),
                             std::plus<uint32_t>());
  reduce_by_key(c, "rbkb", o.sorted_keys.data(), boxes.data(), n, o.rbk_keys.data(), o.rbk_boxes.data(), MergeBox());
  o.rbk_keys.resize(m);
  o.rbk_vals.resize(m);
  o.rbk_boxes.resize(m);
  o.compacted.resize(n);
  o.compacted.resize(compact(c, "compact", v.data(), flags.data(), n, o.compacted.data()));
  o.total = reduce(c, "box", boxes.data(), n, Aabb::empty(), MergeBox());
  o.sum = reduce(c, "sum", k64.data(), n, uint64_t(0), std::plus<uint64_t>());
  return o;
}
bool same(const Outputs& a, const Outputs& b) {
  auto boxes_eq = [](const std::vector<Aabb>& x, const std::vector<Aabb>& y) {
    return x.size() == y.size() && std::memcmp(x.data(), y.data(), x.size() * sizeof(Aabb)) == 0;
  };
  return a.sorted_keys == b.sorted_keys && a.sorted_vals == b.sorted_vals && a.sorted64 == b.sorted64 &&
         a.scan == b.scan && a.rbk_keys == b.rbk_keys && a.rbk_vals == b.rbk_vals && boxes_eq(a.rbk_boxes, b.rbk_boxes) &&
         a.compacted == b.compacted && same_box(a.total, b.total) && a.sum == b.sum;
}
}  // namespace

TEST_F(ExecFixture, DeterministicAcrossThreadCounts) {
  int saved = omp_get_max_threads();
  for (uint64_t n : {uint64_t(1), uint64_t(1000), uint64_t(65537), uint64_t(200003)}) {
    omp_set_num_threads(1);
    Outputs ref = run_all(c, n, n);
    for (int threads : {2, 3, 4, 8}) {
      omp_set_num_threads(threads);
      EXPECT_TRUE(same(ref, run_all(c, n, n))) << "n=" << n << " threads=" << threads;
    }
  }
  omp_set_num_threads(saved);
}

TEST_F(ExecFixture, ManyThreadSortsShareThePoolSafely) {
  // Regression: thrust::omp's stable_sort allocated scratch from inside its parallel region,
  // racing on the pool with four or more threads.
  int saved = omp_get_max_threads();
  omp_set_num_threads(8);
  const uint64_t n = 300000;
  std::vector<uint32_t> k(n), v(n);
  for (int rep = 0; rep < 5; ++rep) {
    for (uint64_t i = 0; i < n; ++i) { k[i] = uint32_t((i * 2654435761u) >> (rep + 3)); v[i] = uint32_t(i); }
    sort_pairs(c, "sp", k.data(), v.data(), n);
    for (uint64_t i = 1; i < n; ++i) ASSERT_LE(k[i - 1], k[i]);
  }
  omp_set_num_threads(saved);
}

TEST_F(ExecFixture, PoolExhaustedInsideASortPropagates) {
  // Regression: the exception used to be thrown inside an OpenMP region (std::terminate).
  const uint64_t n = 1 << 18;
  std::vector<uint32_t> k(n), v(n);
  for (uint64_t i = 0; i < n; ++i) { k[i] = uint32_t(n - i); v[i] = uint32_t(i); }
  MemoryPool small(reserve_backend_memory(1ull << 20));  // too small for the sort's scratch
  Context sc;
  sc.pool = &small;
  EXPECT_THROW(sort_pairs(sc, "sp", k.data(), v.data(), n), PoolExhausted);
  EXPECT_EQ(small.live_allocations(), 0u);
  for (uint64_t k0 = 0; k0 < 2; ++k0) {
    pool.fail_allocation(int64_t(k0));
    EXPECT_THROW(sort_pairs(c, "sp", k.data(), v.data(), n), PoolExhausted);
    EXPECT_EQ(pool.live_allocations(), 0u);
  }
  pool.fail_allocation(-1);
}
