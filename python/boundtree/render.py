"""Rendering: primary rays plus shadow rays to point lights (the paper's Figs. 1, 7, 9).

    import boundtree as bt
    mesh = bt.scene("terrain", 200_000)
    kd = bt.build_kdtree(mesh, memory_limit="64MB")
    img = bt.render(kd, width=1024, height=1024, lights=1)   # (1024, 1024, 3) uint8
    bt.write_png("terrain.png", img)
    print(bt.render.last_stats["primary_mrays_per_s"])
"""

from __future__ import annotations

import numpy as np

from ._native import load as _load_core

_core = _load_core()
from .errors import Error
from .mesh import Mesh
from .trees import Bvh, KdTree

# Above this many ray-triangle tests, brute-force rendering would run for many minutes.
_BRUTEFORCE_LIMIT = 2e11


def _camera_dict(camera):
    if camera is None:
        return None
    if isinstance(camera, dict):
        return {k: (tuple(float(x) for x in v) if k in ("eye", "target", "up") else float(v)) for k, v in camera.items()}
    if isinstance(camera, (tuple, list)) and 2 <= len(camera) <= 4:
        keys = ("eye", "target", "up", "fov_deg")
        return _camera_dict(dict(zip(keys, camera)))
    raise Error("camera must be None (auto-framed), a dict with eye/target/up/fov_deg, "
                "or a tuple (eye, target[, up[, fov_deg]])")


def _clean_stats(stats: dict) -> dict:
    out = {}
    for k, v in stats.items():
        if isinstance(v, float) and v.is_integer() and not k.endswith(("_ms", "_per_s")):
            v = int(v)
        out[k] = v
    return out


def render_options(width=1024, height=1024, camera=None, lights=1, ao_samples=0, device="auto", **extra) -> dict:
    """The options dict of _core.render_* (see render() for their meaning)."""
    for name, v in (("width", width), ("height", height)):
        if not isinstance(v, (int, np.integer)) or isinstance(v, bool):
            raise Error(f"{name} must be an integer, got {v!r}")
    opts = {"width": int(width), "height": int(height), "device": str(device), "ao_samples": int(ao_samples)}
    cam = _camera_dict(camera)
    if cam is not None:
        opts["camera"] = cam
    if isinstance(lights, (int, np.integer)) and not isinstance(lights, bool):
        opts["lights"] = int(lights)
    elif lights is None:
        opts["lights"] = 0
    else:
        opts["lights"] = [tuple(float(x) for x in l) for l in lights]
    if "background" in extra and extra["background"] is not None:
        bg = np.asarray(extra["background"], dtype=np.float64).reshape(-1)
        if bg.size == 3 and bg.max() > 1.0:  # 0..255 colours
            bg = bg / 255.0
        extra["background"] = tuple(float(x) for x in bg)
    opts.update({k: v for k, v in extra.items() if v is not None})
    return opts


def render(tree_or_mesh, mesh: Mesh | None = None, width=1024, height=1024, camera=None, lights=1, ao_samples=0,
           device="auto", return_stats=False, **options):
    """Renders a kd-tree, a BVH, or (brute force, small scenes only) a bare Mesh.

    Returns an (height, width, 3) uint8 RGB image, rows top to bottom; with
    ``return_stats=True`` returns (image, stats). The stats of the last call are also kept in
    ``boundtree.render.last_stats``: backend, primary_rays, shadow_rays, ao_rays, primary_ms,
    shadow_ms, ao_ms, shade_ms, upload_ms, primary_mrays_per_s, shadow_mrays_per_s, render_ms.

    tree_or_mesh: a boundtree.KdTree or boundtree.Bvh (its own mesh is used unless ``mesh``
        is given), or a boundtree.Mesh (every ray tested against every triangle: the oracle).
    width, height: pixels, 1..16384 each (default 1024 x 1024).
    camera: None to frame the scene's bounds automatically (a three-quarter view from above),
        or dict(eye=..., target=..., up=(0, 1, 0), fov_deg=45) (vertical field of view), or a
        tuple (eye, target[, up[, fov_deg]]). A camera inside the geometry is allowed: it
        sees the surrounding faces from inside (shading is two-sided).
    lights: a count of point lights placed automatically above and around the scene
        (default 1, as in the paper's figures), or a list of (x, y, z) or (x, y, z, intensity).
        0: ambient plus a headlight at the camera, no shadow rays (shadow_rays == 0).
    ao_samples: ambient-occlusion rays per hit (0 = off); deterministic per pixel.
    device: 'auto' (default: a GPU if present), 'cpu' or 'cuda'.
    options: ambient (0.18), ao_radius (0.1 of the scene diagonal), shadow_offset (1e-4 of the
        diagonal, along the normal), background ((r, g, b) in 0..1 or 0..255),
        color_mode ('height' | 'gray' | 'prim'), up ('auto' | 'x' | 'y' | 'z': the scene's up
        axis for auto-framing, auto lights and height colours; 'auto' takes the thinnest
        axis of a clearly flat scene, else y; the built-in scenes are z-up).
    """
    opts = render_options(width, height, camera, lights, ao_samples, device, **options)
    if isinstance(tree_or_mesh, (KdTree, Bvh)):
        m = mesh or tree_or_mesh.mesh
        if m is None:
            raise Error("this tree was loaded without its mesh: pass mesh=... to render it")
        m.validate()
        m = m.readable_on(device)
        fn = _core.render_kdtree if isinstance(tree_or_mesh, KdTree) else _core.render_bvh
        img, stats = fn(tree_or_mesh._native, m.vertices, m.indices, opts)
        stats["tree"] = "kdtree" if isinstance(tree_or_mesh, KdTree) else "bvh"
    elif isinstance(tree_or_mesh, Mesh):
        if mesh is not None and mesh is not tree_or_mesh:
            raise Error("render(mesh, mesh=other): pass a tree as the first argument, or only the mesh")
        m = tree_or_mesh
        m.validate()
        tests = float(m.num_triangles) * float(opts["width"]) * float(opts["height"]) * (1 + max(1, len(opts["lights"]) if isinstance(opts["lights"], list) else opts["lights"]))
        if tests > _BRUTEFORCE_LIMIT:
            raise Error(f"brute-force rendering of {m.num_triangles} triangles at {opts['width']}x{opts['height']} "
                        "would take very long: build a tree first (bt.build_kdtree / bt.build_bvh)")
        m = m.readable_on(device)
        img, stats = _core.render_bruteforce(m.vertices, m.indices, opts)
        stats["tree"] = "bruteforce"
    else:
        raise Error("render needs a boundtree.KdTree, boundtree.Bvh or boundtree.Mesh, got "
                    f"{type(tree_or_mesh).__name__}")
    stats = _clean_stats(stats)
    stats["triangles"] = m.num_triangles
    render.last_stats = stats
    return (img, stats) if return_stats else img


render.last_stats = None
