// Host halves of the out-of-core BVH build: the run merge of the chunked phase 1 against a
// sort of the whole array, and the box gather (assembly: every out-of-core digest test).
#include <gtest/gtest.h>

#include <algorithm>
#include <numeric>
#include <random>
#include <utility>
#include <vector>

#include "bvh/bvh_out_of_core.h"

using namespace boundtree;

namespace {

// Runs as phase 1 pass 2 makes them: ids grow from run to run, each run sorted by code
// (stable: ids ascending on equal codes); few distinct codes, so ties cross runs.
void make_runs(uint64_t n, const std::vector<uint64_t>& sizes, HostVector<uint64_t>& codes,
               HostVector<uint32_t>& ids, std::vector<uint64_t>& run_begin, uint32_t seed) {
  std::mt19937_64 rng(seed);
  codes.resize(n);
  ids.resize(n);
  run_begin = {0};
  uint64_t at = 0;
  for (uint64_t s : sizes) {
    std::vector<std::pair<uint64_t, uint32_t>> run(s);
    for (uint64_t i = 0; i < s; ++i) run[i] = {rng() % 97, uint32_t(at + i)};
    std::stable_sort(run.begin(), run.end(), [](auto& a, auto& b) { return a.first < b.first; });
    for (uint64_t i = 0; i < s; ++i) {
      codes[at + i] = run[i].first;
      ids[at + i] = run[i].second;
    }
    at += s;
    run_begin.push_back(at);
  }
}

}  // namespace

TEST(BvhOutOfCoreHost, MergedRunsEqualOneStableSort) {
  for (const std::vector<uint64_t>& sizes : std::vector<std::vector<uint64_t>>{
           {5}, {1, 1}, {0, 7, 0}, {300000, 1, 250000}, {70000, 90000, 65536, 100, 131072}, {3, 200000, 5, 7, 11, 13, 17},
           std::vector<uint64_t>(41, 1500)}) {
    const uint64_t n = std::accumulate(sizes.begin(), sizes.end(), uint64_t(0));
    HostVector<uint64_t> codes;
    std::vector<uint64_t> run_begin;
    HostVector<uint32_t> ids;
    make_runs(n, sizes, codes, ids, run_begin, uint32_t(n));
    std::vector<std::pair<uint64_t, uint32_t>> want(n);
    for (uint64_t i = 0; i < n; ++i) want[i] = {codes[i], ids[i]};
    std::sort(want.begin(), want.end());
    bvh_merge_sorted_runs(codes, ids, run_begin);
    ASSERT_EQ(codes.size(), n);
    for (uint64_t i = 0; i < n; ++i) {
      ASSERT_EQ(codes[i], want[i].first) << "at " << i << " of " << n;
      ASSERT_EQ(ids[i], want[i].second) << "at " << i << " of " << n;
    }
  }
}

TEST(BvhOutOfCoreHost, GatherBoxesFollowsIds) {
  HostVector<Aabb> tri(1000);
  for (uint32_t t = 0; t < tri.size(); ++t) tri[t] = Aabb{Vec3{float(t), 0.f, 0.f}, Vec3{float(t) + 1.f, 1.f, 1.f}};
  HostVector<uint32_t> ids(400);
  for (uint32_t i = 0; i < ids.size(); ++i) ids[i] = (i * 7919u) % 1000u;
  HostVector<Aabb> out;
  bvh_gather_boxes(tri, ids, out);
  ASSERT_EQ(out.size(), ids.size());
  for (uint32_t i = 0; i < ids.size(); ++i) EXPECT_EQ(out[i].lo.x, float(ids[i]));
}
