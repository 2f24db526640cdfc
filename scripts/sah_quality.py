#!/usr/bin/env python3
"""SAH quality against the reference builders on every shared scene: the kd-tree's default
builder (Zhou et al. two-stage, PBFS) against the CPU reference sweep (Wald & Havran, perfect
splits), and the BVH's hybrid builder against the full-sweep reference, same costs. The trees
do not depend on the backend (CUDA trees equal CPU trees), so the CPU backend gives the figures.

    python3 scripts/sah_quality.py [--scenes DIR] [--out FILE.md] [--json FILE.json]

Prints a Markdown table (and writes it to --out): SAH cost of each tree, the ratios, and the
kd-tree's leaf references per triangle.
"""
import argparse
import json
import os
import sys
import time

import boundtree as bt


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    here = os.path.dirname(os.path.abspath(__file__))
    ap.add_argument("--scenes", default=os.environ.get("BOUNDTREE_SCENES",
                                                       os.path.join(here, "..", "..", "shared", "scenes")))
    ap.add_argument("--out")
    ap.add_argument("--json")
    a = ap.parse_args()
    names = sorted(f for f in os.listdir(a.scenes) if f.endswith((".obj", ".ply", ".stl", ".off")))
    if not names:
        sys.exit(f"no meshes in {a.scenes} (set --scenes or BOUNDTREE_SCENES)")
    rows = []
    for name in names:
        t0 = time.perf_counter()
        m = bt.load_mesh(os.path.join(a.scenes, name))
        kd = bt.build_kdtree(m, device="cpu")
        kd_ref = bt.build_kdtree(m, device="cpu", method="reference")
        bvh = bt.build_bvh(m, device="cpu", out_of_core=False)
        bvh_ref = bt.build_bvh(m, device="cpu", method="reference")
        r = {"scene": name, "triangles": m.num_triangles,
             "kd_sah": kd.stats.sah_cost, "kd_ref_sah": kd_ref.stats.sah_cost,
             "kd_ratio": kd.stats.sah_cost / kd_ref.stats.sah_cost,
             "kd_refs_per_tri": kd.stats.references / max(m.num_triangles, 1),
             "kd_ref_refs_per_tri": kd_ref.stats.references / max(m.num_triangles, 1),
             "bvh_sah": bvh.stats.sah_cost, "bvh_ref_sah": bvh_ref.stats.sah_cost,
             "bvh_ratio": bvh.stats.sah_cost / bvh_ref.stats.sah_cost,
             "kd_digest": kd.digest(), "bvh_digest": bvh.digest()}
        rows.append(r)
        print(f"{name}: kd {r['kd_ratio']:.4f}, BVH {r['bvh_ratio']:.4f} ({time.perf_counter() - t0:.1f} s)",
              file=sys.stderr, flush=True)
    lines = ["| scene | triangles | kd SAH | kd reference SAH | kd / reference | kd refs/tri (reference) "
             "| BVH SAH | BVH reference SAH | BVH / reference |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['scene']} | {r['triangles']:,} | {r['kd_sah']:.2f} | {r['kd_ref_sah']:.2f} | "
                     f"{r['kd_ratio']:.4f} | {r['kd_refs_per_tri']:.2f} ({r['kd_ref_refs_per_tri']:.2f}) | "
                     f"{r['bvh_sah']:.2f} | {r['bvh_ref_sah']:.2f} | {r['bvh_ratio']:.4f} |")
    worst_kd = max(rows, key=lambda r: r["kd_ratio"])
    worst_bvh = max(rows, key=lambda r: r["bvh_ratio"])
    lines.append("")
    lines.append(f"Worst kd-tree ratio {worst_kd['kd_ratio']:.4f} ({worst_kd['scene']}), worst BVH ratio "
                 f"{worst_bvh['bvh_ratio']:.4f} ({worst_bvh['scene']}); goals <= 1.10 for both.")
    text = "\n".join(lines)
    print(text)
    if a.out:
        with open(a.out, "w") as f:
            f.write(text + "\n")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"backend": "cpu", "boundtree": bt.__version__ if hasattr(bt, "__version__") else None,
                       "rows": rows}, f, indent=1)


if __name__ == "__main__":
    main()
