// Small vector and box types used on host and device.
#pragma once

#include <cmath>
#include <cfloat>
#include "boundtree/config.h"

namespace boundtree {

struct Vec3 {
  float x, y, z;
  BT_INLINE float operator[](int i) const { return i == 0 ? x : (i == 1 ? y : z); }
  BT_INLINE float& operator[](int i) { return i == 0 ? x : (i == 1 ? y : z); }
};

BT_INLINE Vec3 make_vec3(float x, float y, float z) { return Vec3{x, y, z}; }
BT_INLINE Vec3 operator+(Vec3 a, Vec3 b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
BT_INLINE Vec3 operator-(Vec3 a, Vec3 b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
BT_INLINE Vec3 operator*(Vec3 a, float s) { return {a.x * s, a.y * s, a.z * s}; }
BT_INLINE Vec3 operator*(float s, Vec3 a) { return {a.x * s, a.y * s, a.z * s}; }
BT_INLINE float dot(Vec3 a, Vec3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
BT_INLINE Vec3 cross(Vec3 a, Vec3 b) {
  return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}
// fminf/fmaxf, result for result: the host's libm answers (a < b ? a : b), or the operand that
// is not NaN, which is written out here because under -fno-fast-math g++ turns every fminf
// into a call into libm (boxes grow through six of them). Written as a min/max followed by a
// NaN select, it compiles to minss/maxss and a cmov: no branch (as `a < b || b != b` was,
// which mispredicts on every other box of a random scene). The GPU keeps its own instructions.
BT_INLINE float bt_fminf(float a, float b) {
#if defined(__CUDA_ARCH__)
  return fminf(a, b);
#else
  const float m = a < b ? a : b;
  return b != b ? a : m;
#endif
}
BT_INLINE float bt_fmaxf(float a, float b) {
#if defined(__CUDA_ARCH__)
  return fmaxf(a, b);
#else
  const float m = a > b ? a : b;
  return b != b ? a : m;
#endif
}
BT_INLINE Vec3 vmin(Vec3 a, Vec3 b) { return {bt_fminf(a.x, b.x), bt_fminf(a.y, b.y), bt_fminf(a.z, b.z)}; }
BT_INLINE Vec3 vmax(Vec3 a, Vec3 b) { return {bt_fmaxf(a.x, b.x), bt_fmaxf(a.y, b.y), bt_fmaxf(a.z, b.z)}; }
BT_INLINE float length(Vec3 a) { return sqrtf(dot(a, a)); }
BT_INLINE Vec3 normalize(Vec3 a) { float l = length(a); return l > 0.f ? a * (1.0f / l) : a; }

// Axis-aligned box; an empty box has lo > hi.
struct Aabb {
  Vec3 lo, hi;
  BT_INLINE static Aabb empty() { return {{FLT_MAX, FLT_MAX, FLT_MAX}, {-FLT_MAX, -FLT_MAX, -FLT_MAX}}; }
  BT_INLINE bool is_empty() const { return lo.x > hi.x || lo.y > hi.y || lo.z > hi.z; }
  // b nonempty and inside this closed box
  BT_INLINE bool contains(const Aabb& b) const {
    return !b.is_empty() && b.lo.x >= lo.x && b.lo.y >= lo.y && b.lo.z >= lo.z && b.hi.x <= hi.x && b.hi.y <= hi.y &&
           b.hi.z <= hi.z;
  }
  BT_INLINE void grow(Vec3 p) { lo = vmin(lo, p); hi = vmax(hi, p); }
  BT_INLINE void grow(const Aabb& b) { lo = vmin(lo, b.lo); hi = vmax(hi, b.hi); }
  BT_INLINE Vec3 extent() const { return hi - lo; }
  BT_INLINE Vec3 center() const { return (lo + hi) * 0.5f; }
  // Half the surface area: the SAH only needs ratios of areas.
  BT_INLINE float half_area() const {
    if (is_empty()) return 0.f;
    Vec3 e = extent();
    return e.x * e.y + e.y * e.z + e.z * e.x;
  }
  BT_INLINE int longest_axis() const {
    Vec3 e = extent();
    return (e.x >= e.y && e.x >= e.z) ? 0 : (e.y >= e.z ? 1 : 2);
  }
};

// Half the surface area in double, from the float corners (tree-wide SAH sums; 0 if empty).
BT_INLINE double half_area_double(const Aabb& b) {
  double ex = double(b.hi.x) - double(b.lo.x), ey = double(b.hi.y) - double(b.lo.y), ez = double(b.hi.z) - double(b.lo.z);
  if (ex < 0 || ey < 0 || ez < 0) return 0.0;
  return ex * ey + ey * ez + ez * ex;
}

BT_INLINE Aabb intersect(const Aabb& a, const Aabb& b) { return {vmax(a.lo, b.lo), vmin(a.hi, b.hi)}; }
BT_INLINE Aabb merge(const Aabb& a, const Aabb& b) { return {vmin(a.lo, b.lo), vmax(a.hi, b.hi)}; }

// Functor form for Thrust reductions (min/max are exact, so reductions are deterministic).
struct AabbMerge {
  BT_INLINE Aabb operator()(const Aabb& a, const Aabb& b) const { return merge(a, b); }
};

}  // namespace boundtree
