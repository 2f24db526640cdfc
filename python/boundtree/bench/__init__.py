"""Benchmarks: the paper's Tables 1-3 and Fig. 8, the issues' throughput targets, and peers.

    from boundtree.bench import run_suite
    results = run_suite("quick", out_dir="bench-out", device="cpu")

Suites: 'quick' (small scenes; runs on a 2-core CPU in a few minutes; the CI smoke test),
'paper' (GPU: the paper's scene sizes), 'peers' (Embree via embreex, NVIDIA Warp via
warp-lang, against boundtree on the same scenes and rays). ``smoke=True`` shrinks 'quick'
further (tests). Writes out_dir/results.json, out_dir/summary.md and PNG plots; prints a
table per section. See bench/README.md.

Environment: BOUNDTREE_BENCH_SECTIONS=table1,table3 runs only those sections;
BOUNDTREE_BENCH_BUDGET_S overrides the suite's wall-clock budget (rows past it are recorded as
skipped); BOUNDTREE_BENCH_200M=1 adds the 200M-triangle Table 3 row to 'paper' (host RAM
permitting).
"""

from __future__ import annotations

import os
import sys
import time

from .common import GiB, MB, Budget, environment, error_string, inst, markdown_table, proc, resolve_device, shared
from .common import text_table, write_json

SECTIONS = ["table1", "table2", "table3", "fig8", "targets", "peers"]


def _paper_table1_scenes():
    return [
        shared("maple", "Fig. 7(a) Fairy Forest 178K"),
        shared("cruiser", "(extra: 180K thin parts)"),
        shared("turbineblade", "(extra: Turbine Blade scan 199K decimated)"),
        shared("igea", "(extra: 269K scan)"),
        shared("motorBike", "(extra: 332K CAD)"),
        shared("windAroundBuildings", "(extra: 400K architecture)"),
        inst("lucy x9", "lucy", 9, "Fig. 7(b) Dragon 871K"),
        inst("turbineblade x9", "turbineblade", 9, "Fig. 7(c) Turbine Blade 1,765K"),
        proc("terrain 2.2M", "terrain", 2_195_000, "Fig. 7(d) Soda Hall 2,195K"),
        inst("igea x15", "igea", 15, "Fig. 7(e) Neptune 4,008K"),
        inst("lucy x72", "lucy", 72, "Fig. 7(f) Asian Dragon 7,219K"),
        # the kd-tree issue's own sizes and the shared meshes not above
        proc("terrain 1M", "terrain", 1_000_000, "(1M procedural)"),
        proc("terrain 4M", "terrain", 4_000_000, "(4M procedural)"),
        proc("terrain 8M", "terrain", 8_000_000, "(8M procedural: the 150 Mtri/s goal)"),
        shared("suzanne", "(extra: 968 tris)"),
        shared("teapot", "(extra)"),
        shared("pig", "(extra)"),
        shared("bullet", "(extra)"),
        shared("armadillo", "(extra)"),
        shared("bunny", "(extra)"),
        shared("lucy", "(extra)"),
    ]


