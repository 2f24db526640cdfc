"""Both trees' trace calls report tree_bytes (what they upload, and what the CUDA backend
checks against the device's free memory before the upload)."""
import numpy as np
import pytest

import boundtree as bt
from conftest import devices, random_rays


@pytest.fixture(scope="module")
def mesh():
    return bt.scene("soup", 3000, seed=2)


@pytest.mark.parametrize("device", devices())
def test_kd_trace_reports_tree_bytes(mesh, device):
    kd = bt.build_kdtree(mesh, device="cpu")
    o, d = random_rays(mesh, 200, seed=4)
    kd.trace(o, d, device=device)
    s = kd.last_trace_stats
    assert s["tree_bytes"] == kd.nodes().nbytes + kd.leaf_indices().nbytes
    assert s["tree_bytes"] > 0


@pytest.mark.parametrize("device", devices())
def test_bvh_trace_reports_tree_bytes(mesh, device):
    t = bt.build_bvh(mesh, device="cpu")
    o, d = random_rays(mesh, 200, seed=4)
    t.trace(o, d, device=device)
    boxes, links = t.nodes()
    assert t.last_trace_stats["tree_bytes"] == boxes.nbytes + links.nbytes + t.prim_indices().nbytes


def test_trace_empty_kd_tree_bytes():
    empty = bt.Mesh(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint32))
    kd = bt.build_kdtree(empty, device="cpu")
    _, prim = kd.trace(np.zeros((2, 3), np.float32), np.ones((2, 3), np.float32), device="cpu")
    assert (prim == -1).all()
    assert kd.last_trace_stats["tree_bytes"] == kd.nodes().nbytes + kd.leaf_indices().nbytes
