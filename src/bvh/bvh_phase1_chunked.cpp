// Out-of-core BVH phase 1 for scenes whose primitives do not fit the bound at once: the work
// of bvh_prepare, a chunk of triangles at a time on the backend, with sorted runs merged on
// the host.
//
//   pass 1, per chunk: degenerate test and AABB of every triangle; the AABBs go to the host
//           (in triangle order, empty for a degenerate one), the centroid bounds are reduced.
//   pass 2, per chunk: ids of the kept triangles, their Morton codes in the frame of the whole
//           scene's centroid bounds, a stable sort by code; the sorted run goes to the host.
//   host:   the runs are merged by (code, id), the AABBs gathered in that order.
//
// Ids grow with the chunk, so the merged order is the in-core sort's (stable by code, ids
// ascending on ties), and the phase 1 that follows (bvh_phase1_top) is the same. The scene's
// vertices are read in place where the backend can, else copied once outside the pool, as a
// mesh always is (SceneArrays); indices travel a chunk at a time through the pool.
#include <algorithm>
#include <vector>

#include "bvh/bvh_budget.h"
#include "bvh/bvh_out_of_core.h"
#include "bvh/bvh_prepare.h"
#include "core/morton.h"
#include "core/triangle.h"
#include "exec/exec.h"

namespace boundtree {
namespace BT_BACKEND {

namespace {

constexpr uint64_t kBvhChunkedSlack = 2ull << 20;

// Pool bytes per triangle of a chunk, the larger of the two passes: pass 1 holds AABBs, pass 2
// ids, codes and the larger of the degenerate flags and the sort's scratch; both hold the
// chunk's indices unless they are read in place. The CUDA radix sort's scratch (its second
// keys and values, 12 B, and its temporary storage) is planned at 24 B; the CPU merge sort
// needs one copy of keys and values.
uint64_t bvh_chunk_bytes_per_tri(bool indices_in_place) {
#if defined(BOUNDTREE_CUDA_BACKEND)
  const uint64_t sort_scratch = 24;
#else
  const uint64_t sort_scratch = 12;
#endif
  const uint64_t staging = indices_in_place ? 0 : 12;
  const uint64_t pass1 = staging + sizeof(Aabb);
  const uint64_t pass2 = staging + 4 + 8 + std::max<uint64_t>(4 + 1, sort_scratch);
  return std::max(pass1, pass2);
}

// The indices of triangles [t0, t0 + m): in place, or copied into `staging`.
const uint32_t* chunk_indices(Context& c, const MeshView& mesh, Buffer<uint32_t>& staging, uint64_t t0, uint64_t m,
                              double& uploaded) {
  if (scene_read_in_place(mesh)) return mesh.indices + 3 * t0;
  copy_to_device(c, staging.data(), mesh.indices + 3 * t0, m * 12);
  uploaded += double(m * 12);
  return staging.data();
}

}  // namespace

uint64_t bvh_phase1_chunk_tris(uint64_t bound, const MeshView& mesh) {
  return bound > kBvhChunkedSlack + kBvhSlack
             ? (bound - kBvhChunkedSlack - kBvhSlack) / bvh_chunk_bytes_per_tri(scene_read_in_place(mesh))
             : 0;
}

BvhPhase1 bvh_phase1_chunked(const MeshView& mesh, const BvhParams& p, MemoryPool& pool, uint64_t chunk,
                             uint64_t splitting_nodes, uint64_t max_node_prims, Timings* timings,
                             const ProgressFn& progress) {
  Context c;
  c.pool = &pool;
  c.timings = timings;
  c.profile = timings != nullptr;
  BvhPhase1 r;
  const uint64_t nt = mesh.num_triangles;
  MeshView vertices_only = mesh;
  vertices_only.indices = nullptr;
  vertices_only.num_triangles = 0;
  SceneArrays vertices(c, vertices_only);
  r.scene_upload_bytes = double(vertices.uploaded_bytes());
  const float* verts = vertices.vertices();
  chunk = std::max<uint64_t>(1, std::min(chunk, nt));
  // Progress over both passes' triangles (phase 2 reports its own, as "bvh").
  auto tick = [&](uint64_t done) {
    if (progress) progress("bvh phase 1", double(done) / double(2 * std::max<uint64_t>(nt, 1)));
  };

  // Pass 1: AABBs (empty: degenerate) and the centroid bounds.
  HostVector<Aabb> tri_box;
  resize_for_copy(tri_box, nt);  // filled chunk by chunk
  Aabb cbounds = Aabb::empty();
  {
    Buffer<uint32_t> staging(c, scene_read_in_place(mesh) ? 1 : 3 * chunk, "bvh phase 1: index chunk");
    Buffer<Aabb> box(c, chunk, "bvh phase 1: chunk AABBs");
    for (uint64_t t0 = 0; t0 < nt; t0 += chunk) {
      const uint64_t m = std::min(chunk, nt - t0);
      TriangleArrays tris{verts, chunk_indices(c, mesh, staging, t0, m, r.scene_upload_bytes), m};
      Aabb* b = box.data();
      parallel_for(c, "bvh/chunk_aabbs", m, [=] BT_HD(uint64_t i) {
        Vec3 v0, v1, v2;
        tris.get(i, v0, v1, v2);
        b[i] = triangle_is_degenerate(v0, v1, v2) ? Aabb::empty() : tris.bounds(i);
      });
      Aabb cb = transform_reduce(
          c, "bvh/chunk_centroid_bounds", m,
          [=] BT_HD(uint64_t i) {
            if (b[i].lo.x > b[i].hi.x) return Aabb::empty();
            Vec3 q = bvh_centroid(b[i]);
            return Aabb{q, q};
          },
          Aabb::empty(), AabbMerge());
      cbounds.grow(cb);
      r.root_box.grow(reduce(c, "bvh/chunk_bounds", b, m, Aabb::empty(), AabbMerge()));  // degenerate: empty
      copy_to_host(c, tri_box.data() + t0, b, m * sizeof(Aabb));
      r.bytes_to_host += double(m * sizeof(Aabb));
      ++r.phase1_chunks;
      tick(t0 + m);
    }
  }
  const MortonFrame frame = MortonFrame::make(cbounds);

  // Pass 2: per chunk, the kept ids sorted by Morton code, appended as one run.
  HostVector<uint64_t> codes;
  resize_for_copy(codes, nt);
  resize_for_copy(r.ids, nt);
  std::vector<uint64_t> run_begin;
  uint64_t n = 0;
  {
    Buffer<uint32_t> staging(c, scene_read_in_place(mesh) ? 1 : 3 * chunk, "bvh phase 1: index chunk");
    for (uint64_t t0 = 0; t0 < nt; t0 += chunk) {
      const uint64_t m = std::min(chunk, nt - t0);
      TriangleArrays tris{verts, chunk_indices(c, mesh, staging, t0, m, r.scene_upload_bytes), m};
      Buffer<uint32_t> ids(c, m, "bvh phase 1: chunk ids");
      Buffer<uint64_t> code(c, m, "bvh phase 1: chunk Morton codes");
      const uint64_t k = bvh_kept_ids(c, tris, t0, ids.data());
      uint32_t* id = ids.data();
      uint64_t* cd = code.data();
      parallel_for(c, "bvh/chunk_morton", k, [=] BT_HD(uint64_t i) {
        cd[i] = frame.code(bvh_centroid(tris.bounds(id[i] - t0)));
      });
      sort_pairs(c, "bvh/chunk_morton_sort", cd, id, k);
      run_begin.push_back(n);
      copy_to_host(c, codes.data() + n, cd, k * 8);
      copy_to_host(c, r.ids.data() + n, id, k * 4);
      r.bytes_to_host += double(k * 12);
      n += k;
      tick(nt + t0 + m);
    }
  }
  run_begin.push_back(n);
  codes.resize(n);
  r.ids.resize(n);
  r.n = n;
  if (n == 0) return r;
  bvh_merge_sorted_runs(codes, r.ids, run_begin);
  r.aabb.resize(n);
  bvh_gather_boxes(tri_box, r.ids, r.aabb);
  tri_box = HostVector<Aabb>();
  cpu::bvh_phase1_top(r, p.morton_levels ? cpu::bvh_host_morton_splitter(codes.data()) : BvhMortonSplitter(), p,
                      splitting_nodes, max_node_prims, timings);
  return r;
}

}  // namespace BT_BACKEND
}  // namespace boundtree
