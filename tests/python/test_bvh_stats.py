"""BVH build stats degenerate / empty_leaves / references, recomputed from the tree's nodes."""
import numpy as np
import pytest

import boundtree as bt
from conftest import devices


def recount(tree):
    """(leaves, empty_leaves, references, distinct ids, depth) walking nodes() from the root."""
    boxes, links = tree.nodes()
    prims = tree.prim_indices()
    leaves = empty = refs = depth = 0
    seen = set()
    stack = [(0, 1)] if len(links) else []
    while stack:
        node, d = stack.pop()
        depth = max(depth, d)
        first, count = (int(x) for x in links[node])
        if count == 0:  # inner node: children at first, first + 1
            stack += [(first, d + 1), (first + 1, d + 1)]
            continue
        leaves += 1
        refs += count
        seen.update(int(p) for p in prims[first:first + count])
    return leaves, empty, refs, len(seen), depth


def with_degenerates(mesh):
    """mesh plus 4 zero-area triangles: repeated index, all one vertex, collinear, a far repeat."""
    v0 = len(mesh.vertices)
    v = np.concatenate([mesh.vertices, np.float32([[0, 0, 0], [1, 1, 1], [2, 2, 2], [50, 50, 50]])])
    extra = np.uint32([[0, 0, 1], [v0 + 3, v0 + 3, v0 + 3], [v0, v0 + 1, v0 + 2], [v0 + 3, v0, v0 + 3]])
    return bt.Mesh(v, np.concatenate([mesh.indices.astype(np.uint32), extra]))


def assert_stats(tree, mesh):
    s = tree.stats
    for k in ("degenerate", "empty_leaves", "references"):
        assert k in s.as_dict(), k
    leaves, empty, refs, distinct, depth = recount(tree)
    expected_degenerate = mesh.validate()["degenerate"]
    assert s.leaves == leaves
    assert s.depth == depth
    assert s.sah_cost == pytest.approx(tree.sah_cost(), rel=1e-12)
    assert s.empty_leaves == empty == 0  # a BVH node with count 0 is an inner node
    assert s.references == refs
    assert s.degenerate == mesh.num_triangles - distinct == expected_degenerate
    assert s.references + s.degenerate == s.triangles == mesh.num_triangles
    assert 0 <= s.empty_leaves <= s.leaves


@pytest.fixture(scope="module")
def soup():
    return bt.scene("soup", 5000, seed=1)


@pytest.mark.parametrize("device", devices())
def test_bvh_stats_soup(soup, device):
    t = bt.build_bvh(soup, device=device)
    assert_stats(t, soup)
    assert t.stats.degenerate == soup.validate()["degenerate"]


def test_bvh_stats_of_a_tree_deeper_than_the_parallel_walks_top():
    # Enough leaves (> 4096) that the stats' walk hands whole subtrees to the host threads.
    m = bt.scene("terrain", 40_000)
    t = bt.build_bvh(m, device="cpu")
    assert t.stats.leaves > 4096
    assert_stats(t, m)


@pytest.mark.parametrize("device", devices())
def test_bvh_stats_with_degenerates(soup, device):
    m = with_degenerates(soup)
    base = soup.validate()["degenerate"]
    assert m.validate()["degenerate"] == base + 4
    t = bt.build_bvh(m, device=device)
    assert_stats(t, m)
    assert t.stats.degenerate == base + 4


def test_bvh_stats_reference_and_out_of_core(soup):
    m = with_degenerates(soup)
    ref = bt.build_bvh(m, device="cpu", method="reference")
    assert_stats(ref, m)
    ooc = bt.build_bvh(m, device="cpu", memory_limit="3MB", out_of_core=True, splitting_nodes=64)
    assert ooc.stats.out_of_core == 1
    assert_stats(ooc, m)
    inc = bt.build_bvh(m, device="cpu")
    for k in ("degenerate", "empty_leaves", "references", "leaves"):
        assert ooc.stats[k] == inc.stats[k], k
    # Both builds hand their reservation back inside build_ms, and say how long it took.
    for b in (ooc, inc):
        assert 0 <= b.stats["pool_release_ms"] <= b.stats["build_ms"]


def test_bvh_stats_empty_and_all_degenerate():
    empty = bt.Mesh(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint32))
    t = bt.build_bvh(empty, device="cpu")
    assert (t.stats.degenerate, t.stats.references, t.stats.empty_leaves, t.stats.leaves) == (0, 0, 0, 0)
    v = np.float32([[0, 0, 0], [1, 1, 1], [2, 2, 2]])
    flat = bt.Mesh(v, np.uint32([[0, 1, 2], [0, 0, 1], [2, 2, 2]]))
    for ooc in (False, True):
        t = bt.build_bvh(flat, device="cpu", out_of_core=ooc)
        assert t.stats.nodes == 0
        assert (t.stats.degenerate, t.stats.references, t.stats.leaves) == (3, 0, 0)
        assert len(t.prim_indices()) == 0, "no primitive ids for a tree without primitives"


def test_bvh_stats_survive_save_load(soup, tmp_path):
    m = with_degenerates(soup)
    t = bt.build_bvh(m, device="cpu")
    p = tmp_path / "bvh.bt"
    t.save(p)
    u = bt.load_tree(p, m)
    for k in ("degenerate", "empty_leaves", "references"):
        assert u.stats[k] == t.stats[k], k
