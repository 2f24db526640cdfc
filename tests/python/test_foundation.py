"""Foundation: Mesh input checks, memory-limit parsing, the brute-force oracle against an
independent float64 NumPy reference, and the exec/pool self-test on every backend."""

import math
import os

import numpy as np
import pytest

import boundtree as bt
from boundtree import _core

from conftest import SCENES_DIR, devices, random_rays


# ---- Mesh ----------------------------------------------------------------------------------

TRI_V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], np.float32)


@pytest.mark.parametrize("dtype", [np.int32, np.uint32, np.int64, np.uint64])
def test_mesh_accepts_integer_indices(dtype):
    m = bt.Mesh(TRI_V, np.array([[0, 1, 2], [0, 2, 3]], dtype))
    assert m.indices.dtype == np.uint32 and m.indices.shape == (2, 3)
    assert m.vertices.dtype == np.float32
    assert m.num_triangles == 2 and m.num_vertices == 4
    assert m.validate()["triangles"] == 2


def test_mesh_accepts_lists_and_empty():
    m = bt.Mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    assert m.num_triangles == 1
    e = bt.Mesh(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32))
    assert e.num_triangles == 0
    assert e.validate()["triangles"] == 0


@pytest.mark.parametrize(
    "vertices, indices",
    [
        (TRI_V, np.array([0, 1, 2], np.int32)),             # 1-D
        (TRI_V, np.array([[0, 1], [2, 3]], np.int32)),      # (N, 2)
        (TRI_V, np.array([[[0, 1, 2]]], np.int32)),         # 3-D
        (TRI_V[:, :2], np.array([[0, 1, 2]], np.int32)),    # vertices (N, 2)
        (TRI_V.reshape(-1), np.array([[0, 1, 2]], np.int32)),
    ],
)
def test_mesh_rejects_bad_shapes(vertices, indices):
    with pytest.raises(bt.InvalidMeshError, match="shape"):
        bt.Mesh(vertices, indices)


def test_mesh_rejects_negative_indices_naming_the_triangle():
    with pytest.raises(bt.InvalidMeshError, match=r"triangle 1 .*-1"):
        bt.Mesh(TRI_V, np.array([[0, 1, 2], [0, -1, 3]], np.int32))


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_mesh_rejects_float_indices(dtype):
    with pytest.raises(bt.InvalidMeshError, match="integer"):
        bt.Mesh(TRI_V, np.array([[0, 1, 2]], dtype))


def test_validate_names_out_of_range_triangle():
    m = bt.Mesh(TRI_V, np.array([[0, 1, 2], [0, 2, 3], [1, 2, 4]], np.uint32))
    with pytest.raises(bt.InvalidMeshError, match=r"triangle 2 .*index 4.*out of range"):
        m.validate()


def test_validate_names_the_first_bad_triangle_of_a_large_mesh():
    # The scan runs on all host cores: the lowest bad index is named, whatever thread saw it,
    # and the degenerate count and first degenerate triangle are those of the whole mesh.
    m = bt.scene("terrain", 200_000)
    idx = m.indices.astype(np.uint32).copy()
    idx[150_000, 1] = len(m.vertices) + 7
    idx[70_001, 2] = len(m.vertices)
    with pytest.raises(bt.InvalidMeshError, match=r"triangle 70001 .*out of range"):
        bt.Mesh(m.vertices, idx).validate()
    idx = m.indices.astype(np.uint32).copy()
    idx[[120_000, 9_999, 180_000]] = idx[[120_000, 9_999, 180_000]][:, [0, 0, 1]]  # zero area
    assert m.validate()["degenerate"] == 0
    r = bt.Mesh(m.vertices, idx).validate()
    assert (r["degenerate"], r["first_degenerate"]) == (3, 9_999)


