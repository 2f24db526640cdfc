// Closest-hit / any-hit traversal of a BVH (host and device).
//
// Stack-based; the nearer child (by slab entry distance) is visited first. The slab test
// handles zero direction components without NaNs (the origin must lie inside that slab) and
// widens each slab interval by 4u at both ends (u = 2^-24; together more than the 2*gamma(3)
// of Ize 2013 on the far end), so a box is never missed by rounding when its triangle is hit.
// Nodes are pruned only when they start strictly beyond the best hit, so equal-t hits are all
// seen and better_hit's tie rule gives the brute-force answer exactly.
#pragma once

#include <type_traits>

#include "boundtree/bvh.h"
#include "core/triangle.h"

namespace boundtree {

constexpr int kBvhStackSize = 128;  // trees deeper than this are refused by trace_bvh
// A thread's traversal stack is local memory, which the driver reserves for every thread the
// GPU can hold (some 270k on an H100): 128 entries (1 KB) with the other locals exceed the
// context's default 1 KB a thread, and the driver would grow that reservation outside any
// pool. Trees no deeper than this (nearly all) are traced with the short stack.
constexpr int kBvhShortStackSize = 64;

// Calls f(std::integral_constant<int, N>{}) with the smaller stack that holds a tree this deep,
// so trace and render instantiate one traversal per size from one choice.
template <class F>
inline auto with_bvh_stack_size(uint32_t depth, F&& f) {
  if (depth <= uint32_t(kBvhShortStackSize)) return f(std::integral_constant<int, kBvhShortStackSize>{});
  return f(std::integral_constant<int, kBvhStackSize>{});
}

struct BvhRaySlab {
  Vec3 org, inv;
  int zero[3];
  BT_INLINE static BvhRaySlab make(const Ray& r) {
    BvhRaySlab s;
    s.org = r.org;
    for (int a = 0; a < 3; ++a) {
      s.zero[a] = r.dir[a] == 0.f;
      s.inv[a] = s.zero[a] ? 0.f : 1.0f / r.dir[a];
    }
    return s;
  }
  // Entry distance of the box on [tmin, tmax], or false on a miss.
  BT_INLINE bool hit(const Aabb& b, float tmin, float tmax, float& tnear) const {
    float t0 = tmin, t1 = tmax;
    for (int a = 0; a < 3; ++a) {
      if (zero[a]) {
        if (org[a] < b.lo[a] || org[a] > b.hi[a]) return false;
        continue;
      }
      float n = (b.lo[a] - org[a]) * inv[a];
      float f = (b.hi[a] - org[a]) * inv[a];
      if (n > f) { float t = n; n = f; f = t; }
      f = f + fabsf(f) * 2.4e-7f;  // 4u (u = 2^-24) out at each end: 8u in all
      n = n - fabsf(n) * 2.4e-7f;
      t0 = n > t0 ? n : t0;
      t1 = f < t1 ? f : t1;
      if (!(t0 <= t1)) return false;
    }
    tnear = t0;
    return true;
  }
};

// StackSize: at least the tree's depth (trace_bvh and render pick it from the depth).
template <int StackSize = kBvhStackSize>
BT_INLINE bool bvh_intersect(const BvhView& tree, const TriangleArrays& tris, const Ray& ray, bool any_hit, float& t,
                             int32_t& prim) {
  t = INFINITY;
  prim = -1;
  if (tree.num_nodes == 0) return false;
  RayShear sh = RayShear::make(ray.dir);
  BvhRaySlab slab = BvhRaySlab::make(ray);
  float tn;
  if (!slab.hit(tree.nodes[0].box, ray.tmin, ray.tmax, tn)) return false;
  uint32_t stack[StackSize];
  float stack_t[StackSize];
  int sp = 0;
  uint32_t node = 0;
  float best_t = INFINITY;
  int32_t best = -1;
  for (;;) {
    const BvhNode& n = tree.nodes[node];
    if (n.is_leaf()) {
      for (uint32_t i = n.first; i < n.first + n.count; ++i) {
        uint32_t id = tree.prim_indices[i];
        Vec3 a, b, c;
        tris.get(id, a, b, c);
        float th;
        if (intersect_triangle(ray, sh, a, b, c, th) && better_hit(th, int32_t(id), best_t, best)) {
          best_t = th;
          best = int32_t(id);
          if (any_hit) { t = best_t; prim = best; return true; }
        }
      }
    } else {
      float limit = best < 0 ? ray.tmax : (best_t < ray.tmax ? best_t : ray.tmax);
      float tl, tr;
      bool hl = slab.hit(tree.nodes[n.first].box, ray.tmin, limit, tl);
      bool hr = slab.hit(tree.nodes[n.first + 1].box, ray.tmin, limit, tr);
      if (hl && hr) {
        uint32_t nearer = tl <= tr ? n.first : n.first + 1;
        stack_t[sp] = tl <= tr ? tr : tl;
        stack[sp++] = tl <= tr ? n.first + 1 : n.first;
        node = nearer;
        continue;
      }
      if (hl) { node = n.first; continue; }
      if (hr) { node = n.first + 1; continue; }
    }
    // Pop the next node that may still hold a hit no farther than the best one.
    bool found = false;
    while (sp > 0) {
      --sp;
      if (best < 0 || stack_t[sp] <= best_t) { node = stack[sp]; found = true; break; }
    }
    if (!found) break;
  }
  t = best_t;
  prim = best;
  return best >= 0;
}

}  // namespace boundtree
