"""BVH: oracle hits, in-core == out-of-core, workers, memory bound, faults, edge cases."""
import os

import numpy as np
import pytest

import boundtree as bt
from boundtree import _core
from conftest import assert_any_hits_are_hits, bvh_in_core_bound, devices, random_rays, shared_scenes, SCENES_DIR


def soup(n, seed=0, spread=10.0, size=0.3):
    rng = np.random.default_rng(seed)
    c = rng.random((n, 1, 3), dtype=np.float32) * spread
    v = (c + (rng.random((n, 3, 3), dtype=np.float32) - 0.5) * size).reshape(-1, 3)
    return bt.Mesh(v, np.arange(3 * n, dtype=np.uint32).reshape(-1, 3), name="soup")


TREE_STATS = ("sah_cost", "leaves", "references", "depth", "degenerate", "nodes")


def assert_same_stats(a, b):
    """Equal stats of equal trees: in core they are summed on the device over the node array,
    out of core per batch on the device and over phase 1's top on the host, in exact fixed
    point, so every schedule gives the same bits."""
    for k in TREE_STATS:
        assert a.stats[k] == b.stats[k], (k, a.stats[k], b.stats[k])


def grid(n_side, z=0.0):
    """A flat (all coplanar) grid of 2*n_side^2 triangles at height z."""
    xs = np.linspace(0, 1, n_side + 1, dtype=np.float32)
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    v = np.stack([X.ravel(), Y.ravel(), np.full(X.size, z, np.float32)], 1)
    idx = []
    for i in range(n_side):
        for j in range(n_side):
            a = i * (n_side + 1) + j
            b, c, d = a + 1, a + n_side + 1, a + n_side + 2
            idx += [(a, c, b), (b, c, d)]
    return bt.Mesh(v, np.array(idx, np.uint32), name="grid")


def check(tree, mesh):
    r = _core.check_bvh(tree._native, mesh.vertices, mesh.indices)
    assert r["ok"], r["errors"]
    # The builder's stats against the checker's own walk.
    s = tree.stats
    assert (s["nodes"], s["leaves"], s["depth"]) == (r["nodes"], r["leaves"], r["depth"])
    assert s["references"] == r["reachable_prims"] and s["degenerate"] == mesh.num_triangles - r["expected_prims"]
    return r


def assert_hits_equal(tree, mesh, o, d, device="cpu", any_hit=False):
    t1, p1 = tree.trace(o, d, device=device, any_hit=any_hit)
    t2, p2 = bt.trace_bruteforce(mesh, o, d, device="cpu", any_hit=any_hit)
    assert np.array_equal(p1 >= 0, p2 >= 0)
    if any_hit:
        assert_any_hits_are_hits(mesh, o, d, t1, p1)
        return
    same = p1 == p2
    # Equal-t ties resolve to the lower id in both, so ids should match; allow tie t within 1e-5.
    diff = ~same
    assert np.allclose(t1[diff], t2[diff], rtol=1e-5), (np.nonzero(diff)[0][:5])
    assert np.array_equal(t1[same & (p1 >= 0)], t2[same & (p1 >= 0)])


@pytest.fixture(scope="module")
def soup20k():
    return soup(20000, seed=1)


@pytest.mark.parametrize("device", devices())
@pytest.mark.parametrize("any_hit", [False, True])
def test_in_core_matches_bruteforce(soup20k, device, any_hit):
    t = bt.build_bvh(soup20k, device=device)
    check(t, soup20k)
    o, d = random_rays(soup20k, 400 if device == "cpu" else 100_000, seed=3)
    if device != "cpu":
        o, d = o[:2000], d[:2000]
    assert_hits_equal(t, soup20k, o, d, device=device, any_hit=any_hit)
    assert t.stats.sah_cost == pytest.approx(t.sah_cost(), rel=1e-12)
    assert t.stats.out_of_core == 0


