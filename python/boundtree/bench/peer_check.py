"""Standalone check that the peer wheels work on this machine (needs numpy only, not boundtree):

    python3 python/boundtree/bench/peer_check.py [cuda|cpu]

Builds a UV sphere, traces rays at it with Embree (embreex) and Warp (wp.Mesh +
wp.mesh_query_ray), and prints versions, timings and whether the two agree."""

import os
import sys
import time

import numpy as np


def sphere(n_lat=200, n_lon=400):
    th = np.linspace(0, np.pi, n_lat + 1)
    ph = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    t, p = np.meshgrid(th, ph, indexing="ij")
    v = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], -1).reshape(-1, 3).astype(np.float32)
    i0 = np.arange(n_lat)[:, None] * n_lon + np.arange(n_lon)[None, :]
    i1 = np.arange(n_lat)[:, None] * n_lon + (np.arange(n_lon)[None, :] + 1) % n_lon
    a, b, c, d = i0, i1, i0 + n_lon, i1 + n_lon
    tri = np.concatenate([np.stack([a, c, b], -1).reshape(-1, 3), np.stack([b, c, d], -1).reshape(-1, 3)])
    return v, tri.astype(np.int32)


def main():
    dev = sys.argv[1] if len(sys.argv) > 1 else "cuda"
    v, tri = sphere()
    rng = np.random.default_rng(0)
    n = 1 << 18
    o = np.tile(np.array([[0.0, 0.0, 3.0]], np.float32), (n, 1))
    tgt = rng.uniform(-1.2, 1.2, (n, 3)).astype(np.float32)
    tgt[:, 2] = 0
    d = tgt - o
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    print(f"python {sys.version.split()[0]}, numpy {np.__version__}, {len(tri)} triangles, {n} rays")
    pe = pw = None
    try:
        import embreex
        from embreex import mesh_construction, rtcore_scene

        t0 = time.perf_counter()
        s = rtcore_scene.EmbreeScene()
        mesh_construction.TriangleMesh(s, v, tri)
        s.run(o[:1], d[:1])
        t1 = time.perf_counter()
        r = s.run(o, d, output=1)
        t2 = time.perf_counter()
        pe = np.asarray(r["primID"])
        print(f"embreex {embreex.__version__}: build {1e3 * (t1 - t0):.1f} ms, trace {n / (t2 - t1) / 1e6:.2f} Mrays/s "
              f"(1 process), hits {np.mean(pe >= 0):.3f}")
    except Exception as e:  # noqa: BLE001
        print(f"embreex FAILED: {type(e).__name__}: {e}")
    try:
        sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
        import warp as wp

        wp.init()
        wdev = "cuda:0" if dev == "cuda" else "cpu"
        from _warp_kernel import bt_bench_mesh_rays

        pts = wp.array(v, dtype=wp.vec3, device=wdev)
        ind = wp.array(tri.reshape(-1), dtype=int, device=wdev)
        m = wp.Mesh(points=pts, indices=ind)
        wo, wd = wp.array(o, dtype=wp.vec3, device=wdev), wp.array(d, dtype=wp.vec3, device=wdev)
        tt, ff = wp.zeros(n, dtype=float, device=wdev), wp.zeros(n, dtype=int, device=wdev)
        wp.launch(bt_bench_mesh_rays, dim=n, inputs=[m.id, wo, wd, tt, ff], device=wdev)
        wp.synchronize()
        t0 = time.perf_counter()
        m = wp.Mesh(points=pts, indices=ind)
        wp.synchronize()
        t1 = time.perf_counter()
        wp.launch(bt_bench_mesh_rays, dim=n, inputs=[m.id, wo, wd, tt, ff], device=wdev)
        wp.synchronize()
        t2 = time.perf_counter()
        pw = ff.numpy()
        print(f"warp {wp.config.version} on {wdev}: build {1e3 * (t1 - t0):.2f} ms, trace {n / (t2 - t1) / 1e6:.1f} "
              f"Mrays/s, hits {np.mean(pw >= 0):.3f}")
    except Exception as e:  # noqa: BLE001
        print(f"warp FAILED: {type(e).__name__}: {e}")
    if pe is not None and pw is not None:
        print(f"embree/warp agree on {np.mean(np.where(pe < 0, -1, pe) == np.where(pw < 0, -1, pw)):.4f} of rays")
    return 0


if __name__ == "__main__":
    sys.exit(main())
