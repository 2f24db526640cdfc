"""boundtree: memory-bounded SAH kd-tree and BVH construction on the GPU (and CPU).

    import boundtree as bt
    mesh = bt.scene("terrain", triangles=200_000)
    kd = bt.build_kdtree(mesh, memory_limit="64MB")
    t, prim = kd.trace(origins, directions)
"""

from .errors import BackendError, Error, InvalidMeshError, MemoryLimitError
from .mesh import Mesh, load_mesh, resolve_scene, scene, scene_names
from .trees import Bvh, GpuArrayView, KdTree, build_bvh, build_kdtree, load_tree, parse_memory, trace_bruteforce
from .render import render
from .png import write_png
from .animate import animate
from .demo import demo
from ._native import load as _load_core

_core = _load_core()

__version__ = "0.1.0"


def backends():
    """Backends this build can run now: 'cpu' always, 'cuda' with a CUDA build and a GPU."""
    out = ["cpu"]
    if _core.cuda_backend_compiled() and _core.cuda_device_available():
        out.append("cuda")
    return out


def cuda_compiled() -> bool:
    """Whether this build contains the CUDA backend (a GPU may still be absent: see backends())."""
    return bool(_core.cuda_backend_compiled())


__all__ = [
    "Error", "InvalidMeshError", "MemoryLimitError", "BackendError",
    "Mesh", "load_mesh", "scene", "scene_names", "resolve_scene",
    "build_kdtree", "build_bvh", "load_tree", "KdTree", "Bvh", "GpuArrayView", "trace_bruteforce",
    "parse_memory", "backends", "cuda_compiled",
    "render", "write_png", "animate", "demo",
]