@pytest.mark.parametrize("any_hit", [False, True])
def test_out_of_core_equals_in_core_and_oracle(soup20k, any_hit):
    a = bt.build_bvh(soup20k, device="cpu", morton_levels=3)
    b = bt.build_bvh(soup20k, device="cpu", morton_levels=3, memory_limit="3MB", out_of_core=True, splitting_nodes=64)
    assert b.stats.out_of_core == 1 and b.stats.batches > 1
    assert b.stats.peak_bytes <= 3 * 2**20
    assert a.digest() == b.digest()
    assert_same_stats(a, b)
    check(b, soup20k)
    o, d = random_rays(soup20k, 300, seed=5)
    assert_hits_equal(b, soup20k, o, d, any_hit=any_hit)


@pytest.mark.parametrize("limit", ["6MB", "4MB"])
def test_out_of_core_oversized_node_split_on_host(limit):
    """A dense cluster in the last Morton cell leaves one LBVH node too large for a batch: phase
    1 splits it on the host by SAH levels that see only its primitives (rebased, so the scratch
    holds that node, not the scene). Same tree as in-core."""
    rng = np.random.default_rng(3)

    def soup(n, lo, hi):
        c = rng.uniform(lo, hi, (n, 1, 3))
        return (c + rng.normal(0, 0.002 * (hi - lo), (n, 3, 3))).reshape(-1, 3).astype(np.float32)

    v = np.concatenate([soup(60000, 0.9, 1.0), soup(20000, 0.0, 1.0)])
    m = bt.Mesh(v, np.arange(len(v), dtype=np.uint32).reshape(-1, 3), name="cluster")
    a = bt.build_bvh(m, device="cpu", morton_levels=3)
    b = bt.build_bvh(m, device="cpu", morton_levels=3, memory_limit=limit, out_of_core=True)
    assert b.stats.phase1_on_host == 0 and b.stats.splitting_nodes > 8  # SAH levels below the LBVH's 8
    assert b.stats.peak_bytes <= bt.parse_memory(limit)
    assert a.digest() == b.digest()
    assert_same_stats(a, b)


def test_out_of_core_host_levels_profiled_apart(soup20k):
    """Phase 1's SAH levels on the host are profiled under their own labels, not summed into
    the backend's labels of the same pass (on the CUDA backend those are phase 2's kernels)."""
    b = bt.build_bvh(soup20k, device="cpu", morton_levels=3, memory_limit="3MB", out_of_core=True,
                     splitting_nodes=64, profile=True)
    host = [k for k in b._native.stats if k.startswith("ms.phase1_host/bvh/")]
    assert "ms.phase1_host/bvh/split_flags" in host
    assert all(b._native.stats["calls." + k[3:]] >= 1 for k in host)


@pytest.mark.parametrize("morton_levels,limit", [(3, "3MB"), (1, "2MB"), (0, "2MB")])
def test_out_of_core_phase1_top_paths(soup20k, morton_levels, limit):
    """Phase 1 builds the LBVH levels from the codes alone and leaves the rest to phase 2; a
    node too large for one batch (one LBVH level: halves of 10K, 2 MB batches hold fewer; no
    LBVH: the root) is split by SAH levels on the host first. Same tree as in-core each way."""
    a = bt.build_bvh(soup20k, device="cpu", morton_levels=morton_levels)
    b = bt.build_bvh(soup20k, device="cpu", morton_levels=morton_levels, memory_limit=limit, out_of_core=True)
    assert b.stats.out_of_core == 1 and b.stats.batches > 1
    assert a.digest() == b.digest()
    assert_same_stats(a, b)
    assert b.stats.splitting_nodes >= 2
    if morton_levels == 3:
        assert b.stats.splitting_nodes == 8  # the LBVH levels' nodes, nothing split on the host
    check(b, soup20k)


