"""GPU checks (run by scripts/gpu-check; skipped without a CUDA device).

CUDA trees are bit-identical to CPU trees, PBFS keeps the tree under any bound on the GPU,
the bound holds by the device's own free-memory readings, and traces match brute force.
"""

import os

import numpy as np
import pytest

import boundtree as bt
from conftest import SCENES_DIR, assert_any_hits_are_hits, bvh_in_core_bound, devices, random_rays, shared_scenes

pytestmark = pytest.mark.skipif("cuda" not in devices(), reason="no CUDA device")

SCENES = shared_scenes()
# The shared meshes and three procedural scenes (NAME:TRIANGLES:SEED), as the issues ask.
PROCEDURAL = ["terrain:300000:1", "soup:200000:2", "slivers:200000:3"]


def _mesh(name):
    path = os.path.join(SCENES_DIR, name)
    return bt.load_mesh(path) if os.path.exists(path) else bt.resolve_scene(name)


def _device_free_bytes():
    """The device's own free-memory reading (cudaMemGetInfo through CuPy): a test that needs it
    is skipped, visibly, where CuPy is missing rather than passing without the check."""
    cupy = pytest.importorskip("cupy", reason="the device's free-memory readings need CuPy")
    return cupy.cuda.runtime.memGetInfo()[0]


def _free_memory_lows():
    """(readings, progress callback): the device's free memory, read at every progress report."""
    lows = []

    def progress(phase, fraction):
        f = _device_free_bytes()
        if f is not None:
            lows.append(f)

    return lows, progress


def _hits_match(t, p, tb, pb):
    same = p == pb
    tie = (~same) & np.isclose(t, tb, rtol=1e-5, atol=0) & (p >= 0) & (pb >= 0)
    return int(np.count_nonzero(~(same | tie)))


def _assert_traces_match_bruteforce(tree, m, rays, seed, label):
    """Closest hits equal brute force's (same triangle or same t at ties); any-hit finds a
    hit exactly where brute force does, and each one it names is a real hit at its t."""
    org, d = random_rays(m, rays, seed=seed)
    tb, pb = bt.trace_bruteforce(m, org, d, device="cuda")
    t, p = tree.trace(org, d, device="cuda")
    assert _hits_match(t, p, tb, pb) == 0, f"{label}: hits differ from brute force"
    ta, pa = tree.trace(org, d, device="cuda", any_hit=True)
    assert np.array_equal(pa >= 0, pb >= 0), f"{label}: any-hit disagreement"
    assert_any_hits_are_hits(m, org, d, ta, pa)


@pytest.mark.parametrize("scene", SCENES + PROCEDURAL)
def test_kdtree_cuda_equals_cpu_and_bruteforce(scene):
    m = _mesh(scene)
    g = bt.build_kdtree(m, device="cuda")
    c = bt.build_kdtree(m, device="cpu")
    assert g.digest() == c.digest(), f"{scene}: CUDA kd-tree differs from CPU kd-tree"
    assert g.stats.backend == "cuda"
    assert g.stats.sah_cost == pytest.approx(c.stats.sah_cost, rel=1e-12)
    for k in ("leaves", "empty_leaves", "depth", "nodes", "references"):  # summed by the kernels
        assert g.stats[k] == c.stats[k], k
    _assert_traces_match_bruteforce(g, m, 100_000, 7, f"{scene} kd-tree")


@pytest.mark.parametrize("scene", ["of_bullet.stl", "of_windAroundBuildings.ply", "terrain:300000:1"])
def test_kdtree_large_node_sah_bins_cuda_equals_cpu(scene):
    """The binned-SAH large-node split (option) gives the CPU tree on the GPU, under a bound too."""
    m = _mesh(scene)
    g = _sweep_bounds_on_gpu(m, (0.6,), f"{scene} (binned SAH)", large_node_sah_bins=16)
    c = bt.build_kdtree(m, device="cpu", large_node_sah_bins=16)
    assert g.digest() == c.digest(), f"{scene}: CUDA kd-tree (binned SAH) differs from CPU kd-tree"
    _assert_traces_match_bruteforce(g, m, 100_000, 8, f"{scene} kd-tree (binned SAH)")


