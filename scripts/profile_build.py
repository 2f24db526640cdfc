#!/usr/bin/env python3
"""Where a build's time goes: wall time, the builder's own phase times and, with profile=True,
the synchronised per-label times of every exec-layer call (top labels by total ms).

    python3 scripts/profile_build.py [--device cuda] [--tree kd,bvh] [--sizes 1M,4M,8M] [--json FILE]
                                     [--compare-warp] [--memory 0.8x ...]

--compare NAME=VALUE (repeatable) also times the same builds with that environment switch in
the same run and checks that the trees are equal: BOUNDTREE_WARP_KERNELS=0 (the GPU's one-thread
twins of its warp-cooperative kernels; --compare-warp for short), BOUNDTREE_STAGED_COPIES=0
(large host <-> GPU copies straight from pageable memory rather than through pinned chunks).

--memory BOUND (repeatable) also profiles each build under a bound: '0.8x' of that tree's
unbounded peak_bytes, or a memory_limit ('150MB', as the library reads it); it says where a
bounded build's extra time goes (the PBFS small node stages).

Scenes are instanced copies of the procedural terrain (``boundtree.scene("instances", n)``).
Profiled builds synchronise after every labelled call, so their total is slower than an
unprofiled build; the unprofiled median is the figure to quote, the labels say where it goes.
"""
import argparse
import json
import os
import statistics
import sys
import time

import boundtree


def parse_size(s):
    s = s.strip().upper()
    mult = {"K": 1e3, "M": 1e6}.get(s[-1], 1)
    return int(float(s.rstrip("KM")) * mult)


def build(tree, mesh, device, **kw):
    fn = boundtree.build_kdtree if tree == "kd" else boundtree.build_bvh
    t0 = time.perf_counter()
    t = fn(mesh, device=device, **kw)
    return t, (time.perf_counter() - t0) * 1e3


def compare_variant(switch, tree, mesh, device, repeats, reference, row, **kw):
    """The same build with one environment switch set, against the default row."""
    name, _, value = switch.partition("=")
    before = os.environ.get(name)
    os.environ[name] = value
    try:
        ms, copy_ms = [], []
        try:
            build(tree, mesh, device, **kw)
        except boundtree.MemoryLimitError as e:  # a switch can move the smallest bound
            return {"switch": switch, "error": str(e), "build_ms": float("nan"), "copy_out_ms": float("nan"),
                    "default_vs_variant": float("nan"), "same_tree": None, "profile": {}}
        for _ in range(repeats):
            tv, _w = build(tree, mesh, device, **kw)
            ms.append(tv.stats["build_ms"])
            copy_ms.append(tv._native.stats.get("copy_out_ms", 0.0))
        tp, _w = build(tree, mesh, device, profile=True, **kw)  # where the variant's time goes, label by label
        prof = {k[3:]: v for k, v in tp._native.stats.items() if k.startswith("ms.")}
    finally:
        if before is None:
            del os.environ[name]
        else:
            os.environ[name] = before
    return {"switch": switch, "build_ms": statistics.median(ms), "copy_out_ms": statistics.median(copy_ms),
            "default_vs_variant": statistics.median(ms) / row["build_ms"],
            "same_tree": tv.digest() == reference.digest(), "profile": prof,
            "small_node_stages": tv._native.stats.get("small_node_stages"), "peak_bytes": tv._native.stats.get("peak_bytes")}


