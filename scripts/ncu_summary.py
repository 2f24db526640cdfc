"""Summarises an Nsight Compute CSV (`ncu --csv --page raw`, one row per kernel launch) of a
build: launches grouped by kernel (the lambda's enclosing function and index, from nvcc's
extended-lambda tag) and registers, with their total time, mean achieved occupancy and the
stall reasons that cost each group most. Used by `scripts/gpu-check ncu`.

    python3 scripts/ncu_summary.py ncu.csv [--top 12]
"""
import argparse
import csv
import re
import sys
from collections import defaultdict


def short_name(name):
    tags = re.findall(r"&boundtree::\w+::(\w+), (\d+)u", name)
    base = re.match(r"\s*(?:void\s+)?([\w:]+)", name)
    base = base.group(1).split("::")[-1] if base else name[:40]
    if tags:
        return f"{base}[{tags[-1][0]}#{tags[-1][1]}]"
    inner = re.search(r"(bt_\w+|for_each|DeviceScan\w*|DeviceSelect\w*|DeviceReduce\w*|DeviceRadixSort\w*|DeviceSegmented\w*|transform\w*)", name)
    return f"{base}[{inner.group(1)}]" if inner and inner.group(1) != base else base


def number(text):
    try:
        return float(text.replace(",", ""))
    except (AttributeError, ValueError):
        return None


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("csv")
    ap.add_argument("--top", type=int, default=12)
    a = ap.parse_args()
    with open(a.csv, newline="") as f:
        lines = [l for l in f if l.startswith('"')]  # ncu's own messages are not CSV rows
    rows = list(csv.reader(lines))
    if len(rows) < 3:
        sys.exit("ncu_summary: no kernel rows in " + a.csv)
    head, units, data = rows[0], rows[1], rows[2:]
    if units and units[0].strip().isdigit():  # no units row: ncu gave times in ns
        units, data = [""] * len(head), rows[1:]
    col = {h: i for i, h in enumerate(head)}
    name_col = col.get("Kernel Name", col.get("Function Name"))
    time_col = col.get("gpu__time_duration.sum")
    if name_col is None or time_col is None:
        sys.exit("ncu_summary: no kernel name or gpu__time_duration.sum column")
    scale = {"nsecond": 1e-6, "usecond": 1e-3, "msecond": 1.0, "second": 1e3}.get(units[time_col], 1e-6)
    stall_cols = [(h[len("smsp__average_warps_issue_stalled_"):].split("_per_issue_active")[0], i)
                  for h, i in col.items()
                  if h.startswith("smsp__average_warps_issue_stalled_") and h.endswith("_per_issue_active.ratio")]
    occ_col = col.get("sm__warps_active.avg.pct_of_peak_sustained_active")
    reg_col = col.get("launch__registers_per_thread")
    grid_col = col.get("launch__grid_size")
    groups = defaultdict(lambda: {"n": 0, "ms": 0.0, "occ": 0.0, "grid": 0.0, "stall": defaultdict(float)})
    for r in data:
        if len(r) != len(head):
            continue
        ms = (number(r[time_col]) or 0.0) * scale
        regs = r[reg_col] if reg_col is not None else "?"
        g = groups[(short_name(r[name_col]), regs)]
        g["n"] += 1
        g["ms"] += ms
        if occ_col is not None:
            g["occ"] += (number(r[occ_col]) or 0.0) * ms
        if grid_col is not None:
            g["grid"] += number(r[grid_col]) or 0.0
        for reason, i in stall_cols:
            g["stall"][reason] += (number(r[i]) or 0.0) * ms
    total = sum(g["ms"] for g in groups.values())
    print(f"ncu: {len(data)} launches, {total:.2f} ms of kernel time (replayed one at a time)")
    print(f"{'ms':>8} {'share':>6} {'launches':>8} {'regs':>4} {'occ%':>5} {'blocks/launch':>13}  kernel; stalls (warps per issue, time-weighted)")
    for (name, regs), g in sorted(groups.items(), key=lambda kv: -kv[1]["ms"])[: a.top]:
        w = g["ms"] or 1.0
        stalls = sorted(((v / w, k) for k, v in g["stall"].items()), reverse=True)[:4]
        stall_text = ", ".join(f"{k} {v:.1f}" for v, k in stalls)
        print(f"{g['ms']:8.3f} {g['ms'] / (total or 1):6.1%} {g['n']:8d} {regs:>4} {g['occ'] / w:5.1f} {g['grid'] / g['n']:13.0f}  {name}; {stall_text}")


if __name__ == "__main__":
    main()
