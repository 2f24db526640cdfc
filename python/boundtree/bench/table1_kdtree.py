"""Table 1: kd-tree build time, trace time of primary rays, and Mpeak per scene (unbounded).

Paper: Ttree, Ttrace (1024x1024, primary + shadow rays), Mpeak (final tree included, scene
data not). Here: build_ms from the builder's stats (median of repeats), trace_ms of the same
width x height primary rays through tree.trace (median), and, where bt.render exists, the
render time (primary + shadow rays to 1 light; 2 for the Fairy Forest stand-in as in Fig. 7a).
"""

from __future__ import annotations

from .common import (Section, load_scene, mtri_per_s, primary_rays, record_error, stat, timed_build,
                     timed_trace)

COLUMNS = [
    ("scene", "scene", "str"), ("paper", "paper scene", "str"), ("triangles", "tris", "int"),
    ("build_ms", "Ttree ms", "ms"), ("mtri_per_s", "Mtri/s", "f1"), ("trace_ms", "Ttrace ms", "ms"),
    ("mrays_per_s", "Mrays/s", "f1"), ("render_ms", "render ms", "ms"), ("peak_bytes", "Mpeak MB", "mb"),
    ("small_node_stages", "#SNS", "int"), ("sah_cost", "SAH", "f1"), ("nodes", "nodes", "int"),
]


def run(cfg, device, budget):
    import boundtree as bt

    sec = Section("table1", f"Table 1: kd-tree, unbounded, {cfg['width']}x{cfg['height']} primary rays ({device})",
                  COLUMNS)
    sec.extra["scenes"] = [s.to_json() for s in cfg["scenes"]]
    for spec in cfg["scenes"]:
        row = sec.row(scene=spec.label, paper=spec.paper, source=spec.describe())
        if budget.expired():
            row["error"] = "skipped: suite time budget spent"
            continue
        try:
            mesh = load_scene(spec)
            row["triangles"] = mesh.num_triangles
            tree, b = timed_build(lambda: bt.build_kdtree(mesh, memory_limit=None, device=device), cfg["repeats"])
            row.update(build_ms=b["build_ms"], wall_ms=b["wall_ms"], peak_bytes=b["peak_bytes"],
                       mtri_per_s=mtri_per_s(mesh.num_triangles, b["build_ms"]),
                       small_node_stages=stat(tree, "small_node_stages"), rollbacks=stat(tree, "rollbacks"),
                       sah_cost=stat(tree, "sah_cost"), nodes=stat(tree, "nodes"),
                       large_stage_ms=stat(tree, "large_stage_ms"), small_stage_ms=stat(tree, "small_stage_ms"))
        except Exception as e:  # noqa: BLE001
            record_error(row, e, "build")
            continue
        try:
            o, d = primary_rays(mesh, cfg["width"], cfg["height"])
            _, prim, t = timed_trace(tree, o, d, cfg["trace_repeats"], device=device)
            row.update(trace_ms=t["trace_ms"], trace_wall_ms=t["trace_wall_ms"], mrays_per_s=t["mrays_per_s"],
                       rays=t["rays"], hit_fraction=float((prim >= 0).mean()))
        except Exception as e:  # noqa: BLE001
            record_error(row, e, "trace")
        if cfg.get("render", True):
            try:
                lights = 2 if "Fairy" in spec.paper else 1
                res = [bt.render(tree, mesh=mesh, width=cfg["width"], height=cfg["height"], lights=lights,
                                 device=device, return_stats=True)[1] for _ in range(1 + cfg["trace_repeats"])][1:]
                from .common import median

                row["render_ms"] = median([r["primary_ms"] + r["shadow_ms"] for r in res])
                row["render_primary_mrays_per_s"] = median([r.get("primary_mrays_per_s") for r in res])
                row["render_shadow_mrays_per_s"] = median([r.get("shadow_mrays_per_s") for r in res])
            except Exception as e:  # noqa: BLE001
                record_error(row, e, "render")
        del tree
    return sec
