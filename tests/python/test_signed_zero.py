"""Signed zeros must not reach the trees: fminf/fmaxf of -0 and +0 may return either, and the
CPU and the GPU choose differently, so a -0 in a box would make CUDA and CPU trees differ."""

import numpy as np

import boundtree as bt


def mesh_with_negative_zeros():
    rng = np.random.default_rng(5)
    v = rng.random((3000, 3), dtype=np.float32) - 0.5
    v[::7, 0] = -0.0
    v[1::7, 1] = -0.0
    v[2::7, 2] = 0.0
    i = rng.integers(0, len(v), (4000, 3)).astype(np.uint32)
    return bt.Mesh(v, i)


def no_negative_zero(a):
    a = np.asarray(a, dtype=np.float32)
    return not np.any((a == 0) & np.signbit(a))


def test_bvh_boxes_have_no_negative_zero():
    m = mesh_with_negative_zeros()
    boxes, _ = bt.build_bvh(m, device="cpu").nodes()
    assert no_negative_zero(boxes)


def test_kdtree_splits_and_bounds_have_no_negative_zero():
    m = mesh_with_negative_zeros()
    t = bt.build_kdtree(m, device="cpu")
    nodes = t.nodes()
    inner = (nodes[:, 0] & 3) != 3
    splits = nodes[inner, 1].view(np.float32)
    assert no_negative_zero(splits)
    lo, hi = t.bounds()
    assert no_negative_zero(lo) and no_negative_zero(hi)
