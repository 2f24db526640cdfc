"""Peers in the same run, on the same machine, scenes and rays:

- Embree 4 (PyPI `embreex`) on the host CPU cores: scene build (TriangleMesh + commit, Embree's
  own multi-threaded BVH builder) and closest-hit tracing. embreex traces one ray at a time
  under the GIL, so the rays are split over forked worker processes (one per core) that share
  the committed scene; the single-process rate is kept too.
- NVIDIA Warp (PyPI `warp-lang`): wp.Mesh construction (its GPU BVH builder; points and
  indices already on the device, wp.synchronize() after) and a kernel calling
  wp.mesh_query_ray for every ray (rays already on the device, wp.synchronize() after).

Ratio columns are boundtree / peer: build time (below 1: boundtree faster) and Mrays/s
(above 1: boundtree faster). boundtree's side is its BVH (in core, unbounded) built and traced
on the suite's device. 'agree' is the fraction of rays on which the peer and boundtree report
the same triangle (or both miss).
"""

from __future__ import annotations

import os
import time

import numpy as np

from .common import (Section, error_string, hit_agreement, load_scene, median, primary_rays, record_error, repeat,
                     timed_build, timed_trace)

COLUMNS = [
    ("scene", "scene", "str"), ("triangles", "tris", "int"), ("peer", "peer", "str"),
    ("peer_build_ms", "peer build ms", "ms"), ("bt_build_ms", "bt build ms", "ms"), ("build_ratio", "build bt/peer", "f2"),
    ("peer_mrays_per_s", "peer Mrays/s", "f1"), ("bt_mrays_per_s", "bt Mrays/s", "f1"),
    ("trace_ratio", "trace bt/peer", "f2"), ("agree", "agree", "pct"),
]


def peer_versions():
    out = {}
    try:
        import embreex  # noqa: F401
        from importlib.metadata import version

        out["embreex"] = version("embreex")
    except Exception as e:  # noqa: BLE001
        out["embreex"] = f"unavailable ({error_string(e)})"
    try:
        import warp as wp

        out["warp"] = getattr(wp.config, "version", None) or getattr(wp, "__version__", "?")
    except Exception as e:  # noqa: BLE001
        out["warp"] = f"unavailable ({error_string(e)})"
    return out


def available():
    v = peer_versions()
    return [k for k, s in v.items() if not str(s).startswith("unavailable")]


# ----------------------------------------------------------------------------- Embree

_EMB = {}


def _emb_chunk(bounds):
    a, b = bounds
    s, o, d = _EMB["scene"], _EMB["o"], _EMB["d"]
    r = s.run(o[a:b], d[a:b], output=1)
    return a, np.asarray(r["primID"], np.int32), np.asarray(r["tfar"], np.float32)


