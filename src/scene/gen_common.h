// Shared pieces of the procedural scenes: a counter-based RNG (every random value is a pure
// function of seed, stream and element index, so generation runs in parallel and gives the
// same arrays at any thread count), small built-in meshes, and instance placement.
#pragma once

#include <cmath>
#include <cstdint>
#include <vector>

#include "boundtree/mesh.h"

namespace boundtree {
namespace scene_detail {

inline uint64_t splitmix64(uint64_t x) {
  x += 0x9E3779B97F4A7C15ull;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}

// Random stream `stream` of a scene with `seed`; draw(i, k) is the k-th value of element i.
struct Rng {
  uint64_t key;
  Rng(uint64_t seed, uint64_t stream) : key(splitmix64(splitmix64(seed) ^ (stream * 0xD1B54A32D192ED03ull))) {}
  uint64_t bits(uint64_t i, uint64_t k = 0) const { return splitmix64(key ^ splitmix64(i * 64 + k)); }
  // Uniform in [0, 1).
  double u(uint64_t i, uint64_t k = 0) const { return double(bits(i, k) >> 11) * (1.0 / 9007199254740992.0); }
  double range(uint64_t i, uint64_t k, double lo, double hi) const { return lo + (hi - lo) * u(i, k); }
  double log_uniform(uint64_t i, uint64_t k, double lo, double hi) const {
    return lo * std::exp(std::log(hi / lo) * u(i, k));
  }
};

struct D3 {
  double x, y, z;
};
inline D3 operator+(D3 a, D3 b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
inline D3 operator-(D3 a, D3 b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
inline D3 operator*(D3 a, double s) { return {a.x * s, a.y * s, a.z * s}; }
inline double dot(D3 a, D3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
inline D3 cross(D3 a, D3 b) { return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x}; }
inline D3 normalized(D3 a) {
  double l = std::sqrt(dot(a, a));
  return l > 0 ? a * (1.0 / l) : D3{1, 0, 0};
}

// Uniform random unit vector / rotation from uniforms (Shoemake's quaternion method).
inline D3 unit_vector(double u1, double u2) {
  double z = 2 * u1 - 1, r = std::sqrt(std::fmax(0.0, 1 - z * z)), phi = 2 * M_PI * u2;
  return {r * std::cos(phi), r * std::sin(phi), z};
}
struct Rot {
  double m[9];
  D3 apply(D3 v) const {
    return {m[0] * v.x + m[1] * v.y + m[2] * v.z, m[3] * v.x + m[4] * v.y + m[5] * v.z,
            m[6] * v.x + m[7] * v.y + m[8] * v.z};
  }
};
inline Rot random_rotation(double u1, double u2, double u3) {
  double a = std::sqrt(1 - u1), b = std::sqrt(u1);
  double w = a * std::sin(2 * M_PI * u2), x = a * std::cos(2 * M_PI * u2);
  double y = b * std::sin(2 * M_PI * u3), z = b * std::cos(2 * M_PI * u3);
  return {{1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y), 2 * (x * y + w * z),
           1 - 2 * (x * x + z * z), 2 * (y * z - w * x), 2 * (x * z - w * y), 2 * (y * z + w * x),
           1 - 2 * (x * x + y * y)}};
}
inline Rot axis_rotation(D3 axis, double angle) {
  D3 k = normalized(axis);
  double c = std::cos(angle), s = std::sin(angle), t = 1 - c;
  return {{t * k.x * k.x + c, t * k.x * k.y - s * k.z, t * k.x * k.z + s * k.y, t * k.x * k.y + s * k.z,
           t * k.y * k.y + c, t * k.y * k.z - s * k.x, t * k.x * k.z - s * k.y, t * k.y * k.z + s * k.x,
           t * k.z * k.z + c}};
}
inline Rot operator*(const Rot& a, const Rot& b) {
  Rot r;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) r.m[3 * i + j] = a.m[3 * i] * b.m[j] + a.m[3 * i + 1] * b.m[3 + j] + a.m[3 * i + 2] * b.m[6 + j];
  return r;
}

// A small built-in mesh centred at the origin with bounding radius about 1.
struct Shape {
  std::vector<D3> vertices;
  std::vector<uint32_t> indices;
  uint64_t triangles() const { return indices.size() / 3; }
};

// The built-in shapes used by `instances` and the animation: icosphere (320 triangles),
// torus (288), capped cylinder / "can" (96), rounded box-ish "pebble" (icosphere level 1
// squashed, 80). Built once, deterministic.
const std::vector<Shape>& builtin_shapes();

// One placed copy of a shape.
struct Instance {
  uint32_t shape;
  Rot rot;
  double scale;
  D3 pos;
};

// Writes the instances' vertices and the first `max_triangles` of their triangles (the last
// instance may be cut short so the count is exact). Parallel over instances; the output
// does not depend on the thread count. Appends after what `mesh` already holds.
void emit_instances(Mesh& mesh, const std::vector<Instance>& inst, uint64_t max_triangles);

// A mesh of `triangles` unconnected triangles with 3 own vertices each (triangle t: vertices
// 3t..3t+2, indices 3t, 3t+1, 3t+2). `corners(rng, t, p)` fills p[0..2] for triangle t from
// the counter-based `rng` alone, so the loop runs in parallel and the arrays do not depend on
// the thread count.
template <class Corners>
Mesh make_separate_triangles(uint64_t triangles, const Rng& rng, Corners corners) {
  Mesh m;
  m.vertices.resize(triangles * 9);
  m.indices.resize(triangles * 3);
  float* V = m.vertices.data();
  uint32_t* I = m.indices.data();
#pragma omp parallel for schedule(static)
  for (int64_t tt = 0; tt < int64_t(triangles); ++tt) {
    uint64_t t = uint64_t(tt);
    D3 p[3];
    corners(rng, t, p);
    for (int k = 0; k < 3; ++k) {
      V[9 * t + 3 * k + 0] = float(p[k].x);
      V[9 * t + 3 * k + 1] = float(p[k].y);
      V[9 * t + 3 * k + 2] = float(p[k].z);
      I[3 * t + k] = uint32_t(3 * t + uint64_t(k));
    }
  }
  return m;
}

// Generators (one file each).
Mesh make_terrain(uint64_t triangles, uint64_t seed);
Mesh make_instances(uint64_t triangles, uint64_t seed);
Mesh make_soup(uint64_t triangles, uint64_t seed);
Mesh make_slivers(uint64_t triangles, uint64_t seed);

}  // namespace scene_detail
}  // namespace boundtree