@pytest.mark.parametrize("build", [bt.build_kdtree, bt.build_bvh])
def test_trace_with_a_bad_mesh_names_the_triangle(build):
    # Same triangle count as the tree's mesh, so only validation can catch the bad index.
    tree = build(bt.Mesh(TRI_V, np.array([[0, 1, 2], [0, 2, 3]], np.uint32)), device="cpu")
    bad = bt.Mesh(TRI_V, np.array([[0, 1, 2], [0, 2, 9]], np.uint32))
    o = np.array([[0.25, 0.25, 1.0]], np.float32)
    d = np.array([[0.0, 0.0, -1.0]], np.float32)
    with pytest.raises(bt.InvalidMeshError, match=r"triangle 1 .*index 9.*out of range"):
        tree.trace(o, d, device="cpu", mesh=bad)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_validate_names_non_finite_coordinate(bad):
    v = TRI_V.copy()
    v[3, 1] = bad
    m = bt.Mesh(v, np.array([[0, 1, 2], [0, 2, 3]], np.int32))
    with pytest.raises(bt.InvalidMeshError, match=r"triangle 1 .*vertex 3.*coordinate y"):
        m.validate()


def test_validate_counts_degenerate_triangles():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 0, 0]], np.float32)
    m = bt.Mesh(v, np.array([[0, 1, 2], [0, 0, 1], [0, 1, 3]], np.int32))  # repeated, collinear
    r = m.validate()
    assert r["degenerate"] == 2 and r["first_degenerate"] == 1


# ---- memory limits --------------------------------------------------------------------------

@pytest.mark.parametrize(
    "text, value",
    [("512MB", 512 << 20), ("1.5GiB", 3 << 29), ("12 kb", 12 << 10), ("1000000", 10**6), ("2 g", 2 << 30),
     (4096, 4096), (np.int64(8192), 8192), (1e6, 10**6), (None, 0), ("unbounded", 0), ("none", 0)],
)
def test_parse_memory(text, value):
    assert bt.parse_memory(text) == value


@pytest.mark.parametrize("bad", [0, "0", "0MB", -1, "-5MB", "", "12 parsecs", "abc", math.nan, math.inf, -2.0, [1], "1e30TB"])
def test_parse_memory_rejects(bad):
    with pytest.raises(bt.Error):
        bt.parse_memory(bad)


def test_format_bytes_round_trip():
    for v in (0, 1023, 1024, 5 << 20, 3 << 29):
        text = _core.format_bytes(v)
        assert abs(_core.parse_bytes(text) - v) <= 0.01 * v, text
    assert _core.format_bytes(3 << 29) == "1.50 GiB"


# ---- brute force against float64 NumPy ------------------------------------------------------

def mt64(v, idx, org, dirs):
    """Float64 Moller-Trumbore, vectorised over rays x triangles: t (inf on miss), margin."""
    a, b, c = (v[idx[:, k]].astype(np.float64) for k in range(3))
    o = org.astype(np.float64)[:, None, :]
    d = dirs.astype(np.float64)[:, None, :]
    e1, e2 = b - a, c - a
    p = np.cross(d, e2[None])
    det = np.einsum("rtk,tk->rt", p, e1)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / det
        s = o - a[None]
        u = np.einsum("rtk,rtk->rt", s, p) * inv
        q = np.cross(s, e1[None])
        w = np.einsum("rtk,rtk->rt", d, q) * inv
        t = np.einsum("tk,rtk->rt", e2, q) * inv
    margin = np.minimum(np.minimum(u, w), 1 - u - w)
    margin = np.where(det == 0, -np.inf, margin)
    return t, margin


def soup(n, seed):
    rng = np.random.default_rng(seed)
    c = rng.random((n, 1, 3))
    v = (c + rng.uniform(-0.15, 0.15, (n, 3, 3))).reshape(-1, 3).astype(np.float32)
    idx = np.arange(3 * n, dtype=np.uint32).reshape(n, 3)
    idx[5::20, 1] = idx[5::20, 0]  # exactly degenerate (repeated index)
    return bt.Mesh(v, idx)


