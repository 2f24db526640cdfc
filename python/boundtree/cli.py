"""The `boundtree` command: info, build, render, animate, bench, demo.

Bad input exits with status 2 and a one-line reason on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
import time

from .errors import Error, MemoryLimitError
from .png import check_writable

EXAMPLES = """
scenes: a mesh file (.obj .ply .stl .off) or NAME:TRIANGLES[:SEED] with NAME one of
terrain, instances, soup, slivers (e.g. terrain:2000000)

examples:
  boundtree info of_motorBike.obj
  boundtree build terrain:1000000 --tree kd --memory 100MB --json stats.json
  boundtree build soup:2000000 --tree bvh --memory 32MB --out-of-core auto
  boundtree render c3d_igea.ply --tree kd --size 1024x1024 --lights 2 --out igea.png
  boundtree animate --frames 8 --memory 512MB --out frames/
  boundtree bench --suite quick --out bench-out/
  boundtree demo
"""


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        self.exit(2, f"boundtree: error: {message}\n")


class _Help(argparse.ArgumentDefaultsHelpFormatter):
    """Shows defaults, except the unset ones (None, False) whose help already says what happens."""

    def _get_help_string(self, action):
        if action.default is None or action.default is False:
            return action.help
        return super()._get_help_string(action)


def _size(text):
    try:
        w, h = text.lower().split("x")
        return int(w), int(h)
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must look like 1024x768, got '{text}'") from None


def _progress_bar(label):
    state = {"last": -1.0, "t0": time.time()}
    tty = sys.stderr.isatty()

    def update(phase, fraction):
        pct = int(fraction * 100)
        if pct == state["last"] and fraction < 1.0:
            return
        state["last"] = pct
        bar = "#" * (pct // 4) + "-" * (25 - pct // 4)
        msg = f"{label} {phase:10s} [{bar}] {pct:3d}% {time.time() - state['t0']:6.1f}s"
        if tty:
            sys.stderr.write("\r" + msg + ("\n" if fraction >= 1.0 else ""))
        elif pct % 10 == 0:
            sys.stderr.write(msg + "\n")
        sys.stderr.flush()

    return update


def _fmt(v):
    if isinstance(v, float):
        if v != v or math.isinf(v):
            return str(v)
        if abs(v) >= 1e6 or v.is_integer():
            return f"{v:,.0f}"
        return f"{v:.4g}"
    if isinstance(v, int):
        return f"{v:,}"
    return str(v)


def print_table(rows, title=None, out=sys.stdout):
    """rows: list of (key, value)."""
    if title:
        print(title, file=out)
    width = max((len(str(k)) for k, _ in rows), default=0)
    for k, v in rows:
        print(f"  {str(k):<{width}}  {_fmt(v)}", file=out)


def _stats_rows(stats):
    d = stats.as_dict() if hasattr(stats, "as_dict") else dict(stats)
    rows = []
    for k, v in d.items():
        if k.endswith("_bytes") or k == "memory_limit":
            from . import _core

            rows.append((k, f"{_core.format_bytes(int(v))} ({int(v):,} B)"))
        else:
            rows.append((k, v))
    return rows


def cmd_info(args):
    import boundtree as bt

    mesh = bt.resolve_scene(args.scene)
    r = mesh.validate()
    lo, hi = r["bounds_lo"], r["bounds_hi"]
    rows = [
        ("scene", args.scene),
        ("triangles", r["triangles"]),
        ("vertices", r["vertices"]),
        ("degenerate", r["degenerate"]),
        ("bounds min", " ".join(f"{x:.6g}" for x in lo)),
        ("bounds max", " ".join(f"{x:.6g}" for x in hi)),
        ("backends", ", ".join(bt.backends())),
        ("cuda compiled", bt.cuda_compiled()),
    ]
    print_table(rows)
    return 0


def _build(args, mesh, progress=True):
    import boundtree as bt

    opts = {}
    if getattr(args, "method", None):
        opts["method"] = args.method
    if progress and sys.stderr.isatty() or getattr(args, "progress", False):
        opts["progress"] = _progress_bar(args.tree)
    if args.tree == "kd":
        return bt.build_kdtree(mesh, memory_limit=args.memory, device=args.device, **opts)
    ooc = {"auto": "auto", "on": True, "off": False}[getattr(args, "out_of_core", "auto")]
    return bt.build_bvh(mesh, memory_limit=args.memory, device=args.device, out_of_core=ooc, **opts)


def cmd_build(args):
    import boundtree as bt

    if args.json:
        check_writable(args.json)
    if args.save:
        check_writable(args.save)
    mesh = bt.resolve_scene(args.scene)
    tree = _build(args, mesh)
    stats = tree.stats
    print_table(_stats_rows(stats), title=f"{args.tree} tree of {mesh.name}")
    digest = tree.digest()
    print(f"  {'digest':<20}  {digest}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"scene": args.scene, "tree": args.tree, "stats": stats.as_dict(), "digest": digest}, f, indent=2)
    if args.save:
        tree.save(args.save)
        print(f"saved {args.save}")
    return 0


def cmd_render(args):
    import boundtree as bt

    check_writable(args.out)
    w, h = args.size
    if w <= 0 or h <= 0:
        raise Error(f"image size must be positive, got {w}x{h}")
    if args.lights < 0:
        raise Error(f"lights must be >= 0, got {args.lights}")
    mesh = bt.resolve_scene(args.scene)
    tree = _build(args, mesh) if args.tree != "none" else mesh
    img, rstats = bt.render(tree, mesh=mesh, width=w, height=h, lights=args.lights, ao_samples=args.ao,
                            device=args.device, return_stats=True)
    bt.write_png(args.out, img)
    rows = [("scene", mesh.name), ("triangles", mesh.num_triangles), ("tree", args.tree)]
    if args.tree != "none":
        rows += [("build_ms", tree.stats.build_ms), ("peak_bytes", tree.stats.peak_bytes)]
    rows += sorted(rstats.items())
    print_table(rows)
    print(f"wrote {args.out}")
    return 0


def cmd_animate(args):
    from .animate import animate

    os.makedirs(args.out, exist_ok=True)
    check_writable(os.path.join(args.out, "x"))
    animate(frames=args.frames, memory_limit=args.memory, out_dir=args.out, max_triangles=args.max_triangles,
            size=args.size, device=args.device)
    return 0


def cmd_bench(args):
    from .bench import run_suite

    run_suite(args.suite, out_dir=args.out, device=args.device)
    return 0


def cmd_demo(args):
    from .demo import demo

    if args.out:
        check_writable(args.out)
    demo(out=args.out, device=args.device)
    return 0


def make_parser():
    """The argparse parser of the ``boundtree`` command."""
    p = _Parser(prog="boundtree", description="Memory-bounded SAH kd-trees and BVHs on the GPU (or CPU).",
                epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", parser_class=_Parser, metavar="COMMAND")
    fmt = _Help
    scene_help = "a mesh file (.obj .ply .stl .off) or NAME:TRIANGLES[:SEED], e.g. terrain:2000000"
    device_help = "backend: auto (a GPU if present, else the CPU), cpu, cuda, cuda:all or cuda:0,cuda:1"
    memory_help = "memory bound of the build, e.g. 256MB or 1.5GiB (KB = 1024 B); none = unbounded"

    def device(sp):
        sp.add_argument("--device", default="auto", metavar="DEVICE", help=device_help)

    def tree_options(sp, default_tree, trees):
        sp.add_argument("scene", help=scene_help)
        sp.add_argument("--tree", choices=trees, default=default_tree,
                        help="which tree to build" + ("; none = brute-force rendering" if "none" in trees else ""))
        sp.add_argument("--method", choices=["gpu", "reference"], default="gpu",
                        help="gpu = the bounded builder (on any backend); reference = the host-only reference")
        sp.add_argument("--memory", default="none", metavar="BYTES", help=memory_help)
        sp.add_argument("--out-of-core", dest="out_of_core", choices=["auto", "on", "off"], default="auto",
                        help="BVH only: auto = only when the in-core build does not fit --memory")
        device(sp)

    sp = sub.add_parser("info", help="describe a scene", description="Triangle and vertex counts, bounds, backends.",
                        formatter_class=fmt)
    sp.add_argument("scene", help=scene_help)
    sp.set_defaults(func=cmd_info)

    sp = sub.add_parser("build", help="build a tree and print its stats", formatter_class=fmt,
                        description="Builds a kd-tree or BVH under --memory and prints its stats and digest.")
    tree_options(sp, "kd", ["kd", "bvh"])
    sp.add_argument("--json", metavar="PATH", help="also write stats and digest as JSON")
    sp.add_argument("--save", metavar="PATH", help="save the tree (boundtree.load_tree reads it)")
    sp.add_argument("--progress", action="store_true", help="show progress even when stderr is not a terminal")
    sp.set_defaults(func=cmd_build)

    sp = sub.add_parser("render", help="build a tree and render the scene to PNG", formatter_class=fmt,
                        description="Builds a tree, renders primary + shadow rays, writes a PNG, prints timings.")
    tree_options(sp, "bvh", ["kd", "bvh", "none"])
    sp.add_argument("--size", type=_size, default="1024x1024", metavar="WxH", help="image size in pixels")
    sp.add_argument("--lights", type=int, default=1, help="point lights placed automatically, 0 = a headlight only")
    sp.add_argument("--ao", type=int, default=0, metavar="SAMPLES", help="ambient occlusion rays per pixel, 0 = off")
    sp.add_argument("--out", default="render.png", metavar="PATH", help="PNG to write")
    sp.set_defaults(func=cmd_render)

    sp = sub.add_parser("animate", help="falling-objects animation: rebuild + render per frame", formatter_class=fmt,
                        description="The paper's Fig. 8: a kd-tree rebuilt every frame under one memory bound.")
    sp.add_argument("--frames", type=int, default=8, help="number of frames")
    sp.add_argument("--memory", default="512MB", metavar="BYTES", help=memory_help)
    sp.add_argument("--max-triangles", dest="max_triangles", type=int, default=None,
                    help="triangles of the last frame (default: 7,000,000 on CUDA as in the paper, 300,000 on the CPU)")
    sp.add_argument("--size", type=_size, default="512x512", metavar="WxH", help="frame size in pixels")
    sp.add_argument("--out", default="animation", metavar="DIR", help="directory for frames, CSV/JSON and plot")
    device(sp)
    sp.set_defaults(func=cmd_animate)

    sp = sub.add_parser("bench", help="benchmarks: the paper's tables and peers", formatter_class=fmt,
                        description="Runs a benchmark suite and writes results.json and summary.md.")
    sp.add_argument("--suite", choices=["quick", "paper", "peers"], default="quick",
                    help="quick = small scenes, minutes on a 2-core CPU; paper = the paper's scene sizes (GPU); "
                         "peers = Embree and Warp on the same scenes and rays")
    sp.add_argument("--out", default="bench-out", metavar="DIR", help="output directory")
    device(sp)
    sp.set_defaults(func=cmd_bench)

    sp = sub.add_parser("demo", help="build both trees on a built-in scene, render, print a table", formatter_class=fmt,
                        description="Builds a kd-tree and a BVH of a procedural scene under a bound and renders it.")
    sp.add_argument("--out", default="boundtree-demo.png", metavar="PATH", help="PNG to write")
    device(sp)
    sp.set_defaults(func=cmd_demo)
    return p


def _fail(message):
    """The one-line reason on stderr and exit status 2."""
    print("boundtree: error: " + " ".join(message.split()), file=sys.stderr)
    return 2


def _join_option_values(argv):
    """argv with `--memory -5MB` as `--memory=-5MB`: argparse takes a value that starts with
    '-' and a digit (other than a plain number) for an option and says only "expected one
    argument"; joined, the value reaches parse_memory, which says what is wrong with it."""
    out, k = [], 0
    while k < len(argv):
        if argv[k] == "--":
            return out + list(argv[k:])
        if argv[k] == "--memory" and k + 1 < len(argv) and re.match(r"-[\d.]", argv[k + 1]):
            out.append(f"--memory={argv[k + 1]}")
            k += 2
            continue
        out.append(argv[k])
        k += 1
    return out


