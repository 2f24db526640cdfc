// Out-of-core BVH phase 1 (paper Sec. 4): every primitive's AABB and Morton code, sorted, on
// the backend; then the top of the tree on the host, where it costs next to nothing:
//
// - The LBVH levels split a node at a Morton prefix, which needs only the sorted codes: a
//   binary search per node, no pass over the primitives, run where the codes are (on the
//   backend, a level's nodes at once; on the host after the chunked phase 1, which merges the
//   codes there). Their boxes are the unions of their
//   children's, filled in once phase 2 has built the children (bvh_fill_lbvh_boxes): the
//   same bits as a min/max over the primitives, as vertices carry no -0 (TriangleArrays).
// - Nodes the LBVH levels leave whole become splitting nodes for phase 2, which builds their
//   subtrees on the backend. Only a node too large for one phase 2 batch (or more splitting
//   nodes than the LBVH gives, when `splitting_nodes` asks for them) is split here, by the
//   CPU backend's SAH level pass.
//
// The paper makes a few thousand splitting nodes, for the parallelism of its phase 2; ours
// spreads a batch's large nodes over chunks, so the extra SAH levels over all primitives were
// only cost (most of an out-of-core build whose phase 1 ran on the host). Each node's split is
// still decided by the same rules from its own primitives, so the tree is the in-core tree.
#include <algorithm>
#include <iterator>
#include <vector>

#include "bvh/bvh_budget.h"
#include "bvh/bvh_levels.h"
#include "bvh/bvh_out_of_core.h"
#include "bvh/bvh_prepare.h"
#include "core/host_pages.h"
#include "core/triangle.h"
#include "exec/exec.h"

