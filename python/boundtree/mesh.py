"""Meshes: NumPy-backed triangle meshes, file loaders and procedural scenes."""

from __future__ import annotations

import os

import numpy as np

from ._native import load as _load_core

_core = _load_core()
from .errors import Error, InvalidMeshError


def _as_array(a, dtype, name):
    # DLPack producers (CuPy, PyTorch) are brought to host memory here; builders read host
    # arrays and upload them themselves.
    if not isinstance(a, np.ndarray):
        if hasattr(a, "__dlpack__"):
            try:
                a = np.from_dlpack(a)
            except (RuntimeError, BufferError, TypeError):
                a = np.asarray(a.get() if hasattr(a, "get") else a.cpu())
        else:
            a = np.asarray(a)
    if a.ndim != 2 or a.shape[1] != 3:
        raise InvalidMeshError(f"{name} must have shape (N, 3), got {a.shape}")
    return np.ascontiguousarray(a, dtype=dtype)


class Mesh:
    """A triangle mesh: ``vertices`` (V, 3) float32 and ``indices`` (T, 3) uint32."""

    def __init__(self, vertices, indices, name: str = "mesh"):
        v = _as_array(vertices, np.float32, "vertices")
        raw_i = indices if isinstance(indices, np.ndarray) else np.asarray(indices)
        if raw_i.size and raw_i.dtype.kind == "i" and raw_i.min() < 0:
            t = int(np.argwhere(raw_i < 0)[0][0])
            raise InvalidMeshError(f"triangle {t} has a negative vertex index {int(raw_i.reshape(-1, 3)[t].min())}")
        if raw_i.dtype.kind == "f":
            raise InvalidMeshError("indices must be integers (int32 or uint32), got floating point")
        i = _as_array(raw_i, np.uint32, "indices")
        self.vertices = v
        self.indices = i
        self.name = name
        self._report = None

    @property
    def num_triangles(self) -> int:
        """T, the number of triangles (degenerate ones included)."""
        return int(self.indices.shape[0])

    @property
    def num_vertices(self) -> int:
        """V, the number of vertices."""
        return int(self.vertices.shape[0])

    def validate(self) -> dict:
        """Checks indices and coordinates (raises InvalidMeshError); counts degenerate triangles."""
        if self._report is None:
            self._report = _core.validate_mesh(self.vertices, self.indices)
        return self._report

    @property
    def bounds(self):
        """(lo, hi): float32 (3,) arrays, the box of all vertices in world units."""
        r = self.validate()
        return np.array(r["bounds_lo"], np.float32), np.array(r["bounds_hi"], np.float32)

    def __repr__(self):
        return f"Mesh({self.name!r}, triangles={self.num_triangles}, vertices={self.num_vertices})"


def load_mesh(path) -> Mesh:
    """Loads an OBJ, PLY (ASCII/binary), STL (ASCII/binary) or OFF file."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise InvalidMeshError(f"{path}: no such file")
    v, i = _core.load_mesh(path)
    return Mesh(v, i, name=os.path.basename(path))


def scene_names():
    """Names of the procedural scenes scene() makes (terrain, instances, soup, slivers, ...)."""
    return list(_core.scene_names())


def scene(name: str, triangles: int = 100_000, seed: int = 0) -> Mesh:
    """A procedural scene of about ``triangles`` triangles, deterministic by ``seed``."""
    if name not in scene_names():
        raise Error(f"unknown scene '{name}' (choose from {', '.join(scene_names())})")
    if int(triangles) < 1:
        raise Error(f"triangles must be at least 1, got {triangles}")
    v, i = _core.make_scene(name, int(triangles), int(seed))
    return Mesh(v, i, name=f"{name}:{int(triangles)}")


def resolve_scene(spec: str) -> Mesh:
    """A mesh path, or NAME:TRIANGLES[:SEED] for a procedural scene (e.g. terrain:2000000)."""
    if os.path.exists(spec):
        return load_mesh(spec)
    parts = spec.split(":")
    if parts[0] in scene_names():
        try:
            tris = int(float(parts[1])) if len(parts) > 1 else 100_000
            seed = int(parts[2]) if len(parts) > 2 else 0
        except ValueError:
            raise Error(f"cannot read '{spec}': use NAME:TRIANGLES[:SEED], e.g. terrain:2000000") from None
        return scene(parts[0], tris, seed)
    if os.sep in spec or os.path.splitext(spec)[1].lower() in (".obj", ".ply", ".stl", ".off"):
        raise InvalidMeshError(f"{spec}: no such file")
    raise Error(f"'{spec}' is neither a mesh file nor a scene name ({', '.join(scene_names())})")
