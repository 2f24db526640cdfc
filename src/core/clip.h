// Clipped triangles in 32 bytes (paper Sec. 3.4): the polygon triangle ∩ box as a cyclic
// sequence of edge labels, rebuilt exactly from (triangle, AABB, code).
//
// Labels: AABB faces 0..5 = xmin, xmax, ymin, ymax, zmin, zmax; triangle edges 6 = v0v1,
// 7 = v1v2, 8 = v2v0. Code: count in bits [3:0]; labels from bit 31 down, 3 bits each, except
// label 8 (binary 1000) which, when present, is rotated to the front and takes bits [31:28].
// Without label 8 the cycle is rotated so that its first label is not 4 (100): then
// "bits [31:28] == 1000" means label 8, unambiguously. A 9-gon takes 4 + 8*3 + 4 = 32 bits.
//
// Exactness: every vertex is a fixed function of its two adjacent labels (the triangle and
// the face values), clamped to the box. A reference's box lies between its float polygon's
// AABB and the box it was clipped to; each face label present gives both that same face value
// (the polygon's vertices have p_k = s exactly), and clamping the same raw points to either
// gives the same result, so decode(tri, box, code) reproduces the clipping output bit for bit.
// The box itself is grown to contain the exact polygon (clipped_box_outward): float vertices
// can round a sliver of a triangle flat, and a later cut at that plane would lose it.
// The orientation v0->v1->v2 is kept by clipping.
#pragma once

#include <cfloat>
#include <cmath>
#include <cstdint>

#include "boundtree/math.h"