def test_trace_bruteforce_matches_float64_reference():
    m = soup(300, 1)
    deg = np.array([_core.validate_mesh(m.vertices, m.indices[i : i + 1])["degenerate"] for i in range(m.num_triangles)])
    assert deg.sum() == 15
    org, dirs = random_rays(m, 6000, seed=2)
    dirs = dirs * np.random.default_rng(3).uniform(0.3, 3, (len(dirs), 1)).astype(np.float32)  # unnormalised
    t, prim = bt.trace_bruteforce(m, org, dirs, device="cpu")
    assert t.dtype == np.float32 and prim.dtype == np.int32
    assert t.shape == (6000,) and prim.shape == (6000,)

    tt, margin = mt64(m.vertices, m.indices, org, dirs)
    eps = 1e-5
    hit = (margin >= 0) & (tt >= 0) & (deg[None] == 0)
    tref = np.where(hit, tt, np.inf)
    best = np.where(np.isfinite(tref.min(1)), tref.argmin(1), -1)
    bt_ = tref.min(1)
    second = np.partition(tref, 1, axis=1)[:, 1]
    with np.errstate(invalid="ignore"):  # inf - inf on misses
        agree = (prim == best) & np.where(best >= 0, np.abs(t - bt_) <= eps * np.maximum(1, np.abs(bt_)), np.isinf(t))
        near_edge = ((np.abs(margin) < eps) & np.isfinite(tt) & (tt > -eps) & (deg[None] == 0)).any(1)
        tie = (best >= 0) & (second - bt_ <= eps * np.maximum(1, bt_))
    grazing = ~agree & (near_edge | tie)
    bad = ~agree & ~grazing
    assert not bad.any(), f"{bad.sum()} rays disagree, first {np.argwhere(bad)[0][0]}"
    assert grazing.sum() <= len(org) // 500
    assert 1000 < (prim >= 0).sum() < 6000
    assert np.all(np.isinf(t[prim < 0])) and np.all(t[prim < 0] > 0)
    assert not np.isin(prim, np.flatnonzero(deg)).any(), "a degenerate triangle was hit"


def test_trace_bruteforce_interval_and_any_hit():
    m = soup(200, 4)
    org, dirs = random_rays(m, 3000, seed=5)
    t, prim = bt.trace_bruteforce(m, org, dirs, device="cpu")
    t2, prim2 = bt.trace_bruteforce(m, org, dirs, tmin=0.2, tmax=0.6, device="cpu")
    ok = prim2 >= 0
    assert np.all((t2[ok] >= 0.2) & (t2[ok] <= 0.6))
    inside = (prim >= 0) & (t >= 0.2) & (t <= 0.6)
    assert np.array_equal(prim2[inside], prim[inside])  # the closest hit was in the interval
    ta, pa = bt.trace_bruteforce(m, org, dirs, any_hit=True, device="cpu")
    assert np.array_equal(pa >= 0, prim >= 0)
    assert np.all(ta[pa >= 0] >= t[pa >= 0])
    tt, margin = mt64(m.vertices, m.indices, org, dirs)
    rows = np.flatnonzero(pa >= 0)
    assert np.all(margin[rows, pa[rows]] > -1e-5)
    assert np.allclose(tt[rows, pa[rows]], ta[rows], rtol=1e-5, atol=1e-6)


def test_trace_bruteforce_misses_and_exact_interval():
    v = np.array([[0, 0, 2], [1, 0, 2], [1, 1, 2]], np.float32)
    m = bt.Mesh(v, [[0, 1, 2]])
    org = np.array([[0.75, 0.25, 0], [5, 5, 0], [0.75, 0.25, 0]], np.float32)
    dirs = np.array([[0, 0, 1], [0, 0, 1], [0, 0, -1]], np.float32)
    t, prim = bt.trace_bruteforce(m, org, dirs, device="cpu")
    assert prim.tolist() == [0, -1, -1]
    assert t[0] == 2.0 and np.isinf(t[1]) and np.isinf(t[2])
    assert bt.trace_bruteforce(m, org[:1], dirs[:1], tmax=2.0, device="cpu")[1][0] == 0
    assert bt.trace_bruteforce(m, org[:1], dirs[:1], tmax=np.nextafter(np.float32(2), np.float32(0)), device="cpu")[1][0] == -1
    t0, p0 = bt.trace_bruteforce(m, np.zeros((0, 3), np.float32), np.zeros((0, 3), np.float32), device="cpu")
    assert t0.shape == (0,) and p0.dtype == np.int32


