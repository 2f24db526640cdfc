"""Inputs that once crashed, hung or gave wrong results: each is now a clear error or a right
answer (CPU backend; test_gpu.py covers the CUDA paths)."""

import struct

import numpy as np
import pytest

import boundtree as bt
from test_kdtree import assert_hits_match, assert_invariants

TRI = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)


def leaf_sizes(kd):
    word0 = np.asarray(kd.nodes())[:, 0]
    return (word0 >> 2)[(word0 & 3) == 3]


def down_rays(n, seed, lo=-0.1, hi=1.1, z=1.0):
    rng = np.random.default_rng(seed)
    o = np.column_stack([rng.uniform(lo, hi, n), rng.uniform(lo, hi, n), np.full(n, z)]).astype(np.float32)
    d = np.tile(np.array([[0, 0, -1]], np.float32), (n, 1))
    return o, d


# ---- kd-tree large nodes whose median splits separate nothing --------------------------------

@pytest.mark.parametrize("copies", [65, 1000])
def test_coincident_triangles_end_in_a_small_tree(copies):
    # Every median split copies all of them to both sides: before the stall rule the tree grew
    # to 2^depth leaves of all copies (1000 copies did not finish).
    m = bt.Mesh(TRI, np.tile(np.array([[0, 1, 2]], np.uint32), (copies, 1)))
    kd = bt.build_kdtree(m, device="cpu")
    assert kd.stats["references"] <= 8 * copies and kd.stats["nodes"] <= 64
    assert kd.stats["forced_leaves"] >= 1
    assert_invariants(kd, m)
    o, d = down_rays(500, seed=1)
    assert_hits_match(kd, m, o, d, "cpu")


def test_bundle_of_long_triangles_is_cut_across_after_a_stalled_split():
    # 96 long triangles along x around a thin cylinder: the cell's longest axis is x, and its
    # median cuts every triangle. The next split takes another axis and separates them.
    k = 48
    a = np.linspace(0, 2 * np.pi, k, endpoint=False)
    ring = np.column_stack([np.zeros(k), 0.01 * np.cos(a), 0.01 * np.sin(a)])
    v = np.concatenate([ring, ring + [10, 0, 0]]).astype(np.float32)
    tris = []
    for i in range(k):
        j = (i + 1) % k
        tris += [(i, j, k + j), (i, k + j, k + i)]
    m = bt.Mesh(v, np.array(tris, np.uint32))
    kd = bt.build_kdtree(m, device="cpu")
    assert leaf_sizes(kd).max() <= 64
    assert_invariants(kd, m)
    rng = np.random.default_rng(3)
    o = np.column_stack([rng.uniform(0, 10, 400), rng.uniform(-0.02, 0.02, 400), np.full(400, 1.0)]).astype(np.float32)
    d = np.tile(np.array([[0, 0, -1]], np.float32), (400, 1))
    assert_hits_match(kd, m, o, d, "cpu")


# ---- out-of-core BVH: the bound an error names works ------------------------------------------

@pytest.mark.parametrize("n", [100, 5000, 20000])
def test_out_of_core_required_bytes_is_a_bound_that_builds(n):
    m = bt.scene("soup", n)
    with pytest.raises(bt.MemoryLimitError) as e:
        bt.build_bvh(m, device="cpu", memory_limit=4096, out_of_core=True)
    need = e.value.required_bytes
    t = bt.build_bvh(m, device="cpu", memory_limit=need, out_of_core=True)
    assert t.stats.peak_bytes <= need
    assert t.digest() == bt.build_bvh(m, device="cpu").digest()

