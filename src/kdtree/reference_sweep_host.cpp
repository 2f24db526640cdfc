// Reference SAH kd-tree (method="reference"): the sequential O(n log n) sweep builder of
// Wald & Havran 2006 with perfect splits, on one CPU core. It is the quality yardstick for
// the GPU builder and an independent tree for the traversal tests.
//
// Per node, per axis, a list of events sorted by (position, type, triangle) with the order
// end < planar < start, made from the triangles' boxes *clipped to the node's cell*. The
// sweep gives, at each candidate plane p strictly inside the cell, with P = #{planar at p},
//   N_L(p) = #{lo < p} (+ P),   N_R(p) = #{hi > p} (+ P),
// the planar triangles going to whichever side is cheaper (Wald & Havran; the GPU builder
// always puts them left), and a triangle touching the plane from one side only going to that
// side. SAH(p) = C_t + C_i (N_L A_L + N_R A_R) / A. A plane on a face of the cell is a
// candidate too when triangles lie in it: it cuts them off into a flat child (A_L or A_R =
// the face's area), the only way to separate e.g. a floor and a roof bounding a tall cell.
// The node becomes a leaf when no plane beats C_i N or at the depth limit. Events of
// one-sided triangles keep their order; only the triangles straddling the plane are clipped
// against each child cell ("perfect splits"), their new events sorted and merged in: one sort
// at the root, linear work per node after.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <vector>

#include "api/backend_api.h"
#include "boundtree/errors.h"
#include "core/clip.h"
#include "core/triangle.h"
#include "kdtree/kd_depth_limit.h"

