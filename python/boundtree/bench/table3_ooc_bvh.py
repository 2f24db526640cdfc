"""Table 3: out-of-core BVH construction.

Per scene and bound: Mpeak (device pool high-water), Ttree = build_ms including the GPU-CPU
copies (the paper counts them), its parts (phase 1, phase 2, transfers, batches, bytes each
way), Mtri/s, and the trace speed of the out-of-core tree relative to the reference full-sweep
SAH builder's tree (method='reference') on the same rays. The reference builder is too slow
for tens of millions of triangles, so the relative speed is measured on a subset scene of the
same generator (cfg['quality_triangles']) built out of core under the same bound.
"""

from __future__ import annotations

from .common import (GiB, Section, clear_cache, load_scene, meminfo, mtri_per_s, primary_rays, proc, record_error,
                     stat, timed_build, timed_trace)

COLUMNS = [
    ("scene", "scene", "str"), ("triangles", "tris", "int"), ("memory_limit", "Mbound MB", "mb"),
    ("peak_bytes", "Mpeak MB", "mb"), ("build_ms", "Ttree ms", "ms"), ("mtri_per_s", "Mtri/s", "f1"),
    ("transfer_ms", "xfer ms", "ms"), ("batches", "batches", "int"), ("out_of_core", "ooc", "int"),
    ("mrays_per_s", "Mrays/s", "f1"), ("rel_trace_speed", "Ttrace vs ref", "pct"), ("sah_ratio", "SAH/ref", "f3"),
]


def _quality(gen, n, limit, device, cfg, cache):
    """Relative trace speed and SAH of the out-of-core tree vs the reference builder's tree.
    The reference tree (independent of the bound) is built once per generator."""
    import boundtree as bt

    key = (gen, n, limit)
    if key in cache:
        return cache[key]
    if (gen, n) not in cache:
        mesh = load_scene(proc(f"{gen}:{n}", gen, n), cache=False)
        o, d = primary_rays(mesh, cfg["width"], cfg["height"])
        ref = bt.build_bvh(mesh, method="reference")
        _, p2, t2 = timed_trace(ref, o, d, cfg["trace_repeats"], device=device)
        cache[(gen, n)] = (mesh, o, d, p2, t2["mrays_per_s"], stat(ref, "sah_cost"), stat(ref, "build_ms"))
        del ref
    mesh, o, d, p2, ref_mrays, ref_sah, ref_ms = cache[(gen, n)]
    ooc = bt.build_bvh(mesh, memory_limit=limit, device=device, out_of_core=True)
    _, p1, t1 = timed_trace(ooc, o, d, cfg["trace_repeats"], device=device)
    out = {"quality_triangles": mesh.num_triangles, "ooc_mrays_per_s": t1["mrays_per_s"], "ref_mrays_per_s": ref_mrays,
           "rel_trace_speed": t1["mrays_per_s"] / ref_mrays if ref_mrays and t1["mrays_per_s"] else None,
           "sah_ratio": stat(ooc, "sah_cost") / ref_sah if ref_sah else None,
           "ref_build_ms": ref_ms, "quality_hits_equal": float((p1 == p2).mean())}
    cache[key] = out
    return out


def run(cfg, device, budget, out_dir=None):
    import os

    import boundtree as bt
    from ..plot import timeline_png

    sec = Section("table3", f"Table 3: out-of-core BVH ({device})", COLUMNS)
    avail = meminfo().get("MemAvailable", 0)
    sec.extra["host_mem_available_bytes"] = avail
    qcache = {}
    for item in cfg["rows"]:
        gen, n, limit = item["gen"], int(item["triangles"]), int(item["limit"])
        label = item.get("label", f"{gen}:{n / 1e6:g}M")
        row = sec.row(scene=label, triangles=n, memory_limit=limit, paper=item.get("paper", ""))
        need = item.get("host_bytes_needed", 0)
        if need and avail and avail < need:
            row["error"] = f"skipped: needs ~{need / GiB:.0f} GiB host RAM, {avail / GiB:.0f} GiB available"
            row["expected_failure"] = True
            continue
        if budget.expired(item.get("reserve_s", 0)):
            row["error"] = "skipped: suite time budget spent"
            row["expected_failure"] = item.get("optional", False)
            continue
        try:
            mesh = load_scene(proc(label, gen, n), cache=False)
            row["triangles"] = mesh.num_triangles
            tree, b = timed_build(lambda: bt.build_bvh(mesh, memory_limit=limit, device=device, out_of_core=True),
                                  item.get("repeats", cfg["repeats"]), warmup=item.get("warmup", 1))
            row.update(build_ms=b["build_ms"], wall_ms=b["wall_ms"], peak_bytes=b["peak_bytes"],
                       mtri_per_s=mtri_per_s(mesh.num_triangles, b["build_ms"]), within_bound=b["peak_bytes"] <= limit)
            for k in ("out_of_core", "batches", "bytes_to_device", "bytes_to_host", "phase1_ms", "phase2_ms",
                      "transfer_ms", "sah_cost", "nodes", "host_peak_bytes", "splitting_nodes", "phase1_chunks",
                      "phase1_on_host", "overlap_transfers", "transfer_hidden_ms", "phase2_build_ms", "pinned_staging",
                      "duplex_transfers", "rollbacks"):
                row[k] = stat(tree, k)
            if out_dir:
                png = f"table3-timeline-{gen}-{n // 1_000_000}M-{limit >> 20}MB.png"
                timeline_png(os.path.join(out_dir, png), tree.timeline(),
                             title=f"{label} under {limit >> 20} MB ({device})")
                row["timeline_png"] = png
            if item.get("compare_serial") and not budget.expired():
                # The same build with the transfers in line: what the overlap saves.
                _, bs = timed_build(lambda: bt.build_bvh(mesh, memory_limit=limit, device=device, out_of_core=True,
                                                         overlap_transfers=False), 1, warmup=0)
                row["serial_build_ms"] = bs["build_ms"]
                row["overlap_speedup"] = bs["build_ms"] / b["build_ms"] if b["build_ms"] else None
        except Exception as e:  # noqa: BLE001
            record_error(row, e, "build")
            continue
        try:
            o, d = primary_rays(mesh, cfg["width"], cfg["height"])
            _, _, t = timed_trace(tree, o, d, cfg["trace_repeats"], device=device)
            row.update(mrays_per_s=t["mrays_per_s"], trace_ms=t["trace_ms"])
        except Exception as e:  # noqa: BLE001
            record_error(row, e, "trace")
        del tree, mesh
        clear_cache()
        try:
            q = _quality(gen, cfg["quality_triangles"], limit, device, cfg, qcache)
            row.update(q)
        except Exception as e:  # noqa: BLE001
            record_error(row, e, "reference comparison")
    sec.notes.append("xfer ms: host<->device copy time of phase 2, the part hidden beside builds included "
                     "(transfer_hidden_ms); phase 1's copies are in its own time; with overlap_transfers the "
                     "uploads and node/id downloads run beside builds, timeline PNGs per row; "
                     "serial_build_ms / overlap_speedup: the same build with copies in line")
    sec.notes.append(f"Ttrace vs ref: primary-ray Mrays/s of the out-of-core tree / of the reference (full-sweep SAH) "
                     f"tree, both on the same generator at {cfg['quality_triangles']:,} triangles, same rays")
    return sec