def test_trace_bruteforce_rejects_mismatched_rays():
    m = soup(10, 0)
    with pytest.raises(bt.Error):
        bt.trace_bruteforce(m, np.zeros((3, 3), np.float32), np.ones((2, 3), np.float32), device="cpu")


def octahedron():
    v = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], np.float32)
    i = [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]]
    return bt.Mesh(v, i)


def test_watertight_through_edges_and_vertices():
    m = octahedron()
    rng = np.random.default_rng(9)
    v = m.vertices
    edges = {tuple(sorted((a, b))) for tri in m.indices.tolist() for a, b in zip(tri, tri[1:] + tri[:1])}
    s = rng.random((len(edges), 50, 1)).astype(np.float32)
    pts = np.concatenate([v] + [v[a] + s[k] * (v[b] - v[a]) for k, (a, b) in enumerate(sorted(edges))])
    for c in (np.zeros(3, np.float32), np.array([0.1, -0.2, 0.3], np.float32)):
        d = (pts - c).astype(np.float32)
        o = np.broadcast_to(c, d.shape).astype(np.float32)
        t, prim = bt.trace_bruteforce(m, o, d, device="cpu")
        assert (prim >= 0).all(), f"{(prim < 0).sum()} interior rays fell through an edge or vertex"
        assert np.allclose(t, 1.0, atol=1e-5)
        t, prim = bt.trace_bruteforce(m, (c + 3 * d).astype(np.float32), -d, device="cpu")
        assert (prim >= 0).all(), f"{(prim < 0).sum()} exterior rays fell through an edge or vertex"
        assert np.allclose(t, 2.0, atol=1e-4)


# ---- exec/pool self-test and CUDA agreement --------------------------------------------------

def check_selftest(r, backend):
    assert r["backend"] == backend
    assert r["failures"] == 0, r["first_failure"] + " | " + "; ".join(r["failure_list"])
    assert r["passed"] and r["checks"] > 500
    assert r["live_allocations_after"] == 0 and r["blocks_after"] == 0
    assert 0 < r["pool_high_water"] <= r["pool_capacity"]
    assert r["scratch_allocations"] > 0


def test_exec_selftest_cpu():
    check_selftest(_core.exec_selftest("cpu", 7), "cpu")


def test_exec_selftest_unknown_device():
    with pytest.raises(bt.Error):
        _core.exec_selftest("tpu", 0)


needs_cuda = pytest.mark.skipif("cuda" not in devices(), reason="no CUDA device")


@needs_cuda
@pytest.mark.parametrize("seed", [1, 2])
def test_exec_selftest_cuda(seed):
    check_selftest(_core.exec_selftest("cuda", seed), "cuda")


def _shared_or_procedural():
    path = os.path.join(SCENES_DIR, "c3d_suzanne.obj")
    if os.path.exists(path):
        return bt.load_mesh(path)
    return bt.scene(bt.scene_names()[0], triangles=2000)


@needs_cuda
def test_bruteforce_cuda_equals_cpu_bit_for_bit():
    m = _shared_or_procedural()
    org, dirs = random_rays(m, 1_000_000, seed=11)
    tc, pc = bt.trace_bruteforce(m, org, dirs, device="cpu")
    tg, pg = bt.trace_bruteforce(m, org, dirs, device="cuda")
    assert (pc >= 0).sum() > 10_000
    assert np.array_equal(pc, pg), f"{(pc != pg).sum()} rays hit different triangles"
    assert np.array_equal(tc.view(np.uint32), tg.view(np.uint32)), "t differs in some bits"
    ta_c, pa_c = bt.trace_bruteforce(m, org[:100_000], dirs[:100_000], any_hit=True, device="cpu")
    ta_g, pa_g = bt.trace_bruteforce(m, org[:100_000], dirs[:100_000], any_hit=True, device="cuda")
    assert np.array_equal(pa_c, pa_g) and np.array_equal(ta_c.view(np.uint32), ta_g.view(np.uint32))