@pytest.mark.parametrize("scene", SCENES + PROCEDURAL)
def test_bvh_cuda_equals_cpu_and_bruteforce(scene):
    m = _mesh(scene)
    g = bt.build_bvh(m, device="cuda")
    c = bt.build_bvh(m, device="cpu")
    assert g.digest() == c.digest(), f"{scene}: CUDA BVH differs from CPU BVH"
    assert g.stats.sah_cost == pytest.approx(c.stats.sah_cost, rel=1e-12)
    for k in ("leaves", "depth", "nodes", "references", "degenerate"):  # summed on the device
        assert g.stats[k] == c.stats[k], k
    _assert_traces_match_bruteforce(g, m, 100_000, 8, f"{scene} BVH")


@pytest.mark.parametrize("bins", [8, 48, 64])
def test_bvh_bins_cuda_equals_cpu(bins):
    """Other bin counts than the default 32: above 32 a warp's lane owns two bins of a small node."""
    m = bt.scene("instances", 300_000, seed=6)
    g = bt.build_bvh(m, device="cuda", bins=bins)
    c = bt.build_bvh(m, device="cpu", bins=bins)
    assert g.digest() == c.digest(), f"bins={bins}: CUDA BVH differs from CPU BVH"


def _sweep_bounds_on_gpu(m, fracs, label, **options):
    """Builds `m` (with kd-tree `options`) under each fraction of its unbounded peak (or, below
    the minimum, under the bound the error names): the unbounded tree, peak_bytes <= bound, and
    the device's own free-memory readings during the build within the bound plus the scene and
    the CUDA runtime's own small allocations. Returns the unbounded tree."""
    free0 = _device_free_bytes()
    unb = bt.build_kdtree(m, device="cuda", **options)
    scene_bytes = m.vertices.nbytes + m.indices.nbytes
    for frac in fracs:
        limit = int(unb.stats.peak_bytes * frac)
        lows, progress = _free_memory_lows()
        try:
            t = bt.build_kdtree(m, memory_limit=limit, device="cuda", progress=progress, **options)
        except bt.MemoryLimitError as e:
            assert e.required_bytes > limit
            limit = e.required_bytes
            t = bt.build_kdtree(m, memory_limit=limit, device="cuda", progress=progress, **options)
        assert t.digest() == unb.digest(), f"{label}: tree under {limit} B differs from the unbounded tree"
        assert t.stats.peak_bytes <= limit
        assert lows, f"{label}: no progress report read the device's free memory"
        used = free0 - min(lows)
        assert used <= limit + scene_bytes + (64 << 20), (label, used, limit)
    return unb


@pytest.mark.parametrize("name,tris", [("terrain", 400_000), ("instances", 300_000)])
def test_pbfs_sweep_on_gpu_same_tree_and_bound_holds(name, tris):
    _sweep_bounds_on_gpu(bt.scene(name, tris, seed=3), (0.75, 0.5, 1 / 3), name)


@pytest.mark.parametrize("scene", SCENES)
def test_pbfs_bounds_on_gpu_shared_scenes(scene):
    """Every shared scene under bounds below its unbounded peak, down to the smallest."""
    _sweep_bounds_on_gpu(_mesh(scene), (0.9, 0.5), scene)


# A 200k soup gave no rollback on the H100 (2026-12-17): on the CPU backend its smallest bound is
# 0.89 of its unbounded peak (terrain's 0.94), too little room for a frozen estimate to overrun a
# stage; the instanced scene does overrun on the CPU backend at 0.9.
@pytest.mark.parametrize("name,tris", [("soup", 20_000), ("instances", 200_000)])
def test_pbfs_rollback_on_gpu(name, tris):
    m = bt.scene(name, tris, seed=1)
    unb = bt.build_kdtree(m, device="cuda")
    rollbacks = 0
    for frac in (0.9, 2 / 3, 0.5, 0.4):
        bound = int(unb.stats.peak_bytes * frac)
        try:
            t = bt.build_kdtree(m, memory_limit=bound, device="cuda", small_root_overhead_bytes=1,
                                freeze_estimator=True)
        except bt.MemoryLimitError as e:
            if e.required_bytes <= bound:
                continue
            bound = e.required_bytes  # the smallest bound that works: the tightest stages
            t = bt.build_kdtree(m, memory_limit=bound, device="cuda", small_root_overhead_bytes=1,
                                freeze_estimator=True)
        assert t.digest() == unb.digest()
        assert t.stats.peak_bytes <= bound
        rollbacks += t.stats.rollbacks
    assert rollbacks > 0, "a frozen, far too small estimate never caused a rollback"


