#!/usr/bin/env python3
"""GPU gallery and ray throughput (issue: rendering): renders shared scenes and a procedural
scene at 1024x1024 with both trees, checks that kd-tree and BVH images agree, and measures
primary and shadow rays per second. Writes PNGs and gallery.json into the folder given.

    python3 scripts/render_gallery.py OUT_DIR [--device cuda] [--scenes a.ply,b.obj] [--procedural terrain:5000000]
"""

import argparse
import json
import os
import statistics
import sys
import time

import numpy as np

import boundtree as bt


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--device", default="cuda")
    ap.add_argument("--size", type=int, default=1024)
    ap.add_argument("--lights", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--scenes", default="c3d_igea.ply,of_motorBike.obj,sh3d_scopia_japaneseMaple.ply,vtkdata_turbineblade.ply,of_windAroundBuildings.ply")
    ap.add_argument("--procedural", default="terrain:5000000,instances:1000000")
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    scenes_dir = os.environ.get("BOUNDTREE_SCENES", os.path.join(os.path.dirname(__file__), "..", "..", "shared", "scenes"))
    specs = [os.path.join(scenes_dir, s) for s in a.scenes.split(",") if s] + [s for s in a.procedural.split(",") if s]
    rows = []
    for spec in specs:
        mesh = bt.resolve_scene(spec)
        row = {"scene": mesh.name, "triangles": mesh.num_triangles}
        images = {}
        for kind in ("kd", "bvh"):
            t0 = time.time()
            tree = bt.build_kdtree(mesh, device=a.device) if kind == "kd" else bt.build_bvh(mesh, device=a.device)
            row[f"{kind}_build_ms"] = tree.stats.build_ms
            row[f"{kind}_peak_bytes"] = tree.stats.peak_bytes
            prim, shadow = [], []
            img = None
            for r in range(a.repeats + 1):  # first one warms up (uploads, module load)
                img, st = bt.render(tree, width=a.size, height=a.size, lights=a.lights, device=a.device,
                                    return_stats=True, up="z" if ":" in spec else None)
                if r:
                    prim.append(st["primary_mrays_per_s"])
                    shadow.append(st["shadow_mrays_per_s"])
            row[f"{kind}_primary_mrays_s"] = statistics.median(prim)
            row[f"{kind}_shadow_mrays_s"] = statistics.median(shadow)
            images[kind] = img
            print(f"{mesh.name:32s} {kind:3s} build {tree.stats.build_ms:9.1f} ms  primary {row[f'{kind}_primary_mrays_s']:8.1f} Mrays/s  "
                  f"shadow {row[f'{kind}_shadow_mrays_s']:8.1f} Mrays/s  ({time.time() - t0:.1f} s)", flush=True)
        row["kd_equals_bvh_image"] = bool(np.array_equal(images["kd"], images["bvh"]))
        row["differing_pixels"] = int(np.count_nonzero(np.any(images["kd"] != images["bvh"], axis=2)))
        name = os.path.splitext(os.path.basename(mesh.name))[0].replace(":", "_")
        bt.write_png(os.path.join(a.out, f"{name}.png"), images["bvh"])
        rows.append(row)
    env = {"gpu": os.popen("nvidia-smi --query-gpu=name,driver_version --format=csv,noheader").read().strip(),
           "commit": os.popen("git rev-parse --short HEAD 2>/dev/null").read().strip() or os.environ.get("BOUNDTREE_COMMIT", ""), "date": time.strftime("%Y-%m-%d"),
           "size": a.size, "lights": a.lights, "repeats": a.repeats}
    with open(os.path.join(a.out, "gallery.json"), "w") as f:
        json.dump({"environment": env, "rows": rows}, f, indent=2)
    print("\n| scene | tris | kd build ms | kd primary Mrays/s | kd shadow | BVH build ms | BVH primary Mrays/s | BVH shadow | kd img == BVH img |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---|")
    for r in rows:
        print(f"| {r['scene']} | {r['triangles']:,} | {r['kd_build_ms']:.1f} | {r['kd_primary_mrays_s']:.0f} | {r['kd_shadow_mrays_s']:.0f} | "
              f"{r['bvh_build_ms']:.1f} | {r['bvh_primary_mrays_s']:.0f} | {r['bvh_shadow_mrays_s']:.0f} | {r['kd_equals_bvh_image']} ({r['differing_pixels']} px) |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
