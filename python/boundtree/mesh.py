"""Meshes: NumPy-backed triangle meshes, file loaders and procedural scenes."""

from __future__ import annotations

import os

import numpy as np

from . import arrays
from ._native import load as _load_core

_core = _load_core()
from .errors import Error, InvalidMeshError


def _as_array(a, dtype, name):
    # Host DLPack producers (CuPy/PyTorch CPU arrays) become NumPy views; GPU arrays are
    # handled by _as_device_array.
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


def _as_device_array(a, dtype, name):
    if len(a.shape) != 2 or a.shape[1] != 3:
        raise InvalidMeshError(f"{name} must have shape (N, 3), got {tuple(a.shape)}")
    try:
        return arrays.to_device_dtype(a, dtype, name)
    except TypeError as e:
        raise InvalidMeshError(str(e)) from e


def _check_index_dtype(kind: str):
    if kind == "f":
        raise InvalidMeshError("indices must be integers (int32 or uint32), got floating point")


class Mesh:
    """A triangle mesh: ``vertices`` (V, 3) float32 and ``indices`` (T, 3) uint32.

    Arrays may be NumPy (or any host array) or CUDA arrays from CuPy or PyTorch (DLPack): a
    mesh of CUDA arrays stays on the GPU (``on_device``), and the CUDA backend builds and
    traces it in place, without a copy. Host-only work reads ``to_host()``."""

    def __init__(self, vertices, indices, name: str = "mesh"):
        dv, di = arrays.cuda_device_of(vertices), arrays.cuda_device_of(indices)
        self.name = name
        self._report = None
        self._host = None
        if dv is not None or di is not None:
            if dv != di:
                where = lambda d: "host memory" if d is None else f"cuda:{d}"  # noqa: E731
                raise InvalidMeshError(f"vertices are in {where(dv)} but indices in {where(di)}: "
                                       "pass both from the same place")
            self.device = dv
            self.vertices = _as_device_array(vertices, "float32", "vertices")
            kind = np.dtype(str(indices.dtype).replace("torch.", "")).kind  # CuPy and torch dtypes
            _check_index_dtype(kind)
            if kind == "i" and int(indices.shape[0]) and bool((indices < 0).any()):
                host = arrays.to_host(indices).reshape(-1, 3)
                t = int(np.argwhere(host < 0)[0][0])
                raise InvalidMeshError(f"triangle {t} has a negative vertex index {int(host[t].min())}")
            self.indices = _as_device_array(indices, "uint32", "indices")
            # The conversions ran on the stream current now; later calls may use another.
            arrays.synchronize(self.vertices)
            return
        self.device = None
        v = _as_array(vertices, np.float32, "vertices")
        raw_i = indices if isinstance(indices, np.ndarray) else np.asarray(indices)
        if raw_i.size and raw_i.dtype.kind == "i" and raw_i.min() < 0:
            t = int(np.argwhere(raw_i < 0)[0][0])
            raise InvalidMeshError(f"triangle {t} has a negative vertex index {int(raw_i.reshape(-1, 3)[t].min())}")
        _check_index_dtype(raw_i.dtype.kind)
        i = _as_array(raw_i, np.uint32, "indices")
        self.vertices = v
        self.indices = i

    @property
    def on_device(self) -> bool:
        """True when the arrays are in GPU memory (see the class docstring)."""
        return self.device is not None

    def readable_on(self, device: str) -> "Mesh":
        """This mesh as the backend `device` reads it: the host copy for 'cpu', else itself."""
        return self.to_host() if self.on_device and device == "cpu" else self

    def to_host(self) -> "Mesh":
        """This mesh with NumPy arrays: itself for a host mesh, else a host copy (made once)."""
        if not self.on_device:
            return self
        if self._host is None:
            arrays.synchronize(self.vertices)
            self._host = Mesh(arrays.to_host(self.vertices), arrays.to_host(self.indices), name=self.name)
        return self._host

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
            if self.on_device:
                arrays.synchronize(self.vertices)
            self._report = _core.validate_mesh(self.vertices, self.indices)
        return self._report

    @property
    def bounds(self):
        """(lo, hi): float32 (3,) arrays, the box of all vertices in world units."""
        r = self.validate()
        return np.array(r["bounds_lo"], np.float32), np.array(r["bounds_hi"], np.float32)

    def __repr__(self):
        where = f", device='cuda:{self.device}'" if self.on_device else ""
        return f"Mesh({self.name!r}, triangles={self.num_triangles}, vertices={self.num_vertices}{where})"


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
