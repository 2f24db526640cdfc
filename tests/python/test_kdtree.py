"""Kd-trees through Python: traced hits == brute force, invariants, SAH, digest, save/load."""

import os

import numpy as np
import pytest

import boundtree as bt
from boundtree.trees import _core
from conftest import SCENES_DIR, assert_any_hits_are_hits, devices, random_rays, shared_scenes


def random_mesh(n, seed=0, size=0.08):
    rng = np.random.default_rng(seed)
    c = rng.random((n, 1, 3), dtype=np.float32)
    v = (c + (rng.random((n, 3, 3), dtype=np.float32) - 0.5) * 2 * size).reshape(-1, 3)
    return bt.Mesh(v, np.arange(3 * n, dtype=np.uint32).reshape(-1, 3), name=f"random{n}")


def grid_mesh(n):
    xs = np.linspace(0, 1, n + 1, dtype=np.float32)
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    v = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size, np.float32)], 1)
    idx = lambda i, j: i * (n + 1) + j
    tris = []
    for i in range(n):
        for j in range(n):
            tris += [(idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)), (idx(i, j), idx(i + 1, j + 1), idx(i, j + 1))]
    return bt.Mesh(v, np.array(tris, np.uint32), name="grid")


def load_scene(name):
    return bt.load_mesh(os.path.join(SCENES_DIR, name))


def assert_hits_match(tree, mesh, o, d, device, tmin=0.0, tmax=np.inf):
    for any_hit in (False, True):
        t, prim = tree.trace(o, d, tmin=tmin, tmax=tmax, any_hit=any_hit, device=device)
        bt_t, bt_p = bt.trace_bruteforce(mesh, o, d, tmin=tmin, tmax=tmax, device=device, any_hit=any_hit)
        if not any_hit:
            same = prim == bt_p
            with np.errstate(invalid="ignore"):
                tie = (prim >= 0) & (bt_p >= 0) & (np.abs(t - bt_t) <= 1e-5 * np.abs(bt_t))
            bad = np.flatnonzero(~(same | tie))
            assert bad.size == 0, f"{bad.size}/{len(o)} closest-hit mismatches, first ray {bad[0]}: kd {prim[bad[0]]}@{t[bad[0]]} vs oracle {bt_p[bad[0]]}@{bt_t[bad[0]]}"
            assert np.array_equal(t[same], bt_t[same])
        else:
            bad = np.flatnonzero((prim >= 0) != (bt_p >= 0))
            assert bad.size == 0, f"{bad.size}/{len(o)} any-hit hit/miss mismatches"
            assert_any_hits_are_hits(mesh, o, d, t, prim, tmin, tmax)


def sah_from_node_arrays(tree, traversal_cost=1.0, intersection_cost=1.5):
    """The SAH cost from nodes() and bounds() alone, level by level in NumPy: an oracle that
    shares no code with the library's own walk (KdTree::sah_cost) or the builder's sums."""
    nodes = np.asarray(tree.nodes()).astype(np.int64)
    if len(nodes) == 0:
        return 0.0
    lo, hi = (np.asarray(b, np.float64)[None, :] for b in tree.bounds())
    def half_area(lo, hi):
        e = hi - lo
        return e[:, 0] * e[:, 1] + e[:, 1] * e[:, 2] + e[:, 2] * e[:, 0]
    root = half_area(lo, hi)[0]
    ids = np.zeros(1, np.int64)
    inner_area = leaf_area = 0.0
    while len(ids):
        w0, w1 = nodes[ids, 0], nodes[ids, 1]
        axis, a = w0 & 3, half_area(lo, hi)
        leaf, k = axis == 3, axis != 3
        leaf_area += float(np.sum((w0[leaf] >> 2) * a[leaf]))
        inner_area += float(np.sum(a[k]))
        ax, left = axis[k], w0[k] >> 2
        split = w1[k].astype(np.uint32).view(np.float32).astype(np.float64)
        rows = np.arange(len(ax))
        llo, lhi, rlo, rhi = lo[k].copy(), hi[k].copy(), lo[k].copy(), hi[k].copy()
        lhi[rows, ax] = split
        rlo[rows, ax] = split
        ids = np.concatenate([left, left + 1])
        lo, hi = np.concatenate([llo, rlo]), np.concatenate([lhi, rhi])
    return (traversal_cost * inner_area + intersection_cost * leaf_area) / root if root > 0 else 0.0


