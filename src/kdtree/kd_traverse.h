// Kd-tree ray traversal: stack-based, front to back, early exit. Shared by trace_kdtree and
// the renderer's kernels (self-contained: BT_INLINE functions over POD arguments).
//
// Robustness rules (why they are safe):
//  * Every hit the watertight test reports is a real hit inside [tmin, tmax], so every hit
//    found in any visited leaf is accepted into the closest-hit bookkeeping (better_hit: the
//    smaller t, ties by the smaller id). Accepting a hit that lies outside the current leaf's
//    interval can never make the answer wrong; only *stopping* early can, so all the care
//    goes into when to stop and which cells to skip.
//  * Early exit: a pending subtree is skipped only when its interval starts after
//    best_t + slack: every hit at a smaller t lies in a cell the ray reaches before that, so
//    it has been tested. The slack makes the ray look one leaf further when its best hit lies
//    on (or within rounding of) a cell's far face, where a triangle touching the split plane
//    from the other side only (the builder assigns those to the side they extend into) could
//    tie or win by an ulp.
//  * A child is skipped only when the ray's interval misses it by more than the slack, so a
//    ray that crosses a cell for an interval shorter than the rounding error of t_split still
//    visits it.
//  * slack(t) = 1e-5 * |t| + abs_eps, abs_eps = 1e-5 * (max |coord| of root box and origin) /
//    max |dir component|: t values are rounded relative to the scene's coordinates divided by
//    the direction's scale, which matters for origins inside the scene (t near 0).
//  * Rays parallel to an axis (dir component 0, inverse +-inf) never multiply 0 by inf: the
//    parallel case is decided from the origin alone, and an origin exactly on a plane gives
//    t_split = 0 explicitly. A parallel ray lying exactly in a split plane visits both
//    children (triangles in the plane are on the left, triangles touching it from the right
//    are on the right; both can be hit by such a ray).
//  * A ray starting exactly on a plane and moving right sees the left child as its near
//    child over [t_near, 0]: triangles on the left that touch the origin are still tested.
#pragma once

#include <cmath>
#include <cstdint>

#include "boundtree/kdtree.h"
#include "core/triangle.h"