def main(argv=None):
    """Runs the command line ``argv`` (default sys.argv[1:]); returns the exit status:
    0 on success, 2 on bad input or a failure (with a one-line reason on stderr), 130 on Ctrl-C."""
    parser = make_parser()
    args = parser.parse_args(_join_option_values(sys.argv[1:] if argv is None else list(argv)))
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    try:
        if getattr(args, "memory", None) is not None:
            from .trees import parse_memory

            parse_memory(args.memory)  # a bad bound fails before a scene is loaded or made
        return args.func(args)
    except BrokenPipeError:
        # Output piped into `head` and the like: not an error of ours.
        try:
            sys.stdout = open(os.devnull, "w")
        except OSError:
            pass
        return 0
    except MemoryLimitError as e:
        # A larger bound helps only where the error asks for more than was given (a pool the
        # device could not reserve asks for the bound itself).
        from .trees import parse_memory

        try:
            given = parse_memory(getattr(args, "memory", None))
        except (Error, ValueError, TypeError):
            given = 0
        hint = (f" (required_bytes={e.required_bytes}: rerun with --memory {e.required_bytes})"
                if e.required_bytes > given else "")
        return _fail(f"{e}{hint}")
    except (Error, OSError, ValueError) as e:
        return _fail(str(e))
    except MemoryError as e:
        # Loaders allocate what a file's header declares; a damaged header can ask for absurd counts.
        detail = f" ({e})" if str(e) else ""
        return _fail(f"out of memory in '{args.command}'{detail}: the input needs more memory than this machine "
                     "has (a mesh file whose header declares more elements than it holds can cause this)")
    except KeyboardInterrupt:
        print("boundtree: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
