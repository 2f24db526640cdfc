"""Shared helpers of the benchmark suite: scenes, rays, timing, sections (rows + errors),
environment, tables, Markdown, plots.

Timing rules (every table follows them):
- a warm-up run before the timed ones (first-call costs: module loads, JIT, allocations);
- boundtree's own figures (build_ms, trace ms) are taken from its stats, which the library
  measures with synchronised clocks; wall-clock times around the Python call are kept beside
  them (they include Python-side work such as uploads of the scene);
- the median of >= 3 repeats (>= 5 for short runs);
- the same rays for every tracer of a scene.
"""

from __future__ import annotations

import datetime
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import time
import traceback

import numpy as np

MB = 1 << 20
GiB = 1 << 30

# ----------------------------------------------------------------------------- sections


class Section:
    """One table: a list of rows, each with every column key (None where not measured) and an
    'error' key (None, or the error string of the part that failed)."""

    def __init__(self, key, title, columns, notes=None):
        self.key = key
        self.title = title
        self.columns = list(columns)  # [(key, header, fmt)]; fmt: 'int' 'ms' 'mb' 'f1' 'f2' 'f3' 'pct' 'str'
        self.rows = []
        self.notes = list(notes or [])
        self.extra = {}

    @property
    def keys(self):
        return [c[0] for c in self.columns]

    def row(self, **values):
        r = {k: None for k in self.keys}
        r["error"] = None
        r.update(values)
        self.rows.append(r)
        return r

    def to_json(self):
        return {"title": self.title, "columns": [{"key": k, "header": h, "format": f} for k, h, f in self.columns],
                "rows": self.rows, "notes": self.notes, **self.extra}


def error_string(e: BaseException) -> str:
    s = f"{type(e).__name__}: {e}".strip()
    if getattr(e, "required_bytes", 0):
        s += f" (required_bytes={e.required_bytes})"
    return s.replace("\n", " ")[:500]


def record_error(row: dict, e: BaseException, where: str = ""):
    msg = error_string(e)
    if where:
        msg = f"{where}: {msg}"
    row["error"] = msg if not row.get("error") else row["error"] + "; " + msg
    if os.environ.get("BOUNDTREE_BENCH_TRACEBACK"):
        traceback.print_exc()
    return msg


# ----------------------------------------------------------------------------- budget


class Budget:
    """Wall-clock budget of a suite: rows after the deadline are recorded as skipped."""

    def __init__(self, seconds):
        self.t0 = time.perf_counter()
        self.seconds = float(seconds) if seconds else math.inf

    def elapsed(self):
        return time.perf_counter() - self.t0

    def left(self):
        return self.seconds - self.elapsed()

    def expired(self, reserve=0.0):
        return self.left() < reserve


# ----------------------------------------------------------------------------- timing


def median(xs):
    xs = [float(x) for x in xs if x is not None and not (isinstance(x, float) and math.isnan(x))]
    return statistics.median(xs) if xs else None


def repeat(fn, repeats=3, warmup=1):
    """Runs fn warmup + repeats times; returns (results of the timed runs, wall ms of each)."""
    for _ in range(max(0, warmup)):
        fn()
    results, walls = [], []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        r = fn()
        walls.append((time.perf_counter() - t0) * 1e3)
        results.append(r)
    return results, walls


def stat(tree, key, default=None):
    try:
        st = tree.stats
        v = st.get(key, default) if hasattr(st, "get") else getattr(st, key, default)
    except Exception:  # noqa: BLE001
        return default
    return v


def timed_build(build, repeats, warmup=1):
    """build() -> tree. Returns (last tree, dict of medians: build_ms (stats), wall_ms, peak_bytes (max))."""
    trees, walls = repeat(build, repeats, warmup)
    tree = trees[-1]
    out = {
        "build_ms": median([stat(t, "build_ms") for t in trees]),
        "wall_ms": median(walls),
        "peak_bytes": max(int(stat(t, "peak_bytes", 0) or 0) for t in trees),
        "repeats": len(trees),
    }
    if out["build_ms"] is None:
        out["build_ms"] = out["wall_ms"]
    del trees
    return tree, out


def timed_trace(tree, origins, directions, repeats=5, warmup=1, **kw):
    """Traces the same rays repeats times; returns (t, prim, dict: trace_ms (stats, median),
    wall_ms, mrays_per_s)."""
    res, walls = repeat(lambda: (tree.trace(origins, directions, **kw), dict(getattr(tree, "last_trace_stats", {}) or {})),
                        repeats, warmup)
    (t, prim), _ = res[-1]
    # trace_ms: the traversal itself (synchronised, in the library); call_ms: the whole call
    # as the library times it (ray upload and hit download included on the GPU).
    ms = median([r[1].get("trace_ms", r[1].get("ms")) for r in res])
    call_ms = median([r[1].get("ms") for r in res])
    if ms is None:
        ms = median(walls)
    n = len(origins)
    return t, prim, {"trace_ms": ms, "trace_call_ms": call_ms, "trace_wall_ms": median(walls),
                     "mrays_per_s": n / (ms * 1e3) if ms else None, "rays": n}


