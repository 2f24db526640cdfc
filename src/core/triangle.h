// Triangle access and the watertight ray-triangle test (Woop, Benthin, Wald 2013).
// Shared by the brute-force oracle and every traversal, so hits agree bit for bit.
#pragma once

#include <cfloat>
#include <cmath>

#include "boundtree/math.h"

namespace boundtree {

struct TriangleArrays {
  const float* vertices;    // 3 floats per vertex
  const uint32_t* indices;  // 3 per triangle
  uint64_t count;
  // "+ 0.0f" turns -0 into +0: fminf/fmaxf may return either zero when both are present,
  // and they choose differently on the CPU and the GPU, which would change box bits.
  BT_INLINE Vec3 vertex(uint32_t v) const {
    const uint64_t i = 3 * uint64_t(v);  // soups above 477M triangles have vertex ids past 2^32 / 3
    return {vertices[i] + 0.0f, vertices[i + 1] + 0.0f, vertices[i + 2] + 0.0f};
  }
  BT_INLINE void get(uint64_t t, Vec3& a, Vec3& b, Vec3& c) const {
    a = vertex(indices[3 * t]);
    b = vertex(indices[3 * t + 1]);
    c = vertex(indices[3 * t + 2]);
  }
  BT_INLINE Aabb bounds(uint64_t t) const {
    Vec3 a, b, c;
    get(t, a, b, c);
    Aabb box = Aabb::empty();
    box.grow(a); box.grow(b); box.grow(c);
    return box;
  }
};

// The largest vertex coordinate a mesh may have (validate_mesh rejects beyond it). The ray
// test's edge products (U, V, W below) grow with the square of the coordinates and overflow
// float near 1.8e19; below this they stay finite (T, with the cube, falls back to double).
constexpr float kMaxCoordinate = 1e18f;

// Zero-area triangles (the float cross product of two edges is exactly zero) are never hit
// and never enter a tree; the same test decides both.
BT_INLINE bool triangle_is_degenerate(Vec3 a, Vec3 b, Vec3 c) {
  Vec3 n = cross(b - a, c - a);
  return n.x == 0.f && n.y == 0.f && n.z == 0.f;
}

struct Ray {
  Vec3 org, dir;
  float tmin, tmax;
};

// Per-ray constants of the watertight test.
struct RayShear {
  int kx, ky, kz;
  float sx, sy, sz;
  BT_INLINE static RayShear make(Vec3 d) {
    RayShear s;
    float ax = fabsf(d.x), ay = fabsf(d.y), az = fabsf(d.z);
    s.kz = (ax >= ay && ax >= az) ? 0 : (ay >= az ? 1 : 2);
    s.kx = s.kz == 2 ? 0 : s.kz + 1;
    s.ky = s.kx == 2 ? 0 : s.kx + 1;
    if (d[s.kz] < 0.f) { int t = s.kx; s.kx = s.ky; s.ky = t; }
    s.sx = d[s.kx] / d[s.kz];
    s.sy = d[s.ky] / d[s.kz];
    s.sz = 1.0f / d[s.kz];
    return s;
  }
};

// Returns true and sets t_out when the ray hits the triangle at tmin <= t <= tmax. Edges and vertices are hit by exactly one of two adjacent triangles
// or by both, never by neither (watertight).
BT_INLINE bool intersect_triangle(const Ray& r, const RayShear& s, Vec3 v0, Vec3 v1, Vec3 v2, float& t_out) {
  Vec3 A = v0 - r.org, B = v1 - r.org, C = v2 - r.org;
  float Ax = A[s.kx] - s.sx * A[s.kz], Ay = A[s.ky] - s.sy * A[s.kz];
  float Bx = B[s.kx] - s.sx * B[s.kz], By = B[s.ky] - s.sy * B[s.kz];
  float Cx = C[s.kx] - s.sx * C[s.kz], Cy = C[s.ky] - s.sy * C[s.kz];
  float U = Cx * By - Cy * Bx;
  float V = Ax * Cy - Ay * Cx;
  float W = Bx * Ay - By * Ax;
  if (U == 0.f || V == 0.f || W == 0.f) {
    // Fall back to double precision on edges, as in the paper by Woop et al.
    double CxBy = double(Cx) * double(By), CyBx = double(Cy) * double(Bx);
    U = float(CxBy - CyBx);
    double AxCy = double(Ax) * double(Cy), AyCx = double(Ay) * double(Cx);
    V = float(AxCy - AyCx);
    double BxAy = double(Bx) * double(Ay), ByAx = double(By) * double(Ax);
    W = float(BxAy - ByAx);
  }
  if ((U < 0.f || V < 0.f || W < 0.f) && (U > 0.f || V > 0.f || W > 0.f)) return false;
  float det = U + V + W;
  if (det == 0.f) return false;
  float Az = s.sz * A[s.kz], Bz = s.sz * B[s.kz], Cz = s.sz * C[s.kz];
  float T = U * Az + V * Bz + W * Cz;
  float t = T / det;
  // T grows with the cube of the coordinates: where it overflows (large scenes: about 7e12 for
  // unit directions), the same sum in double. A t that is still not finite (a direction so
  // short that no float t reaches the triangle) is a miss: only a miss has t = inf.
  if (!(fabsf(T) < INFINITY)) t = float((double(U) * Az + double(V) * Bz + double(W) * Cz) / double(det));
  if (!(t >= r.tmin && t <= r.tmax && t < INFINITY)) return false;
  t_out = t;
  return true;
}

// Closest-hit bookkeeping with a deterministic tie rule: smaller t, then smaller triangle id.
BT_INLINE bool better_hit(float t, int32_t prim, float best_t, int32_t best_prim) {
  return best_prim < 0 || t < best_t || (t == best_t && prim < best_prim);
}

// The oracle: `r` against every triangle. Sets the closest hit (or, with any_hit, the first
// found) in t_out / prim_out, INFINITY / -1 on a miss; returns whether it hit.
BT_INLINE bool intersect_all_triangles(const TriangleArrays& tris, const Ray& r, bool any_hit, float& t_out,
                                       int32_t& prim_out) {
  RayShear s = RayShear::make(r.dir);
  float best_t = INFINITY;
  int32_t best = -1;
  for (uint64_t k = 0; k < tris.count; ++k) {
    Vec3 a, b, c;
    tris.get(k, a, b, c);
    if (triangle_is_degenerate(a, b, c)) continue;
    float t;
    if (intersect_triangle(r, s, a, b, c, t) && better_hit(t, int32_t(k), best_t, best)) {
      best_t = t;
      best = int32_t(k);
      if (any_hit) break;
    }
  }
  t_out = best_t;
  prim_out = best;
  return best >= 0;
}

}  // namespace boundtree
