"""Meshes: NumPy-backed triangle meshes, file loaders and procedural scenes."""

from __future__ import annotations

import math
import numbers
import os

import numpy as np

from . import arrays
from ._native import load as _load_core

_core = _load_core()
from .errors import Error, InvalidMeshError


_UINT32_MAX = 2**32 - 1  # indices are stored as uint32
MAX_SCENE_TRIANGLES = 1_000_000_000  # the scene generators' own limit
_MAX_SEED = 2**64 - 1  # the generators' seeds are uint64


def _host_array(a, name):
    # Host DLPack producers (CuPy/PyTorch CPU arrays) become NumPy views; GPU arrays are
    # handled by _as_device_array.
    if isinstance(a, np.ndarray):
        return a
    if hasattr(a, "__dlpack__"):
        try:
            return np.from_dlpack(a)
        except (RuntimeError, BufferError, TypeError):
            return np.asarray(a.get() if hasattr(a, "get") else a.cpu())
    try:
        return np.asarray(a)
    except ValueError as e:  # ragged nested lists
        raise InvalidMeshError(f"{name} must have shape (N, 3): {e}") from None


def _check_shape(a, name):
    if len(a.shape) != 2 or a.shape[1] != 3:
        raise InvalidMeshError(f"{name} must have shape (N, 3), got {tuple(a.shape)}")


def _is_integer(x) -> bool:
    return isinstance(x, (int, np.integer)) and not isinstance(x, (bool, np.bool_))


def _real_or_none(x):
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, numbers.Real):
        return None
    try:
        return float(x)
    except OverflowError:
        return math.inf  # validate() reports it as a non-finite coordinate


def _as_vertices(vertices) -> np.ndarray:
    a = _host_array(vertices, "vertices")
    _check_shape(a, "vertices")
    kind = a.dtype.kind
    if kind == "O":
        # A cast would raise numpy's message (or turn None into NaN): name the vertex instead.
        f = np.frompyfunc(_real_or_none, 1, 1)(a)
        bad = np.vectorize(lambda x: x is None, otypes=[bool])(f)
        if bad.any():
            r, c = (int(k) for k in np.argwhere(bad)[0])
            raise InvalidMeshError(f"vertex {r} has coordinate {'xyz'[c]} = {a[r, c]!r}: "
                                   "vertices must be real numbers (float32)")
        a = f.astype(np.float64)
    elif kind not in "fiu":
        raise InvalidMeshError(f"vertices must be real numbers (float32), got {a.dtype}")
    return np.ascontiguousarray(a, dtype=np.float32)


def _outside_uint32(a) -> np.ndarray:
    """Mask of the entries of the integer array `a` that a cast to uint32 would wrap."""
    if a.dtype.kind == "O":
        return np.vectorize(lambda x: x < 0 or x > _UINT32_MAX, otypes=[bool])(a)
    if a.dtype.itemsize <= 4:
        return a < 0
    return (a < 0) | (a > _UINT32_MAX)


def _index_range_error(a) -> InvalidMeshError:
    """The error naming the first triangle of the (T, 3) integer array `a` with an index
    outside 0 .. 2^32 - 1 (there must be one)."""
    t, k = (int(x) for x in np.argwhere(_outside_uint32(a))[0])
    value = int(a[t, k])
    if value < 0:
        return InvalidMeshError(f"triangle {t} has a negative vertex index {value}")
    return InvalidMeshError(f"triangle {t} has vertex index {value}, above {_UINT32_MAX} "
                            "(indices are stored as uint32)")


def _as_indices(indices) -> np.ndarray:
    a = _host_array(indices, "indices")
    _check_shape(a, "indices")
    if a.dtype.kind == "O":
        # Python ints of any size: a cast would raise numpy's OverflowError, naming no triangle.
        ok = np.vectorize(_is_integer, otypes=[bool])(a)
        if not ok.all():
            t, k = (int(x) for x in np.argwhere(~ok)[0])
            raise InvalidMeshError(f"triangle {t} has vertex index {a[t, k]!r}: "
                                   "indices must be integers (int32 or uint32)")
        if a.size and _outside_uint32(a).any():
            raise _index_range_error(a)
        return np.ascontiguousarray(a.astype(np.int64), dtype=np.uint32)
    _check_index_dtype(a.dtype)
    # A cast to uint32 wraps: -1 and 2^32 + 1 would become valid-looking indices.
    if a.size and ((a.dtype.kind == "i" and a.min() < 0) or (a.dtype.itemsize > 4 and a.max() > _UINT32_MAX)):
        raise _index_range_error(a)
    return np.ascontiguousarray(a, dtype=np.uint32)


def _as_device_array(a, dtype, name):
    _check_shape(a, name)
    try:
        return arrays.to_device_dtype(a, dtype, name)
    except TypeError as e:
        raise InvalidMeshError(str(e)) from e


