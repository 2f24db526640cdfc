#!/usr/bin/env python3
"""The local frames of the CUDA backend's kernels, from a build log with -Xptxas -v
(cmake -DBOUNDTREE_PTXAS_REPORT=ON; build with Ninja, or -j1, so that each unit's report stays
in one piece).

    python3 scripts/kernel_frames.py BUILD_LOG [--min 512]

A thread's local frame is memory the driver reserves for every thread the GPU can hold (some
270k on an H100): within the context's default stack of 1 KB it comes with the context, but the
first launch of a kernel with a larger frame makes the driver grow the reservation, for the rest
of the process and outside any pool. Lists the kernels with frames of --min bytes or more and
exits 1 if one above 1 KB is not among the known exceptions below (paths a default build never
takes; each says why).
"""
import argparse
import re
import shutil
import subprocess
import sys

DEFAULT_STACK = 1024

# (pattern in the demangled name, why the frame is allowed to exceed the default stack)
KNOWN = [
    (r"BvhTraceIsect<128>|RenderBvhIsect<128>",
     "trees deeper than 64 levels only: the 128-entry traversal stack"),
    # bvh_process_level's third one-argument lambda (the first is the tiny-node pass, the
    # second the thread-node pass).
    (r"bvh_process_level\(.*\{lambda\(unsigned long\)#3\}",
     "the BVH small-node twin (BOUNDTREE_WARP_KERNELS=0 only): 3 x 64 bins a thread"),
]


def demangle(names):
    if not names or not shutil.which("c++filt"):
        return {n: n for n in names}
    out = subprocess.run(["c++filt"], input="\n".join(names), capture_output=True, text=True).stdout.splitlines()
    return dict(zip(names, out)) if len(out) == len(names) else {n: n for n in names}


def short(name):
    """The kernel's body: the lambda or functor a thrust/CUB kernel runs, else the name."""
    i = name.find("op_wrapper_t<unsigned long, ")
    body = name[i + len("op_wrapper_t<unsigned long, "):] if i >= 0 else name
    body = body.split(", thrust::")[0]
    return re.sub(r"boundtree::cuda::|_INTERNAL_\w+::|\(anonymous namespace\)::", "", body)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("log")
    ap.add_argument("--min", type=int, default=512, help="list frames of at least this many bytes")
    a = ap.parse_args()
    frames = {}
    current = None
    for line in open(a.log, errors="replace"):
        m = re.search(r"Function properties for (\S+)", line)
        if m:
            current = m.group(1)
            continue
        m = re.search(r"(\d+) bytes stack frame, (\d+) bytes spill stores, (\d+) bytes spill loads", line)
        if m and current:
            frames[current] = max(frames.get(current, 0), int(m.group(1)))
            current = None
    if not frames:
        print(f"no ptxas reports in {a.log} (configure with -DBOUNDTREE_PTXAS_REPORT=ON)")
        return 2
    names = demangle(sorted(frames))
    rows = sorted(((b, names[k]) for k, b in frames.items() if b >= a.min), reverse=True)
    bad = 0
    print(f"{len(frames)} kernels; local frames of {a.min} B or more:")
    for b, name in rows:
        why = next((w for p, w in KNOWN if re.search(p, name)), None)
        flag = "" if b <= DEFAULT_STACK else (f"  (allowed: {why})" if why else "  ABOVE THE DEFAULT STACK")
        bad += b > DEFAULT_STACK and not why
        print(f"  {b:6d} B  {short(name)[:150]}{flag}")
    print(f"kernels above the default {DEFAULT_STACK} B stack outside the known exceptions: {bad}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
