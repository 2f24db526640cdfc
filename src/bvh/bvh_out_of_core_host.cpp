// Host halves of the out-of-core BVH build, over the host's cores (OpenMP; results do not
// depend on the thread count): for the chunked phase 1 (bvh_phase1_chunked.cpp), merging
// the sorted runs of Morton codes and gathering the AABBs in the merged order; after phase 2,
// appending the batches' subtrees to the tree.
#include <algorithm>
#include <cstdint>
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

// Merges A = [a0, a1) and B = [b0, b1) of (code, id) into out[o0...), split over threads by
// merge path: the output's diagonal d is split where A's first d - j and B's first j meet.
void merge_two(const uint64_t* code, const uint32_t* id, uint64_t a0, uint64_t a1, uint64_t b0, uint64_t b1,
               uint64_t* out_code, uint32_t* out_id, uint64_t o0) {
  const uint64_t na = a1 - a0, nb = b1 - b0, total = na + nb;
  const KeyRef k{code, id};
  // Number of A's elements among the first d outputs.
  auto split = [&](uint64_t d) {
    uint64_t lo = d > nb ? d - nb : 0, hi = std::min(d, na);
    while (lo < hi) {
      uint64_t mid = lo + (hi - lo) / 2;  // take A[mid] before B[d - mid - 1]?
      if (k.less(a0 + mid, k, b0 + d - mid - 1)) lo = mid + 1; else hi = mid;
    }
    return lo;
  };
  const int64_t parts = std::max<int64_t>(1, int64_t(total / (1u << 16)));
#pragma omp parallel for schedule(static)
  for (int64_t t = 0; t < parts; ++t) {
    uint64_t d0 = total * uint64_t(t) / uint64_t(parts), d1 = total * uint64_t(t + 1) / uint64_t(parts);
    uint64_t i = split(d0), i1 = split(d1);
    uint64_t j = d0 - i, j1 = d1 - i1;
    for (uint64_t o = d0; o < d1; ++o) {
      bool take_a = j >= j1 || (i < i1 && k.less(a0 + i, k, b0 + j));
      uint64_t src = take_a ? a0 + i++ : b0 + j++;
      out_code[o0 + o] = code[src];
      out_id[o0 + o] = id[src];
    }
  }
}

}  // namespace

void bvh_merge_sorted_runs(std::vector<uint64_t>& codes, std::vector<uint32_t>& ids,
                           const std::vector<uint64_t>& run_begin) {
  std::vector<uint64_t> runs = run_begin;  // boundaries, runs.size() - 1 runs
  if (runs.size() <= 2) return;
  std::vector<uint64_t> tmp_code(codes.size());
  std::vector<uint32_t> tmp_id(ids.size());
  while (runs.size() > 2) {
    std::vector<uint64_t> merged{runs[0]};
    for (size_t r = 0; r + 1 < runs.size(); r += 2) {
      if (r + 2 < runs.size()) {
        merge_two(codes.data(), ids.data(), runs[r], runs[r + 1], runs[r + 1], runs[r + 2], tmp_code.data(),
                  tmp_id.data(), runs[r]);
        merged.push_back(runs[r + 2]);
      } else {  // an odd run out: copied over unchanged
        std::copy(codes.begin() + int64_t(runs[r]), codes.begin() + int64_t(runs[r + 1]),
                  tmp_code.begin() + int64_t(runs[r]));
        std::copy(ids.begin() + int64_t(runs[r]), ids.begin() + int64_t(runs[r + 1]), tmp_id.begin() + int64_t(runs[r]));
        merged.push_back(runs[r + 1]);
      }
    }
    codes.swap(tmp_code);
    ids.swap(tmp_id);
    runs.swap(merged);
  }
}

void bvh_gather_boxes(const std::vector<Aabb>& tri_boxes, const std::vector<uint32_t>& ids, std::vector<Aabb>& boxes) {
  const int64_t n = int64_t(ids.size());
  boxes.resize(ids.size());
#pragma omp parallel for schedule(static)
  for (int64_t i = 0; i < n; ++i) boxes[size_t(i)] = tri_boxes[ids[size_t(i)]];
}

void bvh_assemble_batches(std::vector<BvhNode>& tree, const std::vector<uint32_t>& split_ids,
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
