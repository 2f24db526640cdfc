"""Meshes larger than host memory: arrays memory-mapped from .npy files are used in place (no
copy into the Mesh: its pages stay file-backed, which is what lets such a mesh exceed memory;
the resident sets of such builds are measured in the README, not here), and the trees equal
those of the same mesh in memory."""
import numpy as np
import pytest

import boundtree as bt


@pytest.fixture(scope="module")
def mapped(tmp_path_factory):
    d = tmp_path_factory.mktemp("memmap")
    m = bt.scene("soup", 30000, seed=3)
    np.save(d / "v.npy", m.vertices)
    np.save(d / "i.npy", m.indices)
    v = np.load(d / "v.npy", mmap_mode="r")
    i = np.load(d / "i.npy", mmap_mode="r")
    return m, v, i


def test_mesh_uses_mapped_arrays_in_place(mapped):
    _, v, i = mapped
    mm = bt.Mesh(v, i)
    assert np.shares_memory(mm.vertices, v) and np.shares_memory(mm.indices, i)


def test_trees_from_mapped_arrays_equal_in_memory_trees(mapped):
    m, v, i = mapped
    mm = bt.Mesh(v, i)
    assert bt.build_kdtree(mm, device="cpu").digest() == bt.build_kdtree(m, device="cpu").digest()
    ooc = bt.build_bvh(mm, device="cpu", memory_limit="2MB", out_of_core=True)
    assert ooc.stats["out_of_core"] == 1 and ooc.stats["batches"] > 1
    assert ooc.digest() == bt.build_bvh(m, device="cpu").digest()