def assert_invariants(tree, mesh, allow_box_only=False):
    r = _core.check_kdtree(tree._native, mesh.vertices, mesh.indices)
    bad = r["bad_references"] - (r["box_only_references"] if allow_box_only else 0)
    assert r["structure_errors"] == 0 and r["unreachable_nodes"] == 0, r["examples"]
    assert bad == 0 and r["degenerate_references"] == 0, r["examples"]
    assert r["missing_references"] == 0 and r["unreachable_triangles"] == 0, r["examples"]
    assert r["sah_cost"] == pytest.approx(sah_from_node_arrays(tree), rel=1e-9)  # default costs
    # The build's own stats (summed as its stages finish nodes) against the checker's walk.
    s = tree.stats
    assert (s["leaves"], s["depth"]) == (r["leaves"], r["max_depth"])
    word0 = np.asarray(tree.nodes())[:, 0]
    assert s["empty_leaves"] == np.count_nonzero(((word0 & 3) == 3) & ((word0 >> 2) == 0))
    assert s["sah_cost"] == pytest.approx(r["sah_cost"], rel=1e-9)
    return r


# ---- reference builder -----------------------------------------------------------------------

@pytest.mark.parametrize("device", devices())
def test_reference_random_matches_bruteforce(device):
    mesh = random_mesh(3000, seed=1)
    kd = bt.build_kdtree(mesh, method="reference")
    o, d = random_rays(mesh, 4000 if device == "cpu" else 100_000, seed=2)
    assert_hits_match(kd, mesh, o, d, device)
    assert_hits_match(kd, mesh, o, d, device, tmin=0.3, tmax=0.9)
    assert kd.last_trace_stats["backend"] == device
    assert kd.last_trace_stats["mrays_per_s"] >= 0


def test_reference_stats_and_invariants():
    mesh = random_mesh(5000, seed=3)
    kd = bt.build_kdtree(mesh, method="reference")
    s = kd.stats
    assert s.backend == "reference"
    assert s["nodes"] == len(kd.nodes()) and s["references"] == len(kd.leaf_indices())
    assert s["peak_bytes"] == 0 and s["depth"] <= s["max_depth"]
    assert s["sah_cost"] == pytest.approx(kd.sah_cost(), rel=1e-9)
    r = assert_invariants(kd, mesh)
    assert r["ok"] and r["leaves"] + r["inner_nodes"] == s["nodes"]


def test_coplanar_grid_and_axis_rays():
    mesh = grid_mesh(20)
    kd = bt.build_kdtree(mesh, method="reference")
    assert_invariants(kd, mesh)
    rng = np.random.default_rng(4)
    g = rng.integers(0, 21, (500, 2)).astype(np.float32) / 20
    o = np.concatenate([np.c_[g, np.ones(500, np.float32)],                       # down through vertices
                        np.c_[rng.random((500, 2), dtype=np.float32), np.zeros(500, np.float32)]])  # in the plane
    d = np.concatenate([np.tile(np.float32([0, 0, -1]), (500, 1)),
                        np.c_[rng.random((500, 2), dtype=np.float32) - 0.5, np.zeros(500, np.float32)]])
    assert_hits_match(kd, mesh, o.astype(np.float32), d.astype(np.float32), "cpu")


def test_empty_mesh_and_degenerates():
    empty = bt.Mesh(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint32))
    kd = bt.build_kdtree(empty, method="reference")
    t, prim = kd.trace(np.zeros((4, 3), np.float32), np.ones((4, 3), np.float32), device="cpu")
    assert (prim == -1).all() and np.isinf(t).all()
    m = random_mesh(200, seed=5)
    v = np.concatenate([m.vertices, np.float32([[0, 0, 0], [1, 1, 1], [2, 2, 2]])])
    i = np.concatenate([m.indices, np.uint32([[600, 601, 602], [0, 0, 1]])])
    mesh = bt.Mesh(v, i)
    kd = bt.build_kdtree(mesh, method="reference")
    assert kd.leaf_indices().max() < 200
    assert_invariants(kd, mesh)


