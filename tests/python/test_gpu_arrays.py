"""Zero-copy GPU arrays (run by scripts/gpu-check; skipped without a CUDA device and CuPy).

A mesh of CuPy (or PyTorch) CUDA arrays builds the same trees as the host mesh without being
uploaded; CUDA rays come back as CUDA hits equal to the host hits; validation of a GPU mesh
names the same triangle with the same message; host-only paths read a host copy.
"""

import os

import numpy as np
import pytest

import boundtree as bt
from conftest import SCENES_DIR, devices, random_rays

cupy = pytest.importorskip("cupy") if "cuda" in devices() else None
pytestmark = pytest.mark.skipif("cuda" not in devices(), reason="no CUDA device")

SCENE = "c3d_igea.ply"


def _host_mesh():
    path = os.path.join(SCENES_DIR, SCENE)
    if not os.path.exists(path):
        return bt.scene("terrain", triangles=50_000)
    return bt.load_mesh(path)


def _gpu_mesh(m):
    return bt.Mesh(cupy.asarray(m.vertices), cupy.asarray(m.indices.astype(np.int64)), name=m.name)


def test_gpu_mesh_builds_the_host_trees_without_upload():
    m = _host_mesh()
    g = _gpu_mesh(m)
    assert g.on_device and g.device == 0 and g.num_triangles == m.num_triangles
    assert g.validate()["degenerate"] == m.validate()["degenerate"]
    assert np.array_equal(g.bounds[0], m.bounds[0]) and np.array_equal(g.bounds[1], m.bounds[1])
    for build in (bt.build_kdtree, bt.build_bvh):
        host = build(m, device="cuda")
        dev = build(g, device="cuda")
        assert dev.digest() == host.digest()
        assert host.stats.scene_upload_bytes > 0
        assert dev.stats.scene_upload_bytes == 0
        # Host-only paths read the host copy: the CPU backend and the reference builder.
        assert build(g, device="cpu").digest() == host.digest()
        assert build(g, method="reference").digest() == build(m, method="reference").digest()


def test_gpu_mesh_under_a_bound_and_out_of_core():
    m = _host_mesh()
    g = _gpu_mesh(m)
    kd = bt.build_kdtree(m, device="cuda")
    bound = int(kd.stats.peak_bytes * 0.95)
    assert bt.build_kdtree(g, memory_limit=bound, device="cuda").digest() == kd.digest()
    bvh = bt.build_bvh(m, device="cuda")
    # 16 MB: phase 1 takes every primitive at once; 4 MB: a chunk at a time, reading the GPU
    # mesh in place.
    for limit, chunked in ((16 << 20, False), (4 << 20, True)):
        ooc = bt.build_bvh(g, memory_limit=limit, device="cuda", out_of_core=True)
        assert ooc.digest() == bvh.digest(), limit
        assert ooc.stats.peak_bytes <= limit
        assert (ooc.stats.phase1_chunks > 0) == chunked and ooc.stats.phase1_on_host == 0
        assert ooc.stats.scene_upload_bytes == 0


@pytest.mark.parametrize("tree", ["kd", "bvh", "bruteforce"])
def test_gpu_rays_give_gpu_hits_equal_to_host_hits(tree):
    m = _host_mesh()
    g = _gpu_mesh(m)
    org, d = random_rays(m, 50_000, seed=11)
    if tree == "bruteforce":
        trace = lambda mesh, o, dd, **kw: bt.trace_bruteforce(mesh, o, dd, device="cuda", **kw)  # noqa: E731
    else:
        t_host = (bt.build_kdtree if tree == "kd" else bt.build_bvh)(g, device="cuda")
        trace = lambda mesh, o, dd, **kw: t_host.trace(o, dd, device="cuda", mesh=mesh, **kw)  # noqa: E731
    for any_hit in (False, True):
        th, ph = trace(m, org, d, any_hit=any_hit)
        td, pd = trace(g, cupy.asarray(org), cupy.asarray(d), any_hit=any_hit)
        assert isinstance(td, cupy.ndarray) and isinstance(pd, cupy.ndarray)
        assert td.dtype == cupy.float32 and pd.dtype == cupy.int32
        assert np.array_equal(cupy.asnumpy(pd), ph) and np.array_equal(cupy.asnumpy(td), th)
        # Host rays against the GPU mesh: NumPy hits, same values.
        tm, pm = trace(g, org, d, any_hit=any_hit)
        assert isinstance(pm, np.ndarray) and np.array_equal(pm, ph)


