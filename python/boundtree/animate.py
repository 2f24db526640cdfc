"""The "falling objects" animation (paper Fig. 8): rebuild a kd-tree every frame under one
fixed memory bound, render the frame, record build time and peak memory.

    import boundtree as bt
    rows = bt.animate(frames=30, memory_limit="512MB", out_dir="anim")
    # anim/frame_000.png ..., anim/frames.csv, anim/frames.json, anim/build_vs_triangles.png
"""

from __future__ import annotations

import csv
import json
import os
import time

from ._native import load as _load_core

_core = _load_core()
from .demo import resolve_device
from .errors import Error
from .mesh import _MAX_SEED, MAX_SCENE_TRIANGLES, Mesh, _integer_in
from .png import check_writable, write_png
from .trees import build_kdtree, parse_memory

COLUMNS = ("frame", "triangles", "build_ms", "peak_bytes", "trace_ms")


def animate(frames: int = 30, memory_limit="512MB", out_dir="boundtree-animation", max_triangles=None, size=None,
            device="auto", seed: int = 0, lights: int = 1, write_frames: bool = True, quiet: bool = False,
            progress=None):
    """Renders `frames` frames of the falling-objects animation; returns the per-frame rows.

    Per frame: _core.make_animation_frame(frame, frames, max_triangles, seed) -> kd-tree built
    under the fixed bound `memory_limit` (bt.build_kdtree(mesh, memory_limit=..., device=...))
    -> render -> out_dir/frame_NNN.png. Prints a table (frame, triangles, build_ms, peak_bytes,
    trace_ms) and saves out_dir/frames.csv, out_dir/frames.json and out_dir/build_vs_triangles.png
    (build time and Mpeak against triangle count).

    max_triangles: triangles of the last frame, 3 to 1,000,000,000 (default 7,000,000 on CUDA
        as in the paper, 300,000 on the CPU). size: image side in pixels, or (width, height)
        (default 1024 on CUDA, 256 on the CPU). trace_ms is the render time (primary + shadow passes).
    progress: optional callable(frame_index, frames, row) after each frame.
    Returns a list of dicts with COLUMNS plus 'png' (the frame's path or None).
    """
    frames = int(frames)
    if frames < 1:
        raise Error(f"frames must be at least 1, got {frames}")
    dev, render_dev = resolve_device(device)
    on_gpu = render_dev == "cuda"
    if max_triangles is None:
        max_triangles = 7_000_000 if on_gpu else 300_000
    # The native generator takes uint64: -5 would be a nanobind TypeError, not a message.
    max_triangles = _integer_in(max_triangles, "max_triangles", 3, MAX_SCENE_TRIANGLES)
    seed = _integer_in(seed, "seed", 0, _MAX_SEED)
    if size is None:
        size = 1024 if on_gpu else 256
    width, height = (int(size), int(size)) if isinstance(size, (int, float)) else (int(size[0]), int(size[1]))
    bound = parse_memory(memory_limit)
    out_dir = os.fspath(out_dir)
    try:
        os.makedirs(out_dir, exist_ok=True)
    except OSError as e:
        raise Error(f"{out_dir}: cannot create the output directory ({e.strerror or e})") from None
    # Fail on an unwritable directory before any work.
    check_writable(os.path.join(out_dir, "frames.csv"))

    from .render import render

    rows = []
    if not quiet:
        print(f"{'frame':>5} {'triangles':>10} {'build_ms':>10} {'peak_MB':>9} {'trace_ms':>9}", flush=True)
    for f in range(frames):
        v, i = _core.make_animation_frame(f, frames, max_triangles, seed)
        mesh = Mesh(v, i, name=f"animation:{f}/{frames}")
        t0 = time.perf_counter()
        tree = build_kdtree(mesh, memory_limit=bound or None, device=dev)
        wall_ms = (time.perf_counter() - t0) * 1e3
        st = tree._native.stats
        img, rs = render(tree, width=width, height=height, lights=lights, device=render_dev, up="z", return_stats=True)
        png = None
        if write_frames:
            png = write_png(os.path.join(out_dir, f"frame_{f:03d}.png"), img)
        row = {
            "frame": f,
            "triangles": mesh.num_triangles,
            "build_ms": float(st.get("build_ms", wall_ms)),
            "peak_bytes": int(st.get("peak_bytes", 0)),
            "trace_ms": float(rs["primary_ms"] + rs["shadow_ms"]),
            "render_ms": float(rs["render_ms"]),
            "primary_mrays_per_s": float(rs["primary_mrays_per_s"]),
            "png": png,
        }
        rows.append(row)
        if not quiet:
            print(f"{f:>5} {row['triangles']:>10} {row['build_ms']:>10.1f} {row['peak_bytes'] / 2**20:>9.1f} "
                  f"{row['trace_ms']:>9.1f}", flush=True)
        if progress is not None:
            progress(f, frames, row)
    save_rows(rows, out_dir, meta={"memory_limit_bytes": bound, "device": dev, "frames": frames,
                                   "max_triangles": max_triangles, "width": width, "height": height})
    return rows


def save_rows(rows, out_dir, meta=None):
    """Writes frames.csv, frames.json and build_vs_triangles.png for animation rows."""
    from .plot import line_plot

    with open(os.path.join(out_dir, "frames.csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for r in rows:
            w.writerow([r[c] for c in COLUMNS])
    with open(os.path.join(out_dir, "frames.json"), "w") as f:
        json.dump({"meta": meta or {}, "frames": rows}, f, indent=1)
    tris = [r["triangles"] for r in rows]
    line_plot(os.path.join(out_dir, "build_vs_triangles.png"),
              [("kd-tree build ms", tris, [r["build_ms"] for r in rows])],
              xlabel="triangles", ylabel="build ms", title="Falling objects: build time and Mpeak",
              series2=[("Mpeak MB", tris, [r["peak_bytes"] / 2**20 for r in rows])], ylabel2="Mpeak MB")