@pytest.mark.parametrize("limit,chunks", [("6MB", 2), ("4.5MB", 3), ("3.5MB", 7)])
def test_out_of_core_chunked_phase1_same_tree(limit, chunks):
    """Primitives that do not fit the bound at once: phase 1 computes AABBs and sorted Morton
    runs a chunk at a time within the bound and merges the runs on the host (odd run counts
    included); degenerate triangles fall in every chunk. Same tree as in-core."""
    m = bt.scene("instances", 150_000, seed=5)
    idx = m.indices.copy()
    idx[::997, 2] = idx[::997, 1]  # degenerate: two equal corners
    m = bt.Mesh(m.vertices, idx, name="instances-degenerate")
    a = bt.build_bvh(m, device="cpu")
    b = bt.build_bvh(m, device="cpu", memory_limit=limit, out_of_core=True)
    assert b.stats.phase1_on_host == 0 and b.stats.phase1_chunks == chunks
    assert b.stats.peak_bytes <= bt.parse_memory(limit)
    assert a.digest() == b.digest()
    assert_same_stats(a, b)
    assert b.stats.degenerate == a.stats.degenerate > 0


def test_out_of_core_chunked_phase1_retry_halves_chunk():
    """A first chunk planned past what the bound holds (testing knob phase1_chunk_tris) runs
    out of pool memory and is retried at half the size until it fits; same tree, bound kept."""
    m = bt.scene("soup", 300_000, seed=2)
    a = bt.build_bvh(m, device="cpu")
    b = bt.build_bvh(m, device="cpu", memory_limit="4MB", out_of_core=True, phase1_chunk_tris=300_000)
    assert b.stats.phase1_retries >= 1 and b.stats.phase1_chunks >= 2
    assert b.stats.peak_bytes <= 4 * 2**20
    assert a.digest() == b.digest()
    assert_same_stats(a, b)


def test_out_of_core_lbvh_boxes_with_signed_zeros():
    """LBVH boxes are united from their children's after phase 2; a scene whose coordinates hold
    both -0.0 and +0.0 on its box faces gives the same bits as the in-core build's min/max
    (vertices are read with -0 turned to +0)."""
    m = soup(20_000, seed=4)
    v = m.vertices.copy()
    rng = np.random.default_rng(0)
    for axis in range(3):
        low = v[:, axis] < np.quantile(v[:, axis], 0.05)
        v[low, axis] = np.where(rng.random(low.sum()) < 0.5, np.float32(-0.0), np.float32(0.0))
    z = bt.Mesh(v, m.indices, name="signed-zeros")
    a = bt.build_bvh(z, device="cpu", morton_levels=4)
    b = bt.build_bvh(z, device="cpu", morton_levels=4, memory_limit="3MB", out_of_core=True)
    assert b.stats.out_of_core == 1
    assert a.digest() == b.digest()
    boxes = a.nodes()[0]
    assert (boxes == 0).any() and not np.signbit(boxes[boxes == 0]).any()


def test_workers_identical(soup20k):
    kw = dict(device="cpu", memory_limit="3MB", out_of_core=True, splitting_nodes=128)
    trees = [bt.build_bvh(soup20k, workers=w, **kw) for w in (1, 2, 3)]
    assert len({t.digest() for t in trees}) == 1
    for t in trees[1:]:
        assert_same_stats(trees[0], t)