def test_gpu_rays_on_a_non_default_stream_and_float64():
    m = _host_mesh()
    bvh = bt.build_bvh(m, device="cuda")
    org, d = random_rays(m, 20_000, seed=12)
    th, ph = bvh.trace(org, d, device="cuda")
    s = cupy.cuda.Stream(non_blocking=True)
    with s:
        o64 = cupy.asarray(org, dtype=cupy.float64)
        d64 = cupy.asarray(d, dtype=cupy.float64)
        td, pd = bvh.trace(o64, d64, device="cuda")
    assert np.array_equal(cupy.asnumpy(pd), ph)


def test_gpu_mesh_validation_names_the_same_triangle():
    m = bt.scene("terrain", triangles=5_000)
    v = m.vertices.copy()
    v[m.indices[1234, 1], 2] = np.nan
    with pytest.raises(bt.InvalidMeshError) as host_err:
        bt.Mesh(v, m.indices).validate()
    with pytest.raises(bt.InvalidMeshError) as dev_err:
        bt.Mesh(cupy.asarray(v), cupy.asarray(m.indices)).validate()
    assert str(dev_err.value) == str(host_err.value)
    i = m.indices.astype(np.int64)
    i[777, 2] = m.num_vertices + 5
    with pytest.raises(bt.InvalidMeshError, match="triangle 777 has vertex index"):
        bt.build_bvh(bt.Mesh(cupy.asarray(m.vertices), cupy.asarray(i)), device="cuda")
    i[700, 0] = -1
    with pytest.raises(bt.InvalidMeshError, match="triangle 700 has a negative vertex index"):
        bt.Mesh(cupy.asarray(m.vertices), cupy.asarray(i))


def test_gpu_rays_on_the_cpu_backend_are_refused():
    m = bt.scene("terrain", triangles=2_000)
    bvh = bt.build_bvh(m, device="cpu")
    org, d = random_rays(m, 100, seed=1)
    with pytest.raises(bt.Error, match="GPU memory"):
        bvh.trace(cupy.asarray(org), cupy.asarray(d), device="cpu")


def test_torch_tensors_build_and_trace_in_place():
    torch = pytest.importorskip("torch")
    if not torch.cuda.is_available():
        pytest.skip("torch without CUDA")
    m = _host_mesh()
    try:
        g = bt.Mesh(torch.from_numpy(m.vertices).cuda(), torch.from_numpy(m.indices.astype(np.int64)).cuda())
    except bt.InvalidMeshError as e:  # PyTorch without a uint32 view
        pytest.skip(str(e))
    kd = bt.build_kdtree(g, device="cuda")
    assert kd.digest() == bt.build_kdtree(m, device="cuda").digest()
    org, d = random_rays(m, 10_000, seed=13)
    th, ph = kd.trace(org, d, device="cuda")
    td, pd = kd.trace(torch.from_numpy(org).cuda(), torch.from_numpy(d).cuda(), device="cuda")
    assert isinstance(pd, torch.Tensor) and pd.is_cuda
    assert np.array_equal(pd.cpu().numpy(), ph)


@pytest.mark.parametrize("build", [bt.build_kdtree, bt.build_bvh])
def test_trees_stay_on_the_gpu_between_traces(build):
    m = _host_mesh()
    g = _gpu_mesh(m)
    tree = build(g, device="cuda")
    org, d = random_rays(m, 20_000, seed=14)
    o, dd = cupy.asarray(org), cupy.asarray(d)
    t1, p1 = tree.trace(o, dd, device="cuda")
    # The in-core BVH stays on the GPU after its build: its first trace uploads nothing.
    resident = build is bt.build_bvh
    if resident:
        assert tree.stats.tree_on_device == 1
    assert (tree.last_trace_stats["tree_upload_bytes"] == 0) == resident
    t2, p2 = tree.trace(o, dd, device="cuda")
    assert tree.last_trace_stats["tree_upload_bytes"] == 0
    assert tree.last_trace_stats["scene_upload_bytes"] == 0
    assert bool((p1 == p2).all()) and bool((t1 == t2).all())
    tree.release_device_copy()
    tree.trace(o, dd, device="cuda")
    assert tree.last_trace_stats["tree_upload_bytes"] > 0
    # The CPU backend traverses the host arrays: nothing is uploaded there.
    tree.trace(org, d, device="cpu")
    assert tree.last_trace_stats["tree_upload_bytes"] == 0