def _device_indices_out_of_range(indices, dt) -> bool:
    """Whether a GPU index array holds a value the uint32 conversion would wrap (checked by
    its own library on the GPU; a full host copy only where that library cannot compare)."""
    try:
        if dt.kind == "i" and bool((indices < 0).any()):
            return True
        return dt.itemsize > 4 and bool((indices > _UINT32_MAX).any())
    except (RuntimeError, TypeError):  # e.g. PyTorch comparisons of uint64 tensors
        host = arrays.to_host(indices)
        return bool(host.size) and ((dt.kind == "i" and host.min() < 0) or host.max() > _UINT32_MAX)


def _check_index_dtype(dtype):
    kind = dtype.kind
    if kind == "f":
        raise InvalidMeshError("indices must be integers (int32 or uint32), got floating point")
    if kind not in "iu":
        raise InvalidMeshError(f"indices must be integers (int32 or uint32), got {dtype}")


def _integer_in(value, name, lo, hi) -> int:
    """`value` (an int, or a float holding a whole number) as an int in lo .. hi, else an Error
    naming `name`: the native generators take uint64 and would raise a TypeError past it."""
    ok = isinstance(value, (int, np.integer, float, np.floating)) and not isinstance(value, (bool, np.bool_))
    if ok and isinstance(value, (float, np.floating)):
        ok = math.isfinite(value) and float(value).is_integer()
    if ok and lo <= int(value) <= hi:
        return int(value)
    raise Error(f"{name} must be an integer, at least {lo:,} and at most {hi:,}, got {value!r}")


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
            dt = np.dtype(str(indices.dtype).replace("torch.", ""))  # CuPy and torch dtypes
            _check_index_dtype(dt)
            if int(indices.shape[0]) and _device_indices_out_of_range(indices, dt):
                raise _index_range_error(arrays.to_host(indices).reshape(-1, 3))
            self.indices = _as_device_array(indices, "uint32", "indices")
            # The conversions ran on the stream current now; later calls may use another.
            arrays.synchronize(self.vertices)
            return
        self.device = None
        self.vertices = _as_vertices(vertices)
        self.indices = _as_indices(indices)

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
        """(lo, hi): float32 (3,) arrays in world units, the box of the triangles that have
        area (the ones trees hold, so it is a kd-tree's root cell, ``KdTree.bounds()``):
        vertices that only degenerate triangles use, or none at all, are left out. A mesh with
        no such triangle (empty or all degenerate) has the empty box, lo = +FLT_MAX and
        hi = -FLT_MAX on every axis (lo > hi), as its kd-tree's root cell has."""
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
    """A procedural scene of about ``triangles`` triangles (1 to 1,000,000,000), deterministic
    by ``seed`` (0 to 2^64 - 1)."""
    if name not in scene_names():
        raise Error(f"unknown scene '{name}' (choose from {', '.join(scene_names())})")
    triangles = _integer_in(triangles, "triangles", 1, MAX_SCENE_TRIANGLES)
    seed = _integer_in(seed, "seed", 0, _MAX_SEED)
    v, i = _core.make_scene(name, triangles, seed)
    return Mesh(v, i, name=f"{name}:{triangles}")


def _spec_number(text: str):
    """A TRIANGLES or SEED field: an int, or a float such as 2e6 (scene() checks it is whole)."""
    try:
        return int(text)
    except ValueError:
        return float(text)


def resolve_scene(spec: str) -> Mesh:
    """A mesh path, or NAME:TRIANGLES[:SEED] for a procedural scene (e.g. terrain:2000000)."""
    if os.path.exists(spec):
        return load_mesh(spec)
    parts = spec.split(":")
    if parts[0] in scene_names():
        usage = f"cannot read '{spec}': use NAME:TRIANGLES[:SEED], e.g. terrain:2000000"
        if len(parts) > 3:
            raise Error(f"{usage} (it has {len(parts) - 1} fields after the name)")
        try:
            tris = _spec_number(parts[1]) if len(parts) > 1 else 100_000
            seed = _spec_number(parts[2]) if len(parts) > 2 else 0
        except ValueError:
            raise Error(usage) from None
        try:
            tris = _integer_in(tris, "triangles", 1, MAX_SCENE_TRIANGLES)
            seed = _integer_in(seed, "seed", 0, _MAX_SEED)
        except Error as e:
            raise Error(f"'{spec}': {e}") from None
        return scene(parts[0], tris, seed)
    if os.sep in spec or os.path.splitext(spec)[1].lower() in (".obj", ".ply", ".stl", ".off"):
        raise InvalidMeshError(f"{spec}: no such file")
    raise Error(f"'{spec}' is neither a mesh file nor a scene name ({', '.join(scene_names())})")