namespace boundtree {

// One reference of the kd-tree build: 32 bytes.
struct KdRef {
  Aabb box;       // contains the clipped polygon, exactly (== the triangle's AABB when not clipped)
  uint32_t tri;   // original triangle id
  uint32_t code;  // edge code of the polygon
};
static_assert(sizeof(KdRef) == 32, "a clipped triangle takes 32 bytes");

struct ClipPolygon {
  int n;             // number of edges == number of vertices
  uint8_t label[9];  // cyclic, edges in orientation order
  Vec3 v[9];         // v[i] = label[i] ∩ label[(i+1) % n]
};

// -0 -> +0 so that min/max and bit patterns agree on every backend.
BT_INLINE float canon0(float x) { return x + 0.0f; }

BT_INLINE float clampf_exact(float x, float lo, float hi) { return x < lo ? lo : (x > hi ? hi : x); }

BT_INLINE float box_face(const Aabb& b, int face) {
  int k = face >> 1;
  return (face & 1) ? b.hi[k] : b.lo[k];
}

// Code of an unrotated label cycle (labels unique, 1 <= n <= 9).
BT_INLINE uint32_t encode_labels(const uint8_t* labels, int n) {
  int start = 0;
  bool has8 = false;
  for (int i = 0; i < n; ++i)
    if (labels[i] == 8) { start = i; has8 = true; }
  if (!has8 && n > 1 && labels[0] == 4) start = 1;
  uint32_t code = uint32_t(n) & 15u;
  int bit = 32;
  for (int j = 0; j < n; ++j) {
    uint32_t l = labels[(start + j) % n];
    if (l == 8) { bit -= 4; code |= 8u << bit; }
    else { bit -= 3; code |= l << bit; }
  }
  return code;
}

BT_INLINE int decode_labels(uint32_t code, uint8_t* labels) {
  int n = int(code & 15u);
  if (n > 9) n = 9;
  int bit = 32;
  for (int j = 0; j < n; ++j) {
    if (j == 0 && (code >> 28) == 8u) { labels[0] = 8; bit -= 4; }
    else { bit -= 3; labels[j] = uint8_t((code >> bit) & 7u); }
  }
  return n;
}

BT_INLINE Vec3 tri_vertex(const Vec3 tv[3], int i) { return i == 0 ? tv[0] : (i == 1 ? tv[1] : tv[2]); }

// The vertex shared by two adjacent edges (order-independent), clamped to the box.
BT_INLINE Vec3 canonical_vertex(const Vec3 tv[3], const Aabb& box, int la, int lb) {
  if (la > lb) { int t = la; la = lb; lb = t; }
  Vec3 p;
  if (la >= 6) {
    // Two triangle edges: their shared original vertex. 6&7 -> v1, 7&8 -> v2, 6&8 -> v0.
    int v = (la == 6 && lb == 7) ? 1 : ((la == 7 && lb == 8) ? 2 : 0);
    p = tri_vertex(tv, v);
  } else if (lb >= 6) {
    // Triangle edge a->b (fixed orientation) against face (k, s); p_k = s exactly.
    int e = lb - 6;
    Vec3 a = tri_vertex(tv, e), b = tri_vertex(tv, e == 2 ? 0 : e + 1);
    int k = la >> 1;
    float s = box_face(box, la);
    float den = b[k] - a[k];
    float t = den != 0.f ? (s - a[k]) / den : 0.f;
    if (!(t >= 0.f)) t = 0.f;
    if (!(t <= 1.f)) t = 1.f;
    p = a + (b - a) * t;
    p[k] = s;
  } else {
    // Two faces: the point of the triangle's plane on both.
    int k1 = la >> 1, k2 = lb >> 1;
    float s1 = box_face(box, la), s2 = box_face(box, lb);
    p = tv[0];
    if (k1 != k2) {
      int k3 = 3 - k1 - k2;
      Vec3 nrm = cross(tv[1] - tv[0], tv[2] - tv[0]);
      float d = dot(nrm, tv[0]);
      float x = nrm[k3] != 0.f ? (d - nrm[k1] * s1 - nrm[k2] * s2) / nrm[k3] : tv[0][k3];
      if (!(x == x)) x = tv[0][k3];
      p[k1] = s1;
      p[k2] = s2;
      p[k3] = x;
    } else {
      p[k1] = s1;  // degenerate (zero-thickness box): any fixed point will do
    }
  }
  p.x = canon0(clampf_exact(p.x, box.lo.x, box.hi.x));
  p.y = canon0(clampf_exact(p.y, box.lo.y, box.hi.y));
  p.z = canon0(clampf_exact(p.z, box.lo.z, box.hi.z));
  return p;
}

BT_INLINE void polygon_vertices(const Vec3 tv[3], const Aabb& box, ClipPolygon& poly) {
  for (int i = 0; i < poly.n; ++i)
    poly.v[i] = canonical_vertex(tv, box, poly.label[i], poly.label[i + 1 == poly.n ? 0 : i + 1]);
}

BT_INLINE void polygon_bounds_grow(Aabb& b, const Vec3& p) {
  b.lo.x = p.x < b.lo.x ? p.x : b.lo.x; b.hi.x = p.x > b.hi.x ? p.x : b.hi.x;
  b.lo.y = p.y < b.lo.y ? p.y : b.lo.y; b.hi.y = p.y > b.hi.y ? p.y : b.hi.y;
  b.lo.z = p.z < b.lo.z ? p.z : b.lo.z; b.hi.z = p.z > b.hi.z ? p.z : b.hi.z;
}

// The AABB of the float polygon with these labels (code order) in `box`, its vertices computed
// one at a time: clip_ref keeps no vertex array (a GPU thread's arrays are local memory).
BT_INLINE Aabb label_polygon_bounds(const Vec3 tv[3], const Aabb& box, const uint8_t* label, int n) {
  Aabb b = Aabb::empty();
  for (int i = 0; i < n; ++i) polygon_bounds_grow(b, canonical_vertex(tv, box, label[i], label[i + 1 == n ? 0 : i + 1]));
  return b;
}

BT_INLINE Aabb polygon_bounds(const ClipPolygon& poly) {
  Aabb b = Aabb::empty();
  for (int i = 0; i < poly.n; ++i) polygon_bounds_grow(b, poly.v[i]);
  return b;
}

// The code of an unclipped triangle: cycle 6, 7, 8 -> rotated to 8, 6, 7.
BT_INLINE uint32_t triangle_code() {
  uint8_t l[3] = {6, 7, 8};
  return encode_labels(l, 3);
}

// Rebuilds the polygon of a reference (labels in code order).
BT_INLINE void decode_polygon(const Vec3 tv[3], const Aabb& box, uint32_t code, ClipPolygon& poly) {
  poly.n = decode_labels(code, poly.label);
  polygon_vertices(tv, box, poly);
}

// Sutherland–Hodgman over the label cycle: the labels (code order, returned count) of the part
// of the polygon with labels `in` and axis coordinates `coord` (vertex i at the end of edge i)
// with p_k <= s (keep_low) or p_k >= s.
BT_INLINE int clip_labels_half(const uint8_t* in, const float* coord, int n, int axis, float s, bool keep_low,
                               uint8_t* out) {
  bool inside[9];
  for (int i = 0; i < n; ++i) inside[i] = keep_low ? (coord[i] < s) : (coord[i] > s);
  uint8_t face = uint8_t(2 * axis + (keep_low ? 1 : 0));
  uint8_t raw[10];
  int m = 0;
  bool inserted = false;
  // Edge i runs from v[i-1] to v[i]; it is kept when one of its ends is strictly inside,
  // and the polygon leaves the kept side after a kept edge whose end is not inside: the new
  // face edge goes there (once, even if float non-convexity gives a second exit).
  for (int i = 0; i < n; ++i) {
    int prev = i == 0 ? n - 1 : i - 1;
    if (!(inside[prev] || inside[i])) continue;
    if (in[i] != face && m < 9) raw[m++] = in[i];
    if (!inside[i] && !inserted && m < 9) {
      raw[m++] = face;
      inserted = true;
    }
  }
  if (m > 9) m = 9;
  return decode_labels(encode_labels(raw, m), out);
}

// The same on a polygon with its vertices: `box` is the box the output is clipped to (the
// input's box with the new face at s); the output's vertices are computed.
BT_INLINE void clip_polygon_half(const Vec3 tv[3], const ClipPolygon& in, int axis, float s, bool keep_low,
                                 const Aabb& box, ClipPolygon& out) {
  float coord[9];
  for (int i = 0; i < in.n; ++i) coord[i] = in.v[i][axis];
  out.n = clip_labels_half(in.label, coord, in.n, axis, s, keep_low, out.label);
  polygon_vertices(tv, box, out);
}

// The AABB of triangle ∩ box, rounded outward to floats; empty when the triangle misses the
// box. Sutherland–Hodgman in double: its polygon is the exact one to double precision, some
// 2^29 times finer than the float ulps a box is rounded to, and the tree's exactness tests
// (tri_touches_cell, the invariant checker) decide in double too. Coordinates of a vertex or a
// face are floats already and stay exact.
BT_INLINE Aabb clipped_box_outward(const Vec3 tv[3], const Aabb& box) {
  constexpr int kCap = 12;  // a triangle cut by six planes has at most 9 vertices
  double p[2][kCap][3];
  int n = 3, cur = 0;
  for (int i = 0; i < 3; ++i)
    for (int a = 0; a < 3; ++a) p[0][i][a] = tv[i][a];
  for (int a = 0; a < 3 && n > 0; ++a) {
    for (int side = 0; side < 2 && n > 0; ++side) {
      const double c = side == 0 ? box.lo[a] : box.hi[a];
      const double(*in)[3] = p[cur];
      bool all_in = true;
      for (int i = 0; i < n; ++i) all_in = all_in && (side == 0 ? in[i][a] >= c : in[i][a] <= c);
      if (all_in) continue;  // most planes of a half's box do not cut the triangle
      double(*out)[3] = p[cur ^ 1];
      int m = 0;
      for (int i = 0; i < n; ++i) {
        const int j = i + 1 == n ? 0 : i + 1;
        const double* P = in[i];
        const double* Q = in[j];
        const bool inP = side == 0 ? P[a] >= c : P[a] <= c;
        const bool inQ = side == 0 ? Q[a] >= c : Q[a] <= c;
        if (inP && m < kCap) {
          for (int b = 0; b < 3; ++b) out[m][b] = P[b];
          ++m;
        }
        if (inP != inQ && m < kCap) {
          // t is exactly 1 when Q lies on the plane (a split at a vertex): then the crossing
          // is Q itself, which P + (Q - P) need not round back to.
          const double t = (c - P[a]) / (Q[a] - P[a]);
          for (int b = 0; b < 3; ++b) out[m][b] = t == 1.0 ? Q[b] : P[b] + t * (Q[b] - P[b]);
          out[m][a] = c;
          ++m;
        }
      }
      n = m;
      cur ^= 1;
    }
  }
  Aabb r = Aabb::empty();
  if (n == 0) return r;
  for (int a = 0; a < 3; ++a) {
    double lo = p[cur][0][a], hi = lo;
    for (int i = 1; i < n; ++i) {
      const double v = p[cur][i][a];
      lo = v < lo ? v : lo;
      hi = v > hi ? v : hi;
    }
    float flo = float(lo), fhi = float(hi);
    if (double(flo) > lo) flo = ::nextafterf(flo, -FLT_MAX);
    if (double(fhi) < hi) fhi = ::nextafterf(fhi, FLT_MAX);
    r.lo[a] = canon0(flo);
    r.hi[a] = canon0(fhi);
  }
  return intersect(r, box);
}

// The box a clipped half keeps: its float polygon's AABB (decode needs the polygon inside the
// box, with the box's faces at the polygon's face labels) grown to the exact polygon's outward
// box, inside `half_box` (the parent's box with the new face). A half whose triangle part
// rounds away entirely keeps the flat piece of its box at the cut: a superset of nothing.
BT_INLINE Aabb clipped_half_box(const Vec3 tv[3], const Aabb& float_polygon_box, const Aabb& half_box, int axis,
                                 float s) {
  Aabb b = float_polygon_box;
  b.grow(clipped_box_outward(tv, half_box));
  b = intersect(b, half_box);
  if (b.is_empty()) {
    b = half_box;
    b.lo[axis] = b.hi[axis] = s;
  }
  return b;
}

// Splits a straddling reference at (axis, s) into its two clipped halves. Labels and one
// coordinate a vertex, not whole polygons: the same results as clip_polygon_half on the
// decoded polygon, in a smaller GPU frame.
BT_INLINE void clip_ref(const Vec3 tv[3], const KdRef& r, int axis, float s, KdRef& left, KdRef& right) {
  uint8_t label[9], half[9];
  const int n = decode_labels(r.code, label);
  float coord[9];
  for (int i = 0; i < n; ++i) coord[i] = canonical_vertex(tv, r.box, label[i], label[i + 1 == n ? 0 : i + 1])[axis];
  for (int side = 0; side < 2; ++side) {
    Aabb box = r.box;
    if (side == 0) box.hi[axis] = s; else box.lo[axis] = s;
    const int m = clip_labels_half(label, coord, n, axis, s, side == 0, half);
    KdRef& out = side == 0 ? left : right;
    out.box = clipped_half_box(tv, label_polygon_bounds(tv, box, half, m), box, axis, s);
    out.tri = r.tri;
    out.code = encode_labels(half, m);
  }
}

}  // namespace boundtree
