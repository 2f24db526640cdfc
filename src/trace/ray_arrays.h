// Rays and hits on the backend: uploaded from host SoA arrays, results downloaded.
#pragma once

#include <chrono>

#include "boundtree/trace.h"
#include "core/triangle.h"
#include "exec/exec.h"

namespace boundtree {
namespace BT_BACKEND {

struct RayArrays {
  UnpooledArray<float> org, dir, t;
  UnpooledArray<int32_t> prim;
  uint64_t n = 0;
  RayArrays(Context& c, const RayBatch& rays) : n(rays.count) {
#if defined(BOUNDTREE_CUDA_BACKEND)
    org = UnpooledArray<float>(c, rays.origins, 3 * n);
    dir = UnpooledArray<float>(c, rays.directions, 3 * n);
    t = UnpooledArray<float>(n);
    prim = UnpooledArray<int32_t>(n);
#else
    (void)c;
    t = UnpooledArray<float>(n);
    prim = UnpooledArray<int32_t>(n);
#endif
    origins = org.data() ? org.data() : rays.origins;
    directions = dir.data() ? dir.data() : rays.directions;
  }
  const float* origins = nullptr;
  const float* directions = nullptr;
  Hits download(Context& c) {
    Hits h;
    h.t.resize(n);
    h.prim.resize(n);
    copy_to_host(c, h.t.data(), t.data(), n * sizeof(float));
    copy_to_host(c, h.prim.data(), prim.data(), n * sizeof(int32_t));
    return h;
  }
};

BT_INLINE Ray load_ray(const float* o, const float* d, uint64_t i, float tmin, float tmax) {
  Ray r;
  r.org = {o[3 * i], o[3 * i + 1], o[3 * i + 2]};
  r.dir = {d[3 * i], d[3 * i + 1], d[3 * i + 2]};
  r.tmin = tmin;
  r.tmax = tmax;
  return r;
}

}  // namespace BT_BACKEND
}  // namespace boundtree
