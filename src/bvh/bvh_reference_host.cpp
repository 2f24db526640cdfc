// Reference BVH (method="reference"): full-sweep SAH over all three axes with presorted
// centroids (Wald 2007), the quality yardstick the paper compares against. Same costs and
// leaf rule as the hybrid builder (bvh_common.h); host only, single-threaded.
#include <algorithm>
#include <chrono>
#include <numeric>
#include <vector>

#include "api/backend_api.h"
#include "boundtree/errors.h"
#include "bvh/bvh_common.h"
#include "bvh/bvh_host.h"
#include "core/triangle.h"

namespace boundtree {

Bvh build_bvh_reference(const MeshView& mesh, const BvhOptions& o) {
  auto t0 = std::chrono::steady_clock::now();
  require_host_mesh(mesh, "method='reference'");
  if (!(o.traversal_cost >= 0) || !(o.intersection_cost > 0))
    throw Error("traversal_cost must be >= 0 and intersection_cost > 0");
  BvhParams p;
  p.ct = o.traversal_cost;
  p.ci = o.intersection_cost;
  p.max_leaf = o.max_leaf_size;
  TriangleArrays tris{mesh.vertices, mesh.indices, mesh.num_triangles};
  std::vector<Aabb> box;
  std::vector<uint32_t> ids;
  for (uint64_t i = 0; i < mesh.num_triangles; ++i) {
    Vec3 a, b, c;
    tris.get(i, a, b, c);
    if (triangle_is_degenerate(a, b, c)) continue;
    ids.push_back(uint32_t(i));
    box.push_back(tris.bounds(i));
  }
  const uint32_t n = uint32_t(ids.size());
  Bvh t;
  t.num_triangles = mesh.num_triangles;
  t.options = o;
  t.options.progress = nullptr;
  if (n) {
    // order[a]: primitive slots (into box/ids) sorted by centroid on axis a, ties by slot.
    std::vector<uint32_t> order[3];
    for (int a = 0; a < 3; ++a) {
      order[a].resize(n);
      std::iota(order[a].begin(), order[a].end(), 0u);
      std::stable_sort(order[a].begin(), order[a].end(), [&](uint32_t x, uint32_t y) {
        return bvh_centroid(box[x])[a] < bvh_centroid(box[y])[a];
      });
    }
    std::vector<uint8_t> left(n);
    std::vector<float> right_area(n);
    std::vector<uint32_t> tmp(n);
    BvhArrays& out = t.edit();
    out.nodes.reserve(2 * size_t(n));
    out.nodes.push_back(BvhNode{});
    struct Task { uint32_t node, b, e; };
    std::vector<Task> stack{{0u, 0u, n}};
    while (!stack.empty()) {
      Task k = stack.back();
      stack.pop_back();
      uint32_t cnt = k.e - k.b;
      Aabb nb = Aabb::empty();
      for (uint32_t i = k.b; i < k.e; ++i) nb.grow(box[order[0][i]]);
      float area = nb.half_area();
      BvhSplit best = BvhSplit::none();
      for (int a = 0; a < 3 && cnt > 1; ++a) {
        const std::vector<uint32_t>& ord = order[a];
        Aabb acc = Aabb::empty();
        for (uint32_t i = k.e - 1; i > k.b; --i) {
          acc.grow(box[ord[i]]);
          right_area[i] = acc.half_area();
        }
        acc = Aabb::empty();
        for (uint32_t i = k.b; i + 1 < k.e; ++i) {
          acc.grow(box[ord[i]]);
          uint32_t nl = i + 1 - k.b;
          best.offer(a, i, nl, bvh_split_cost(p, area, acc.half_area(), nl, right_area[i + 1], cnt - nl));
        }
      }
      BvhNode& node = out.nodes[k.node];
      node.box = nb;
      if (bvh_make_leaf(p, cnt, best.axis >= 0, best.cost)) {
        node.first = k.b;
        node.count = cnt;
        continue;
      }
      uint32_t m = k.b + best.left;
      for (uint32_t i = k.b; i < k.e; ++i) left[order[best.axis][i]] = i < m;
      for (int a = 0; a < 3; ++a) {
        if (a == best.axis) continue;
        uint32_t li = k.b, ri = m;
        for (uint32_t i = k.b; i < k.e; ++i) {
          uint32_t s = order[a][i];
          tmp[left[s] ? li++ : ri++] = s;
        }
        std::copy(tmp.begin() + k.b, tmp.begin() + k.e, order[a].begin() + k.b);
      }
      uint32_t child = uint32_t(out.nodes.size());
      node.first = child;
      node.count = 0;
      out.nodes.push_back(BvhNode{});
      out.nodes.push_back(BvhNode{});
      stack.push_back({child + 1, m, k.e});
      stack.push_back({child, k.b, m});
    }
    out.prim_indices.resize(n);
    for (uint32_t i = 0; i < n; ++i) out.prim_indices[i] = ids[order[0][i]];
  }
  t.stats.backend = "reference";
  t.stats.set("triangles", double(mesh.num_triangles));
  bvh_fill_tree_stats(t);
  t.set_built_depth(uint32_t(t.stats.get("depth")));
  t.stats.set("peak_bytes", 0.0);    // host vectors, no pool: the reference is unbounded
  t.stats.set("memory_limit", 0.0);  // 0 = unbounded, as in BvhOptions
  t.stats.set("build_ms", std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
  return t;
}

}  // namespace boundtree