def test_overlapped_transfers_same_tree_and_timeline(soup20k):
    kw = dict(device="cpu", memory_limit="3MB", out_of_core=True, splitting_nodes=128)
    serial = bt.build_bvh(soup20k, overlap_transfers=False, **kw)
    ov = bt.build_bvh(soup20k, **kw)
    assert (ov.stats.overlap_transfers, serial.stats.overlap_transfers) == (1, 0)
    assert ov.digest() == serial.digest()
    assert_same_stats(ov, serial)
    assert ov.stats.peak_bytes <= 3 * 2**20
    ev = ov.timeline()
    builds = [e for e in ev if e["what"] == "build"]
    uploads = [e for e in ev if e["what"] == "upload"]
    assert ev[0]["what"] == "phase1" and len(builds) == len(uploads) >= 2
    # every batch is uploaded before it builds and its ids leave after it
    for b in builds:
        up = next(e for e in uploads if e["batch"] == b["batch"])
        ids = next(e for e in ev if e["what"] == "download ids" and e["batch"] == b["batch"])
        nodes = next(e for e in ev if e["what"] == "download nodes" and e["batch"] == b["batch"])
        assert up["end_ms"] <= b["start_ms"] and ids["start_ms"] >= b["end_ms"] and nodes["start_ms"] >= b["end_ms"]
        # batch i + 2 builds into the node buffer of batch i only once those nodes have left,
        # and is uploaded into its input slot only once its ids have left
        later = next((e for e in builds if e["batch"] == b["batch"] + 2), None)
        assert later is None or later["start_ms"] >= nodes["end_ms"]
        later_up = next((e for e in uploads if e["batch"] == b["batch"] + 2), None)
        assert later_up is None or ids["end_ms"] <= later_up["start_ms"]
    assert ov.stats.duplex_transfers == 1  # on the CPU backend uploads always have their own thread
    n = soup20k.num_triangles
    assert sum(e["bytes"] for e in uploads) >= 28 * n
    assert ov.stats.bytes_to_device == pytest.approx(sum(e["bytes"] for e in uploads))
    assert serial.timeline() and bt.build_bvh(soup20k, device="cpu").timeline() == []


def test_phase2_rollback_same_tree():
    """Batches planned past the estimate (testing knob phase2_max_prims), swept over sizes:
    some leave the two input slots and node buffers room but not a build's scratch (rollback
    inside the overlapped schedule), larger ones do not fit the slots either (the in-line
    schedule takes over and rolls back). Same tree and bound kept every time."""
    m = bt.scene("soup", 60_000, seed=1)
    base = bt.build_bvh(m, device="cpu")
    seen = set()
    for max_prims in range(12_000, 26_001, 500):
        t = bt.build_bvh(m, device="cpu", memory_limit="3MB", out_of_core=True, splitting_nodes=128,
                         phase2_max_prims=max_prims)
        assert t.stats.peak_bytes <= 3 * 2**20, max_prims
        assert t.digest() == base.digest(), max_prims
        assert_same_stats(base, t)
        if t.stats.rollbacks:
            seen.add(t.stats.overlap_transfers)
    assert seen == {0, 1}, "rollbacks were not exercised in both schedules"


def test_auto_goes_out_of_core_under_small_bound(soup20k):
    a = bt.build_bvh(soup20k, device="cpu")
    b = bt.build_bvh(soup20k, device="cpu", memory_limit="3MB")
    assert b.stats.out_of_core == 1 and b.stats.peak_bytes <= 3 * 2**20
    assert a.digest() == b.digest()


def test_progress_reported(soup20k):
    seen = []
    bt.build_bvh(soup20k, device="cpu", memory_limit="3MB", out_of_core=True, splitting_nodes=64,
                 progress=lambda phase, f: seen.append((phase, f)))
    assert seen and seen[-1] == ("bvh", 1.0) and all(p == "bvh" for p, _ in seen)


@pytest.mark.parametrize("limit", ["2MB", "4MB", "16MB"])
def test_peak_within_bound(limit):
    m = soup(30000, seed=2)
    t = bt.build_bvh(m, device="cpu", memory_limit=limit)
    assert t.stats.peak_bytes <= bt.parse_memory(limit)
    if not t.stats.out_of_core:  # the in-core tree is built in device memory: it counts in Mpeak
        assert t.stats.peak_bytes >= 32 * len(t.nodes()[0]) + t.prim_indices().nbytes
    check(t, m)


def test_in_core_forced_too_small_is_memory_error():
    m = soup(30000, seed=2)
    with pytest.raises(bt.MemoryLimitError):
        bt.build_bvh(m, device="cpu", memory_limit="1MB", out_of_core=False)