def mtri_per_s(triangles, ms):
    return triangles / (ms * 1e3) if ms else None


# ----------------------------------------------------------------------------- scenes

# Shared meshes used by name; the INDEX of /work/shared/scenes lists them all.
SHARED = {
    "suzanne": "c3d_suzanne.obj",
    "teapot": "c3d_teapot.obj",
    "pig": "cgal_pig.stl",
    "bullet": "of_bullet.stl",
    "armadillo": "cgal_armadillo.off",
    "bunny": "c3d_stanford-bunny.obj",
    "lucy": "vtkdata_lucy.ply",
    "cruiser": "flightgear_CG-57_cruiser.ply",
    "maple": "sh3d_scopia_japaneseMaple.ply",
    "turbineblade": "vtkdata_turbineblade.ply",
    "igea": "c3d_igea.ply",
    "motorBike": "of_motorBike.obj",
    "windAroundBuildings": "of_windAroundBuildings.ply",
}


def scene_dirs():
    here = os.path.dirname(os.path.abspath(__file__))
    root = os.path.abspath(os.path.join(here, "..", "..", ".."))
    out = []
    if os.environ.get("BOUNDTREE_SCENES"):
        out.append(os.environ["BOUNDTREE_SCENES"])
    out += [os.path.join(root, "..", "shared", "scenes"), os.path.join(root, "shared", "scenes"), "/work/shared/scenes",
            "/tmp/scenes"]
    return [d for d in out if os.path.isdir(d)]


def find_shared(filename):
    for d in scene_dirs():
        for base, _dirs, files in os.walk(d):
            if filename in files:
                return os.path.join(base, filename)
    return None


def _rotation(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]], np.float32)


