"""Table 2: kd-tree construction under memory bounds.

Per scene: unbounded, then 3/4, 1/2 and 1/3 of the unbounded Mpeak, and the smallest bound
that builds (MemoryLimitError.required_bytes, which the builder verified by a build under it;
bisection on success/failure only where the error names no figure);
where the smallest bound is above 3/4 of the peak, also two bounds a third and two thirds of
the way from it to the peak.
Columns as in the paper: Mbound, #SNS (small node stages), Mpeak, Ttree; plus rollbacks and
whether the tree equals the unbounded one (PBFS changes only the order of work).
A PNG plots Mpeak and Ttree against the bound.
"""

from __future__ import annotations

import os

from .common import MB, Section, load_scene, plot, record_error, stat, timed_build

COLUMNS = [
    ("scene", "scene", "str"), ("triangles", "tris", "int"), ("bound_label", "Mbound", "str"),
    ("memory_limit", "Mbound MB", "mb"), ("small_node_stages", "#SNS", "int"), ("peak_bytes", "Mpeak MB", "mb"),
    ("build_ms", "Ttree ms", "ms"), ("slowdown", "vs unb.", "x"), ("rollbacks", "rollb.", "int"),
    ("same_tree", "same tree", "str"),
]


def find_min_bound(build, start_hi, max_builds=10, tol=0.02):
    """Smallest bound (bytes) that builds: the builder's figure (MemoryLimitError.required_bytes,
    verified by the builder) where it gives one, else bisection between the largest failing and
    the smallest working bound."""
    from boundtree import MemoryLimitError

    lo, hi = 0, int(start_hi)  # lo fails (or untested), hi works
    probe = max(1 << 20, hi // 64)
    tries = []
    from_hint = False
    for _ in range(max_builds):
        try:
            build(probe)
            tries.append((probe, "ok"))
            hi = min(hi, probe)
            if from_hint:
                # The builder's figure is verified and at most a little above the true minimum;
                # confirming that just below fails would cost another failing build (each one
                # reruns frugally to find its figure), which took a GPU call's whole section.
                break
        except MemoryLimitError as e:
            tries.append((probe, f"MemoryLimitError required={e.required_bytes}"))
            lo = max(lo, probe)
            req = int(getattr(e, "required_bytes", 0) or 0)
            if lo < req < hi:
                probe, from_hint = req, True
                continue
        if hi - lo <= max(tol * hi, 1 << 16):
            break
        probe = (lo + hi) // 2
        from_hint = False
    return hi, tries


def run(cfg, device, budget, out_dir):
    import boundtree as bt

    sec = Section("table2", f"Table 2: kd-tree under memory bounds ({device})", COLUMNS)
    sec.extra["scenes"] = [s.to_json() for s in cfg["scenes"]]
    plot_series = {"peak": [], "time": []}
    for spec in cfg["scenes"]:
        if budget.expired():
            sec.row(scene=spec.label, bound_label="all", error="skipped: suite time budget spent")
            continue
        try:
            mesh = load_scene(spec)
        except Exception as e:  # noqa: BLE001
            record_error(sec.row(scene=spec.label, bound_label="all"), e, "scene")
            continue
        n = mesh.num_triangles
        build = lambda lim: bt.build_kdtree(mesh, memory_limit=lim, device=device)  # noqa: E731
        row = sec.row(scene=spec.label, paper=spec.paper, triangles=n, bound_label="unbounded")
        try:
            tree, b = timed_build(lambda: build(None), cfg["repeats"])
            base_peak, base_ms, base_digest = b["peak_bytes"], b["build_ms"], tree.digest()
            row.update(build_ms=b["build_ms"], wall_ms=b["wall_ms"], peak_bytes=b["peak_bytes"], slowdown=1.0,
                       small_node_stages=stat(tree, "small_node_stages"), rollbacks=stat(tree, "rollbacks"),
                       memory_limit=None, same_tree="ref")
            del tree
        except Exception as e:  # noqa: BLE001
            record_error(row, e, "unbounded build")
            continue
        xs, peaks, times = [], [], []
        min_bound, tries = None, []
        try:
            min_bound, tries = find_min_bound(lambda lim: build(lim), base_peak, cfg.get("bisect_builds", 10))
        except Exception as e:  # noqa: BLE001
            record_error(row, e, "minimum-bound search")
        bounds = [("3/4", int(base_peak * 3 / 4)), ("1/2", int(base_peak / 2)), ("1/3", int(base_peak / 3))]
        if min_bound:
            # Where the fractions fall under the floor, two bounds between it and the unbounded
            # peak still show how stages and time respond to the bound.
            if min_bound > base_peak * 3 / 4:
                gap = base_peak - min_bound
                bounds += [("min+2/3", int(min_bound + gap * 2 / 3)), ("min+1/3", int(min_bound + gap / 3))]
            bounds.append(("min", int(min_bound)))
        for label, lim in bounds:
            r = sec.row(scene=spec.label, paper=spec.paper, triangles=n, bound_label=label, memory_limit=lim)
            if label == "min":
                r["bisection"] = tries
            if budget.expired():
                r["error"] = "skipped: suite time budget spent"
                continue
            if min_bound and lim < min_bound:
                # Under the smallest bound found: the build would only fail (slowly, see above).
                r["expected_failure"] = True
                r["error"] = f"below the smallest bound that builds ({min_bound / MB:.1f} MB): not built"
                continue
            try:
                tree, b = timed_build(lambda: build(lim), cfg["repeats"])
                r.update(build_ms=b["build_ms"], wall_ms=b["wall_ms"], peak_bytes=b["peak_bytes"],
                         slowdown=b["build_ms"] / base_ms if base_ms else None,
                         small_node_stages=stat(tree, "small_node_stages"), rollbacks=stat(tree, "rollbacks"),
                         same_tree="yes" if tree.digest() == base_digest else "NO",
                         within_bound=b["peak_bytes"] <= lim)
                xs.append(lim / MB)
                peaks.append(b["peak_bytes"] / MB)
                times.append(b["build_ms"])
                del tree
            except Exception as e:  # noqa: BLE001
                record_error(r, e)
        # the unbounded point sits at its own peak on the x axis
        xs.append(base_peak / MB)
        peaks.append(base_peak / MB)
        times.append(base_ms)
        order = sorted(range(len(xs)), key=lambda k: xs[k])
        plot_series["peak"].append((spec.label, [xs[k] for k in order], [peaks[k] for k in order]))
        plot_series["time"].append((spec.label, [xs[k] for k in order], [times[k] for k in order]))
    if out_dir:
        path, note = plot(os.path.join(out_dir, "table2_bounds.png"), plot_series["peak"], "memory bound (MB)",
                          "Mpeak (MB)", "Table 2: kd-tree Mpeak and build time vs memory bound",
                          series2=plot_series["time"], ylabel2="build time (ms)")
        sec.extra["plot"] = os.path.basename(path) if path else None
        if note:
            sec.notes.append(note)
    sec.notes.append("unbounded point plotted at x = its own Mpeak; 'min' = smallest bound that builds")
    return sec
