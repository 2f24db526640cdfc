// LazyHost: a GPU-built tree's host arrays, fetched once on first use.
#include <gtest/gtest.h>

#include <atomic>
#include <stdexcept>
#include <thread>
#include <vector>

#include "boundtree/bvh.h"
#include "boundtree/lazy_host.h"

using namespace boundtree;

TEST(LazyHost, FillsOnceOnFirstAccessAcrossThreads) {
  LazyHost<std::vector<int>> v;
  std::atomic<int> fills{0};
  v.defer([&](std::vector<int>& out) {
    fills++;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));  // others arrive while it runs
    out.assign(1000, 7);
  });
  EXPECT_TRUE(v.pending());
  std::vector<std::thread> readers;
  std::atomic<int> good{0};
  for (int i = 0; i < 8; ++i)
    readers.emplace_back([&] {
      const std::vector<int>& got = v.get();
      if (got.size() == 1000 && got[999] == 7) good++;
    });
  for (auto& t : readers) t.join();
  EXPECT_EQ(fills.load(), 1);
  EXPECT_EQ(good.load(), 8);
  EXPECT_FALSE(v.pending());
}

TEST(LazyHost, CopiesFillFirstMovesCarryThePendingFill) {
  int fills = 0;
  LazyHost<std::vector<int>> a;
  a.defer([&](std::vector<int>& out) { fills++; out = {1, 2, 3}; });
  LazyHost<std::vector<int>> moved(std::move(a));
  EXPECT_EQ(fills, 0);
  EXPECT_TRUE(moved.pending());
  EXPECT_FALSE(a.pending());
  LazyHost<std::vector<int>> copied(moved);
  EXPECT_EQ(fills, 1);
  EXPECT_EQ(copied.get(), (std::vector<int>{1, 2, 3}));
  EXPECT_EQ(moved.get(), (std::vector<int>{1, 2, 3}));
  EXPECT_EQ(fills, 1);
}

TEST(LazyHost, AFillThatThrowsStaysPending) {
  int calls = 0;
  LazyHost<std::vector<int>> v;
  v.defer([&](std::vector<int>& out) {
    if (calls++ == 0) throw std::runtime_error("device lost");
    out = {4};
  });
  EXPECT_THROW(v.get(), std::runtime_error);
  EXPECT_TRUE(v.pending());
  EXPECT_EQ(v.get(), std::vector<int>{4});
  EXPECT_EQ(calls, 2);
}

TEST(LazyHost, BvhSizesWithoutFetchingAndEditFetchesFirst) {
  Bvh t;
  int fetches = 0;
  t.defer_host_arrays(3, 2, [&](BvhArrays& a) {
    fetches++;
    a.nodes.resize(3);
    a.prim_indices = {5, 6};
  });
  EXPECT_EQ(t.num_nodes(), 3u);
  EXPECT_EQ(t.num_prim_indices(), 2u);
  EXPECT_TRUE(t.host_arrays_pending());
  EXPECT_EQ(fetches, 0);
  BvhArrays& a = t.edit();
  EXPECT_EQ(fetches, 1);
  a.prim_indices.push_back(9);
  EXPECT_EQ(t.num_prim_indices(), 3u);
  EXPECT_EQ(t.prim_indices().back(), 9u);
  Bvh copy = t;
  EXPECT_EQ(copy.nodes().size(), 3u);
  EXPECT_EQ(fetches, 1);
}

TEST(LazyHost, BuiltDepthSurvivesCopiesAndIsForgottenOnEdit) {
  Bvh t;
  t.set_built_depth(7);
  Bvh copy = t;
  EXPECT_EQ(copy.built_depth(), 7u);
  copy.edit();  // an edited tree is checked by a walk again
  EXPECT_EQ(copy.built_depth(), 0u);
  EXPECT_EQ(t.built_depth(), 7u);
}