@pytest.mark.parametrize("ooc", [False, True])
def test_fault_injection_typed_error(ooc):
    m = soup(5000, seed=4)
    kw = dict(device="cpu", memory_limit="2MB", out_of_core=ooc, splitting_nodes=32)
    ok = bt.build_bvh(m, **kw).digest()
    failures = 0
    for k in range(0, 400, 7):
        try:
            t = bt.build_bvh(m, fail_allocation=k, **kw)
            assert t.digest() == ok  # k past the last allocation: no failure
        except bt.MemoryLimitError:
            failures += 1
    assert failures > 0


@pytest.mark.parametrize("k", [0, 4, 12])
def test_in_core_shortfall_falls_back_to_out_of_core(k):
    """An in-core build that runs out of its pool (an estimate found short, injected here) is
    redone out of core under the same bound with out_of_core='auto': the same tree, the bound
    kept, and the stats say it happened; forced in core it is a MemoryLimitError."""
    m = soup(20000, seed=5)
    ref = bt.build_bvh(m, device="cpu", out_of_core=False)
    bound = bvh_in_core_bound(m, device="cpu")
    plain = bt.build_bvh(m, device="cpu", memory_limit=bound)
    assert plain.stats.out_of_core == 0 and plain.stats.incore_fallback == 0
    t = bt.build_bvh(m, device="cpu", memory_limit=bound, fail_incore_allocation=k)
    assert t.stats.out_of_core == 1 and t.stats.incore_fallback == 1
    assert t.stats.peak_bytes <= bound
    assert t.digest() == ref.digest()
    with pytest.raises(bt.MemoryLimitError, match="in-core BVH build does not fit"):
        bt.build_bvh(m, device="cpu", memory_limit=bound, out_of_core=False, fail_incore_allocation=k)


def test_reference_quality_and_invariants(soup20k):
    r = bt.build_bvh(soup20k, method="reference")
    g = bt.build_bvh(soup20k, device="cpu")
    check(r, soup20k)
    assert g.sah_cost() <= 1.10 * r.sah_cost()
    o, d = random_rays(soup20k, 200, seed=9)
    assert_hits_equal(r, soup20k, o, d)


def test_empty_mesh():
    m = bt.Mesh(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint32))
    t = bt.build_bvh(m, device="cpu")
    assert t.stats.nodes == 0
    tt, p = t.trace(np.zeros((3, 3), np.float32), np.ones((3, 3), np.float32), device="cpu")
    assert np.all(p == -1) and np.all(np.isinf(tt))


def test_one_triangle_and_degenerates():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 2, 2]], np.float32)
    i = np.array([[0, 1, 2], [0, 0, 1], [3, 3, 3]], np.uint32)
    m = bt.Mesh(v, i)
    t = bt.build_bvh(m, device="cpu")
    r = check(t, m)
    assert r["reachable_prims"] == 1 and t.stats.nodes == 1
    tt, p = t.trace(np.array([[0.2, 0.2, 1]], np.float32), np.array([[0, 0, -1]], np.float32), device="cpu")
    assert p[0] == 0 and tt[0] == pytest.approx(1.0)


def test_coplanar_and_axis_aligned_rays():
    m = grid(40)
    t = bt.build_bvh(m, device="cpu")
    check(t, m)
    rng = np.random.default_rng(0)
    o = np.concatenate([rng.random((200, 2), dtype=np.float32), np.ones((200, 1), np.float32)], 1)
    d = np.tile(np.array([[0, 0, -1]], np.float32), (200, 1))
    assert_hits_equal(t, m, o, d)
    # rays in the plane along x (zero y and z direction components)
    o2 = np.stack([np.full(100, -1, np.float32), rng.random(100, dtype=np.float32), np.zeros(100, np.float32)], 1)
    d2 = np.tile(np.array([[1, 0, 0]], np.float32), (100, 1))
    assert_hits_equal(t, m, o2, d2)


