// Builder input: non-degenerate triangle ids, sorted by the 63-bit Morton code of their
// centroids (stable: equal codes keep triangle order), and their AABBs in that order.
#pragma once

#include "bvh/bvh_common.h"
#include "core/triangle.h"
#include "exec/exec.h"

namespace boundtree {
namespace BT_BACKEND {

struct BvhSorted {
  Buffer<uint32_t> ids;
  Buffer<Aabb> aabb;
  Buffer<uint64_t> morton;
  uint64_t n = 0;
};

// Ids first_id + i of the non-degenerate triangles i of `tris`, in order, into `out` (room
// for tris.count); returns how many.
inline uint64_t bvh_kept_ids(Context& c, const TriangleArrays& tris, uint64_t first_id, uint32_t* out) {
  const uint64_t nt = tris.count;
  Buffer<uint32_t> all(c, nt ? nt : 1, "bvh: triangle ids");
  Buffer<uint8_t> keep(c, nt ? nt : 1, "bvh: non-degenerate flags");
  uint32_t* a = all.data();
  uint8_t* k = keep.data();
  parallel_for(c, "bvh/degenerate", nt, [=] BT_HD(uint64_t i) {
    Vec3 v0, v1, v2;
    tris.get(i, v0, v1, v2);
    a[i] = uint32_t(first_id + i);
    k[i] = triangle_is_degenerate(v0, v1, v2) ? 0 : 1;
  });
  return compact(c, "bvh/compact", a, k, nt, out);
}

inline void bvh_prepare(Context& c, const TriangleArrays& tris, BvhSorted& out) {
  const uint64_t nt = tris.count;
  out.ids = Buffer<uint32_t>(c, nt ? nt : 1, "bvh: primitive ids");
  out.n = bvh_kept_ids(c, tris, 0, out.ids.data());
  const uint64_t n = out.n;
  if (n == 0) return;
  out.aabb = Buffer<Aabb>(c, n, "bvh: primitive AABBs");
  out.morton = Buffer<uint64_t>(c, n, "bvh: Morton codes");
  Aabb* box = out.aabb.data();
  uint32_t* ids = out.ids.data();
  uint64_t* code = out.morton.data();
  parallel_for(c, "bvh/centroids", n, [=] BT_HD(uint64_t i) {
    Vec3 p = bvh_centroid(tris.bounds(ids[i]));
    box[i] = Aabb{p, p};
  });
  Aabb cb = reduce(c, "bvh/centroid_bounds", box, n, Aabb::empty(), AabbMerge());
  MortonFrame frame = MortonFrame::make(cb);
  parallel_for(c, "bvh/morton", n, [=] BT_HD(uint64_t i) { code[i] = frame.code(box[i].lo); });
  sort_pairs(c, "bvh/morton_sort", code, ids, n);
  parallel_for(c, "bvh/aabbs", n, [=] BT_HD(uint64_t i) { box[i] = tris.bounds(ids[i]); });
}

// Upper bound of the pool bytes bvh_prepare needs (sort scratch included with a margin).
inline uint64_t bvh_align256(uint64_t b) { return (b + 255) / 256 * 256; }
inline uint64_t bvh_prepare_bytes(uint64_t nt) {
  uint64_t ids = bvh_align256(4 * nt + 4);
  uint64_t flagging = bvh_align256(4 * nt + 4) + bvh_align256(nt + 1);
  uint64_t sorting = bvh_align256(24 * nt) + bvh_align256(8 * nt) + bvh_align256(12 * nt) + (1ull << 20);
  return ids + (flagging > sorting ? flagging : sorting);
}

}  // namespace BT_BACKEND
}  // namespace boundtree