def instanced(vertices, indices, copies, seed=0):
    """`copies` randomly rotated copies of a mesh on a loose 3D grid (overlapping a little, like
    a cluttered scene: the paper's Fig. 1 builds large scenes from instances too)."""
    rng = np.random.default_rng(seed)
    v = np.asarray(vertices, np.float32)
    i = np.asarray(indices, np.uint32)
    lo, hi = v.min(0), v.max(0)
    c = (lo + hi) / 2
    r = float(np.linalg.norm(hi - lo)) / 2 or 1.0
    side = int(math.ceil(copies ** (1 / 3)))
    nv = v.shape[0]
    vs, idx = [], []
    for k in range(copies):
        g = np.array([k % side, (k // side) % side, k // (side * side)], np.float32)
        off = (g * 1.6 + rng.uniform(-0.3, 0.3, 3)) * r
        vs.append(((v - c) @ _rotation(rng).T + off).astype(np.float32))
        idx.append(i + np.uint32(k * nv))
    return np.concatenate(vs), np.concatenate(idx)


class SceneSpec:
    """A scene of the suite: a shared mesh, N instances of one, or a procedural generator.
    `paper` names the paper's scene it stands in for."""

    def __init__(self, label, kind, source=None, triangles=None, copies=1, seed=0, paper=""):
        self.label, self.kind, self.source, self.triangles = label, kind, source, triangles
        self.copies, self.seed, self.paper = copies, seed, paper

    def describe(self):
        if self.kind == "shared":
            return f"shared mesh {SHARED.get(self.source, self.source)}"
        if self.kind == "instanced":
            return f"{self.copies} instances of shared {SHARED.get(self.source, self.source)} (stand-in)"
        return f"procedural {self.source}:{self.triangles} seed {self.seed} (stand-in)"

    def to_json(self):
        return {"label": self.label, "kind": self.kind, "source": self.source, "requested_triangles": self.triangles,
                "copies": self.copies, "paper_scene": self.paper, "description": self.describe()}


def shared(label, paper=""):
    return SceneSpec(label, "shared", label, paper=paper)


def inst(label, source, copies, paper=""):
    return SceneSpec(label, "instanced", source, copies=copies, paper=paper)


def proc(label, gen, triangles, paper="", seed=0):
    return SceneSpec(label, "procedural", gen, triangles=int(triangles), seed=seed, paper=paper)


_MESH_CACHE: dict = {}


def load_scene(spec: SceneSpec, cache=True):
    """Returns a boundtree.Mesh. A shared mesh that is not found (no scenes folder) falls back
    to a procedural terrain of similar size, noted in the mesh name."""
    import boundtree as bt

    key = (spec.label, spec.kind, spec.source, spec.triangles, spec.copies, spec.seed)
    if cache and key in _MESH_CACHE:
        return _MESH_CACHE[key]
    if spec.kind in ("shared", "instanced"):
        path = find_shared(SHARED.get(spec.source, spec.source))
        if path is None:
            raise FileNotFoundError(f"shared mesh {SHARED.get(spec.source, spec.source)} not found "
                                    f"(looked in {scene_dirs() or 'no scenes folder'}; set BOUNDTREE_SCENES)")
        m = bt.load_mesh(path)
        if spec.kind == "instanced":
            v, i = instanced(m.vertices, m.indices, spec.copies, spec.seed)
            m = bt.Mesh(v, i, name=f"{spec.source}x{spec.copies}")
        else:
            m.name = spec.label
    else:
        m = bt.scene(spec.source, spec.triangles, spec.seed)
    if cache:
        _MESH_CACHE[key] = m
    return m


def clear_cache():
    _MESH_CACHE.clear()


# ----------------------------------------------------------------------------- rays


def up_axis(lo, hi):
    """The thinnest axis of a clearly flat scene, else y (scans), as render(up='auto') does."""
    ext = np.maximum(hi - lo, 1e-12)
    k = int(np.argmin(ext))
    if ext[k] < 0.35 * np.max(ext):
        return k
    return 1


def primary_rays(mesh, width, height, fov_deg=45.0):
    """Pinhole camera rays (one per pixel, row-major) framing the scene's bounds from a
    three-quarter view above it. Directions are unit length. The same arrays go to every tracer."""
    lo, hi = (np.asarray(x, np.float64) for x in mesh.bounds)
    c = (lo + hi) / 2
    diag = float(np.linalg.norm(hi - lo)) or 1.0
    up_k = up_axis(lo, hi)
    up = np.zeros(3)
    up[up_k] = 1.0
    a, b = [k for k in range(3) if k != up_k]
    view = np.zeros(3)
    view[a], view[b], view[up_k] = 0.75, -0.9, 0.65
    view /= np.linalg.norm(view)
    dist = 0.5 * diag / math.tan(math.radians(fov_deg) / 2) * 1.05
    eye = c + view * dist
    fwd = c - eye
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, up)
    right /= np.linalg.norm(right)
    upv = np.cross(right, fwd)
    th = math.tan(math.radians(fov_deg) / 2)
    aspect = width / height
    xs = ((np.arange(width) + 0.5) * 2.0 / width - 1.0) * th * aspect
    ys = (1.0 - (np.arange(height) + 0.5) * 2.0 / height) * th
    u, v = np.meshgrid(xs, ys)
    d = fwd[None, :] + u.reshape(-1, 1) * right[None, :] + v.reshape(-1, 1) * upv[None, :]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = np.broadcast_to(eye.astype(np.float32), d.shape).copy()
    return np.ascontiguousarray(o, np.float32), np.ascontiguousarray(d, np.float32)


def hit_agreement(prim_a, prim_b):
    """Fraction of rays on which two tracers agree (both miss, or both hit the same triangle)."""
    a = np.asarray(prim_a).astype(np.int64)
    b = np.asarray(prim_b).astype(np.int64)
    a[a < 0] = -1
    b[b < 0] = -1
    return float(np.mean(a == b)) if a.size else None


# ----------------------------------------------------------------------------- environment


def _run(cmd, timeout=10):
    try:
        return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout).stdout.strip()
    except Exception:  # noqa: BLE001
        return ""


def meminfo():
    out = {}
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                k, v = line.split(":", 1)
                out[k] = int(v.split()[0]) * 1024
    except OSError:
        pass
    return out


def environment(device):
    import boundtree as bt

    env = {
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "device_requested": device,
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "platform": platform.platform(),
        "boundtree_version": getattr(bt, "__version__", None),
        "host": platform.node(),
    }
    try:
        env["backends"] = bt.backends()
        env["cuda_compiled"] = bt.cuda_compiled()
    except Exception as e:  # noqa: BLE001
        env["backends_error"] = error_string(e)
    root = os.path.abspath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", ".."))
    # The GPU machine's copy of the tree may hold a stale .git (the session's first commit), so
    # the commit scripts/gpu-check passes on (from .commit, written here) comes first.
    passed = os.environ.get("BOUNDTREE_COMMIT")
    env["commit"] = passed or _run(["git", "-C", root, "rev-parse", "HEAD"]) or None
    if env["commit"] and not passed:
        env["commit_dirty"] = bool(_run(["git", "-C", root, "status", "--porcelain", "--untracked-files=no"]))
    cpu = None
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    env["cpu_model"] = cpu or platform.processor()
    env["cpu_count"] = os.cpu_count()
    mi = meminfo()
    env["host_mem_total_bytes"] = mi.get("MemTotal")
    env["host_mem_available_bytes"] = mi.get("MemAvailable")
    smi = _run(["nvidia-smi", "--query-gpu=name,driver_version,memory.total", "--format=csv,noheader"])
    if smi:
        first = smi.splitlines()[0].split(",")
        env["gpu_model"] = first[0].strip()
        env["gpu_driver"] = first[1].strip() if len(first) > 1 else None
        env["gpu_memory"] = first[2].strip() if len(first) > 2 else None
        env["gpu_count"] = len(smi.splitlines())
        head = _run(["nvidia-smi"])
        for tok in head.split("|"):
            if "CUDA Version" in tok:
                env["cuda_driver_api_version"] = tok.split("CUDA Version:")[1].strip().split()[0]
    else:
        env["gpu_model"] = None
    nvcc = _run(["nvcc", "--version"])
    if nvcc:
        env["nvcc"] = nvcc.splitlines()[-1].strip() if nvcc.splitlines() else nvcc
    return env


def resolve_device(device):
    import boundtree as bt

    if device in (None, "", "auto"):
        try:
            return "cuda" if "cuda" in bt.backends() else "cpu"
        except Exception:  # noqa: BLE001
            return "cpu"
    return device


# ----------------------------------------------------------------------------- output


def fmt(v, f="str"):
    if v is None:
        return "-"
    try:
        if f == "int":
            return f"{int(v):,}"
        if f == "mb":
            return f"{v / MB:,.1f}"
        if f == "ms":
            return f"{v:,.1f}" if v >= 10 else f"{v:.2f}"
        if f == "f1":
            return f"{v:,.1f}" if abs(v) >= 1 or v == 0 else f"{v:.3g}"
        if f == "f2":
            return f"{v:,.2f}"
        if f == "f3":
            return f"{v:.3f}"
        if f == "pct":
            return f"{100 * v:.0f}%"
        if f == "x":
            return f"{v:.2f}x"
    except (TypeError, ValueError):
        return str(v)
    return str(v)


def _cells(section, row, short_errors=True):
    cells = [fmt(row.get(k), f) for k, _, f in section.columns]
    return cells


def text_table(section):
    heads = [h for _, h, _ in section.columns]
    body = [_cells(section, r) for r in section.rows]
    widths = [max([len(h)] + [len(b[j]) for b in body]) for j, h in enumerate(heads)]
    lines = [section.title, "  " + "  ".join(h.rjust(w) for h, w in zip(heads, widths))]
    for r, b in zip(section.rows, body):
        line = "  " + "  ".join(c.rjust(w) for c, w in zip(b, widths))
        if r.get("error"):
            line += f"   ! {r['error'][:160]}"
        lines.append(line)
    for n in section.notes:
        lines.append(f"  note: {n}")
    return "\n".join(lines)


def markdown_table(section, columns=None, max_error=80):
    cols = [c for c in section.columns if columns is None or c[0] in columns]
    out = [f"### {section.title}", "", "| " + " | ".join(h for _, h, _ in cols) + " | error |",
           "|" + "---|" * (len(cols) + 1)]
    for r in section.rows:
        err = (r.get("error") or "")[:max_error].replace("|", "/")
        out.append("| " + " | ".join(fmt(r.get(k), f) for k, _, f in cols) + f" | {err} |")
    return "\n".join(out)


def _clean(o):
    if isinstance(o, dict):
        return {str(k): _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating, float)):
        f = float(o)
        return f if math.isfinite(f) else None
    if isinstance(o, np.ndarray):
        return _clean(o.tolist())
    if isinstance(o, (str, int, bool)) or o is None:
        return o
    return str(o)


def write_json(path, obj):
    with open(path, "w") as f:
        json.dump(_clean(obj), f, indent=1)


def plot(path, series, xlabel, ylabel, title, series2=None, ylabel2=None):
    """boundtree.plot.line_plot if present; returns (path or None, note or None)."""
    series = [(l, list(map(float, x)), list(map(float, y))) for l, x, y in series if len(x)]
    series2 = [(l, list(map(float, x)), list(map(float, y))) for l, x, y in (series2 or []) if len(x)] or None
    if not series:
        return None, f"{os.path.basename(path)}: nothing to plot (no successful rows)"
    try:
        from boundtree.plot import line_plot
    except Exception as e:  # noqa: BLE001
        return None, f"plot skipped: boundtree.plot unavailable ({error_string(e)})"
    try:
        try:
            line_plot(path, series=series, xlabel=xlabel, ylabel=ylabel, title=title, series2=series2, ylabel2=ylabel2)
        except TypeError:  # an older plotter without a second panel
            line_plot(path, series=series, xlabel=xlabel, ylabel=ylabel, title=title)
        return path, None
    except Exception as e:  # noqa: BLE001
        return None, f"plot {os.path.basename(path)} failed: {error_string(e)}"