def profile_row(a, tree, mesh, bound_label, **kw):
    """Times and profiles one build configuration; prints its table and returns its row."""
    build(tree, mesh, a.device, **kw)  # warm-up (module load, first reservation)
    walls, ms = [], []
    for _ in range(a.repeats):
        t, w = build(tree, mesh, a.device, **kw)
        walls.append(w)
        ms.append(t.stats["build_ms"])
    st = dict(t._native.stats)
    if st.get("tree_on_device"):
        # A tree left on the GPU: its host arrays come on first host use, outside build_ms.
        st["host_fetch_ms"] = t._native.fetch_host_arrays()
    tp, wp = build(tree, mesh, a.device, profile=True, **kw)
    prof = {k[3:]: v for k, v in tp._native.stats.items() if k.startswith("ms.")}
    row = {
        "tree": tree, "scene": a.scene, "triangles": mesh.num_triangles, "bound": bound_label,
        "memory_limit": kw.get("memory_limit"),
        "backend": st.get("backend"), "wall_ms": statistics.median(walls),
        "build_ms": statistics.median(ms),
        "mtri_s": mesh.num_triangles / statistics.median(ms) / 1e3,
        "profiled_wall_ms": wp, "labels_ms": sum(prof.values()),
        "stats": {k: v for k, v in st.items() if k.endswith("_ms") or k in (
            "large_iterations", "small_node_stages", "small_roots", "rollbacks", "nodes", "peak_bytes", "batches",
            "pool_allocations", "out_of_core")},
        "profile": dict(sorted(prof.items(), key=lambda kv: -kv[1])),
        "calls": {k: int(tp._native.stats.get("calls." + k) or 0) for k in prof},
        "digest": t.digest(),
    }
    row["variants"] = [compare_variant(sw, tree, mesh, a.device, a.repeats, t, row, **kw) for sw in a.compare]
    where = "" if bound_label == "unbounded" else f" under {bound_label} ({kw['memory_limit'] / 2**20:.1f} MiB)"
    print(f"\n== {tree} {a.scene} {mesh.num_triangles:,} tris on {row['backend']}{where}: "
          f"build {row['build_ms']:.1f} ms ({row['mtri_s']:.1f} Mtri/s), wall {row['wall_ms']:.1f} ms; "
          f"profiled {wp:.1f} ms, labels sum {row['labels_ms']:.1f} ms, "
          f"{sum(row['calls'].values())} labelled calls ({row['calls'].get('exec: copy to host', 0)} copies to the host)")
    print("   " + ", ".join(f"{k}={v:.1f}" if isinstance(v, float) else f"{k}={v}"
                           for k, v in row["stats"].items()))
    for v in row["variants"]:
        if v.get("error"):
            print(f"   {v['switch']}: {v['error']}")
            continue
        print(f"   {v['switch']}: build {v['build_ms']:.1f} ms (default {v['default_vs_variant']:.2f}x faster), "
              f"copy_out {v['copy_out_ms']:.1f} ms, same tree: {v['same_tree']}, "
              f"small node stages {v['small_node_stages']}, peak {(v['peak_bytes'] or 0) / 2**20:.1f} MiB")
    events = t.timeline() if tree == "bvh" and st.get("out_of_core") else []
    if events:  # an out-of-core build's spans (unprofiled build): where phase 2 waits
        row["timeline"] = events
        end = max(e["end_ms"] for e in events)
        print(f"   timeline of the last unprofiled build (ends {end:.1f} ms of {t.stats['build_ms']:.1f}): " +
              "; ".join(f"{e['what']}#{e['batch']} {e['start_ms']:.1f}-{e['end_ms']:.1f}" for e in events))
    names = [v["switch"].split("=")[0].replace("BOUNDTREE_", "") + "=" + v["switch"].split("=")[1]
             for v in row["variants"]]
    print("   " + " " * 30 + "".join(f"{n:>22s}" for n in names))
    for k, v in list(row["profile"].items())[: a.top]:
        calls = tp._native.stats.get("calls." + k)
        alt = "".join(f"{w['profile'].get(k, 0.0):19.2f} ms" for w in row["variants"])
        print(f"   {v:9.2f} ms  {int(calls or 0):6d} calls  {k:34s}{alt}")
    sys.stdout.flush()
    return row


def bound_bytes(spec, unbounded_peak):
    """A --memory bound: '0.8x' (of the unbounded build's peak_bytes) or what memory_limit takes
    ('150MB', '2e8'; boundtree.parse_memory)."""
    spec = spec.strip()
    if spec.endswith("x"):
        return int(float(spec[:-1]) * unbounded_peak)
    return boundtree.parse_memory(spec)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="auto")
    ap.add_argument("--tree", default="kd,bvh")
    ap.add_argument("--sizes", default="1M,4M,8M")
    ap.add_argument("--scene", default="instances")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--top", type=int, default=14)
    ap.add_argument("--json")
    ap.add_argument("--compare", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--compare-warp", action="store_true")
    ap.add_argument("--memory", action="append", default=[], metavar="BOUND",
                    help="also profile under this bound: '0.8x' of the unbounded peak, or a memory_limit such as '150MB'")
    a = ap.parse_args()
    if a.compare_warp:
        a.compare.append("BOUNDTREE_WARP_KERNELS=0")
    out = []
    for size in a.sizes.split(","):
        n = parse_size(size)
        mesh = boundtree.scene(a.scene, n)
        for tree in a.tree.split(","):
            row = profile_row(a, tree, mesh, "unbounded")
            out.append(row)
            for spec in a.memory:
                # Same scene and tree under a bound: where the bounded build's extra time goes.
                lim = bound_bytes(spec, row["stats"]["peak_bytes"])
                try:
                    r = profile_row(a, tree, mesh, spec, memory_limit=lim)
                except boundtree.MemoryLimitError as e:
                    print(f"\n== {tree} {mesh.num_triangles:,} tris under {spec}: {e}")
                    continue
                r["same_tree_as_unbounded"] = r["digest"] == row["digest"]
                print(f"   same tree as unbounded: {r['same_tree_as_unbounded']}")
                out.append(r)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
