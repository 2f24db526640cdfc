import os
import sys

import numpy as np
import pytest

# Run against the source tree's package when BOUNDTREE_CORE_PATH points at a built _core.
if os.environ.get("BOUNDTREE_CORE_PATH"):
    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "python"))

SCENES_DIR = os.environ.get(
    "BOUNDTREE_SCENES", os.path.join(os.path.dirname(__file__), "..", "..", "..", "shared", "scenes")
)


def shared_scenes():
    if not os.path.isdir(SCENES_DIR):
        return []
    return sorted(f for f in os.listdir(SCENES_DIR) if f.endswith((".obj", ".ply", ".stl", ".off")))


def gpu_available():
    import boundtree

    return "cuda" in boundtree.backends()


def devices():
    """Backends to test: cpu always; cuda where a GPU is present."""
    return ["cpu"] + (["cuda"] if gpu_available() else [])


def random_rays(mesh, n, seed=0):
    """Rays from points around and inside the scene's box toward random targets in it."""
    rng = np.random.default_rng(seed)
    lo, hi = mesh.bounds
    c = (lo + hi) / 2
    ext = np.maximum(hi - lo, 1e-3)
    org = c + (rng.random((n, 3), dtype=np.float32) - 0.5) * ext * 2.0
    tgt = lo + rng.random((n, 3), dtype=np.float32) * ext
    d = tgt - org
    d /= np.linalg.norm(d, axis=1, keepdims=True) + 1e-12
    return org.astype(np.float32), d.astype(np.float32)


def assert_any_hits_are_hits(mesh, o, d, t, prim, tmin=0.0, tmax=np.inf):
    """Every any-hit answer names a triangle the ray really crosses at the t returned, inside
    [tmin, tmax]: Moeller-Trumbore in float64 on the returned triangles (an oracle of its own,
    with margins for float32 that grow with the triangle's length / height ratio)."""
    hit = np.flatnonzero(prim >= 0)
    if hit.size == 0:
        return
    tri = np.asarray(mesh.indices)[prim[hit]].astype(np.int64)
    v = np.asarray(mesh.vertices, np.float64)
    a, b, c = v[tri[:, 0]], v[tri[:, 1]], v[tri[:, 2]]
    oo, dd = np.asarray(o, np.float64)[hit], np.asarray(d, np.float64)[hit]
    e1, e2 = b - a, c - a
    p = np.cross(dd, e2)
    det = np.einsum("ij,ij->i", e1, p)
    s = oo - a
    q = np.cross(s, e1)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.einsum("ij,ij->i", s, p) / det
        w = np.einsum("ij,ij->i", dd, q) / det
        t64 = np.einsum("ij,ij->i", e2, q) / det
    # Margins for float32 (the tracers' arithmetic): a few ulps of the coordinates, not of t (a
    # hit near the origin on a large triangle far from 0 has a small t and an absolute error of
    # the scene's magnitude), times the triangle's conditioning: on a sliver (long edges, tiny
    # area) float32 barycentrics and t drift by its length / height ratio.
    edge2 = np.max(np.stack([np.einsum("ij,ij->i", e, e) for e in (e1, e2, c - b)]), axis=0)
    area2 = np.linalg.norm(np.cross(e1, e2), axis=1)
    kappa = np.where(area2 > 0, edge2 / np.maximum(area2, 1e-300), np.inf)
    scale = np.max(np.abs(np.concatenate([a, b, c, oo], axis=1)), axis=1)
    eps = 1e-5 * kappa
    ok = (np.abs(det) > 0) & (u >= -eps) & (w >= -eps) & (u + w <= 1 + eps)
    ok &= np.abs(t64 - t[hit]) <= 1e-4 * np.abs(t64) + 1e-5 * scale * kappa
    ok &= (t[hit] >= tmin) & (t[hit] <= tmax)
    bad = hit[~ok]
    assert bad.size == 0, f"{bad.size}/{hit.size} any-hit answers are not hits, first ray {bad[0]}: prim {prim[bad[0]]} t {t[bad[0]]}"


def bvh_in_core_bound(mesh, **options):
    """The bound an in-core BVH build of `mesh` needs: the MemoryLimitError of a forced in-core
    build under a tiny bound names it."""
    import boundtree

    with pytest.raises(boundtree.MemoryLimitError) as e:
        boundtree.build_bvh(mesh, memory_limit="64KB", out_of_core=False, **options)
    return e.value.required_bytes


@pytest.fixture(scope="session")
def scenes_dir():
    return SCENES_DIR