def suite_config(suite, smoke=False):
    """Every parameter of a suite (scenes, sizes, bounds, repeats). Kept in results.json."""
    if suite == "quick":
        w = 64 if smoke else 128
        rep = 1 if smoke else 3
        tr = 1 if smoke else 5
        if smoke:
            t1 = [shared("suzanne", "(tiny)"), proc("terrain 5k", "terrain", 5_000, "(procedural)")]
            t2 = [proc("terrain 5k", "terrain", 5_000, "(procedural)")]
        else:
            t1 = [shared("teapot", "(small)"), shared("bunny", "(69K scan)"),
                  proc("terrain 20k", "terrain", 20_000, "(procedural)"),
                  proc("instances 40k", "instances", 40_000, "(procedural)")]
            t2 = [proc("terrain 20k", "terrain", 20_000, "(procedural)"), shared("pig", "(17K)")]
        n3 = 8_000 if smoke else 30_000
        return {
            "suite": "quick", "smoke": smoke, "budget_s": 900,
            "table1": {"scenes": t1, "width": w, "height": w, "repeats": rep, "trace_repeats": tr},
            "table2": {"scenes": t2, "repeats": 1, "bisect_builds": 4 if smoke else 6},
            "table3": {"rows": [{"gen": "soup", "triangles": n3, "limit": 4 * MB, "compare_serial": True},
                                {"gen": "terrain", "triangles": n3, "limit": 3 * MB}],
                       "quality_triangles": n3, "width": w, "height": w, "repeats": rep, "trace_repeats": tr},
            "fig8": {"frames": 2, "max_triangles": 5_000 if smoke else 30_000, "memory_limit": "16MB",
                     "repeats": 1},
            "targets": {"build_scene": proc("terrain 10k" if smoke else "terrain 40k", "terrain",
                                            10_000 if smoke else 40_000),
                        "trace_scene": proc("terrain 10k" if smoke else "terrain 40k", "terrain",
                                            10_000 if smoke else 40_000),
                        "width": w, "height": w, "repeats": rep, "trace_repeats": tr, "ooc_limit": 4 * MB,
                        "kd_mtri": 150, "bvh_mtri": 500, "ooc_mtri": 100, "bvh_mrays": 1000, "kd_mrays": 500},
            "peers": {"scenes": [shared("bunny", "(69K)")] if not smoke else [shared("suzanne")],
                      "peers": ["embreex", "warp"], "peers_optional": True, "width": w, "height": w,
                      "repeats": rep, "trace_repeats": tr},
        }
    if suite == "paper":
        big_rows = [
            {"gen": "terrain", "triangles": 10_000_000, "limit": GiB, "paper": "Fig. 9(a) Thai Statue 10M"},
            {"gen": "instances", "triangles": 20_000_000, "limit": GiB, "paper": "Fig. 9(c) Swarm 20M",
             "compare_serial": True},
            {"gen": "instances", "triangles": 20_000_000, "limit": 256 * MB, "paper": "Swarm 20M, 256 MB"},
            {"gen": "terrain", "triangles": 50_000_000, "limit": GiB, "repeats": 1, "paper": "(50M)"},
        ]
        if os.environ.get("BOUNDTREE_BENCH_200M") == "1":
            big_rows.append({"gen": "soup", "triangles": 200_000_000, "limit": GiB, "repeats": 1, "warmup": 0,
                             "host_bytes_needed": 80 * GiB, "optional": True, "reserve_s": 120, "paper": "(200M)"})
        return {
            "suite": "paper", "smoke": False, "budget_s": 540,
            "table1": {"scenes": _paper_table1_scenes(), "width": 1024, "height": 1024, "repeats": 3,
                       "trace_repeats": 5},
            "table2": {"scenes": [inst("lucy x9", "lucy", 9, "Fig. 7(b) Dragon 871K"),
                                  inst("turbineblade x9", "turbineblade", 9, "Fig. 7(c) Turbine Blade 1,765K"),
                                  inst("igea x15", "igea", 15, "Fig. 7(e) Neptune 4,008K")],
                       "repeats": 3, "bisect_builds": 8},
            "table3": {"rows": big_rows, "quality_triangles": 1_500_000, "width": 1024, "height": 1024,
                       "repeats": 3, "trace_repeats": 5},
            "fig8": {"frames": 12, "max_triangles": 7_140_000, "memory_limit": "650MB", "repeats": 3},
            "targets": {"build_scene": proc("terrain 8M", "terrain", 8_000_000),
                        "trace_scene": proc("terrain 1M", "terrain", 1_000_000),
                        "width": 1024, "height": 1024, "repeats": 5, "trace_repeats": 5, "ooc_limit": GiB,
                        "kd_mtri": 150, "bvh_mtri": 500, "ooc_mtri": 100, "bvh_mrays": 1000, "kd_mrays": 500},
        }
    if suite == "peers":
        return {
            "suite": "peers", "smoke": False, "budget_s": 540,
            "peers": {"scenes": [shared("maple", "Fig. 7(a) Fairy Forest 178K"),
                                 shared("windAroundBuildings", "(400K architecture)"),
                                 inst("lucy x9", "lucy", 9, "Fig. 7(b) Dragon 871K"),
                                 proc("terrain 8M", "terrain", 8_000_000, "(8M procedural)")],
                      "peers": ["embreex", "warp"], "peers_optional": False, "width": 1024, "height": 1024,
                      "repeats": 3, "trace_repeats": 5},
        }
    raise ValueError(f"unknown suite '{suite}' (choose quick, paper or peers)")


def _sections_for(suite, cfg):
    want = [s for s in SECTIONS if s in cfg]
    env = os.environ.get("BOUNDTREE_BENCH_SECTIONS")
    if env:
        sel = [s.strip() for s in env.split(",") if s.strip()]
        want = [s for s in sel if s in want]  # in the order given: the budget runs out last
    return want


def _config_json(cfg):
    def conv(v):
        if hasattr(v, "to_json"):
            return v.to_json()
        if isinstance(v, dict):
            return {k: conv(x) for k, x in v.items()}
        if isinstance(v, list):
            return [conv(x) for x in v]
        return v

    return conv(cfg)