def test_bvh_out_of_core_on_gpu_equals_in_core():
    m = bt.scene("instances", 2_000_000, seed=2)
    inc = bt.build_bvh(m, device="cuda", out_of_core=False)
    bound = 2_000_000 * 24 // 12
    ooc = bt.build_bvh(m, device="cuda", memory_limit=bound, out_of_core=True)
    assert ooc.stats.out_of_core == 1
    assert ooc.stats.peak_bytes <= bound
    assert ooc.digest() == inc.digest()
    cpu = bt.build_bvh(m, device="cpu", out_of_core=False)
    assert cpu.digest() == inc.digest()
    # The out-of-core tree (in host memory, uploaded for the trace) against brute force.
    _assert_traces_match_bruteforce(ooc, m, 20_000, 9, "out-of-core BVH")


def test_bvh_out_of_core_chunked_phase1_on_gpu():
    """Primitives that do not fit the bound at once: phase 1 a chunk at a time on the GPU
    (vertices uploaded once, indices per chunk); the CPU in-core tree, the bound by the pool and
    by the device's own free-memory readings."""
    m = bt.scene("terrain", 3_000_000, seed=4)
    cpu = bt.build_bvh(m, device="cpu", out_of_core=False)
    bound = 48 << 20
    free0 = _device_free_bytes()
    lows, progress = _free_memory_lows()
    ooc = bt.build_bvh(m, device="cuda", memory_limit=bound, out_of_core=True, progress=progress)
    assert ooc.stats.phase1_chunks >= 3 and ooc.stats.phase1_on_host == 0
    assert ooc.stats.peak_bytes <= bound
    assert ooc.digest() == cpu.digest()
    assert lows, "no progress report read the device's free memory"
    assert free0 - min(lows) <= bound + m.vertices.nbytes + (64 << 20)


@pytest.mark.parametrize("k", [2, 9])
def test_bvh_in_core_shortfall_falls_back_on_gpu_within_the_bound(k):
    """An in-core build that runs out of its pool (injected) falls back to out of core: its
    output and pool are freed before the out-of-core pool is reserved, so the device's own
    free-memory readings stay within the bound; the tree is the in-core CPU tree."""
    m = bt.scene("terrain", 1_000_000, seed=7)
    cpu = bt.build_bvh(m, device="cpu", out_of_core=False)
    bound = bvh_in_core_bound(m, device="cuda")
    free0 = _device_free_bytes()
    lows, progress = _free_memory_lows()
    t = bt.build_bvh(m, device="cuda", memory_limit=bound, fail_incore_allocation=k, progress=progress)
    assert t.stats.out_of_core == 1 and t.stats.incore_fallback == 1
    assert t.stats.peak_bytes <= bound
    assert t.digest() == cpu.digest()
    assert lows, "no progress report read the device's free memory"
    assert free0 - min(lows) <= bound + m.vertices.nbytes + m.indices.nbytes + (64 << 20)


def test_bvh_out_of_core_overlap_on_gpu():
    """Transfers beside builds: same tree as the serial schedule, within the bound, every kind
    of span in the timeline. How much of the copying the builds hide (transfer_hidden_ms) is a
    speed, reported by Table 3 (bench/), not asserted here."""
    m = bt.scene("soup", 4_000_000, seed=5)
    bound = 64 << 20
    serial = bt.build_bvh(m, device="cuda", memory_limit=bound, out_of_core=True, overlap_transfers=False)
    ov = bt.build_bvh(m, device="cuda", memory_limit=bound, out_of_core=True)
    assert ov.stats.overlap_transfers == 1 and serial.stats.overlap_transfers == 0
    assert ov.digest() == serial.digest()
    assert ov.stats.peak_bytes <= bound
    assert ov.stats.batches >= 4
    assert ov.stats.pinned_staging == 1 and ov.stats.duplex_transfers == 1  # both stagings pinned
    assert "transfer_hidden_ms" in ov.stats  # reported (its size is a speed: Table 3)
    kinds = {e["what"] for e in ov.timeline()}
    assert {"phase1", "upload", "build", "download nodes", "download ids"} <= kinds


