"""Building, tracing, saving and loading kd-trees and BVHs."""

from __future__ import annotations

import dataclasses
import keyword
import math
import numbers
import os
import re

import numpy as np

from . import arrays
from ._native import load as _load_core

_core = _load_core()
from .errors import Error
from .mesh import Mesh


_MAX_BYTES = 2**63 - 1  # past any machine; the native options read byte counts as int64


def _round_bytes(x: float) -> int:
    # Half away from zero, as the string parser's llround: 1.5 and '1.5' are both 2 bytes.
    n = math.floor(x)
    return n + 1 if x - n >= 0.5 else n


def parse_memory(limit) -> int:
    """A memory bound in bytes: None, 'none' or 'unbounded' -> 0 (unbounded); an int or float
    is a number of bytes (rounded to the nearest byte, at least 1, at most 2^63 - 1); a string
    is a number with an optional binary unit, B, KB/KiB, MB/MiB, GB/GiB or TB/TiB (KB = 1024
    bytes), e.g. '256MB', '1.5GiB', '1000000', rounded the same way."""
    if limit is None:
        return 0
    if isinstance(limit, (bool, np.bool_)):
        raise Error(f"memory_limit must be None, a number of bytes or a string like '256MB', got {limit!r}")
    if isinstance(limit, (int, np.integer)):
        value = int(limit)
        if value < 0:
            raise Error(f"memory_limit must be a positive number of bytes, got {value}")
        if value == 0:
            raise Error("memory_limit of 0 bytes cannot hold any tree (use None for unbounded)")
    elif isinstance(limit, (float, np.floating)):
        if not math.isfinite(limit) or limit <= 0:
            raise Error(f"memory_limit must be a positive number of bytes, got {limit}")
        if limit > _MAX_BYTES:  # before rounding: floor of 1e300 is an int of 300 digits
            raise Error(f"memory_limit of {limit} bytes is too large (at most 2^63 - 1 bytes)")
        value = _round_bytes(float(limit))
        if value == 0:
            raise Error(f"memory_limit of {limit} bytes rounds to 0 bytes, which cannot hold any tree "
                        "(use None for unbounded)")
    elif isinstance(limit, str):
        text = limit.strip()
        if not text:
            raise Error("memory_limit is an empty string: give a size such as '256MB' (None or 'none' for unbounded)")
        if text.startswith("-"):
            raise Error(f"memory_limit must be a positive size, got '{limit}'")
        value = _core.parse_bytes(limit)
        if value == 0 and text.lower() not in ("none", "unbounded"):
            raise Error(f"memory_limit '{limit}' is 0 bytes (rounded to the nearest byte), which cannot hold any "
                        "tree (use None for unbounded)")
        return value
    else:
        raise Error(f"memory_limit must be None, an int (bytes) or a string like '256MB', got {type(limit).__name__}")
    if value > _MAX_BYTES:
        raise Error(f"memory_limit of {limit} bytes is too large (at most 2^63 - 1 bytes)")
    return value


def _stats_dataclass(name: str, values: dict):
    cls = dataclasses.make_dataclass(
        name,
        [(k, type(v), dataclasses.field(default=v)) for k, v in values.items()],
        namespace={
            "__getitem__": lambda self, k: getattr(self, k),
            "__contains__": lambda self, k: hasattr(self, k),
            "get": lambda self, k, d=None: getattr(self, k, d),
            "keys": lambda self: [f.name for f in dataclasses.fields(self)],
            # A mapping's iteration (keys), so `for k in stats`, `dict(stats)` and `len(stats)`
            # work; without it Python would fall back to __getitem__ with 0, 1, ...
            "__iter__": lambda self: iter(f.name for f in dataclasses.fields(self)),
            "__len__": lambda self: len(dataclasses.fields(self)),
            "items": lambda self: [(f.name, getattr(self, f.name)) for f in dataclasses.fields(self)],
            "values": lambda self: [getattr(self, f.name) for f in dataclasses.fields(self)],
            "as_dict": lambda self: dataclasses.asdict(self),
        },
        frozen=True,
    )
    return cls()


def stats_object(name: str, values: dict):
    """Build statistics as a (frozen) dataclass that also reads like a mapping."""
    clean = {}
    for k, v in values.items():
        if isinstance(v, float) and v.is_integer() and not k.endswith(("_ms", "_s", "cost", "ratio", "factor")):
            v = int(v)
        field = re.sub(r"\W+", "_", k).strip("_") or "value"
        if field[0].isdigit() or keyword.iskeyword(field):
            field = "_" + field
        while field in clean:
            field += "_"
        clean[field] = v
    return _stats_dataclass(name, clean)