def test_rays_from_inside(soup20k):
    rng = np.random.default_rng(1)
    o = (rng.random((300, 3), dtype=np.float32) * 10).astype(np.float32)
    d = rng.normal(size=(300, 3)).astype(np.float32)
    t = bt.build_bvh(soup20k, device="cpu")
    assert_hits_equal(t, soup20k, o, d)


def test_all_equal_centroids():
    # 50 identical triangles: no SAH split exists, forced middle splits.
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
    i = np.zeros((50, 3), np.uint32) + np.array([0, 1, 2], np.uint32)
    m = bt.Mesh(v, i)
    t = bt.build_bvh(m, device="cpu", max_leaf_size=4)
    r = check(t, m)
    assert r["max_leaf"] <= 4
    tt, p = t.trace(np.array([[0.2, 0.2, 1]], np.float32), np.array([[0, 0, -1]], np.float32), device="cpu")
    assert p[0] == 0


def test_save_load_roundtrip(tmp_path, soup20k):
    t = bt.build_bvh(soup20k, device="cpu")
    path = tmp_path / "t.bvh"
    t.save(path)
    u = bt.load_tree(path, mesh=soup20k)
    assert isinstance(u, bt.Bvh) and u.digest() == t.digest()
    assert u.sah_cost() == pytest.approx(t.sah_cost())


def test_device_arrays_need_cuda(soup20k):
    if "cuda" in devices():
        pytest.skip("a CUDA device is present: test_gpu_arrays.py covers device_arrays()")
    t = bt.build_bvh(soup20k, device="cpu")
    with pytest.raises(bt.Error, match="need a CUDA device"):
        t.device_arrays()
    with pytest.raises(bt.Error, match="need a CUDA device"):
        bt.build_kdtree(soup20k, device="cpu").device_arrays()


def test_bad_options(soup20k):
    with pytest.raises(bt.Error):
        bt.build_bvh(soup20k, device="cpu", bins=100)
    with pytest.raises(bt.Error):
        bt.build_bvh(soup20k, device="cpu", method="nope")


@pytest.mark.parametrize("name", shared_scenes())
def test_shared_scenes(name):
    m = bt.load_mesh(os.path.join(SCENES_DIR, name))
    a = bt.build_bvh(m, device="cpu")
    check(a, m)
    b = bt.build_bvh(m, device="cpu", out_of_core=True, memory_limit="8MB", splitting_nodes=256)
    assert a.digest() == b.digest()
    o, d = random_rays(m, 200, seed=11)
    assert_hits_equal(a, m, o, d)
    assert_hits_equal(a, m, o, d, any_hit=True)


@pytest.mark.parametrize("kind", ["soup", "terrain", "instances"])
def test_procedural_scenes(kind):
    m = bt.scene(kind, 20000)
    a = bt.build_bvh(m, device="cpu")
    check(a, m)
    b = bt.build_bvh(m, device="cpu", memory_limit="3MB", out_of_core=True, splitting_nodes=128)
    assert a.digest() == b.digest()
    o, d = random_rays(m, 200, seed=12)
    assert_hits_equal(a, m, o, d)


# Runs in CI (the 2M-triangle out-of-core case the brief asks for): about 30-60 s on 2 cores.
def test_two_million_out_of_core_under_tenth_of_aabbs():
    n = 2_000_000
    m = soup(n, seed=7, spread=100.0, size=0.5)
    limit = n * 24 // 12  # < 1/10 of the AABB bytes (24 B each)
    t = bt.build_bvh(m, device="cpu", memory_limit=limit)
    assert t.stats.out_of_core == 1
    assert t.stats.peak_bytes <= limit
    assert t.stats.phase1_on_host == 0 and t.stats.phase1_chunks > 10  # phase 1 too, within the bound
    assert t.stats.nodes > n // 8
    o, d = random_rays(m, 50, seed=13)
    assert_hits_equal(t, m, o, d)