namespace boundtree {
namespace {

enum : uint32_t { kEvEnd = 0, kEvPlanar = 1, kEvStart = 2 };

struct SweepEvent {
  float pos;
  uint32_t key;  // triangle << 2 | type
  uint32_t tri() const { return key >> 2; }
  uint32_t type() const { return key & 3u; }
};

struct EventLess {
  bool operator()(const SweepEvent& a, const SweepEvent& b) const {
    if (a.pos != b.pos) return a.pos < b.pos;
    if (a.type() != b.type()) return a.type() < b.type();
    return a.tri() < b.tri();
  }
};

using EventList = std::vector<SweepEvent>;

void add_events(EventList& out, uint32_t tri, float lo, float hi) {
  if (lo == hi) {
    out.push_back({lo, (tri << 2) | kEvPlanar});
  } else {
    out.push_back({lo, (tri << 2) | kEvStart});
    out.push_back({hi, (tri << 2) | kEvEnd});
  }
}

struct Work {
  uint32_t node;
  uint32_t depth;
  uint32_t count;  // triangles in the node
  Aabb cell;
  EventList ev[3];
};

}  // namespace

KdTree build_kdtree_reference(const MeshView& mesh, const KdTreeOptions& options) {
  auto t_start = std::chrono::steady_clock::now();
  require_host_mesh(mesh, "method='reference'");
  if (!(options.traversal_cost >= 0) || !(options.intersection_cost > 0))
    throw Error("traversal_cost must be >= 0 and intersection_cost > 0");
  if (mesh.num_triangles >= (1ull << 30))
    throw Error("the reference kd-tree builder takes at most 2^30 triangles, got " + std::to_string(mesh.num_triangles));
  if (options.progress) options.progress("reference sweep", 0.0);
  TriangleArrays tris{mesh.vertices, mesh.indices, mesh.num_triangles};
  const double Ct = options.traversal_cost, Ci = options.intersection_cost;

  KdTree tree;
  tree.num_triangles = mesh.num_triangles;
  tree.options = options;
  tree.options.method = "reference";
  tree.options.progress = nullptr;

  // Root: every non-degenerate triangle with its full box.
  Work root;
  root.node = 0;
  root.depth = 0;
  root.count = 0;
  root.cell = Aabb::empty();
  std::vector<Aabb> boxes;
  std::vector<uint32_t> kept;
  for (uint64_t i = 0; i < mesh.num_triangles; ++i) {
    Vec3 a, b, c;
    tris.get(i, a, b, c);
    if (triangle_is_degenerate(a, b, c)) continue;
    Aabb box = tris.bounds(i);
    kept.push_back(uint32_t(i));
    boxes.push_back(box);
    root.cell.grow(box);
  }
  root.count = uint32_t(kept.size());
  for (int a = 0; a < 3; ++a) {
    root.ev[a].reserve(2 * kept.size());
    for (size_t k = 0; k < kept.size(); ++k) add_events(root.ev[a], kept[k], boxes[k].lo[a], boxes[k].hi[a]);
    std::sort(root.ev[a].begin(), root.ev[a].end(), EventLess());
  }
  boxes.clear();
  boxes.shrink_to_fit();
  tree.bounds = root.cell;

  const uint32_t max_depth = kd_depth_limit(options.max_depth, kept.size());

  tree.nodes.push_back(KdNode::leaf(0, 0));
  std::vector<uint8_t> side(mesh.num_triangles, 0);  // 0 both, 1 left only, 2 right only
  std::vector<Work> stack;
  stack.push_back(std::move(root));
  uint64_t leaves = 0, inner = 0, empty_leaves = 0;
  uint32_t depth_reached = 0;
  std::vector<uint32_t> straddlers;
  EventList new_l[3], new_r[3];

  while (!stack.empty()) {
    Work w = std::move(stack.back());
    stack.pop_back();
    const Aabb& cell = w.cell;
    const double leaf_cost = Ci * double(w.count);

    // ---- sweep: best plane over the three axes --------------------------------------------
    double best_cost = INFINITY;
    int best_axis = -1;
    float best_pos = 0.f;
    bool best_planar_left = true;
    if (w.count > 0 && w.depth < max_depth) {
      double area = half_area_double(cell);
      for (int k = 0; k < 3; ++k) {
        float lo = cell.lo[k], hi = cell.hi[k];
        if (!(lo < hi)) continue;
        int k1 = (k + 1) % 3, k2 = (k + 2) % 3;
        double e1 = double(cell.hi[k1]) - double(cell.lo[k1]);
        double e2 = double(cell.hi[k2]) - double(cell.lo[k2]);
        double cap = e1 * e2, ring = e1 + e2;
        const EventList& E = w.ev[k];
        uint64_t nl = 0, nr = w.count;
        size_t i = 0, m = E.size();
        while (i < m) {
          float p = E[i].pos;
          uint64_t pe = 0, pp = 0, ps = 0;
          while (i < m && E[i].pos == p && E[i].type() == kEvEnd) { ++pe; ++i; }
          while (i < m && E[i].pos == p && E[i].type() == kEvPlanar) { ++pp; ++i; }
          while (i < m && E[i].pos == p && E[i].type() == kEvStart) { ++ps; ++i; }
          nr -= pe + pp;  // now nl = #{lo < p}, nr = #{hi > p}, pp lie in the plane
          double al = cap + ring * (double(p) - double(lo));
          double ar = cap + ring * (double(hi) - double(p));
          if (p > lo && p < hi) {
            // Both placements of the planar triangles (Wald & Havran), the cheaper wins.
            double cl = Ct + Ci * (double(nl + pp) * al + double(nr) * ar) / area;
            double cr = Ct + Ci * (double(nl) * al + double(nr + pp) * ar) / area;
            if (cl < best_cost) { best_cost = cl; best_axis = k; best_pos = p; best_planar_left = true; }
            if (cr < best_cost) { best_cost = cr; best_axis = k; best_pos = p; best_planar_left = false; }
          } else if (pp > 0) {
            // Planar triangles on a face of the cell: cut them off into a flat cell (area cap).
            // Without this they are never separated from the rest (no candidate lies strictly
            // inside the cell between them), e.g. roofs and floors of a city block filling a
            // tall cell. Only the placement into the flat cell makes progress.
            bool at_lo = p == lo;
            double c = at_lo ? Ct + Ci * (double(pp) * cap + double(nr) * ar) / area
                             : Ct + Ci * (double(nl) * al + double(pp) * cap) / area;
            if (c < best_cost) { best_cost = c; best_axis = k; best_pos = p; best_planar_left = at_lo; }
          }
          nl += pp + ps;
        }
      }
    }

    if (best_axis < 0 || !(best_cost < leaf_cost)) {
      // ---- leaf ---------------------------------------------------------------------------
      uint32_t first = uint32_t(tree.leaf_indices.size());
      for (const SweepEvent& e : w.ev[0])
        if (e.type() != kEvEnd) tree.leaf_indices.push_back(e.tri());
      std::sort(tree.leaf_indices.begin() + first, tree.leaf_indices.end());
      uint32_t n = uint32_t(tree.leaf_indices.size() - first);
      tree.nodes[w.node] = KdNode::leaf(first, n);
      ++leaves;
      if (n == 0) ++empty_leaves;
      depth_reached = std::max(depth_reached, w.depth);
      continue;
    }

    // ---- classify -------------------------------------------------------------------------
    const int k = best_axis;
    const float p = best_pos;
    for (const SweepEvent& e : w.ev[k])
      if (e.type() != kEvEnd) side[e.tri()] = 0;
    for (const SweepEvent& e : w.ev[k]) {
      uint32_t t = e.tri(), ty = e.type();
      if (ty == kEvEnd && e.pos <= p) side[t] = 1;
      else if (ty == kEvStart && e.pos >= p) side[t] = 2;
      else if (ty == kEvPlanar) side[t] = e.pos > p ? 2 : e.pos < p ? 1 : best_planar_left ? 1 : 2;
    }
    straddlers.clear();
    uint32_t n_left = 0, n_right = 0;
    for (const SweepEvent& e : w.ev[k]) {
      if (e.type() == kEvEnd) continue;
      uint8_t s = side[e.tri()];
      if (s == 0) { straddlers.push_back(e.tri()); ++n_left; ++n_right; }
      else if (s == 1) ++n_left;
      else ++n_right;
    }

    Work L, R;
    L.cell = cell; L.cell.hi[k] = p;
    R.cell = cell; R.cell.lo[k] = p;
    L.depth = R.depth = w.depth + 1;
    L.count = n_left;
    R.count = n_right;

    // Perfect splits: clip each straddling triangle to both child cells.
    for (int a = 0; a < 3; ++a) { new_l[a].clear(); new_r[a].clear(); }
    for (uint32_t t : straddlers) {
      Vec3 v[3];
      tris.get(t, v[0], v[1], v[2]);
      Aabb bl = clipped_box_outward(v, L.cell), br = clipped_box_outward(v, R.cell);
      // Rounding can empty a sliver that the parent's box said crosses the plane: keep the
      // triangle conservatively with its box cut to the cell.
      if (bl.is_empty()) bl = intersect(tris.bounds(t), L.cell);
      if (br.is_empty()) br = intersect(tris.bounds(t), R.cell);
      for (int a = 0; a < 3; ++a) {
        add_events(new_l[a], t, bl.lo[a], bl.hi[a]);
        add_events(new_r[a], t, br.lo[a], br.hi[a]);
      }
    }
    for (int a = 0; a < 3; ++a) {
      std::sort(new_l[a].begin(), new_l[a].end(), EventLess());
      std::sort(new_r[a].begin(), new_r[a].end(), EventLess());
      EventList only_l, only_r;
      only_l.reserve(w.ev[a].size());
      only_r.reserve(w.ev[a].size());
      for (const SweepEvent& e : w.ev[a]) {
        uint8_t s = side[e.tri()];
        if (s == 1) only_l.push_back(e);
        else if (s == 2) only_r.push_back(e);
      }
      EventList().swap(w.ev[a]);
      L.ev[a].resize(only_l.size() + new_l[a].size());
      std::merge(only_l.begin(), only_l.end(), new_l[a].begin(), new_l[a].end(), L.ev[a].begin(), EventLess());
      R.ev[a].resize(only_r.size() + new_r[a].size());
      std::merge(only_r.begin(), only_r.end(), new_r[a].begin(), new_r[a].end(), R.ev[a].begin(), EventLess());
    }

    uint32_t left = uint32_t(tree.nodes.size());
    tree.nodes.push_back(KdNode::leaf(0, 0));
    tree.nodes.push_back(KdNode::leaf(0, 0));
    tree.nodes[w.node] = KdNode::inner(k, p, left);
    ++inner;
    L.node = left;
    R.node = left + 1;
    stack.push_back(std::move(R));
    stack.push_back(std::move(L));
  }

  double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t_start).count();
  tree.stats.backend = "reference";
  tree.stats.set("triangles", double(mesh.num_triangles));
  tree.stats.set("degenerate", double(mesh.num_triangles - kept.size()));
  tree.stats.set("nodes", double(tree.nodes.size()));
  tree.stats.set("inner_nodes", double(inner));
  tree.stats.set("leaves", double(leaves));
  tree.stats.set("empty_leaves", double(empty_leaves));
  tree.stats.set("depth", double(depth_reached));
  tree.stats.set("max_depth", double(max_depth));
  tree.stats.set("references", double(tree.leaf_indices.size()));
  tree.stats.set("sah_cost", tree.sah_cost());
  tree.stats.set("build_ms", ms);
  tree.stats.set("peak_bytes", 0.0);    // host vectors, no pool: the reference is unbounded
  tree.stats.set("memory_limit", 0.0);  // 0 = unbounded, as in KdTreeOptions
  if (options.progress) options.progress("reference sweep", 1.0);
  return tree;
}

}  // namespace boundtree