def test_digest_and_save_load(tmp_path):
    mesh = random_mesh(2000, seed=6)
    a = bt.build_kdtree(mesh, method="reference")
    b = bt.build_kdtree(mesh, method="reference")
    assert a.digest() == b.digest()
    assert a.digest() != bt.build_kdtree(mesh, method="reference", intersection_cost=0.5).digest()
    p = tmp_path / "tree.bt"
    a.save(p)
    assert _core.saved_tree_kind(str(p)) == "kdtree"
    c = bt.load_tree(p, mesh)
    assert isinstance(c, bt.KdTree) and c.digest() == a.digest()
    assert c.stats.as_dict() == a.stats.as_dict()
    # The stats read as a mapping all through: iteration, dict(), len, items, values.
    s = a.stats
    assert list(s) == s.keys() and len(s) == len(s.keys()) > 10
    assert dict(s) == s.as_dict() == dict(s.items()) and s.values() == [s[k] for k in s]
    o, d = random_rays(mesh, 500, seed=7)
    assert np.array_equal(c.trace(o, d, device="cpu")[1], a.trace(o, d, device="cpu")[1])
    data = p.read_bytes()
    (tmp_path / "short.bt").write_bytes(data[: len(data) // 2])
    with pytest.raises(bt.Error, match="truncated"):
        bt.load_tree(tmp_path / "short.bt")
    (tmp_path / "junk.bt").write_bytes(b"solid cube\n")
    with pytest.raises(bt.Error, match="not a boundtree tree file"):
        bt.load_tree(tmp_path / "junk.bt")


# ---- shared scenes, both builders --------------------------------------------------------------

SMALL_SCENES = [s for s in shared_scenes() if s.startswith(("c3d_suzanne", "c3d_teapot", "cgal_pig", "of_bullet"))]
BIG_SCENES = [s for s in shared_scenes() if s.startswith(("cgal_armadillo", "c3d_stanford-bunny", "flightgear"))]


# Every shared scene with the builder users get (a few seconds each on the CPU backend, at most
# 400k triangles), the reference builder on the smaller ones.
@pytest.mark.parametrize("scene,method", [(s, "gpu") for s in shared_scenes()] +
                         [(s, "reference") for s in SMALL_SCENES + BIG_SCENES])
def test_scene_traced_hits_match_bruteforce(scene, method):
    mesh = load_scene(scene)
    kd = bt.build_kdtree(mesh, method=method)
    for device in devices():
        n = 100_000 if device == "cuda" else (3000 if scene in SMALL_SCENES else 300)
        o, d = random_rays(mesh, n, seed=11)
        assert_hits_match(kd, mesh, o, d, device)
    assert_invariants(kd, mesh)


@pytest.mark.parametrize("bins", [8, 32])
def test_large_node_sah_bins_traces_and_invariants(bins):
    """Binned-SAH large-node splits: hits == brute force, invariants, SAH recomputed."""
    mesh = load_scene(SMALL_SCENES[-1]) if SMALL_SCENES else random_mesh(4000, seed=5)
    kd = bt.build_kdtree(mesh, device="cpu", large_node_sah_bins=bins)
    assert kd.stats["large_node_sah_bins"] == bins
    assert_invariants(kd, mesh)
    assert kd.stats["sah_cost"] == pytest.approx(kd.sah_cost(), rel=1e-9)
    for device in devices():
        o, d = random_rays(mesh, 100_000 if device == "cuda" else 3000, seed=12)
        assert_hits_match(kd, mesh, o, d, device)


@pytest.mark.parametrize("scene", SMALL_SCENES + BIG_SCENES[:1])
def test_scene_invariants_and_sah_quality(scene):
    mesh = load_scene(scene)
    ref = bt.build_kdtree(mesh, method="reference")
    assert_invariants(ref, mesh)
    gpu = bt.build_kdtree(mesh, device="cpu")
    assert_invariants(gpu, mesh)  # exact leaf references: every leaf ref touches its cell
    boxes = bt.build_kdtree(mesh, device="cpu", exact_leaf_references=False)
    assert_invariants(boxes, mesh, allow_box_only=True)  # Zhou et al.: leaves keep refs by box
    assert gpu.stats["references"] <= boxes.stats["references"]
    assert gpu.sah_cost() <= boxes.sah_cost()
    assert gpu.stats["sah_cost"] == pytest.approx(gpu.sah_cost(), rel=1e-9)
    ratio = gpu.sah_cost() / ref.sah_cost()
    print(f"{scene}: SAH gpu/reference = {ratio:.3f}")
    assert ratio <= 1.10  # the kd-tree issue's quality goal (suzanne 1.095, bullet 1.094)


def test_depth_limit_leaves_of_the_large_stage_keep_exact_references():
    """A large node at the depth limit becomes a leaf; with exact_leaf_references it keeps only
    the refs whose triangle touches its cell, as small-stage leaves do. Long slivers clipped
    down to nodes of 4 refs give such leaves refs whose (outward-rounded) box touches the cell
    while the triangle misses it: 3 of them before the large stage tested its leaves."""
    mesh = bt.scene("slivers", 4000)
    kd = bt.build_kdtree(mesh, device="cpu", large_node_threshold=4)
    assert kd.stats["forced_leaves"] > 0
    assert_invariants(kd, mesh)
    for device in devices():
        o, d = random_rays(mesh, 20_000 if device == "cuda" else 2000, seed=21)
        assert_hits_match(kd, mesh, o, d, device)


@pytest.mark.skipif(not [s for s in BIG_SCENES if s.startswith("flightgear")], reason="shared scene not present")
def test_cruiser_every_overlapping_triangle_is_referenced():
    """Nearly flat triangles through cells one float ulp thick: every overlap is referenced
    (a clipped box rounded to nearest once lost a sliver's sub-ulp extent)."""
    scene = [s for s in BIG_SCENES if s.startswith("flightgear")][0]
    mesh = load_scene(scene)
    assert_invariants(bt.build_kdtree(mesh, device="cpu"), mesh)