def _ray_array(a, name, on_gpu: bool):
    """One of origins/directions as (N, 3) float32: a NumPy array, or for GPU input an array
    of its own library."""
    if not on_gpu:
        try:
            a = np.asarray(a)
        except ValueError as e:  # ragged nested lists
            raise Error(f"{name} must have shape (N, 3): {e}") from None
    shape = tuple(int(n) for n in a.shape)
    # reshape(-1, 3) alone would read (3, 2) as two rays and flatten (1, N, 3).
    if shape == (3,):
        a = a.reshape(1, 3)
    elif len(shape) != 2 or shape[1] != 3:
        raise Error(f"{name} must have shape (N, 3), or (3,) for one ray, got {shape}")
    return arrays.to_device_dtype(a, "float32", name) if on_gpu else np.ascontiguousarray(a, dtype=np.float32)


def _rays(origins, directions):
    """(origins, directions) as (N, 3) float32 C-contiguous arrays: NumPy for host input, the
    same library's CUDA arrays for GPU input (never moved between the two). Each is (N, 3),
    or (3,) for one ray."""
    do, dd = arrays.cuda_device_of(origins), arrays.cuda_device_of(directions)
    if (do is not None or dd is not None) and do != dd:
        raise Error("origins and directions must both be host arrays or both GPU arrays on one device")
    on_gpu = do is not None
    o, d = _ray_array(origins, "origins", on_gpu), _ray_array(directions, "directions", on_gpu)
    if tuple(o.shape) != tuple(d.shape):
        raise Error(f"origins {tuple(o.shape)} and directions {tuple(d.shape)} must have the same shape (N, 3)")
    return o, d


def _ray_bound(x, name) -> float:
    # float(None) is a bare TypeError; NaN is refused natively, with a message of its own.
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, numbers.Real):
        raise Error(f"{name} must be a real number, got {x!r}")
    return float(x)


def _trace_call(fn, mesh: Mesh, origins, directions, tmin, tmax, any_hit, device):
    """Runs a native trace: host rays give NumPy hits; GPU rays give hits in GPU arrays of
    their own library (written in place, no copies). A GPU mesh traced on the CPU backend
    reads its host copy."""
    # bool('no') is True: only a real bool says which search is meant.
    if not isinstance(any_hit, (bool, np.bool_)):
        raise Error(f"any_hit must be True or False, got {any_hit!r}")
    device = _device_string(device)
    tmin, tmax = _ray_bound(tmin, "tmin"), _ray_bound(tmax, "tmax")
    o, d = _rays(origins, directions)
    mesh.validate()  # an index past the vertices would be read out of bounds; cached per Mesh
    m = mesh.readable_on(device)
    if arrays.cuda_device_of(o) is None:
        if m.on_device:
            arrays.synchronize(m.vertices)
        return fn(m.vertices, m.indices, o, d, float(tmin), float(tmax), bool(any_hit), device)
    n = int(o.shape[0])
    try:
        out_t, out_prim = arrays.empty(o, n, "float32"), arrays.empty(o, n, "int32")
    except TypeError as e:
        raise Error(str(e)) from e
    arrays.synchronize(o)
    _, _, stats = fn(m.vertices, m.indices, o, d, float(tmin), float(tmax), bool(any_hit), device, out_t, out_prim)
    return out_t, out_prim, stats


def trace_bruteforce(mesh: Mesh, origins, directions, tmin=0.0, tmax=math.inf, device="auto", any_hit=False):
    """Every ray against every triangle (the oracle; small scenes only).

    origins, directions: (N, 3) arrays (float32), or (3,) for one ray. A ray's points are
    origin + t * direction for tmin <= t <= tmax (default 0 .. inf; t is in units of the
    direction's length, which need not be 1). any_hit=False (default) finds the closest hit,
    ties going to the smaller triangle id; any_hit=True (a bool) stops at the first hit
    found. device: 'auto' (default: a GPU if present), 'cpu' or 'cuda'. Returns (t float32 (N,), prim int32 (N,)); a miss has
    prim -1 and t inf. Rays given as CUDA arrays (CuPy, PyTorch) are read in place and the
    hits come back as CUDA arrays of the same library."""
    mesh.validate()
    t, prim, _ = _trace_call(_core.trace_bruteforce, mesh, origins, directions, tmin, tmax, any_hit, device)
    return t, prim


