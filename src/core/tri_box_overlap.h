// Triangle vs axis-aligned box by the separating axis theorem (Akenine-Moeller), in double.
// Touching counts as overlap. Host and device: the kd-tree's small node stage drops, at every
// small node, the references whose triangle misses the node's cell, and the invariant checker
// tests references with the same predicate. Plain IEEE double operations (no FMA contraction: see CMakeLists),
// so both backends decide alike.
#pragma once

#include "boundtree/math.h"

namespace boundtree {

namespace tri_box_detail {
BT_INLINE double dmin3(double a, double b, double c) { double m = a < b ? a : b; return m < c ? m : c; }
BT_INLINE double dmax3(double a, double b, double c) { double m = a > b ? a : b; return m > c ? m : c; }
BT_INLINE double dabs(double a) { return a < 0 ? -a : a; }
}  // namespace tri_box_detail

// Box given as center c and half-extents h (>= 0).
BT_INLINE bool tri_box_overlap(Vec3 a, Vec3 b, Vec3 cc, const double c[3], const double h[3]) {
  using namespace tri_box_detail;
  double v[3][3];
  for (int k = 0; k < 3; ++k) {
    v[0][k] = double(a[k]) - c[k];
    v[1][k] = double(b[k]) - c[k];
    v[2][k] = double(cc[k]) - c[k];
  }
  for (int k = 0; k < 3; ++k)
    if (dmin3(v[0][k], v[1][k], v[2][k]) > h[k] || dmax3(v[0][k], v[1][k], v[2][k]) < -h[k]) return false;
  double f[3][3];
  for (int k = 0; k < 3; ++k) {
    f[0][k] = v[1][k] - v[0][k];
    f[1][k] = v[2][k] - v[1][k];
    f[2][k] = v[0][k] - v[2][k];
  }
  auto separates = [&](double ax, double ay, double az) {
    double p0 = ax * v[0][0] + ay * v[0][1] + az * v[0][2];
    double p1 = ax * v[1][0] + ay * v[1][1] + az * v[1][2];
    double p2 = ax * v[2][0] + ay * v[2][1] + az * v[2][2];
    double r = h[0] * dabs(ax) + h[1] * dabs(ay) + h[2] * dabs(az);
    return dmin3(p0, p1, p2) > r || dmax3(p0, p1, p2) < -r;
  };
  // Triangle normal, then the box axes crossed with the edges.
  double nx = f[0][1] * f[1][2] - f[0][2] * f[1][1];
  double ny = f[0][2] * f[1][0] - f[0][0] * f[1][2];
  double nz = f[0][0] * f[1][1] - f[0][1] * f[1][0];
  if (separates(nx, ny, nz)) return false;
  for (int j = 0; j < 3; ++j) {
    const double* e = f[j];
    if (separates(0, -e[2], e[1]) || separates(e[2], 0, -e[0]) || separates(-e[1], e[0], 0)) return false;
  }
  return true;
}

// Triangle vs a kd-tree cell, touching included. The center and operations are those of the
// invariant checker, whose completeness test uses the cell shrunk by its tolerance: a larger
// box can only pass more triangles, so every triangle it requires is kept. The growth by 1e-9
// of the cell's magnitude (far below that tolerance) keeps some triangles that touch the
// exact cell when rounding would lose them.
BT_INLINE bool tri_touches_cell(Vec3 a, Vec3 b, Vec3 cc, const Aabb& cell) {
  // A vertex in the closed cell settles it without the axis tests (most refs of a small node).
  auto inside = [&cell](const Vec3& v) {
    return v.x >= cell.lo.x && v.x <= cell.hi.x && v.y >= cell.lo.y && v.y <= cell.hi.y && v.z >= cell.lo.z &&
           v.z <= cell.hi.z;
  };
  if (inside(a) || inside(b) || inside(cc)) return true;
  double c[3], h[3];
  for (int k = 0; k < 3; ++k) {
    const double lo = double(cell.lo[k]), hi = double(cell.hi[k]);
    c[k] = 0.5 * (lo + hi);
    h[k] = 0.5 * (hi - lo) + 1e-9 * (tri_box_detail::dabs(lo) + tri_box_detail::dabs(hi));
  }
  return tri_box_overlap(a, b, cc, c, h);
}

}  // namespace boundtree
