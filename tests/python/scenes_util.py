"""Scenes and kd-tree builds shared by test_pbfs.py and test_workers.py (imported as a plain
module: pytest puts this folder on sys.path, as for `from conftest import ...`)."""

import numpy as np
import pytest

import boundtree as bt


def soup(n, seed=0, size=0.03, slivers=0):
    rng = np.random.default_rng(seed)
    c = rng.random((n, 1, 3), dtype=np.float32)
    v = c + size * rng.random((n, 3, 3), dtype=np.float32)
    v[:, 0] = c[:, 0]
    if slivers:
        a = rng.random((slivers, 3), dtype=np.float32)
        b = rng.random((slivers, 3), dtype=np.float32)
        s = np.stack([a, b, b + np.float32([0.002, 0.002, 0.0])], axis=1)
        v = np.concatenate([v, s])
    v = v.reshape(-1, 3)
    return bt.Mesh(v, np.arange(len(v), dtype=np.uint32).reshape(-1, 3))


def build_kd(mesh, limit=None, **kw):
    """kd-tree on the CPU backend under memory bound `limit` (None: unbounded)."""
    return bt.build_kdtree(mesh, memory_limit=limit, device="cpu", **kw)


# Fixtures for a test module to import (`from scenes_util import full, mesh`): the 5000-
# triangle soup scene and its unbounded kd-tree, built once per module.
@pytest.fixture(scope="module")
def mesh():
    return bt.scene("soup", triangles=5000, seed=1)


@pytest.fixture(scope="module")
def full(mesh):
    return build_kd(mesh)