class GpuArrayView:
    """A zero-copy, read-only view of GPU memory a tree's GPU copy owns, exposed through
    ``__cuda_array_interface__`` (version 3): ``cupy.asarray(view)``,
    ``torch.as_tensor(view, device="cuda")`` and ``numba.cuda.as_cuda_array(view)`` read it in
    place. The view (and arrays made from it) keeps the memory alive; do not write to it,
    traces of the tree read the same memory."""

    def __init__(self, ptr, shape, typestr, strides, device, keep):
        self.device = device
        self._keep = keep
        self.__cuda_array_interface__ = {"shape": tuple(shape), "typestr": typestr, "data": (int(ptr), False),
                                         "strides": tuple(strides), "version": 3, "stream": None}

    @property
    def shape(self):
        return self.__cuda_array_interface__["shape"]

    def __repr__(self):
        cai = self.__cuda_array_interface__
        return f"GpuArrayView(shape={cai['shape']}, typestr={cai['typestr']!r}, device={self.device})"


class _Tree:
    _kind = "tree"

    def __init__(self, native, mesh: Mesh | None):
        self._native = native
        self.mesh = mesh
        self._stats = None

    @property
    def stats(self):
        """Build statistics, read as attributes or like a mapping. Both trees have backend,
        triangles, nodes, leaves, depth, sah_cost, build_ms (milliseconds), peak_bytes (the
        build's pool high-water mark) and memory_limit (bytes, as asked; 0 = unbounded, and 0
        for both in method='reference' builds, which use plain host memory). The kd-tree adds
        reserved_bytes: what its pool reserved (the bound, or for an unbounded build the sized
        first try, or all the backend can give when that did not suffice). sah_cost, leaves
        and depth are summed by the builder as it finishes nodes, in exact fixed point: the
        same for a tree however it was scheduled (any bound, rollbacks, thread count), and
        equal to sah_cost() up to the last bits of a float sum. Phase timers (ms): upload_ms,
        reserve_ms, copy_out_ms (the tree into host memory), output_shrink_ms (an in-core BVH
        built on CUDA: its node array cut to size on the GPU, where it stays), pool_release_ms
        (a BVH build's reservation handed back before it returns) and the builders' own. The
        BVH adds tree_on_device: 1 where the build left the tree on the GPU (in-core on CUDA),
        its host arrays (nodes(), prim_indices(), digest(), save()) then fetched on first use."""
        if self._stats is None:
            self._stats = stats_object(type(self).__name__ + "Stats", self._native.stats)
        return self._stats

    def digest(self) -> str:
        """Hash of a canonical serialisation: equal trees have equal digests."""
        return self._native.digest()

    def sah_cost(self) -> float:
        """SAH cost recomputed from the finished tree."""
        return self._native.sah_cost()

    def trace(self, origins, directions, tmin=0.0, tmax=math.inf, any_hit=False, device="auto", mesh=None):
        """Closest (or any) hit per ray through this tree, as trace_bruteforce (same
        arguments and defaults: tmin=0, tmax=inf, any_hit=False, device='auto'). mesh: the
        mesh the tree was built over (default: the one it was built or loaded with). Returns
        (t float32 (N,), prim int32 (N,)); a miss has prim -1 and t inf. Timing stats of
        the call are kept in ``last_trace_stats``. GPU rays (CuPy, PyTorch CUDA arrays) give
        GPU hits, and a GPU mesh is not uploaded: see boundtree.arrays. On CUDA the first trace
        uploads the tree and keeps it on the GPU for later traces (``tree_upload_bytes`` in
        the stats is 0 then) until the tree is freed or release_device_copy() is called; an
        in-core BVH built on CUDA starts on the GPU (its first trace uploads nothing)."""
        m = mesh or self.mesh
        if m is None:
            raise Error("this tree was loaded without its mesh: pass mesh=... to trace")
        t, prim, stats = _trace_call(self._native.trace, m, origins, directions, tmin, tmax, any_hit, device)
        self.last_trace_stats = stats
        return t, prim

    def release_device_copy(self):
        """Frees the GPU copy that tracing (or a CUDA BVH build) keeps; a tree still only on the
        GPU fetches its host arrays first. The next GPU trace uploads the tree again."""
        self._native.release_device_copy()

    def save(self, path):
        """Writes the tree (without its mesh) to ``path``; read it back with load_tree."""
        self._native.save(os.fspath(path))

    def __repr__(self):
        s = self._native.stats
        return f"{type(self).__name__}(triangles={self._native.num_triangles}, nodes={int(s.get('nodes', 0))}, backend={s.get('backend')})"