def test_in_core_bvh_stays_on_the_gpu_and_fetches_its_host_arrays_on_first_use():
    """The in-core CUDA build leaves its tree on the GPU (its own output, within the bound) and
    fetches the host arrays only when asked: the same arrays as the CPU build's, and after the
    build the device holds the tree's bytes, not the pool's."""
    m = bt.scene("terrain", 600_000, seed=6)
    cpu = bt.build_bvh(m, device="cpu")
    bound = int(bt.build_bvh(m, device="cuda").stats.peak_bytes * 1.02)  # the CUDA build's own peak (CUB scratch)
    cupy.get_default_memory_pool().free_all_blocks()
    free0 = cupy.cuda.runtime.memGetInfo()[0]
    g = bt.build_bvh(m, device="cuda", memory_limit=bound, out_of_core=False)
    assert g.stats.tree_on_device == 1 and g.stats.out_of_core == 0
    assert g.stats.peak_bytes <= bound
    held = free0 - cupy.cuda.runtime.memGetInfo()[0]  # the tree, not the pool (freed)
    tree_bytes = g.stats.nodes * 32 + m.num_triangles * 4
    assert held <= tree_bytes + (64 << 20), (held, tree_bytes)
    assert g.stats.sah_cost == cpu.stats.sah_cost  # stats need no fetch
    org, d = random_rays(m, 20_000, seed=16)
    t, p = g.trace(org, d, device="cuda")
    assert g.last_trace_stats["tree_upload_bytes"] == 0
    assert g.digest() == cpu.digest()  # the first host access fetches the arrays
    # Same code on both backends: the same node numbering and leaf order, not just the same tree.
    boxes, links = g.nodes()
    cboxes, clinks = cpu.nodes()
    assert np.array_equal(boxes, cboxes) and np.array_equal(links, clinks)
    assert np.array_equal(g.prim_indices(), cpu.prim_indices())
    tc, pc = cpu.trace(org, d, device="cpu")
    assert np.array_equal(p, pc)
    g.release_device_copy()
    assert g.digest() == cpu.digest()  # the host arrays outlive the GPU copy


def test_trace_falls_back_to_the_cpu_when_the_tree_does_not_fit_the_gpu():
    m = bt.scene("soup", triangles=400_000, seed=3)
    bvh = bt.build_bvh(m, device="cuda")
    org, d = random_rays(m, 5_000, seed=15)
    th, ph = bvh.trace(org, d, device="cuda")
    assert bvh.last_trace_stats["gpu_fallback"] == 0
    bvh.release_device_copy()
    need = int(bvh.last_trace_stats["tree_bytes"])
    pool = cupy.get_default_memory_pool()
    pool.free_all_blocks()
    free = cupy.cuda.runtime.memGetInfo()[0]
    hog = cupy.empty(max(0, free - need // 2), dtype=cupy.uint8)  # leaves less room than the tree needs
    try:
        if cupy.cuda.runtime.memGetInfo()[0] >= need:
            pytest.skip("could not take enough of the GPU's memory to leave less room than the tree")
        with pytest.raises(bt.MemoryLimitError, match="does not fit the device's free memory"):
            bvh.trace(org, d, device="cuda")
        t, p = bvh.trace(org, d)  # device="auto": traced on the CPU, and the stats say so
        assert bvh.last_trace_stats["gpu_fallback"] == 1
        assert bvh.last_trace_stats["backend"] == "cpu"
        assert bvh.last_trace_stats["gpu_needed_bytes"] == need
        assert np.array_equal(p, ph)
    finally:
        del hog
        pool.free_all_blocks()


@pytest.mark.parametrize("build", [bt.build_kdtree, bt.build_bvh])
def test_device_arrays_are_the_gpu_copy_zero_copy(build):
    """device_arrays() hands out the tree's GPU copy (the one its traces use) as
    __cuda_array_interface__ views: CuPy and PyTorch read them in place, their contents are
    the host arrays, and they outlive the tree and release_device_copy()."""
    m = bt.scene("terrain", 200_000, seed=7)
    tree = build(m, device="cuda")
    views = tree.device_arrays()
    host = (tree.nodes(), tree.leaf_indices()) if build is bt.build_kdtree else (*tree.nodes(), tree.prim_indices())
    assert len(views) == len(host)
    for v, h in zip(views, host):
        g = cupy.asarray(v)
        assert g.data.ptr == v.__cuda_array_interface__["data"][0]  # a view, not a copy
        assert g.shape == h.shape and np.array_equal(cupy.asnumpy(g), h)
    org, d = random_rays(m, 5_000, seed=17)
    tree.trace(org, d, device="cuda")
    assert tree.last_trace_stats["tree_upload_bytes"] == 0  # the same copy
    first = cupy.asarray(views[0])
    tree.release_device_copy()
    del tree
    assert np.array_equal(cupy.asnumpy(first), host[0])  # the views keep the memory alive
    try:
        import torch
    except ImportError:
        return
    if not hasattr(torch, "uint32"):  # before PyTorch 2.3
        return
    t = torch.as_tensor(views[-1], device="cuda")  # uint32: read back through int32 bits
    assert t.is_cuda and np.array_equal(t.cpu().view(torch.int32).numpy().view(np.uint32), host[-1])
