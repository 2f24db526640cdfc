// Built-in meshes for the instanced scenes, and parallel emission of placed instances.
#include <map>
#include <utility>

#include "scene/gen_common.h"

namespace boundtree {
namespace scene_detail {
namespace {

Shape icosphere(int levels) {
  const double t = (1 + std::sqrt(5.0)) / 2;
  Shape s;
  s.vertices = {{-1, t, 0}, {1, t, 0}, {-1, -t, 0}, {1, -t, 0}, {0, -1, t}, {0, 1, t},
                {0, -1, -t}, {0, 1, -t}, {t, 0, -1}, {t, 0, 1}, {-t, 0, -1}, {-t, 0, 1}};
  for (auto& v : s.vertices) v = normalized(v);
  s.indices = {0, 11, 5, 0, 5, 1, 0, 1, 7, 0, 7, 10, 0, 10, 11, 1, 5, 9, 5, 11, 4, 11, 10, 2, 10, 7, 6, 7, 1, 8,
               3, 9, 4, 3, 4, 2, 3, 2, 6, 3, 6, 8, 3, 8, 9, 4, 9, 5, 2, 4, 11, 6, 2, 10, 8, 6, 7, 9, 8, 1};
  for (int l = 0; l < levels; ++l) {
    std::map<std::pair<uint32_t, uint32_t>, uint32_t> mid;
    auto midpoint = [&](uint32_t a, uint32_t b) {
      auto key = std::make_pair(std::min(a, b), std::max(a, b));
      auto it = mid.find(key);
      if (it != mid.end()) return it->second;
      uint32_t id = uint32_t(s.vertices.size());
      s.vertices.push_back(normalized(s.vertices[a] + s.vertices[b]));
      mid[key] = id;
      return id;
    };
    std::vector<uint32_t> next;
    for (size_t i = 0; i < s.indices.size(); i += 3) {
      uint32_t a = s.indices[i], b = s.indices[i + 1], c = s.indices[i + 2];
      uint32_t ab = midpoint(a, b), bc = midpoint(b, c), ca = midpoint(c, a);
      next.insert(next.end(), {a, ab, ca, b, bc, ab, c, ca, bc, ab, bc, ca});
    }
    s.indices.swap(next);
  }
  return s;
}

Shape torus(int major, int minor, double R, double r) {
  Shape s;
  for (int i = 0; i < major; ++i)
    for (int j = 0; j < minor; ++j) {
      double u = 2 * M_PI * i / major, v = 2 * M_PI * j / minor;
      s.vertices.push_back({(R + r * std::cos(v)) * std::cos(u), (R + r * std::cos(v)) * std::sin(u), r * std::sin(v)});
    }
  for (int i = 0; i < major; ++i)
    for (int j = 0; j < minor; ++j) {
      uint32_t a = uint32_t(i * minor + j), b = uint32_t(((i + 1) % major) * minor + j);
      uint32_t c = uint32_t(((i + 1) % major) * minor + (j + 1) % minor), d = uint32_t(i * minor + (j + 1) % minor);
      s.indices.insert(s.indices.end(), {a, b, c, a, c, d});
    }
  return s;
}

Shape can(int segments, double radius, double half_height) {
  Shape s;
  for (int i = 0; i < segments; ++i) {
    double u = 2 * M_PI * i / segments;
    s.vertices.push_back({radius * std::cos(u), radius * std::sin(u), -half_height});
    s.vertices.push_back({radius * std::cos(u), radius * std::sin(u), half_height});
  }
  uint32_t bottom = uint32_t(s.vertices.size()), top = bottom + 1;
  s.vertices.push_back({0, 0, -half_height});
  s.vertices.push_back({0, 0, half_height});
  for (int i = 0; i < segments; ++i) {
    uint32_t a = uint32_t(2 * i), b = uint32_t(2 * ((i + 1) % segments));
    s.indices.insert(s.indices.end(), {a, b, b + 1, a, b + 1, a + 1, bottom, b, a, top, a + 1, b + 1});
  }
  return s;
}

std::vector<Shape> build() {
  std::vector<Shape> v;
  v.push_back(icosphere(2));
  v.push_back(torus(24, 6, 0.72, 0.28));
  v.push_back(can(24, 0.6, 0.8));
  Shape pebble = icosphere(1);
  for (auto& p : pebble.vertices) p = {p.x, p.y * 0.7, p.z * 0.45};
  v.push_back(pebble);
  return v;
}

}  // namespace

const std::vector<Shape>& builtin_shapes() {
  static const std::vector<Shape> shapes = build();
  return shapes;
}

void emit_instances(Mesh& mesh, const std::vector<Instance>& inst, uint64_t max_triangles) {
  const auto& shapes = builtin_shapes();
  const uint64_t n = inst.size();
  std::vector<uint64_t> voff(n + 1), toff(n + 1);
  voff[0] = mesh.num_vertices();
  toff[0] = mesh.num_triangles();
  uint64_t used = n;
  for (uint64_t i = 0; i < n; ++i) {
    if (toff[i] - toff[0] >= max_triangles) {
      used = i;
      break;
    }
    const Shape& s = shapes[inst[i].shape];
    voff[i + 1] = voff[i] + s.vertices.size();
    toff[i + 1] = toff[i] + s.triangles();
  }
  const uint64_t tend = std::min(toff[used], toff[0] + max_triangles);
  mesh.vertices.resize(voff[used] * 3);
  mesh.indices.resize(tend * 3);
  float* V = mesh.vertices.data();
  uint32_t* I = mesh.indices.data();
#pragma omp parallel for schedule(static)
  for (int64_t ii = 0; ii < int64_t(used); ++ii) {
    const uint64_t i = uint64_t(ii);
    const Instance& in = inst[i];
    const Shape& s = shapes[in.shape];
    for (size_t k = 0; k < s.vertices.size(); ++k) {
      D3 p = in.rot.apply(s.vertices[k]) * in.scale + in.pos;
      V[3 * (voff[i] + k) + 0] = float(p.x);
      V[3 * (voff[i] + k) + 1] = float(p.y);
      V[3 * (voff[i] + k) + 2] = float(p.z);
    }
    for (uint64_t t = 0; t < s.triangles() && toff[i] + t < tend; ++t)
      for (int c = 0; c < 3; ++c) I[3 * (toff[i] + t) + c] = uint32_t(voff[i] + s.indices[3 * t + c]);
  }
}

}  // namespace scene_detail
}  // namespace boundtree