namespace boundtree {
namespace BT_BACKEND {

namespace {

// BvhMortonSplitter's work over codes in the backend's memory: the ranges go there in one
// copy, the splits come back in another (a level's LBVH nodes: 2^level of them at most).
// Adds what comes back to *bytes_to_host.
std::vector<uint32_t> bvh_backend_morton_splits(Context& c, const uint64_t* codes, const std::vector<uint32_t>& begin,
                                                const std::vector<uint32_t>& end, double* bytes_to_host) {
  const uint64_t m = begin.size();
  std::vector<uint32_t> ranges(begin);
  ranges.insert(ranges.end(), end.begin(), end.end());
  Buffer<uint32_t> range(c, 2 * m, "bvh phase 1: LBVH node ranges");
  uint32_t* rg = range.data();
  copy_to_device(c, rg, ranges.data(), 2 * m * 4);
  parallel_for(c, "bvh/phase1_morton_splits", m, [=] BT_HD(uint64_t i) { rg[i] = bvh_morton_split(codes, rg[i], rg[m + i]); });
  std::vector<uint32_t> out(m);
  copy_to_host(c, out.data(), rg, m * 4);
  *bytes_to_host += double(m * 4);
  return out;
}

}  // namespace

BvhPhase1 bvh_phase1(const MeshView& mesh, const BvhParams& p, MemoryPool& pool, uint64_t splitting_nodes,
                     uint64_t max_node_prims, Timings* timings) {
  BvhPhase1 r;
  // The host arrays the sorted boxes and ids come back to, faulted in on half the host cores
  // while the mesh goes up and the GPU sorts it (sized for every triangle: degenerate ones are
  // dropped later).
  const uint64_t nt = mesh.num_triangles;
  r.aabb.resize(nt);
  r.ids.resize(nt);
  HostPopulateAhead ahead(host_helper_threads(2));
  ahead.add(r.aabb.data(), nt * sizeof(Aabb));
  ahead.add(r.ids.data(), nt * 4);
  Context c;
  c.pool = &pool;
  c.timings = timings;
  c.profile = timings != nullptr;
  BvhSorted s;
  {
    SceneArrays scene(c, mesh);  // the mesh's upload, freed once its primitives are sorted
    TriangleArrays tris{scene.vertices(), scene.indices(), mesh.num_triangles};
    r.scene_upload_bytes = double(scene.uploaded_bytes());
    bvh_prepare(c, tris, s);
  }
  r.n = s.n;
  r.aabb.resize(r.n);  // before any return: an all-degenerate mesh has no primitives at all
  r.ids.resize(r.n);
  if (r.n == 0) return r;
  r.root_box = reduce(c, "bvh/bounds", s.aabb.data(), r.n, Aabb::empty(), AabbMerge());
  if (!ahead.finish()) {  // the kernel cannot populate: fault them in here
    host_prefault(r.aabb.data(), r.n * sizeof(Aabb));
    host_prefault(r.ids.data(), r.n * 4);
  }
  copy_to_host(c, r.aabb.data(), s.aabb.data(), r.n * sizeof(Aabb));
  copy_to_host(c, r.ids.data(), s.ids.data(), r.n * 4);
  r.bytes_to_host += double(r.n * (sizeof(Aabb) + 4));
  s.aabb.reset();
  s.ids.reset();
  if (!p.morton_levels) {
    s.morton.reset();
    cpu::bvh_phase1_top(r, BvhMortonSplitter(), p, splitting_nodes, max_node_prims, timings);
    return r;
  }
  // The Morton codes stay on the backend: the LBVH levels' binary searches run there, a level
  // at a time, instead of the codes (8 bytes a primitive) going to the host for them.
  const uint64_t* codes = s.morton.data();
  const BvhMortonSplitter splits = [&c, &r, codes](const std::vector<uint32_t>& begin, const std::vector<uint32_t>& end) {
    return bvh_backend_morton_splits(c, codes, begin, end, &r.bytes_to_host);
  };
  cpu::bvh_phase1_top(r, splits, p, splitting_nodes, max_node_prims, timings);
  return r;
}

#if !defined(BOUNDTREE_CUDA_BACKEND) && !defined(BOUNDTREE_WARP_EMULATION)

namespace {

struct BvhOpenNode {
  uint32_t id, begin, count;
};
bool bvh_before(const BvhOpenNode& a, const BvhOpenNode& b) { return a.begin < b.begin; }  // primitive order

// One SAH level over `level` (in primitive order) with the CPU backend's pass, written into
// r.nodes; returns the children that are not leaves, in primitive order. The pass sees only
// the primitives the level spans, so its scratch (grown as needed) holds just those: one
// oversized node costs scratch for its own primitives, not for the scene's.
std::vector<BvhOpenNode> bvh_host_sah_level(Context& c, const BvhParams& p, BvhPhase1& r,
                                            std::vector<Aabb>& tmp_aabb, std::vector<uint32_t>& tmp_ids,
                                            const std::vector<BvhOpenNode>& level) {
  const uint64_t S = level.size();
  const uint32_t lo = level.front().begin;
  const uint64_t span = uint64_t(level.back().begin) + level.back().count - lo;
  if (tmp_aabb.size() < span) {
    tmp_aabb.resize(span);
    tmp_ids.resize(span);
  }
  BvhPrims P{r.aabb.data() + lo, r.ids.data() + lo, nullptr, tmp_aabb.data(), tmp_ids.data()};
  BvhLevel lv;
  lv.begin = Buffer<uint32_t>(c, S, "bvh phase 1: node begins");
  lv.count = Buffer<uint32_t>(c, S, "bvh phase 1: node counts");
  for (uint64_t s = 0; s < S; ++s) {
    lv.begin.data()[s] = level[s].begin - lo;
    lv.count.data()[s] = level[s].count;
  }
  lv.size = S;
  lv.depth = p.morton_levels;  // below the LBVH: the depth decides nothing else
  lv.first_id = 0;
  std::vector<BvhNode> out(S);
  BvhLevel next;
  bvh_process_level(c, p, P, lv, out.data(), next);
  // Children come back with ids S + 2 * (rank among the split nodes); they are appended.
  const uint64_t base = r.nodes.size();
  r.nodes.resize(base + next.size, BvhNode{});  // children are written as their level runs
  for (uint64_t s = 0; s < S; ++s) {
    BvhNode nd = out[s];
    nd.first = nd.is_leaf() ? nd.first + lo : uint32_t(base + (nd.first - S));
    r.nodes[level[s].id] = nd;
  }
  std::vector<BvhOpenNode> children(next.size);
  for (uint64_t j = 0; j < next.size; ++j)
    children[j] = {uint32_t(base + j), next.begin.data()[j] + lo, next.count.data()[j]};
  return children;
}

}  // namespace

BvhMortonSplitter bvh_host_morton_splitter(const uint64_t* codes) {
  return [codes](const std::vector<uint32_t>& begin, const std::vector<uint32_t>& end) {
    std::vector<uint32_t> out(begin.size());
    for (size_t i = 0; i < begin.size(); ++i) out[i] = bvh_morton_split(codes, begin[i], end[i]);
    return out;
  };
}

void bvh_phase1_top(BvhPhase1& r, const BvhMortonSplitter& morton_splits, const BvhParams& p,
                    uint64_t splitting_nodes, uint64_t max_node_prims, Timings* timings) {
  const uint64_t n = r.n;
  // LBVH levels, top down, from the codes alone, a level's splits at once. Children are
  // allocated in pairs (a node's right child is first + 1); boxes come later.
  struct Pending { BvhOpenNode node; uint32_t depth; };
  std::vector<Pending> frontier{{{0u, 0u, uint32_t(n)}, 0u}};
  std::vector<BvhOpenNode> open;
  r.nodes.assign(1, BvhNode{Aabb::empty(), 0u, 0u});
  while (!frontier.empty()) {
    std::vector<uint32_t> begin, end;  // of the level's nodes that take an LBVH split
    for (const Pending& f : frontier)
      if (morton_splits && bvh_use_morton(p, f.depth, f.node.count)) {
        begin.push_back(f.node.begin);
        end.push_back(f.node.begin + f.node.count);
      }
    const std::vector<uint32_t> split = begin.empty() ? std::vector<uint32_t>() : morton_splits(begin, end);
    std::vector<Pending> deeper;
    size_t asked = 0;
    for (const Pending& f : frontier) {
      const BvhOpenNode& o = f.node;
      const uint32_t m = morton_splits && bvh_use_morton(p, f.depth, o.count) ? split[asked++] : 0u;
      if (!m) { open.push_back(o); continue; }
      const uint32_t child = uint32_t(r.nodes.size());
      r.nodes.resize(child + 2, BvhNode{Aabb::empty(), 0u, 0u});
      r.nodes[o.id] = BvhNode{Aabb::empty(), child, 0u};
      r.lbvh_inner.push_back(o.id);
      deeper.push_back({{child, o.begin, m - o.begin}, f.depth + 1});
      deeper.push_back({{child + 1, m, o.begin + o.count - m}, f.depth + 1});
    }
    frontier.swap(deeper);
  }
  std::sort(open.begin(), open.end(), bvh_before);

  // SAH levels where a node does not fit a batch, or where more splitting nodes were asked
  // for than the LBVH gives (then every open node, as a BFS level; stopping once nodes
  // average under two primitives).
  auto too_big = [&](const BvhOpenNode& o) { return o.count > max_node_prims; };
  std::vector<Aabb> tmp_aabb;
  std::vector<uint32_t> tmp_ids;
  MemoryPool pool(reserve_host_memory(unbounded_bytes()));
  Timings host_timings;  // kept apart: phase 2 on the CUDA backend uses the same labels
  Context c;
  c.pool = &pool;
  c.timings = timings ? &host_timings : nullptr;
  c.profile = timings != nullptr;
  while (!open.empty()) {
    const bool more = open.size() < splitting_nodes && open.size() * 2 <= n;
    if (!more && std::none_of(open.begin(), open.end(), too_big)) break;
    std::vector<BvhOpenNode> level, rest;
    for (const BvhOpenNode& o : open) (more || too_big(o) ? level : rest).push_back(o);
    std::vector<BvhOpenNode> children = bvh_host_sah_level(c, p, r, tmp_aabb, tmp_ids, level);
    open.clear();
    std::merge(rest.begin(), rest.end(), children.begin(), children.end(), std::back_inserter(open), bvh_before);
  }
  if (timings) {
    for (const auto& [label, ms] : host_timings.ms) timings->ms["phase1_host/" + label] += ms;
    for (const auto& [label, calls] : host_timings.calls) timings->calls["phase1_host/" + label] += calls;
  }
  r.host_scratch_bytes = pool.high_water() + (tmp_aabb.size() * sizeof(Aabb) + tmp_ids.size() * 4);
  for (const BvhOpenNode& o : open) {
    r.split_ids.push_back(o.id);
    r.split_begin.push_back(o.begin);
    r.split_count.push_back(o.count);
  }
}

#endif

}  // namespace BT_BACKEND
}  // namespace boundtree
