// A C++ program against an installed boundtree (find_package(boundtree)): builds a kd-tree
// under a memory bound and a BVH on a procedural scene or a mesh file, then traces rays
// through both and checks them against the brute-force oracle.
//
//   build_and_trace [MESH_FILE | NAME:TRIANGLES] [--memory BYTES] [--device auto|cpu|cuda] [--rays N]
//
// Exit status: 0 when both trees' hits equal brute force's, 2 when they do not, 1 on an error.
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <random>
#include <string>
#include <vector>

#include "boundtree/bvh.h"
#include "boundtree/errors.h"
#include "boundtree/kdtree.h"
#include "boundtree/scene.h"
#include "boundtree/trace.h"

namespace bt = boundtree;

static bt::Mesh load(const std::string& spec) {
  const size_t colon = spec.rfind(':');
  if (colon != std::string::npos && colon > 0 && spec.find('/') == std::string::npos)
    return bt::make_scene(spec.substr(0, colon), std::strtoull(spec.c_str() + colon + 1, nullptr, 10), 1);
  return bt::load_mesh(spec);
}

// Rays from points around the scene's box towards points inside it.
static void make_rays(const bt::Mesh& m, uint64_t n, std::vector<float>& org, std::vector<float>& dir) {
  float lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
  for (size_t i = 0; i < m.vertices.size(); ++i) {
    lo[i % 3] = std::fmin(lo[i % 3], m.vertices[i]);
    hi[i % 3] = std::fmax(hi[i % 3], m.vertices[i]);
  }
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> u(0.f, 1.f);
  org.resize(3 * n);
  dir.resize(3 * n);
  for (uint64_t r = 0; r < n; ++r)
    for (int a = 0; a < 3; ++a) {
      const float ext = hi[a] - lo[a];
      const float from = lo[a] - ext + 3.f * ext * u(rng), to = lo[a] + ext * u(rng);
      org[3 * r + a] = from;
      dir[3 * r + a] = to - from;
    }
}

static uint64_t same_hits(const bt::Hits& a, const bt::Hits& b) {
  uint64_t same = 0;
  for (size_t i = 0; i < a.prim.size(); ++i)
    same += a.prim[i] == b.prim[i] || std::fabs(a.t[i] - b.t[i]) <= 1e-5f * std::fabs(b.t[i]);
  return same;
}

int main(int argc, char** argv) {
  std::string spec = "terrain:200000", device = "auto";
  uint64_t memory = 32ull << 20, n = 10000;
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--memory") && i + 1 < argc) memory = std::strtoull(argv[++i], nullptr, 10);
    else if (!std::strcmp(argv[i], "--device") && i + 1 < argc) device = argv[++i];
    else if (!std::strcmp(argv[i], "--rays") && i + 1 < argc) n = std::strtoull(argv[++i], nullptr, 10);
    else spec = argv[i];
  }
  try {
    const bt::Mesh mesh = load(spec);
    const bt::Device dev = bt::resolve_device(bt::parse_device(device));
    std::printf("%s: %llu triangles on the %s backend\n", spec.c_str(), (unsigned long long)mesh.num_triangles(),
                bt::device_name(dev));

    bt::KdTreeOptions ko;
    ko.device = dev;
    ko.memory_limit = memory;
    bt::KdTree kd = bt::build_kdtree(mesh.view(), ko);
    std::printf("kd-tree: %.0f nodes, SAH %.3f, peak %.1f MB under a %.1f MB bound, %.0f small node stages, %.1f ms\n",
                kd.stats.get("nodes"), kd.sah_cost(), kd.stats.get("peak_bytes") / 1e6, memory / 1e6,
                kd.stats.get("small_node_stages"), kd.stats.get("build_ms"));

    bt::BvhOptions bo;
    bo.device = dev;
    bt::Bvh bvh = bt::build_bvh(mesh.view(), bo);
    std::printf("BVH: %.0f nodes, SAH %.3f, %.1f ms\n", bvh.stats.get("nodes"), bvh.sah_cost(), bvh.stats.get("build_ms"));

    std::vector<float> org, dir;
    make_rays(mesh, n, org, dir);
    bt::RayBatch rays;
    rays.origins = org.data();
    rays.directions = dir.data();
    rays.count = n;
    const bt::Hits oracle = bt::trace_bruteforce(mesh.view(), rays, dev);
    const bt::Hits kd_hits = bt::trace_kdtree(kd, mesh.view(), rays, dev);
    const bt::Hits bvh_hits = bt::trace_bvh(bvh, mesh.view(), rays, dev);
    uint64_t hits = 0;
    for (int32_t p : oracle.prim) hits += p >= 0;
    const uint64_t kd_same = same_hits(kd_hits, oracle), bvh_same = same_hits(bvh_hits, oracle);
    std::printf("%llu rays, %llu hits: kd-tree agrees with brute force on %llu, BVH on %llu\n", (unsigned long long)n,
                (unsigned long long)hits, (unsigned long long)kd_same, (unsigned long long)bvh_same);
    return kd_same == n && bvh_same == n ? 0 : 2;
  } catch (const bt::MemoryLimitError& e) {
    std::fprintf(stderr, "error: %s\n(a bound of %llu bytes is expected to work)\n", e.what(),
                 (unsigned long long)e.required_bytes);
  } catch (const bt::Error& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
  }
  return 1;
}