_DEFAULT_PATHS_SCRIPT = r"""
import numpy as np
import boundtree as bt
core = bt._core
before = core.cuda_thread_stack_bytes()
m = bt.scene("instances", 300_000, seed=3)
rng = np.random.default_rng(1)
lo, hi = m.bounds
org = (lo + (hi - lo) * rng.random((20_000, 3))).astype(np.float32)
d = rng.standard_normal((20_000, 3)).astype(np.float32)
kd = bt.build_kdtree(m, device="cuda")
try:
    bounded = bt.build_kdtree(m, device="cuda", memory_limit=int(kd.stats.peak_bytes * 0.8))
except bt.MemoryLimitError as e:
    bounded = bt.build_kdtree(m, device="cuda", memory_limit=e.required_bytes)
bvh = bt.build_bvh(m, device="cuda")
ooc = bt.build_bvh(m, device="cuda", memory_limit=8 << 20, out_of_core=True)
for tree in (kd, bounded, bvh, ooc):
    tree.trace(org, d, device="cuda")
    tree.trace(org, d, device="cuda", any_hit=True)
    bt.render(tree, m, width=64, height=64, device="cuda", ao_samples=2)
bt.build_bvh(m, device="cuda", bins=64)
bt.trace_bruteforce(m, org[:1000], d[:1000], device="cuda")
print("STACK", before, core.cuda_thread_stack_bytes())
"""


def test_default_paths_keep_the_driver_stack():
    """A kernel whose local frame exceeds the per-thread stack makes the driver grow its
    local-memory reservation for every resident thread, outside the pool, for the rest of the
    process (some 270k threads on an H100: each extra KB is 270 MB). Builds (kd-tree unbounded
    and bounded, BVH in core and out of core), traces and renders with default options must
    leave it as it was. A fresh process: other tests (the one-thread twins) may have grown it."""
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", _DEFAULT_PATHS_SCRIPT], capture_output=True, text=True,
                         env=os.environ.copy(), timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    line = [x for x in out.stdout.splitlines() if x.startswith("STACK")][-1]
    before, after = (int(v) for v in line.split()[1:])
    assert before > 0
    assert after == before, f"the driver's per-thread stack grew from {before} to {after} bytes"


@pytest.mark.parametrize("name", ["c3d_igea.ply", "of_motorBike.obj"])
def test_warp_kernels_and_their_one_thread_twins_agree(name, monkeypatch):
    """BOUNDTREE_WARP_KERNELS=0 runs the one-thread twins of the GPU's warp kernels (kd
    candidates and SAH, BVH small nodes): both give the CPU tree, so a mismatch points at one."""
    if not os.path.exists(os.path.join(SCENES_DIR, name)):
        pytest.skip("shared scene missing")
    m = _mesh(name)
    cpu = (bt.build_kdtree(m, device="cpu").digest(), bt.build_bvh(m, device="cpu").digest())
    warp = (bt.build_kdtree(m, device="cuda").digest(), bt.build_bvh(m, device="cuda").digest())
    monkeypatch.setenv("BOUNDTREE_WARP_KERNELS", "0")
    twins = (bt.build_kdtree(m, device="cuda").digest(), bt.build_bvh(m, device="cuda").digest())
    assert twins == cpu, "one-thread twins on the GPU differ from the CPU"
    assert warp == cpu, "warp kernels differ from the CPU (the twins agree)"


def test_gpu_traces_check_indices_and_keep_hits_at_large_coordinates():
    """The CUDA side of test_robustness.py: a trace checks the indices it reads on the GPU,
    T overflowing float falls back to double, a t that is not finite is a miss, and the stall
    rule's trees (coincident triangles) are the CPU's."""
    tri = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.5]], np.float32)
    idx = np.array([[0, 1, 2]], np.uint32)
    m = bt.Mesh(tri * np.float32(1e13), idx)
    o = np.array([[0.25, 0.25, 1.0]], np.float32) * np.float32(1e13)
    d = np.array([[0, 0, -1]], np.float32)
    for tree in (bt.build_kdtree(m, device="cuda"), bt.build_bvh(m, device="cuda")):
        t, prim = tree.trace(o, d, device="cuda")
        assert prim[0] == 0 and t[0] == pytest.approx(1e13 * 0.875, rel=1e-5)
        t, prim = tree.trace(o, d * np.float32(1e-42), device="cuda")
        assert prim[0] == -1 and t[0] == np.inf
    kd = bt.build_kdtree(m, device="cuda")
    idx[0, 2] = 2**31
    with pytest.raises(bt.InvalidMeshError, match="triangle 0 has vertex index 2147483648"):
        kd.trace(o, d, device="cuda")
    copies = bt.Mesh(tri, np.zeros((1000, 3), np.uint32) + np.array([0, 1, 2], np.uint32))
    assert bt.build_kdtree(copies, device="cuda").digest() == bt.build_kdtree(copies, device="cpu").digest()