namespace boundtree {

constexpr int kKdStackSize = 64;  // builders cap the depth at 60
constexpr float kKdRelEps = 1e-5f;

struct KdStackEntry {
  uint32_t node;
  float t_near, t_far;
};

// Ray-parameter distance to `coord` along one axis; d != 0. A zero offset stays 0 even when
// 1/d overflowed to inf (denormal d).
BT_INLINE float kd_plane_t(float coord, float org, float inv_d) {
  float off = coord - org;
  return off == 0.f ? 0.f : off * inv_d;
}

// Clips the ray to the tree's root box; false when it misses (by more than the slack).
BT_INLINE bool kd_clip_root(const Aabb& b, const Ray& r, const float inv[3], float slack_abs, float& t0, float& t1) {
  if (b.is_empty()) return false;
  t0 = r.tmin;
  t1 = r.tmax;
  for (int a = 0; a < 3; ++a) {
    float o = r.org[a], d = r.dir[a];
    if (d == 0.f) {
      if (o < b.lo[a] || o > b.hi[a]) return false;
      continue;
    }
    float ta = kd_plane_t(b.lo[a], o, inv[a]);
    float tb = kd_plane_t(b.hi[a], o, inv[a]);
    if (ta > tb) { float s = ta; ta = tb; tb = s; }
    t0 = bt_fmaxf(t0, ta);
    t1 = bt_fminf(t1, tb);
  }
  // Keep the interval even when rounding inverted it by less than the slack.
  return !(t0 > t1 + (kKdRelEps * bt_fmaxf(fabsf(t0), fabsf(t1)) + slack_abs));
}

// Closest hit (any_hit = false) or some hit (any_hit = true) of `ray` in the tree. On a miss
// returns false with t = +inf and prim = -1. `tris` are the mesh's triangles (tree ids index
// them).
BT_INLINE bool kd_intersect(const KdTreeView& tree, const TriangleArrays& tris, const Ray& ray, bool any_hit,
                            float& t, int32_t& prim) {
  t = INFINITY;
  prim = -1;
  if (tree.num_nodes == 0) return false;
  if (!(ray.tmin <= ray.tmax)) return false;
  float inv[3];
  float dmax = 0.f, cmax = 0.f;
  for (int a = 0; a < 3; ++a) {
    float d = ray.dir[a];
    inv[a] = 1.0f / d;  // +-inf for +-0: only used where d != 0
    dmax = bt_fmaxf(dmax, fabsf(d));
    cmax = bt_fmaxf(cmax, bt_fmaxf(fabsf(ray.org[a]), bt_fmaxf(fabsf(tree.bounds.lo[a]), fabsf(tree.bounds.hi[a]))));
  }
  if (dmax == 0.f) return false;  // no direction: the watertight test can hit nothing either
  float slack_abs = kKdRelEps * cmax / dmax;
  float t_near, t_far;
  if (!kd_clip_root(tree.bounds, ray, inv, slack_abs, t_near, t_far)) return false;
  RayShear shear = RayShear::make(ray.dir);

  KdStackEntry stack[kKdStackSize];
  int sp = 0;
  uint32_t node_id = 0;
  float best_t = INFINITY;
  int32_t best = -1;
  for (;;) {
    KdNode node = tree.nodes[node_id];
    if (!node.is_leaf()) {
      int a = node.axis();
      float split = node.split();
      float o = ray.org[a], d = ray.dir[a];
      uint32_t left = node.left(), right = left + 1;
      if (d == 0.f) {
        // Parallel to the plane: one side, or both when lying in it.
        if (o < split) { node_id = left; continue; }
        if (o > split) { node_id = right; continue; }
        if (sp < kKdStackSize) stack[sp++] = {right, t_near, t_far};
        node_id = left;
        continue;
      }
      float t_split = (o == split) ? 0.f : (split - o) * inv[a];
      // Near child: the side the ray is on for t < t_split, i.e. the side it comes from
      // (whatever the origin: this holds for any tmin, and for an origin on the plane).
      bool left_first = d > 0.f;
      uint32_t near_child = left_first ? left : right;
      uint32_t far_child = left_first ? right : left;
      float slack = kKdRelEps * fabsf(t_split) + slack_abs;
      bool visit_near = t_split >= t_near - slack;
      bool visit_far = t_split <= t_far + slack;
      if (visit_near && visit_far) {
        if (sp < kKdStackSize) stack[sp++] = {far_child, bt_fmaxf(t_split, t_near), t_far};
        node_id = near_child;
        t_far = bt_fminf(t_split, t_far);
        continue;
      }
      if (visit_near) { node_id = near_child; continue; }
      if (visit_far) { node_id = far_child; continue; }
      // Neither (only for intervals inverted by rounding): fall through to popping.
    } else {
      uint32_t first = node.first(), n = node.count();
      for (uint32_t k = 0; k < n; ++k) {
        uint32_t id = tree.leaf_indices[first + k];
        Vec3 v0, v1, v2;
        tris.get(id, v0, v1, v2);
        float th;
        if (intersect_triangle(ray, shear, v0, v1, v2, th) && better_hit(th, int32_t(id), best_t, best)) {
          best_t = th;
          best = int32_t(id);
          if (any_hit) { t = best_t; prim = best; return true; }
        }
      }
    }
    // Pop the next subtree, skipping those that start beyond the best hit. This is the early
    // exit: front to back, a leaf whose best hit lies before its exit leaves only entries
    // starting after it, all skipped. (Breaking right after such a leaf would be wrong for
    // a ray lying in a split plane: its second child covers the same interval.)
    bool found = false;
    while (sp > 0) {
      KdStackEntry e = stack[--sp];
      if (best >= 0 && e.t_near > best_t + (kKdRelEps * fabsf(best_t) + slack_abs)) continue;
      node_id = e.node;
      t_near = e.t_near;
      t_far = e.t_far;
      found = true;
      break;
    }
    if (!found) break;
  }
  t = best_t;
  prim = best;
  return best >= 0;
}

}  // namespace boundtree
