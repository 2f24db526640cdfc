// Host halves of the out-of-core BVH build, over the host's cores (OpenMP; results do not
// depend on the thread count): for the chunked phase 1 (bvh_phase1_chunked.cpp), merging
// the sorted runs of Morton codes and gathering the AABBs in the merged order; after phase 2,
// appending the batches' subtrees to the tree.
#include <algorithm>
#include <cstdint>
#include <utility>
#include <vector>

#include "bvh/bvh_out_of_core.h"

namespace boundtree {

namespace {

struct KeyRef {
  const uint64_t* code;
  const uint32_t* id;
  bool less(uint64_t a, const KeyRef& o, uint64_t b) const {
    return code[a] < o.code[b] || (code[a] == o.code[b] && id[a] < o.id[b]);
  }
};

// Two adjacent sorted runs A = [a, m) and B = [m, e) merged into out[a, e), in `parts` pieces
// of the output split by merge path: piece t's diagonal d starts where A's first i and B's
// first d - i outputs meet.
struct RunPair {
  uint64_t a, m, e, parts;
};

void merge_piece(const KeyRef& k, const RunPair& r, uint64_t t, uint64_t* out_code, uint32_t* out_id) {
  const uint64_t na = r.m - r.a, nb = r.e - r.m, total = na + nb;
  auto split = [&](uint64_t d) {  // number of A's elements among the first d outputs
    uint64_t lo = d > nb ? d - nb : 0, hi = std::min(d, na);
    while (lo < hi) {
      uint64_t mid = lo + (hi - lo) / 2;  // does A[mid] come before B[d - mid - 1]?
      if (k.less(r.a + mid, k, r.m + d - mid - 1)) lo = mid + 1; else hi = mid;
    }
    return lo;
  };
  const uint64_t d0 = total * t / r.parts, d1 = total * (t + 1) / r.parts;
  uint64_t i = split(d0), i1 = split(d1);
  uint64_t j = d0 - i, j1 = d1 - i1;
  for (uint64_t o = d0; o < d1; ++o) {
    bool take_a = j >= j1 || (i < i1 && k.less(r.a + i, k, r.m + j));
    uint64_t src = take_a ? r.a + i++ : r.m + j++;
    out_code[r.a + o] = k.code[src];
    out_id[r.a + o] = k.id[src];
  }
}

}  // namespace

void bvh_merge_sorted_runs(HostVector<uint64_t>& codes, HostVector<uint32_t>& ids,
                           const std::vector<uint64_t>& run_begin) {
  std::vector<uint64_t> runs = run_begin;  // boundaries, runs.size() - 1 runs
  if (runs.size() <= 2) return;
  HostVector<uint64_t> tmp_code(codes.size());
  HostVector<uint32_t> tmp_id(ids.size());
  while (runs.size() > 2) {
    // One round: runs 2p and 2p + 1 merge (an odd last run pairs with an empty one, a copy);
    // every pair's pieces of about 64K outputs go to the threads together.
    std::vector<RunPair> pairs;
    std::vector<uint64_t> merged{runs[0]};
    std::vector<std::pair<uint32_t, uint64_t>> pieces;  // (pair, piece)
    for (size_t r = 0; r + 1 < runs.size(); r += 2) {
      const uint64_t e = r + 2 < runs.size() ? runs[r + 2] : runs[r + 1];
      RunPair pr{runs[r], runs[r + 1], e, std::max<uint64_t>(1, (e - runs[r]) >> 16)};
      for (uint64_t t = 0; t < pr.parts; ++t) pieces.emplace_back(uint32_t(pairs.size()), t);
      pairs.push_back(pr);
      merged.push_back(e);
    }
    const KeyRef k{codes.data(), ids.data()};
    const int64_t np = int64_t(pieces.size());
#pragma omp parallel for schedule(dynamic, 1)
    for (int64_t q = 0; q < np; ++q)
      merge_piece(k, pairs[pieces[size_t(q)].first], pieces[size_t(q)].second, tmp_code.data(), tmp_id.data());
    codes.swap(tmp_code);
    ids.swap(tmp_id);
    runs.swap(merged);
  }
}

void bvh_gather_boxes(const HostVector<Aabb>& tri_boxes, const HostVector<uint32_t>& ids, HostVector<Aabb>& boxes) {
  const int64_t n = int64_t(ids.size());
  boxes.resize(ids.size());
#pragma omp parallel for schedule(static)
  for (int64_t i = 0; i < n; ++i) boxes[size_t(i)] = tri_boxes[ids[size_t(i)]];
}

void bvh_phase1_depths(BvhPhase1& ph) {
  std::vector<uint32_t> split_index(ph.nodes.size(), UINT32_MAX);
  for (size_t j = 0; j < ph.split_ids.size(); ++j) split_index[ph.split_ids[j]] = uint32_t(j);
  ph.split_depth.assign(ph.split_ids.size(), 0);
  ph.top_leaf_depth = 0;
  if (ph.nodes.empty()) return;
  std::vector<std::pair<uint32_t, uint32_t>> stack{{0u, 1u}};  // (node, depth)
  while (!stack.empty()) {
    const auto [id, d] = stack.back();
    stack.pop_back();
    if (split_index[id] != UINT32_MAX) {
      ph.split_depth[split_index[id]] = d;
    } else if (ph.nodes[id].is_leaf()) {
      ph.top_leaf_depth = std::max(ph.top_leaf_depth, d);
    } else {
      stack.push_back({ph.nodes[id].first, d + 1});
      stack.push_back({ph.nodes[id].first + 1, d + 1});
    }
  }
}

BvhTreeMeasures bvh_phase1_measures(const BvhPhase1& ph, uint64_t top_nodes, const HostVector<BvhNode>& nodes,
                                    double inv_root) {
  std::vector<uint8_t> is_split(top_nodes, 0);
  for (uint32_t id : ph.split_ids) is_split[id] = 1;
  BvhTreeMeasures m;
  m.depth = ph.top_leaf_depth;
  for (uint64_t i = 0; i < top_nodes; ++i)
    if (!is_split[i]) m.sums = m.sums + BvhMeasureSums::node(nodes[i], inv_root);
  return m;
}

void bvh_assemble_batches(HostVector<BvhNode>& tree, const std::vector<uint32_t>& split_ids,
                          const std::vector<BvhBatchNodes>& parts) {
  // Batch i's nodes k.. go to [base_i, base_i + size - k) after the phase 1 nodes.
  std::vector<uint64_t> base(parts.size() + 1, tree.size());
  for (size_t i = 0; i < parts.size(); ++i) base[i + 1] = base[i] + parts[i].size - parts[i].k;
  tree.resize(base.back());
  for (size_t i = 0; i < parts.size(); ++i) {
    const BvhBatchNodes& b = parts[i];
    const uint64_t bi = base[i];
    auto map = [&](uint64_t local) { return local < b.k ? uint64_t(split_ids[b.j0 + local]) : bi + local - b.k; };
    const int64_t size = int64_t(b.size);
#pragma omp parallel for schedule(static)
    for (int64_t l = 0; l < size; ++l) {
      BvhNode nd = b.nodes[l];
      if (nd.is_leaf()) nd.first += uint32_t(b.rb);
      else nd.first = uint32_t(map(nd.first));
      tree[map(uint64_t(l))] = nd;
    }
  }
}

}  // namespace boundtree