SUMMARY_COLUMNS = {
    "table1": ["scene", "triangles", "build_ms", "mtri_per_s", "trace_ms", "mrays_per_s", "peak_bytes",
               "small_node_stages"],
    "table2": ["scene", "bound_label", "memory_limit", "small_node_stages", "peak_bytes", "build_ms", "same_tree"],
    "table3": ["scene", "memory_limit", "peak_bytes", "build_ms", "mtri_per_s", "batches", "rel_trace_speed"],
    "fig8": ["frame", "triangles", "peak_bytes", "build_ms", "small_node_stages"],
    "targets": ["measure", "value", "unit", "target", "verdict"],
    "peers": ["scene", "peer", "peer_build_ms", "bt_build_ms", "build_ratio", "peer_mrays_per_s", "bt_mrays_per_s",
              "trace_ratio", "agree"],
}


def run_suite(suite="quick", out_dir="bench-out", device="auto", smoke=False, sections=None, budget_s=None,
              quiet=False):
    """Runs a suite; returns the results dict that is also written to out_dir/results.json."""
    cfg = suite_config(suite, smoke=smoke)
    dev = resolve_device(device)
    if out_dir:
        os.makedirs(out_dir, exist_ok=True)
    budget = Budget(budget_s or float(os.environ.get("BOUNDTREE_BENCH_BUDGET_S", 0) or cfg["budget_s"]))
    env = environment(dev)
    try:
        from .peers import peer_versions

        env["peers"] = peer_versions()
    except Exception as e:  # noqa: BLE001
        env["peers"] = {"error": error_string(e)}
    results = {"suite": suite, "smoke": smoke, "device": dev, "environment": env, "config": _config_json(cfg),
               "sections": {}, "schema": 1}
    todo = sections or _sections_for(suite, cfg)
    _sections_cache.clear()
    out = sys.stdout

    def say(text):
        if not quiet:
            print(text, file=out, flush=True)

    say(f"boundtree bench --suite {suite} --device {dev}  GPU: {env.get('gpu_model') or 'none'}  "
        f"CPU: {env.get('cpu_model')}  commit: {(env.get('commit') or '?')[:10]}")
    for name in todo:
        t0 = time.perf_counter()
        try:
            sec = _run_section(name, cfg[name], dev, budget, out_dir)
        except Exception as e:  # noqa: BLE001  (a section that cannot even start)
            from .common import Section

            sec = Section(name, f"{name} (failed)", [("part", "part", "str")])
            sec.row(part=name, error=error_string(e))
        sec.extra["section_s"] = time.perf_counter() - t0
        results["sections"][name] = sec.to_json()
        say("")
        say(text_table(sec))
        say(f"  ({sec.extra['section_s']:.1f} s)")
        if out_dir:
            write_json(os.path.join(out_dir, "results.json"), results)  # partial results survive a kill
    results["total_s"] = budget.elapsed()
    if out_dir:
        write_json(os.path.join(out_dir, "results.json"), results)
        with open(os.path.join(out_dir, "summary.md"), "w") as f:
            f.write(summary_markdown(results, _sections_cache))
    say(f"\nwrote {out_dir}/results.json, summary.md ({results['total_s']:.0f} s)")
    return results


_sections_cache: dict = {}


def _run_section(name, cfg, dev, budget, out_dir):
    from . import fig8_animation, peers, table1_kdtree, table2_bounds, table3_ooc_bvh, targets

    if name == "table1":
        sec = table1_kdtree.run(cfg, dev, budget)
    elif name == "table2":
        sec = table2_bounds.run(cfg, dev, budget, out_dir)
    elif name == "table3":
        sec = table3_ooc_bvh.run(cfg, dev, budget, out_dir)
    elif name == "fig8":
        sec = fig8_animation.run(cfg, dev, budget, out_dir)
    elif name == "targets":
        sec = targets.run(cfg, dev, budget)
    elif name == "peers":
        sec = peers.run(cfg, dev, budget)
    else:
        raise ValueError(f"unknown section {name}")
    _sections_cache[name] = sec
    return sec


def summary_markdown(results, secs):
    env = results["environment"]
    lines = [f"## boundtree bench `{results['suite']}` on {results['device']}",
             "",
             f"GPU {env.get('gpu_model') or 'none'} (driver {env.get('gpu_driver') or '-'}), CPU {env.get('cpu_model')} "
             f"x{env.get('cpu_count')}, commit {(env.get('commit') or '?')[:10]}, {env.get('date')}, "
             f"{results.get('total_s', 0):.0f} s. Peers: {env.get('peers')}", ""]
    for name, sec in secs.items():
        if name not in results["sections"]:
            continue
        cols = SUMMARY_COLUMNS.get(name)
        lines.append(markdown_table(sec, cols))
        errs = sum(1 for r in sec.rows if r.get("error") and not r.get("expected_failure"))
        exp = sum(1 for r in sec.rows if r.get("error") and r.get("expected_failure"))
        if errs or exp:
            lines.append(f"\n{errs} row(s) with errors, {exp} expected failure(s) (e.g. a bound below the minimum): "
                         "see results.json")
        lines.append("")
    return "\n".join(lines) + "\n"