class KdTree(_Tree):
    """An SAH kd-tree (nodes in construction order)."""

    def nodes(self):
        """The nodes as a (nodes, 2) uint32 array in construction order (root at 0): word0's
        low 2 bits are the split axis (3 = leaf) and its upper 30 bits the left child (inner)
        or triangle count (leaf); word1 is the split plane's float bits (inner) or the first
        entry in leaf_indices() (leaf)."""
        return self._native.nodes()

    def leaf_indices(self):
        """Triangle ids of all leaves (uint32), each leaf a contiguous range."""
        return self._native.leaf_indices()

    def bounds(self):
        """The root cell as ((lo x, y, z), (hi x, y, z)), world units."""
        return self._native.bounds()

    def device_arrays(self):
        """The tree's GPU copy for your own CUDA kernels, zero-copy: (nodes (nodes, 2) uint32 as
        nodes(), leaf_indices (n,) uint32), as GpuArrayView objects (cupy.asarray(v),
        torch.as_tensor(v, device="cuda")). Uploads the tree once if it has no GPU copy yet (as
        its first CUDA trace would). Raises boundtree.Error without a CUDA device."""
        dev, nodes, nn, nbytes, idx, ni, keep = self._native.device_arrays()
        return (GpuArrayView(nodes, (nn, 2), "<u4", (nbytes, 4), dev, keep),
                GpuArrayView(idx, (ni,), "<u4", (4,), dev, keep))


class Bvh(_Tree):
    """A binary BVH."""

    def nodes(self):
        """The nodes as (boxes float32 (nodes, 6): lo xyz then hi xyz in world units,
        links uint32 (nodes, 2): (first, count)), root at 0. Inner nodes have count 0 and
        their children at first and first + 1; leaves hold prim_indices()[first:first+count]."""
        return self._native.nodes()

    def prim_indices(self):
        """Triangle ids (uint32) that leaves index into."""
        return self._native.prim_indices()

    def device_arrays(self):
        """The tree's GPU copy for your own CUDA kernels, zero-copy: (boxes (nodes, 6) float32,
        links (nodes, 2) uint32, prim_indices (n,) uint32) as nodes() and prim_indices() lay them
        out, as GpuArrayView objects (cupy.asarray(v), torch.as_tensor(v, device="cuda")); each
        node is 32 bytes (boxes and links are strided views of the same nodes). An in-core BVH
        built on CUDA is already there (nothing is copied); another tree is uploaded once, as
        its first CUDA trace would. Raises boundtree.Error without a CUDA device."""
        dev, nodes, nn, nbytes, idx, ni, keep = self._native.device_arrays()
        return (GpuArrayView(nodes, (nn, 6), "<f4", (nbytes, 4), dev, keep),
                GpuArrayView(nodes + 24 if nn else 0, (nn, 2), "<u4", (nbytes, 4), dev, keep),
                GpuArrayView(idx, (ni,), "<u4", (4,), dev, keep))

    def timeline(self):
        """Spans of an out-of-core build (empty for in-core and loaded trees), as dicts with
        what, batch (-1 for phase 1), start_ms and end_ms (since the build started) and bytes.
        what is 'phase1'; per batch of the overlapped schedule 'upload', 'build', 'download
        nodes', 'download ids' (beside builds: the downloads on a transfer thread, the uploads on
        one of their own where the GPU's second staging can be had, stats.duplex_transfers;
        stats.transfer_hidden_ms sums that overlap), or 'build (rolled back)'; per
        batch of the serial schedule (overlap_transfers=False, workers > 1, or a fallback from
        the overlapped one) one 'upload, build, download'. plot.timeline_png draws it."""
        return list(self._native.timeline())


def _device_string(device) -> str:
    """'auto', 'cpu', 'cuda', 'cuda:all', 'cuda:0,cuda:1' or a list/tuple of such names."""
    if isinstance(device, (list, tuple)):
        if not device or not all(isinstance(d, str) for d in device):
            raise Error(f"device must be a string or a non-empty list of strings, got {device!r}")
        return ",".join(device)
    if not isinstance(device, str):
        raise Error(f"device must be a string such as 'cpu', 'cuda' or 'cuda:all', got {type(device).__name__}")
    return device


