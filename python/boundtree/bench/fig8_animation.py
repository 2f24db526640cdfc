"""Fig. 8: the falling-objects animation (Fig. 1a): a kd-tree rebuilt per frame under one fixed
memory bound; Mpeak (a) and build time (b) against the frame's triangle count, as a PNG.
Frames come from _core.make_animation_frame(frame, frames, max_triangles, seed)."""

from __future__ import annotations

import os

from .common import MB, Section, plot, record_error, stat, timed_build

COLUMNS = [
    ("frame", "frame", "int"), ("triangles", "tris", "int"), ("memory_limit", "Mbound MB", "mb"),
    ("peak_bytes", "Mpeak MB", "mb"), ("build_ms", "Ttree ms", "ms"), ("small_node_stages", "#SNS", "int"),
    ("rollbacks", "rollb.", "int"),
]


def run(cfg, device, budget, out_dir):
    import boundtree as bt
    from boundtree import _core

    frames, limit = int(cfg["frames"]), bt.parse_memory(cfg["memory_limit"])
    sec = Section("fig8", f"Fig. 8: animation, kd-tree per frame under {limit / MB:.0f} MB ({device})", COLUMNS)
    xs, peaks, times = [], [], []
    for f in range(frames):
        row = sec.row(frame=f, memory_limit=limit)
        if budget.expired():
            row["error"] = "skipped: suite time budget spent"
            continue
        try:
            v, i = _core.make_animation_frame(f, frames, int(cfg["max_triangles"]), int(cfg.get("seed", 0)))
            mesh = bt.Mesh(v, i, name=f"animation:{f}/{frames}")
            row["triangles"] = mesh.num_triangles
            tree, b = timed_build(lambda: bt.build_kdtree(mesh, memory_limit=limit, device=device), cfg["repeats"])
            row.update(build_ms=b["build_ms"], wall_ms=b["wall_ms"], peak_bytes=b["peak_bytes"],
                       small_node_stages=stat(tree, "small_node_stages"), rollbacks=stat(tree, "rollbacks"),
                       within_bound=b["peak_bytes"] <= limit)
            xs.append(mesh.num_triangles / 1e6)
            peaks.append(b["peak_bytes"] / MB)
            times.append(b["build_ms"])
            del tree, mesh
        except Exception as e:  # noqa: BLE001
            record_error(row, e)
    if out_dir:
        path, note = plot(os.path.join(out_dir, "fig8_animation.png"), [("Mpeak", xs, peaks)], "triangles (M)",
                          "Mpeak (MB)", f"Fig. 8: animation, kd-tree under {limit / MB:.0f} MB",
                          series2=[("build time", xs, times)], ylabel2="build time (ms)")
        sec.extra["plot"] = os.path.basename(path) if path else None
        if note:
            sec.notes.append(note)
    return sec
