// Self-test of the exec layer and the pool on this backend's memory (see selftest.h).
// Host references are plain sequential loops and std:: algorithms; data go to the backend
// with copy_to_device and come back with copy_to_host, so on CUDA every check runs on the GPU.
#include "exec/selftest.h"

#include <algorithm>
#include <chrono>
#include <cstring>
#include <random>
#include <string>
#include <vector>

#include "boundtree/math.h"
#include "exec/exec.h"

namespace boundtree {
namespace BT_BACKEND {
namespace selftest_detail {

BT_INLINE uint32_t st_mix32(uint64_t x) {
  x ^= x >> 33;
  x *= 0xff51afd7ed558ccdull;
  x ^= x >> 33;
  x *= 0xc4ceb9fe1a85ec53ull;
  x ^= x >> 33;
  return uint32_t(x);
}

struct StHashFill {
  uint32_t* out;
  uint64_t salt;
  BT_HD void operator()(uint64_t i) const { out[i] = st_mix32(i ^ salt); }
};
struct StReverseIncrement {
  const uint32_t* in;
  uint32_t* out;
  uint64_t n;
  BT_HD void operator()(uint64_t i) const { out[i] = in[n - 1 - i] + 1u; }
};
struct StWriteBlock {
  uint32_t* out;
  uint32_t tag;
  BT_HD void operator()(uint64_t i) const { out[i] = tag * 0x9e3779b9u + uint32_t(i); }
};
template <class T>
struct StSum {
  BT_HD T operator()(const T& a, const T& b) const { return a + b; }
};
struct StMaxU32 {
  BT_HD uint32_t operator()(uint32_t a, uint32_t b) const { return a > b ? a : b; }
};
struct StAabbMerge {
  BT_HD Aabb operator()(const Aabb& a, const Aabb& b) const {
    Aabb r = a;
    r.grow(b);
    return r;
  }
};

// ---- bookkeeping --------------------------------------------------------------------------

struct StChecker {
  ExecSelftestReport* r;
  bool check(bool ok, const std::string& what) {
    ++r->checks;
    if (!ok) {
      ++r->failures;
      if (r->first_failure.empty()) r->first_failure = what;
      if (r->failure_list.size() < 20) r->failure_list.push_back(what);
    }
    return ok;
  }
};

template <class T>
bool st_bits_equal(const T& a, const T& b) {
  return std::memcmp(&a, &b, sizeof(T)) == 0;
}

template <class T>
std::string st_str(const T& v) {
  return std::to_string(v);
}
template <>
std::string st_str<Aabb>(const Aabb& b) {
  return "[" + std::to_string(b.lo.x) + "," + std::to_string(b.lo.y) + "," + std::to_string(b.lo.z) + " .. " +
         std::to_string(b.hi.x) + "," + std::to_string(b.hi.y) + "," + std::to_string(b.hi.z) + "]";
}

// One check per array: equal size and every element bit-identical; names the first mismatch.
template <class T>
void st_expect_equal(StChecker& ck, const std::string& what, const std::vector<T>& got, const std::vector<T>& want) {
  if (got.size() != want.size()) {
    ck.check(false, what + ": size " + std::to_string(got.size()) + ", expected " + std::to_string(want.size()));
    return;
  }
  for (size_t i = 0; i < got.size(); ++i) {
    if (!st_bits_equal(got[i], want[i])) {
      ck.check(false, what + ": element " + std::to_string(i) + " is " + st_str(got[i]) + ", expected " +
                          st_str(want[i]));
      return;
    }
  }
  ck.check(true, what);
}

template <class T>
Buffer<T> st_upload(Context& c, const std::vector<T>& h, const char* what) {
  Buffer<T> b(c, h.size(), what);
  copy_to_device(c, b.data(), h.data(), h.size() * sizeof(T));
  return b;
}
template <class T>
std::vector<T> st_download(Context& c, const T* p, uint64_t n) {
  std::vector<T> h(n);
  c.synchronize();
  copy_to_host(c, h.data(), p, n * sizeof(T));
  return h;
}

std::vector<uint64_t> st_sizes() {
  std::vector<uint64_t> s = {0, 1, 2, (1ull << 20) + 1};  // the largest once: time, not coverage
  for (int k : {2, 5, 8, 11, 14, 17})
    for (int64_t d : {-1, 0, 1}) s.push_back(uint64_t((int64_t(1) << k) + d));
  std::sort(s.begin(), s.end());
  s.erase(std::unique(s.begin(), s.end()), s.end());
  return s;
}

Aabb st_random_box(std::mt19937_64& rng) {
  std::uniform_real_distribution<float> u(-100.f, 100.f);
  Vec3 a{u(rng), u(rng), u(rng)}, b{u(rng), u(rng), u(rng)};
  return {vmin(a, b), vmax(a, b)};
}

// Keys with many ties, negatives and both zeros: -0.0 and +0.0 compare equal, so a stable
// sort keeps their input order on either backend.
float st_random_float_key(std::mt19937_64& rng) {
  uint32_t r = uint32_t(rng());
  switch (r % 8) {
    case 0: return 0.0f;
    case 1: return -0.0f;
    case 2: return float(int(r >> 8) % 17 - 8);
    default: return std::uniform_real_distribution<float>(-1e6f, 1e6f)(rng);
  }
}

// ---- the primitives --------------------------------------------------------------------------

void st_primitives(Context& c, StChecker& ck, std::mt19937_64& rng, uint64_t n, ExecSelftestReport& rep) {
  MemoryPool& pool = *c.pool;
  const std::string sz = " n=" + std::to_string(n);
  const uint64_t live0 = pool.live_allocations();

  // parallel_for: write through device memory, then read it back in a second kernel.
  {
    Buffer<uint32_t> a(c, n, "pf a"), b(c, n, "pf b");
    uint64_t salt = rng();
    parallel_for(c, "selftest/parallel_for", n, StHashFill{a.data(), salt});
    parallel_for(c, "selftest/parallel_for2", n, StReverseIncrement{a.data(), b.data(), n});
    std::vector<uint32_t> wa(n), wb(n);
    for (uint64_t i = 0; i < n; ++i) wa[i] = st_mix32(i ^ salt);
    for (uint64_t i = 0; i < n; ++i) wb[i] = wa[n - 1 - i] + 1u;
    st_expect_equal(ck, "parallel_for" + sz, st_download(c, a.data(), n), wa);
    st_expect_equal(ck, "parallel_for (read back)" + sz, st_download(c, b.data(), n), wb);
  }

  // Scans: 32- and 64-bit integer sums (wrapping is exact), with an init, and in place.
  {
    std::vector<uint32_t> h32(n);
    std::vector<uint64_t> h64(n);
    for (auto& v : h32) v = uint32_t(rng() % 1000);
    for (auto& v : h64) v = rng() >> 20;
    Buffer<uint32_t> in32 = st_upload(c, h32, "scan in32"), out32(c, n, "scan out32");
    Buffer<uint64_t> in64 = st_upload(c, h64, "scan in64"), out64(c, n, "scan out64");
    uint64_t before = pool.allocation_count();
    exclusive_scan(c, "selftest/exclusive_scan", in32.data(), out32.data(), n, uint32_t(7));
    rep.scratch_allocations += pool.allocation_count() - before;
    std::vector<uint32_t> w32(n);
    uint32_t acc = 7;
    for (uint64_t i = 0; i < n; ++i) { w32[i] = acc; acc += h32[i]; }
    st_expect_equal(ck, "exclusive_scan<u32, init 7>" + sz, st_download(c, out32.data(), n), w32);

    exclusive_scan(c, "selftest/exclusive_scan64", in64.data(), out64.data(), n);
    std::vector<uint64_t> w64(n);
    uint64_t acc64 = 0;
    for (uint64_t i = 0; i < n; ++i) { w64[i] = acc64; acc64 += h64[i]; }
    st_expect_equal(ck, "exclusive_scan<u64>" + sz, st_download(c, out64.data(), n), w64);

    inclusive_scan(c, "selftest/inclusive_scan", in32.data(), out32.data(), n);
    acc = 0;
    for (uint64_t i = 0; i < n; ++i) { acc += h32[i]; w32[i] = acc; }
    st_expect_equal(ck, "inclusive_scan<u32>" + sz, st_download(c, out32.data(), n), w32);

    inclusive_scan(c, "selftest/inclusive_scan64", in64.data(), out64.data(), n);
    acc64 = 0;
    for (uint64_t i = 0; i < n; ++i) { acc64 += h64[i]; w64[i] = acc64; }
    st_expect_equal(ck, "inclusive_scan<u64>" + sz, st_download(c, out64.data(), n), w64);

    exclusive_scan(c, "selftest/exclusive_scan_inplace", in32.data(), in32.data(), n, uint32_t(0));
    acc = 0;
    for (uint64_t i = 0; i < n; ++i) { w32[i] = acc; acc += h32[i]; }
    st_expect_equal(ck, "exclusive_scan<u32> in place" + sz, st_download(c, in32.data(), n), w32);
  }

  // Sorts: stable, so values (input positions) fix the order of equal keys exactly.
  {
    std::vector<uint32_t> idx(n);
    for (uint64_t i = 0; i < n; ++i) idx[i] = uint32_t(i);
    auto stable_ref = [&](auto keys) {
      using K = typename decltype(keys)::value_type;
      std::vector<std::pair<K, uint32_t>> p(n);
      for (uint64_t i = 0; i < n; ++i) p[i] = {keys[i], uint32_t(i)};
      std::stable_sort(p.begin(), p.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
      std::vector<K> k(n);
      std::vector<uint32_t> v(n);
      for (uint64_t i = 0; i < n; ++i) { k[i] = p[i].first; v[i] = p[i].second; }
      return std::make_pair(k, v);
    };

    std::vector<uint32_t> k32(n);
    uint64_t range32 = n / 4 + 1;  // many ties
    for (auto& k : k32) k = (rng() & 1) ? uint32_t(rng() % range32) : uint32_t(rng());
    {
      Buffer<uint32_t> kb = st_upload(c, k32, "sort keys32"), vb = st_upload(c, idx, "sort values");
      uint64_t before = pool.allocation_count();
      sort_pairs(c, "selftest/sort_pairs32", kb.data(), vb.data(), n);
      uint64_t scratch = pool.allocation_count() - before;
      rep.scratch_allocations += scratch;
      auto want = stable_ref(k32);
      st_expect_equal(ck, "sort_pairs<u32,u32> keys" + sz, st_download(c, kb.data(), n), want.first);
      st_expect_equal(ck, "sort_pairs<u32,u32> values (stability)" + sz, st_download(c, vb.data(), n), want.second);
      // The sort's scratch is drawn from the pool (it counts in the high-water mark).
      if (n >= 2)
        ck.check(scratch > 0, "sort_pairs<u32,u32>" + sz + ": no scratch came from the pool");
    }
    {
      std::vector<uint64_t> k64(n);
      for (auto& k : k64) k = (rng() & 1) ? (rng() % range32) << 33 : rng();  // high bits matter
      Buffer<uint64_t> kb = st_upload(c, k64, "sort keys64");
      Buffer<uint32_t> vb = st_upload(c, idx, "sort values");
      sort_pairs(c, "selftest/sort_pairs64", kb.data(), vb.data(), n);
      auto want = stable_ref(k64);
      st_expect_equal(ck, "sort_pairs<u64,u32> keys" + sz, st_download(c, kb.data(), n), want.first);
      st_expect_equal(ck, "sort_pairs<u64,u32> values (stability)" + sz, st_download(c, vb.data(), n), want.second);
    }
    {
      std::vector<float> kf(n);
      for (auto& k : kf) k = st_random_float_key(rng);
      Buffer<float> kb = st_upload(c, kf, "sort keysf");
      Buffer<uint32_t> vb = st_upload(c, idx, "sort values");
      sort_pairs(c, "selftest/sort_pairsf", kb.data(), vb.data(), n);
      auto want = stable_ref(kf);
      st_expect_equal(ck, "sort_pairs<float,u32> keys (+-0 equal)" + sz, st_download(c, kb.data(), n), want.first);
      st_expect_equal(ck, "sort_pairs<float,u32> values (stability)" + sz, st_download(c, vb.data(), n),
                      want.second);
    }
    {
      Buffer<uint32_t> kb = st_upload(c, k32, "sort keys32");
      sort_keys(c, "selftest/sort_keys32", kb.data(), n);
      std::vector<uint32_t> w = k32;
      std::sort(w.begin(), w.end());
      st_expect_equal(ck, "sort_keys<u32>" + sz, st_download(c, kb.data(), n), w);
    }
    {
      std::vector<uint64_t> k64(n);
      for (auto& k : k64) k = rng();
      Buffer<uint64_t> kb = st_upload(c, k64, "sort keys64");
      sort_keys(c, "selftest/sort_keys64", kb.data(), n);
      std::sort(k64.begin(), k64.end());
      st_expect_equal(ck, "sort_keys<u64>" + sz, st_download(c, kb.data(), n), k64);
    }
    {
      std::vector<int32_t> ki(n);
      for (auto& k : ki) k = int32_t(uint32_t(rng()));  // negatives: signed order, not bit order
      Buffer<int32_t> kb = st_upload(c, ki, "sort keysi");
      sort_keys(c, "selftest/sort_keysi", kb.data(), n);
      std::sort(ki.begin(), ki.end());
      st_expect_equal(ck, "sort_keys<i32>" + sz, st_download(c, kb.data(), n), ki);
    }
  }

  // reduce_by_key over runs of equal keys (equal keys in separate runs stay separate).
  {
    std::vector<uint32_t> keys(n), vals(n);
    std::vector<Aabb> boxes(n);
    uint32_t key = 0;
    for (uint64_t i = 0; i < n;) {
      uint64_t len = 1 + rng() % 8;
      key = (rng() % 4 == 0) ? key : uint32_t(rng() % 5);  // sometimes the same key again
      for (uint64_t j = 0; j < len && i < n; ++j, ++i) keys[i] = key;
    }
    for (auto& v : vals) v = uint32_t(rng());
    for (auto& b : boxes) b = st_random_box(rng);
    std::vector<uint32_t> wk, wv;
    std::vector<Aabb> wb;
    for (uint64_t i = 0; i < n; ++i) {
      if (i == 0 || keys[i] != keys[i - 1]) {
        wk.push_back(keys[i]);
        wv.push_back(vals[i]);
        wb.push_back(boxes[i]);
      } else {
        wv.back() += vals[i];
        wb.back().grow(boxes[i]);
      }
    }
    Buffer<uint32_t> kb = st_upload(c, keys, "rbk keys"), vb = st_upload(c, vals, "rbk values");
    Buffer<Aabb> bb = st_upload(c, boxes, "rbk boxes");
    Buffer<uint32_t> ko(c, n, "rbk keys out"), vo(c, n, "rbk values out");
    Buffer<Aabb> bo(c, n, "rbk boxes out");
    uint64_t m = reduce_by_key(c, "selftest/reduce_by_key", kb.data(), vb.data(), n, ko.data(), vo.data(),
                               StSum<uint32_t>());
    ck.check(m == wk.size(), "reduce_by_key<u32 sum>" + sz + ": " + std::to_string(m) + " segments, expected " +
                                 std::to_string(wk.size()));
    m = std::min<uint64_t>(m, n);
    st_expect_equal(ck, "reduce_by_key<u32 sum> keys" + sz, st_download(c, ko.data(), m), wk);
    st_expect_equal(ck, "reduce_by_key<u32 sum> values" + sz, st_download(c, vo.data(), m), wv);
    uint64_t mb = reduce_by_key(c, "selftest/reduce_by_key_aabb", kb.data(), bb.data(), n, ko.data(), bo.data(),
                                StAabbMerge());
    ck.check(mb == wk.size(), "reduce_by_key<Aabb merge>" + sz + ": " + std::to_string(mb) +
                                  " segments, expected " + std::to_string(wk.size()));
    mb = std::min<uint64_t>(mb, n);
    st_expect_equal(ck, "reduce_by_key<Aabb merge> keys" + sz, st_download(c, ko.data(), mb), wk);
    st_expect_equal(ck, "reduce_by_key<Aabb merge> boxes" + sz, st_download(c, bo.data(), mb), wb);
  }

  // reduce: integer sum, max, and the box merge (exact, so bit-identical at any order).
  {
    std::vector<uint64_t> h64(n);
    std::vector<uint32_t> h32(n);
    std::vector<Aabb> boxes(n);
    for (auto& v : h64) v = rng();
    for (auto& v : h32) v = uint32_t(rng());
    for (auto& b : boxes) b = st_random_box(rng);
    Buffer<uint64_t> b64 = st_upload(c, h64, "reduce u64");
    Buffer<uint32_t> b32 = st_upload(c, h32, "reduce u32");
    Buffer<Aabb> bb = st_upload(c, boxes, "reduce boxes");
    uint64_t s = 5, got_s = reduce(c, "selftest/reduce_sum", b64.data(), n, uint64_t(5), StSum<uint64_t>());
    for (auto v : h64) s += v;
    ck.check(got_s == s, "reduce<u64 sum>" + sz + ": " + std::to_string(got_s) + ", expected " + std::to_string(s));
    uint32_t mx = 3, got_mx = reduce(c, "selftest/reduce_max", b32.data(), n, uint32_t(3), StMaxU32());
    for (auto v : h32) mx = std::max(mx, v);
    ck.check(got_mx == mx, "reduce<u32 max>" + sz + ": " + std::to_string(got_mx) + ", expected " + std::to_string(mx));
    Aabb wbox = Aabb::empty();
    for (auto& b : boxes) wbox.grow(b);
    Aabb got_box = reduce(c, "selftest/reduce_aabb", bb.data(), n, Aabb::empty(), StAabbMerge());
    ck.check(st_bits_equal(got_box, wbox),
             "reduce<Aabb merge>" + sz + ": " + st_str(got_box) + ", expected " + st_str(wbox));
  }

  // compact with 8- and 32-bit flags.
  {
    std::vector<uint32_t> vals(n), want;
    std::vector<uint8_t> f8(n);
    std::vector<uint32_t> f32(n);
    uint64_t density = 1 + rng() % 3;  // sparse, half, dense
    for (uint64_t i = 0; i < n; ++i) {
      vals[i] = uint32_t(rng());
      f8[i] = uint8_t(rng() % 4 < density ? 1 + rng() % 200 : 0);
      f32[i] = f8[i] ? uint32_t(rng() | 1) : 0u;
      if (f8[i]) want.push_back(vals[i]);
    }
    Buffer<uint32_t> vb = st_upload(c, vals, "compact in"), out(c, n, "compact out");
    Buffer<uint8_t> fb8 = st_upload(c, f8, "compact flags8");
    Buffer<uint32_t> fb32 = st_upload(c, f32, "compact flags32");
    uint64_t m = compact(c, "selftest/compact8", vb.data(), fb8.data(), n, out.data());
    ck.check(m == want.size(), "compact<u8 flags>" + sz + ": kept " + std::to_string(m) + ", expected " +
                                   std::to_string(want.size()));
    st_expect_equal(ck, "compact<u8 flags>" + sz, st_download(c, out.data(), std::min(m, n)), want);
    m = compact(c, "selftest/compact32", vb.data(), fb32.data(), n, out.data());
    ck.check(m == want.size(), "compact<u32 flags>" + sz + ": kept " + std::to_string(m) + ", expected " +
                                   std::to_string(want.size()));
    st_expect_equal(ck, "compact<u32 flags>" + sz, st_download(c, out.data(), std::min(m, n)), want);
  }

  // fill and the copies.
  {
    Buffer<uint32_t> a(c, n, "fill u32"), b(c, n, "copy dst");
    Buffer<Aabb> boxes(c, n, "fill boxes");
    uint32_t v = uint32_t(rng());
    Aabb box = st_random_box(rng);
    fill(c, a.data(), n, v);
    fill(c, boxes.data(), n, box);
    st_expect_equal(ck, "fill<u32>" + sz, st_download(c, a.data(), n), std::vector<uint32_t>(n, v));
    st_expect_equal(ck, "fill<Aabb>" + sz, st_download(c, boxes.data(), n), std::vector<Aabb>(n, box));
    std::vector<uint32_t> h(n);
    for (auto& x : h) x = uint32_t(rng());
    copy_to_device(c, a.data(), h.data(), n * sizeof(uint32_t));
    copy_on_device(c, b.data(), a.data(), n * sizeof(uint32_t));
    st_expect_equal(ck, "copy_to_device + copy_on_device" + sz, st_download(c, b.data(), n), h);
    if (n > 0) {
      write_value(c, b.data(), uint32_t(12345u));
      write_value(c, b.data() + (n - 1), uint32_t(0xdeadbeefu));
      h[0] = 12345u;
      h[n - 1] = 0xdeadbeefu;
      uint32_t last = read_value(c, b.data() + (n - 1));
      ck.check(last == 0xdeadbeefu, "read_value/write_value" + sz);
      st_expect_equal(ck, "write_value" + sz, st_download(c, b.data(), n), h);
    }
  }

  ck.check(pool.live_allocations() == live0,
           "primitives" + sz + ": " + std::to_string(pool.live_allocations() - live0) + " allocations leaked");
  ck.check(pool.footprint() <= pool.capacity() && pool.high_water() <= pool.capacity(),
           "primitives" + sz + ": pool footprint above capacity");
}

// ---- the pool on backend memory ------------------------------------------------------------

struct StBlockGuard {  // node blocks are not RAII: give them back on unwinding
  MemoryPool& pool;
  size_t keep;
  ~StBlockGuard() { pool.release_blocks_to(keep); }
};

// A small build-like sequence: buffers, node blocks, a sort (library scratch), more buffers.
// Returns a checksum of its results so that a successful run is also checked.
uint64_t st_workload(Context& c) {
  MemoryPool& pool = *c.pool;
  StBlockGuard guard{pool, pool.block_count()};
  const uint64_t n = 5000;
  Buffer<uint32_t> keys(c, n, "workload keys"), vals(c, n, "workload values");
  parallel_for(c, "selftest/workload_keys", n, StHashFill{keys.data(), 77});
  parallel_for(c, "selftest/workload_vals", n, StWriteBlock{vals.data(), 0});
  uint32_t* blk = static_cast<uint32_t*>(pool.allocate_block("workload block"));
  sort_pairs(c, "selftest/workload_sort", keys.data(), vals.data(), n);
  Buffer<uint32_t> scan(c, n, "workload scan");
  exclusive_scan(c, "selftest/workload_scan", vals.data(), scan.data(), n);
  uint32_t* blk2 = static_cast<uint32_t*>(pool.allocate_block("workload block 2"));
  parallel_for(c, "selftest/workload_block", 1024, StWriteBlock{blk, 1});
  parallel_for(c, "selftest/workload_block2", 1024, StWriteBlock{blk2, 2});
  Buffer<uint32_t> tail(c, 3, "workload tail");
  std::vector<uint32_t> k = st_download(c, keys.data(), n), v = st_download(c, vals.data(), n);
  std::vector<uint32_t> b1 = st_download(c, blk, 1024), b2 = st_download(c, blk2, 1024);
  uint64_t h = 0;
  for (uint64_t i = 0; i < n; ++i) h = h * 1000003u + k[i] * 31u + v[i];
  for (uint64_t i = 0; i < 1024; ++i) h = h * 1000003u + b1[i] + 7u * b2[i];
  return h;
}

void st_pool(StChecker& ck, ExecSelftestReport& rep) {
  const uint64_t cap = 32ull << 20, bb = MemoryPool::kDefaultBlockBytes;
  MemoryPool pool(reserve_backend_memory(cap));
  Context c;
  c.pool = &pool;
  ck.check(pool.capacity() == cap, "pool: capacity " + std::to_string(pool.capacity()));

  // Buffers written and read through the backend's memory; a freed range is reused first-fit.
  {
    Buffer<uint32_t> a(c, 1000, "a"), b(c, 5000, "b"), d(c, 300, "d");
    ck.check(pool.offset_of(a.data()) == 0 && pool.offset_of(b.data()) == 4096 &&
                 pool.offset_of(d.data()) == 4096 + 20224,
             "pool: static buffers not packed at the low end");
    parallel_for(c, "selftest/pool_a", 1000, StWriteBlock{a.data(), 10});
    parallel_for(c, "selftest/pool_b", 5000, StWriteBlock{b.data(), 11});
    parallel_for(c, "selftest/pool_d", 300, StWriteBlock{d.data(), 12});
    b.reset();
    Buffer<uint32_t> e(c, 2000, "e");
    ck.check(pool.offset_of(e.data()) == 4096, "pool: freed range not reused first-fit");
    parallel_for(c, "selftest/pool_e", 2000, StWriteBlock{e.data(), 13});
    // Blocks from the top down, adjacent; their writes must not disturb the low end.
    std::vector<uint32_t*> blocks;
    for (int i = 0; i < 3; ++i) {
      blocks.push_back(static_cast<uint32_t*>(pool.allocate_block()));
      ck.check(pool.offset_of(blocks.back()) == cap - (i + 1) * bb, "pool: block " + std::to_string(i) + " misplaced");
      parallel_for(c, "selftest/pool_block", bb / 4, StWriteBlock{blocks.back(), uint32_t(20 + i)});
    }
    auto expect_pattern = [&](const uint32_t* p, uint64_t n, uint32_t tag, const char* what) {
      std::vector<uint32_t> got = st_download(c, p, n), want(n);
      for (uint64_t i = 0; i < n; ++i) want[i] = tag * 0x9e3779b9u + uint32_t(i);
      st_expect_equal(ck, std::string("pool: data of ") + what, got, want);
    };
    expect_pattern(a.data(), 1000, 10, "a");
    expect_pattern(d.data(), 300, 12, "d");
    expect_pattern(e.data(), 2000, 13, "e");
    for (int i = 0; i < 3; ++i) expect_pattern(blocks[i], bb / 4, uint32_t(20 + i), "a node block");
    ck.check(pool.footprint() == 4096 + 20224 + 1280 + 3 * bb, "pool: footprint " + std::to_string(pool.footprint()));

    // Exhaustion: one byte more than the largest free range fails, typed, and changes nothing.
    uint64_t largest = pool.largest_free_range(), live = pool.live_allocations(), fp = pool.footprint();
    bool threw = false;
    try {
      Buffer<char> big(c, largest + 1, "too big");
    } catch (const PoolExhausted& ex) {
      threw = !ex.injected && ex.requested >= largest + 1 && std::string(ex.what()).find("too big") != std::string::npos;
    }
    ck.check(threw, "pool: oversized request did not raise PoolExhausted naming it");
    ck.check(pool.live_allocations() == live && pool.footprint() == fp, "pool: failed allocation changed the pool");
    {
      Buffer<char> fits(c, largest, "exact fit");
      ck.check(pool.footprint() == cap, "pool: exact fit does not reach capacity");
      threw = false;
      try {
        pool.allocate_block();
      } catch (const PoolExhausted& ex) {
        threw = !ex.injected;
      }
      ck.check(threw, "pool: block into a full pool did not raise PoolExhausted");
    }
    ck.check(pool.high_water() == cap, "pool: high-water " + std::to_string(pool.high_water()) + " != capacity");
    pool.release_blocks_to(1);
    ck.check(pool.block_count() == 1, "pool: release_blocks_to");
    void* again = pool.allocate_block();
    ck.check(pool.offset_of(again) == cap - 2 * bb, "pool: block after rollback misplaced");
    pool.release_blocks_to(0);
  }
  ck.check(pool.live_allocations() == 0 && pool.footprint() == 0, "pool: not empty after RAII owners unwound");

  // Fault injection at every allocation of the workload: typed error, nothing leaked.
  uint64_t count0 = pool.allocation_count();
  uint64_t want = st_workload(c);
  uint64_t total = pool.allocation_count() - count0;
  ck.check(total >= 7, "pool: workload made only " + std::to_string(total) + " allocations");
  for (uint64_t k = 0; k < total; ++k) {
    pool.fail_allocation(int64_t(k));
    bool typed = false;
    try {
      st_workload(c);
    } catch (const PoolExhausted& ex) {
      typed = ex.injected;
    } catch (...) {
    }
    pool.fail_allocation(-1);
    ck.check(typed, "pool: injected failure at allocation " + std::to_string(k) + " did not raise PoolExhausted");
    ck.check(pool.live_allocations() == 0 && pool.block_count() == 0,
             "pool: injected failure at allocation " + std::to_string(k) + " leaked " +
                 std::to_string(pool.live_allocations()) + " buffers, " + std::to_string(pool.block_count()) +
                 " blocks");
  }
  ck.check(st_workload(c) == want, "pool: workload result changed after injected failures");
  ck.check(pool.high_water() <= cap, "pool: high-water above capacity");
  rep.live_allocations_after += pool.live_allocations();
  rep.blocks_after += pool.block_count();
}

}  // namespace selftest_detail

ExecSelftestReport run_exec_selftest(uint64_t seed) {
  using namespace selftest_detail;
  auto t0 = std::chrono::steady_clock::now();
  ExecSelftestReport rep;
#if defined(BOUNDTREE_CUDA_BACKEND)
  rep.backend = "cuda";
#else
  rep.backend = "cpu";
#endif
  StChecker ck{&rep};
  std::mt19937_64 rng(seed);
  {
    // Bounded: the largest case (2^20 + 1 pairs of 64-bit keys, their scratch and the inputs
    // of the other checks alive at once) needs well under this.
    MemoryPool pool(reserve_backend_memory(160ull << 20));
    Context c;
    c.pool = &pool;
    for (uint64_t n : st_sizes()) {
      try {
        st_primitives(c, ck, rng, n, rep);
      } catch (const std::exception& e) {
        ck.check(false, "primitives n=" + std::to_string(n) + ": exception: " + e.what());
      }
    }
    rep.pool_capacity = pool.capacity();
    rep.pool_high_water = pool.high_water();
    rep.pool_allocations = pool.allocation_count();
    rep.live_allocations_after += pool.live_allocations();
    rep.blocks_after += pool.block_count();
  }
  try {
    st_pool(ck, rep);
  } catch (const std::exception& e) {
    ck.check(false, std::string("pool self-test: exception: ") + e.what());
  }
  rep.ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  return rep;
}

}  // namespace BT_BACKEND
}  // namespace boundtree