def embree(mesh, o, d, repeats, trace_repeats):
    from embreex import mesh_construction, rtcore_scene

    v = np.ascontiguousarray(mesh.vertices, np.float32)
    idx = np.ascontiguousarray(mesh.indices.astype(np.int32))
    one_o, one_d = o[:1].copy(), d[:1].copy()

    def build():
        s = rtcore_scene.EmbreeScene()
        mesh_construction.TriangleMesh(s, v, idx)
        s.run(one_o, one_d)  # the first query commits the scene: Embree's BVH build
        return s

    scenes, walls = repeat(build, repeats, warmup=1)
    scene = scenes[-1]
    out = {"peer_build_ms": median(walls)}
    # single process
    n1 = min(len(o), 65536)
    _, w1 = repeat(lambda: scene.run(o[:n1], d[:n1]), 3, warmup=1)
    out["peer_mrays_per_s_1proc"] = n1 / (median(w1) * 1e3)
    # all cores: forked workers share the committed scene (copy-on-write)
    nproc = max(1, min(os.cpu_count() or 1, 64))
    prim = None
    try:
        import multiprocessing as mp

        _EMB.update(scene=scene, o=o, d=d)
        chunks = [(k * len(o) // (nproc * 4), (k + 1) * len(o) // (nproc * 4)) for k in range(nproc * 4)]
        ctx = mp.get_context("fork")
        with ctx.Pool(nproc) as pool:
            def run_all():
                p = np.empty(len(o), np.int32)
                for a, pr, _t in pool.map(_emb_chunk, chunks):
                    p[a:a + len(pr)] = pr
                return p

            res, walls = repeat(run_all, trace_repeats, warmup=1)
        prim = res[-1]
        out["peer_mrays_per_s"] = len(o) / (median(walls) * 1e3)
        out["peer_processes"] = nproc
    except Exception as e:  # noqa: BLE001
        out["peer_parallel_error"] = error_string(e)
        r = scene.run(o, d, output=1)
        prim = np.asarray(r["primID"], np.int32)
        out["peer_mrays_per_s"] = out["peer_mrays_per_s_1proc"]
        out["peer_processes"] = 1
    finally:
        _EMB.clear()
    return out, prim


# ----------------------------------------------------------------------------- Warp

def _warp_kernel():
    from ._warp_kernel import bt_bench_mesh_rays

    return bt_bench_mesh_rays


def warp(mesh, o, d, repeats, trace_repeats, device):
    import warp as wp

    wp.config.quiet = True
    wp.init()
    dev = "cuda:0" if device == "cuda" else "cpu"
    if dev.startswith("cuda") and not wp.is_cuda_available():
        raise RuntimeError("warp sees no CUDA device")
    if dev == "cpu" and not wp.is_cpu_available():
        raise RuntimeError("warp's CPU backend (warp-clang) is not installed (the repacked wheel drops it)")
    kernel = _warp_kernel()
    pts = wp.array(np.ascontiguousarray(mesh.vertices, np.float32), dtype=wp.vec3, device=dev)
    ind = wp.array(np.ascontiguousarray(mesh.indices.reshape(-1).astype(np.int32)), dtype=int, device=dev)
    wp.synchronize()

    def build():
        m = wp.Mesh(points=pts, indices=ind)
        wp.synchronize()
        return m

    meshes, walls = repeat(build, repeats, warmup=1)
    wm = meshes[-1]
    del meshes[:-1]
    out = {"peer_build_ms": median(walls)}
    wo = wp.array(o, dtype=wp.vec3, device=dev)
    wd = wp.array(d, dtype=wp.vec3, device=dev)
    t = wp.zeros(len(o), dtype=float, device=dev)
    f = wp.zeros(len(o), dtype=int, device=dev)

    def trace():
        wp.launch(kernel, dim=len(o), inputs=[wm.id, wo, wd, t, f], device=dev)
        wp.synchronize()

    _, walls = repeat(trace, trace_repeats, warmup=1)
    out["peer_mrays_per_s"] = len(o) / (median(walls) * 1e3)
    prim = f.numpy().astype(np.int32)
    return out, prim


# ----------------------------------------------------------------------------- table


def run(cfg, device, budget):
    import boundtree as bt

    versions = peer_versions()
    sec = Section("peers", f"Peers: same scenes, same {cfg['width']}x{cfg['height']} primary rays ({device})", COLUMNS)
    sec.extra["versions"] = versions
    sec.extra["scenes"] = [s.to_json() for s in cfg["scenes"]]
    for spec in cfg["scenes"]:
        if budget.expired():
            for p in cfg["peers"]:
                sec.row(scene=spec.label, peer=p, error="skipped: suite time budget spent")
            continue
        base = {"scene": spec.label}
        try:
            mesh = load_scene(spec)
            base["triangles"] = mesh.num_triangles
            o, d = primary_rays(mesh, cfg["width"], cfg["height"])
            tree, b = timed_build(lambda: bt.build_bvh(mesh, device=device, out_of_core=False), cfg["repeats"])
            _, bt_prim, tr = timed_trace(tree, o, d, cfg["trace_repeats"], device=device)
            base.update(bt_build_ms=b["build_ms"], bt_mrays_per_s=tr["mrays_per_s"], bt_trace_call_ms=tr["trace_call_ms"])
            del tree
        except Exception as e:  # noqa: BLE001
            for p in cfg["peers"]:
                record_error(sec.row(peer=p, **base), e, "boundtree")
            continue
        for p in cfg["peers"]:
            row = sec.row(peer=p, **base)
            if str(versions.get(p, "")).startswith("unavailable"):
                row["error"] = f"{p} {versions[p]}"
                row["expected_failure"] = bool(cfg.get("peers_optional"))
                continue
            try:
                row["peer_version"] = versions.get(p)
                if p == "embreex":
                    res, prim = embree(mesh, o, d, cfg["repeats"], cfg["trace_repeats"])
                else:
                    res, prim = warp(mesh, o, d, cfg["repeats"], cfg["trace_repeats"], device)
                row.update(res)
                row["build_ratio"] = row["bt_build_ms"] / row["peer_build_ms"] if row["peer_build_ms"] else None
                row["trace_ratio"] = (row["bt_mrays_per_s"] / row["peer_mrays_per_s"]
                                      if row["peer_mrays_per_s"] and row["bt_mrays_per_s"] else None)
                row["agree"] = hit_agreement(prim, bt_prim)
            except Exception as e:  # noqa: BLE001
                record_error(row, e, p)
    sec.notes.append("build bt/peer < 1 and trace bt/peer > 1 favour boundtree; embree traces on "
                     "forked processes, one per core (embreex holds the GIL per call)")
    return sec
