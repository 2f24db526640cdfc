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
