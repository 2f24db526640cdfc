// `terrain`: a heightfield grid whose heights are value noise summed over several octaves
// (fBm) with a ridge term; exactly the requested number of triangles (the last cell row
// may be partial).
#include <algorithm>

#include "scene/gen_common.h"

namespace boundtree {
namespace scene_detail {
namespace {

double smooth(double t) { return t * t * (3 - 2 * t); }

// Value noise of one octave at lattice resolution `freq` over [0, 1]^2.
double value_noise(const Rng& rng, double x, double y) {
  double fx = std::floor(x), fy = std::floor(y);
  int64_t ix = int64_t(fx), iy = int64_t(fy);
  double tx = smooth(x - fx), ty = smooth(y - fy);
  auto at = [&](int64_t i, int64_t j) { return rng.u((uint64_t(i) << 32) ^ uint64_t(j)); };
  double a = at(ix, iy), b = at(ix + 1, iy), c = at(ix, iy + 1), d = at(ix + 1, iy + 1);
  return (a + (b - a) * tx) + ((c + (d - c) * tx) - (a + (b - a) * tx)) * ty;
}

}  // namespace

Mesh make_terrain(uint64_t triangles, uint64_t seed) {
  const uint64_t a = std::max<uint64_t>(1, uint64_t(std::ceil(std::sqrt(double(triangles) / 2))));
  const uint64_t b = std::max<uint64_t>(1, (triangles + 2 * a - 1) / (2 * a));
  const double cell = 100.0 / double(std::max(a, b));
  const int octaves = 7;
  std::vector<Rng> rngs;
  for (int o = 0; o < octaves; ++o) rngs.emplace_back(seed, 100 + uint64_t(o));
  Mesh m;
  const uint64_t nv = (a + 1) * (b + 1);
  m.vertices.resize(nv * 3);
  m.indices.resize(triangles * 3);
  float* V = m.vertices.data();
  uint32_t* I = m.indices.data();
#pragma omp parallel for schedule(static)
  for (int64_t vi = 0; vi < int64_t(nv); ++vi) {
    uint64_t i = uint64_t(vi) % (a + 1), j = uint64_t(vi) / (a + 1);
    double x = double(i) * cell, y = double(j) * cell;
    double h = 0, amp = 1, freq = 3.0 / 100.0;
    for (int o = 0; o < octaves; ++o) {
      double n = value_noise(rngs[size_t(o)], x * freq, y * freq);
      h += amp * (o < 2 ? n : 1 - std::fabs(2 * n - 1));  // ridged upper octaves
      amp *= 0.5;
      freq *= 2.03;
    }
    V[3 * vi + 0] = float(x);
    V[3 * vi + 1] = float(y);
    V[3 * vi + 2] = float(12.0 * h);
  }
#pragma omp parallel for schedule(static)
  for (int64_t t = 0; t < int64_t(triangles); ++t) {
    uint64_t c = uint64_t(t) / 2, i = c % a, j = c / a;
    uint32_t v00 = uint32_t(j * (a + 1) + i), v10 = v00 + 1, v01 = uint32_t(v00 + a + 1), v11 = v01 + 1;
    // Alternate the diagonal per cell so the grid has no global preferred direction.
    bool flip = ((i + j) & 1) != 0;
    uint32_t* o = I + 3 * t;
    if ((t & 1) == 0) {
      o[0] = v00; o[1] = v10; o[2] = flip ? v01 : v11;
    } else {
      o[0] = flip ? v10 : v00; o[1] = v11; o[2] = v01;
    }
  }
  return m;
}

}  // namespace scene_detail
}  // namespace boundtree