def _build_source(mesh: Mesh, kw: dict) -> Mesh:
    """The arrays a build reads: a GPU mesh in place on the CUDA backend, its host copy for
    the CPU backend and the (host) reference builders."""
    if kw.get("method") == "reference":
        return mesh.to_host()
    if mesh.on_device:
        arrays.synchronize(mesh.vertices)
    return mesh.readable_on(kw["device"])


def build_kdtree(mesh: Mesh, memory_limit=None, device="auto", **options) -> KdTree:
    """Builds an SAH kd-tree whose build never holds more than ``memory_limit`` of backend
    memory (bytes, or a string such as '64MB', see parse_memory; default None: unbounded).
    Raises MemoryLimitError, with the bytes the build needs, when the bound is too small.

    ``device``: 'auto', 'cpu', 'cuda', or several GPUs: 'cuda:all', 'cuda:0,cuda:1' (or a
    list of names); several devices set ``workers`` to their number (docs/multi-gpu.md).

    Options: method ('gpu' | 'reference'), traversal_cost, intersection_cost,
    large_node_threshold, empty_space_ratio, large_node_sah_bins (default 0: large nodes
    keeping no empty space split at the spatial median, as Zhou et al.; B in 2..64: at the
    best of B - 1 planes per axis by binned SAH), exact_leaf_references (default True: each
    small node, hence each leaf, keeps only the refs whose triangle touches its cell; False:
    every ref whose box does, as Zhou et al.), max_depth, clipped_slot_factor,
    small_root_overhead_bytes, freeze_estimator, fail_allocation, profile, progress,
    workers (small node stage workers, default 1: each stage's batch of small roots is cut
    into that many contiguous shares, each fitting ``memory_limit`` on its own; on one device
    they run one after another; the tree is the same for any number).
    """
    mesh.validate()
    kw = dict(options)
    kw["memory_limit"] = parse_memory(memory_limit)
    kw["device"] = _device_string(device)
    src = _build_source(mesh, kw)
    return KdTree(_core.build_kdtree(src.vertices, src.indices, kw), mesh)


def build_bvh(mesh: Mesh, memory_limit=None, device="auto", out_of_core="auto", **options) -> Bvh:
    """Builds a BVH (hybrid LBVH + binned SAH), out of core when the scene does not fit.

    ``memory_limit``: bytes, or a string such as '32MB' (see parse_memory; default None:
    unbounded). ``out_of_core``: 'auto' (default: only when the in-core build does not fit
    the bound), True/'on' or False/'off'.

    ``device``: 'auto', 'cpu', 'cuda', or several GPUs: 'cuda:all', 'cuda:0,cuda:1' (or a
    list of names); several devices set ``workers`` to their number (docs/multi-gpu.md).

    Options: method ('gpu' | 'reference'), bins, max_leaf_size, traversal_cost,
    intersection_cost, morton_levels, splitting_nodes (out of core: phase 1 runs SAH levels on
    the host's cores until about this many subtrees wait for phase 2, which builds them faster on
    a GPU; default 0: the nodes the LBVH levels leave), workers (out-of-core phase 2 workers,
    default 1; the tree is the same for any number), overlap_transfers (default True: out-of-core
    phase 2 copies the next batch in and the last one out while a batch builds, in two input
    slots and two node buffers, so batches are about 40% smaller; same tree; with one worker
    and where such a batch still holds 4096 primitives, stats.overlap_transfers says whether it
    ran), profile, progress. For tests: fail_allocation, fail_incore_allocation (the
    k-th in-core pool allocation fails as a short estimate would: 'auto' falls back to out of
    core), phase2_max_prims, phase1_chunk_tris.
    """
    mesh.validate()
    kw = dict(options)
    kw["memory_limit"] = parse_memory(memory_limit)
    kw["device"] = _device_string(device)
    kw["out_of_core"] = {True: "on", False: "off"}.get(out_of_core, str(out_of_core))
    src = _build_source(mesh, kw)
    return Bvh(_core.build_bvh(src.vertices, src.indices, kw), mesh)


def load_tree(path, mesh: Mesh | None = None):
    """Loads a tree saved with ``.save``; pass the mesh to trace it."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise Error(f"{path}: no such file")
    kind = _core.saved_tree_kind(path)
    if kind == "kdtree":
        return KdTree(_core.load_kdtree(path), mesh)
    return Bvh(_core.load_bvh(path), mesh)
