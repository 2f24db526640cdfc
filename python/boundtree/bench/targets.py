"""Throughput targets of the issues (H100): kd-tree build >= 150 Mtri/s and BVH in-core
>= 500 Mtri/s on ~8M triangles, out-of-core BVH >= 100 Mtri/s under 1 GiB, and primary-ray
trace >= 1000 Mrays/s (BVH) and >= 500 Mrays/s (kd-tree) on ~1M triangles.
Pass/fail is judged only on CUDA; on the CPU the figures are reported with 'n/a'."""

from __future__ import annotations

from .common import GiB, Section, load_scene, mtri_per_s, primary_rays, record_error, stat, timed_build, timed_trace

COLUMNS = [
    ("measure", "measure", "str"), ("scene", "scene", "str"), ("triangles", "tris", "int"),
    ("value", "value", "f1"), ("unit", "unit", "str"), ("target", "target", "f1"), ("verdict", "pass?", "str"),
    ("build_ms", "ms", "ms"), ("host_ms", "host ms", "ms"), ("device_value", "w/o host", "f1"),
    ("fetch_ms", "fetch ms", "ms"), ("peak_bytes", "Mpeak MB", "mb"),
]

PHASES = ("reserve_ms", "setup_ms", "large_stage_ms", "small_stage_ms", "phase1_ms", "phase2_ms", "transfer_ms",
          "upload_ms", "copy_out_ms", "output_shrink_ms", "measures_ms")
# The parts of build_ms that are not the build on the device: reserving the pool, the mesh's
# upload, the tree's download (a tree that leaves the GPU), the out-of-core BVH's host sums.
# "w/o host" is the rate without them (what a mesh already on the GPU would see); the target is
# judged on build_ms.
HOST_PHASES = ("reserve_ms", "upload_ms", "copy_out_ms", "measures_ms")


def run(cfg, device, budget):
    import boundtree as bt

    sec = Section("targets", f"Targets (H100 goals; judged on cuda only) ({device})", COLUMNS)
    big, small = cfg["build_scene"], cfg["trace_scene"]
    builds = [
        ("kd-tree build", lambda m: bt.build_kdtree(m, device=device), cfg["kd_mtri"]),
        ("BVH build in-core", lambda m: bt.build_bvh(m, device=device, out_of_core=False), cfg["bvh_mtri"]),
        (f"BVH build out-of-core {cfg.get('ooc_limit', GiB) / 2**20:g} MB",
         lambda m: bt.build_bvh(m, memory_limit=cfg.get("ooc_limit", GiB), device=device, out_of_core=True),
         cfg["ooc_mtri"]),
    ]

    def verdict(v, target):
        if device != "cuda":
            return "n/a"
        return "n/a" if v is None else ("PASS" if v >= target else "FAIL")

    mesh = None
    for name, fn, target in builds:
        row = sec.row(measure=name, scene=big.label, unit="Mtri/s", target=target)
        if budget.expired():
            row["error"] = "skipped: suite time budget spent"
            continue
        try:
            mesh = mesh or load_scene(big, cache=False)
            row["triangles"] = mesh.num_triangles
            tree, b = timed_build(lambda: fn(mesh), cfg["repeats"])
            row.update(build_ms=b["build_ms"], peak_bytes=b["peak_bytes"],
                       value=mtri_per_s(mesh.num_triangles, b["build_ms"]), out_of_core=stat(tree, "out_of_core"))
            # Where the last build's time went (JSON only): the builder's own phase timers.
            row["phases_ms"] = {k: stat(tree, k) for k in PHASES if stat(tree, k) is not None}
            host = sum(row["phases_ms"].get(k, 0.0) for k in HOST_PHASES)
            row["host_ms"] = host
            if b["build_ms"] > host:
                row["device_value"] = mtri_per_s(mesh.num_triangles, b["build_ms"] - host)
            # A BVH left on the GPU brings its host arrays on first host use, outside build_ms.
            row["fetch_ms"] = tree._native.fetch_host_arrays() if stat(tree, "tree_on_device") else 0.0
            row["verdict"] = verdict(row["value"], target)
            del tree
        except Exception as e:  # noqa: BLE001
            record_error(row, e)
            row["verdict"] = "FAIL" if device == "cuda" else "n/a"
    del mesh
    traces = [("BVH primary rays", lambda m: bt.build_bvh(m, device=device), cfg["bvh_mrays"]),
              ("kd-tree primary rays", lambda m: bt.build_kdtree(m, device=device), cfg["kd_mrays"])]
    mesh = None
    for name, fn, target in traces:
        row = sec.row(measure=name, scene=small.label, unit="Mrays/s", target=target)
        if budget.expired():
            row["error"] = "skipped: suite time budget spent"
            continue
        try:
            mesh = mesh or load_scene(small)
            row["triangles"] = mesh.num_triangles
            tree = fn(mesh)
            o, d = primary_rays(mesh, cfg["width"], cfg["height"])
            _, _, t = timed_trace(tree, o, d, cfg["trace_repeats"], device=device)
            row.update(value=t["mrays_per_s"], build_ms=t["trace_ms"], rays=t["rays"])
            row["verdict"] = verdict(row["value"], target)
        except Exception as e:  # noqa: BLE001
            record_error(row, e)
            row["verdict"] = "FAIL" if device == "cuda" else "n/a"
    sec.notes.append("ms column: build time for builds, trace time for traces; rays: "
                     f"{cfg['width']}x{cfg['height']} primary")
    sec.notes.append("host ms: the last build's pool reservation, mesh upload, tree download and host stats; "
                     "w/o host: Mtri/s of build ms minus host ms (the verdict is on build ms); fetch ms: "
                     "an in-core CUDA BVH stays on the GPU (tree_on_device), and its host arrays come "
                     "on first host use, this long, outside build ms")
    return sec
