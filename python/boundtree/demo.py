"""The README's main job in one call: a procedural scene, both trees built under a memory
bound, a render with shadows, a PNG and a short table.

    import boundtree as bt
    result = bt.demo("demo.png")
"""

from __future__ import annotations

import time

import numpy as np

from .errors import Error
from .mesh import Mesh, scene
from .png import check_writable, write_png
from .trees import build_bvh, build_kdtree, parse_memory


def demo_scene(triangles: int = 200_000, seed: int = 0) -> Mesh:
    """A terrain (about 3/4 of the triangles) with instanced objects (the rest) lying on it."""
    triangles = int(triangles)
    if triangles < 100:
        raise Error(f"the demo scene needs at least 100 triangles, got {triangles}")
    n_obj = triangles // 4
    ter = scene("terrain", triangles - n_obj, seed)
    obj = scene("instances", n_obj, seed + 1)
    ov = obj.vertices.astype(np.float64)
    # Squash the pile into a layer resting on the terrain: x, y shrunk to the middle,
    # heights lifted to sit at (and a little above) the terrain's height there.
    ov[:, 0] = 15 + ov[:, 0] * 0.7
    ov[:, 1] = 15 + ov[:, 1] * 0.7
    tv = ter.vertices
    a = int(round(np.sqrt(tv.shape[0]))) - 1
    gx = np.clip(np.rint(ov[:, 0] / 100 * a), 0, a).astype(np.int64)
    gy = np.clip(np.rint(ov[:, 1] / 100 * a), 0, a).astype(np.int64)
    idx = np.clip(gy * (a + 1) + gx, 0, tv.shape[0] - 1)
    ground = tv[idx, 2].astype(np.float64)
    ov[:, 2] = ground + 1.0 + ov[:, 2] * 0.25
    v = np.concatenate([tv, ov.astype(np.float32)])
    i = np.concatenate([ter.indices, obj.indices + np.uint32(tv.shape[0])])
    return Mesh(v, i, name=f"demo:{triangles}")


def resolve_device(device):
    """(build device, render device) for a `device` argument of demo and animate: 'auto' is a
    GPU if there is one; 'gpu', 'cuda:N' and GPU lists build on those GPUs and render on the
    first (rendering uses one device)."""
    from . import backends

    if device in ("auto", "", None):
        device = "cuda" if "cuda" in backends() else "cpu"
    if device in ("gpu", "cuda:0"):
        device = "cuda"
    return device, ("cuda" if str(device).startswith("cuda") else device)


def demo(out="boundtree-demo.png", device="auto", triangles=None, memory_limit="default", size=None, lights=1,
         quiet=False):
    """Builds a kd-tree and a BVH of a procedural scene under `memory_limit`, renders the
    kd-tree (and the BVH, checking both images agree), writes `out` and prints a table.

    triangles: scene size (default 200,000 on the CPU, 2,000,000 on CUDA).
    size: image side (default 512 on the CPU, 1024 on CUDA). memory_limit: the build bound
        for both trees (None: unbounded; "default": 64MB on the CPU, 768MB on CUDA). out: PNG path (None: no file); checked before work.
    Returns a dict: device, triangles, width, height, png, images_equal, rows (one per tree:
    backend, tree, triangles, build_ms, peak_bytes, sah_cost, mrays_per_s, shadow_mrays_per_s,
    render_ms, error), total_s.
    """
    from .render import render

    t_start = time.perf_counter()
    if out is not None:
        out = check_writable(out)
    dev, render_dev = resolve_device(device)
    on_gpu = render_dev == "cuda"
    triangles = int(triangles or (2_000_000 if on_gpu else 200_000))
    side = int(size or (1024 if on_gpu else 512))
    if memory_limit == "default":
        memory_limit = "768MB" if on_gpu else "64MB"
    bound = parse_memory(memory_limit)
    mesh = demo_scene(triangles)
    rows, images = [], {}
    for name, builder in (("kdtree", build_kdtree), ("bvh", build_bvh)):
        row = {"backend": dev, "tree": name, "triangles": mesh.num_triangles}
        try:
            t0 = time.perf_counter()
            tree = builder(mesh, memory_limit=bound or None, device=dev)
            wall = (time.perf_counter() - t0) * 1e3
            st = tree._native.stats
            img, rs = render(tree, width=side, height=side, lights=lights, device=render_dev, up="z", return_stats=True)
            images[name] = img
            row.update(build_ms=float(st.get("build_ms", wall)), peak_bytes=int(st.get("peak_bytes", 0)),
                       sah_cost=float(tree.sah_cost()), mrays_per_s=float(rs["primary_mrays_per_s"]),
                       shadow_mrays_per_s=float(rs["shadow_mrays_per_s"]), render_ms=float(rs["render_ms"]),
                       error=None)
        except Error as e:
            row.update(build_ms=None, peak_bytes=None, sah_cost=None, mrays_per_s=None, shadow_mrays_per_s=None,
                       render_ms=None, error=str(e))
        rows.append(row)
    if not images:
        raise Error("demo: no tree could be built and rendered: " + "; ".join(r["error"] for r in rows))
    img = images.get("kdtree", images.get("bvh"))
    png = write_png(out, img) if out is not None else None
    equal = bool(np.array_equal(images["kdtree"], images["bvh"])) if len(images) == 2 else None
    result = {"device": dev, "triangles": mesh.num_triangles, "width": side, "height": side, "png": png,
              "memory_limit_bytes": bound, "images_equal": equal, "rows": rows,
              "total_s": time.perf_counter() - t_start}
    if not quiet:
        print(format_table(rows))
        if equal is not None:
            print(f"kd-tree and BVH images {'agree pixel for pixel' if equal else 'DIFFER'}")
        if png:
            print(f"wrote {png} ({side}x{side}) in {result['total_s']:.1f} s")
    return result


def format_table(rows) -> str:
    head = f"{'backend':<7} {'tree':<7} {'triangles':>10} {'build ms':>9} {'Mpeak MB':>9} {'SAH':>8} {'Mrays/s':>8}"
    lines = [head, "-" * len(head)]
    for r in rows:
        if r.get("error"):
            lines.append(f"{r['backend']:<7} {r['tree']:<7} {r['triangles']:>10}  failed: {r['error']}")
            continue
        lines.append(f"{r['backend']:<7} {r['tree']:<7} {r['triangles']:>10} {r['build_ms']:>9.1f} "
                     f"{r['peak_bytes'] / 2**20:>9.1f} {r['sah_cost']:>8.2f} {r['mrays_per_s']:>8.2f}")
    return "\n".join(lines)
