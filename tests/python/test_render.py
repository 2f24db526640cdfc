"""Renderer: tree images equal brute-force images pixel for pixel, CPU == CUDA, PNG output,
plots, bad arguments."""

import os
import struct
import zlib

import numpy as np
import pytest

import boundtree as bt
from boundtree.plot import line_plot
from conftest import devices, gpu_available

SIZE = 64


def _cube(lo=-1.0, hi=1.0):
    """A closed axis-aligned cube (12 triangles)."""
    v = np.array([[x, y, z] for x in (lo, hi) for y in (lo, hi) for z in (lo, hi)], np.float32)
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    tri = [(a, b, c) for a, b, c, d in quads] + [(a, c, d) for a, b, c, d in quads]
    return v, np.array(tri, np.uint32)


def _boxes_on_plane():
    """A ground plane with boxes standing on it: shadows everywhere, a few hundred triangles."""
    verts = [np.array([[-10, -10, 0], [10, -10, 0], [10, 10, 0], [-10, 10, 0]], np.float32)]
    idx = [np.array([[0, 1, 2], [0, 2, 3]], np.uint32)]
    rng = np.random.default_rng(3)
    base = 4
    for _ in range(20):
        v, i = _cube(0.0, 1.0)
        s = rng.uniform(0.5, 2.0, 3).astype(np.float32)
        off = np.array([rng.uniform(-8, 8), rng.uniform(-8, 8), 0.0], np.float32)
        verts.append(v * s + off)
        idx.append(i + base)
        base += len(v)
    return bt.Mesh(np.concatenate(verts), np.concatenate(idx), name="boxes")


SCENES = {
    "boxes": _boxes_on_plane,
    "terrain": lambda: bt.scene("terrain", 2000, seed=1),
    "instances": lambda: bt.scene("instances", 3000, seed=2),
}


def _builders():
    return {
        "kd-gpu": lambda m, d: bt.build_kdtree(m, memory_limit="64MB", device=d),
        "kd-reference": lambda m, d: bt.build_kdtree(m, method="reference"),
        "bvh-gpu": lambda m, d: bt.build_bvh(m, memory_limit="64MB", device=d),
        "bvh-reference": lambda m, d: bt.build_bvh(m, method="reference"),
    }


def _build(kind, mesh, device):
    return _builders()[kind](mesh, device)


_cache = {}


def _scene(name):
    if name not in _cache:
        _cache[name] = SCENES[name]()
    return _cache[name]


def _oracle(name, device, **kw):
    key = (name, device, tuple(sorted(kw.items())))
    if key not in _cache:
        _cache[key] = bt.render(_scene(name), width=SIZE, height=SIZE, device=device, **kw)
    return _cache[key]


def _diff_msg(a, b):
    bad = np.argwhere((a != b).any(axis=2))
    return f"{len(bad)} pixels differ, first at (y, x) = {tuple(bad[0]) if len(bad) else None}"


@pytest.mark.parametrize("device", devices())
@pytest.mark.parametrize("kind", ["kd-gpu", "kd-reference", "bvh-gpu", "bvh-reference"])
@pytest.mark.parametrize("scene_name", list(SCENES))
def test_tree_image_equals_bruteforce(scene_name, kind, device):
    mesh = _scene(scene_name)
    tree = _build(kind, mesh, device)
    for kw in ({"lights": 1}, {"lights": 3, "ao_samples": 2} if scene_name == "boxes" else {"lights": 2}):
        ref = _oracle(scene_name, device, **kw)
        img, stats = bt.render(tree, width=SIZE, height=SIZE, device=device, return_stats=True, **kw)
        assert img.shape == (SIZE, SIZE, 3) and img.dtype == np.uint8
        assert stats["backend"] == device
        assert np.array_equal(img, ref), f"{kind} on {device}, {kw}: {_diff_msg(img, ref)}"


def test_images_show_geometry_and_shadows():
    mesh = _scene("boxes")
    img, st = bt.render(mesh, width=SIZE, height=SIZE, device="cpu", return_stats=True)
    bg = bt.render(bt.Mesh(np.zeros((3, 3), np.float32), np.array([[0, 1, 2]], np.uint32)), width=4, height=4,
                   device="cpu")[0, 0]
    hit = (img != bg).any(axis=2)
    assert hit.mean() > 0.15  # the scene fills a good part of the frame
    assert st["primary_rays"] == SIZE * SIZE
    assert 0 < st["shadow_rays"] <= st["primary_rays"]
    for k in ("primary_ms", "shadow_ms", "primary_mrays_per_s", "shadow_mrays_per_s", "render_ms"):
        assert st[k] >= 0
    # Shadows: without the light's occlusion test the image gets brighter somewhere.
    no_shadow = bt.render(mesh, width=SIZE, height=SIZE, device="cpu", lights=0)
    assert not np.array_equal(img, no_shadow)
    assert bt.render.last_stats["shadow_rays"] == 0


def test_deterministic():
    mesh = _scene("boxes")
    a = bt.render(mesh, width=32, height=24, device="cpu", lights=2, ao_samples=4)
    b = bt.render(mesh, width=32, height=24, device="cpu", lights=2, ao_samples=4)
    assert a.shape == (24, 32, 3)
    assert np.array_equal(a, b)


@pytest.mark.skipif(not gpu_available(), reason="no CUDA device")
@pytest.mark.parametrize("kind", ["bruteforce", "kd-gpu", "bvh-gpu"])
def test_cuda_image_equals_cpu(kind):
    mesh = _scene("instances")
    kw = dict(width=SIZE, height=SIZE, lights=2, ao_samples=2)
    if kind == "bruteforce":
        a, b = bt.render(mesh, device="cpu", **kw), bt.render(mesh, device="cuda", **kw)
    else:
        tc, tg = _build(kind, mesh, "cpu"), _build(kind, mesh, "cuda")
        a, b = bt.render(tc, device="cpu", **kw), bt.render(tg, device="cuda", **kw)
        # The CPU-built tree rendered on the GPU, too: only the device changes.
        assert np.array_equal(a, bt.render(tc, device="cuda", **kw))
    assert np.array_equal(a, b), _diff_msg(a, b)


@pytest.mark.parametrize("w,h", [(0, 16), (16, 0), (16385, 16), (16, 20000), (-4, 16)])
def test_bad_size(w, h):
    with pytest.raises(bt.Error, match="16384|width|height"):
        bt.render(_scene("boxes"), width=w, height=h, device="cpu")


def test_bad_arguments():
    mesh = _scene("boxes")
    with pytest.raises(bt.Error, match="KdTree, boundtree.Bvh or boundtree.Mesh"):
        bt.render("not a tree", width=8, height=8)
    with pytest.raises(bt.Error, match="KdTree, boundtree.Bvh or boundtree.Mesh"):
        bt.render((mesh.vertices, mesh.indices), width=8, height=8)
    with pytest.raises(bt.Error, match="eye and target"):
        bt.render(mesh, width=8, height=8, camera=((1, 1, 1), (1, 1, 1)))
    with pytest.raises(bt.Error, match="up"):
        bt.render(mesh, width=8, height=8, camera=dict(eye=(0, 0, 5), target=(0, 0, 0), up=(0, 0, 1)))
    with pytest.raises(bt.Error, match="lights"):
        bt.render(mesh, width=8, height=8, lights=-1)
    with pytest.raises(bt.Error, match="unknown render option"):
        bt.render(mesh, width=8, height=8, shininess=3)
    with pytest.raises(bt.Error, match="device"):
        bt.render(mesh, width=8, height=8, device="tpu")
    tree = bt.build_kdtree(mesh, method="reference")
    other = _scene("terrain")
    with pytest.raises(bt.Error, match="triangles"):
        bt.render(tree, mesh=other, width=8, height=8, device="cpu")


def test_lights_zero_is_headlight_only():
    mesh = _scene("boxes")
    img, st = bt.render(mesh, width=SIZE, height=SIZE, lights=0, device="cpu", return_stats=True)
    assert st["shadow_rays"] == 0 and st["lights"] == 0
    # Headlight: surfaces facing the camera are lit, so the image is not flat ambient.
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 10


def test_explicit_camera_and_lights():
    mesh = _scene("boxes")
    cam = dict(eye=(0, -25, 15), target=(0, 0, 0), up=(0, 0, 1), fov_deg=50)
    a, st = bt.render(mesh, width=48, height=32, camera=cam, lights=[(5, -5, 20), (-5, 5, 20, 0.5)], device="cpu",
                      return_stats=True)
    assert a.shape == (32, 48, 3) and st["lights"] == 2
    b = bt.render(mesh, width=48, height=32, camera=((0, -25, 15), (0, 0, 0), (0, 0, 1), 50),
                  lights=[(5, -5, 20), (-5, 5, 20, 0.5)], device="cpu")
    assert np.array_equal(a, b)


def test_camera_inside_geometry():
    """Documented: a camera inside a closed mesh sees its inside faces, every pixel a hit."""
    v, i = _cube(-1, 1)
    mesh = bt.Mesh(v, i)
    cam = dict(eye=(0.1, 0.2, 0.05), target=(1, 0.3, 0.2), up=(0, 0, 1), fov_deg=90)
    img, st = bt.render(mesh, width=32, height=32, camera=cam, lights=[(0, 0, 0.5)], device="cpu",
                        return_stats=True, background=(255, 0, 255))
    assert not ((img == [255, 0, 255]).all(axis=2)).any()  # no background pixel
    assert st["shadow_rays"] == 32 * 32  # the light inside sees every inside face
    tree = bt.build_kdtree(mesh, method="reference")
    assert np.array_equal(img, bt.render(tree, width=32, height=32, camera=cam, lights=[(0, 0, 0.5)], device="cpu",
                                         background=(255, 0, 255)))


def _decode_png(data: bytes):
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, chunks = 8, []
    while pos < len(data):
        (n,) = struct.unpack(">I", data[pos:pos + 4])
        kind, body = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + n]
        (crc,) = struct.unpack(">I", data[pos + 8 + n:pos + 12 + n])
        assert zlib.crc32(kind + body) & 0xFFFFFFFF == crc
        chunks.append((kind, body))
        pos += 12 + n
    assert chunks[0][0] == b"IHDR" and chunks[-1][0] == b"IEND"
    w, h, depth, ctype, _, _, interlace = struct.unpack(">IIBBBBB", chunks[0][1])
    assert depth == 8 and ctype == 2 and interlace == 0
    raw = zlib.decompress(b"".join(b for k, b in chunks if k == b"IDAT"))
    rows = np.frombuffer(raw, np.uint8).reshape(h, 1 + 3 * w)
    assert (rows[:, 0] == 0).all()  # filter None
    return rows[:, 1:].reshape(h, w, 3)


def test_write_png_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (17, 23, 3), dtype=np.uint8)
    p = bt.write_png(tmp_path / "x.png", img)
    assert np.array_equal(_decode_png(open(p, "rb").read()), img)
    from boundtree.png import read_png

    assert np.array_equal(read_png(p), img)
    rendered = bt.render(_scene("boxes"), width=20, height=10, device="cpu")
    bt.write_png(tmp_path / "r.png", rendered)
    assert np.array_equal(_decode_png((tmp_path / "r.png").read_bytes()), rendered)


def test_write_png_errors(tmp_path):
    img = np.zeros((4, 4, 3), np.uint8)
    with pytest.raises(bt.Error, match="does not exist"):
        bt.write_png(tmp_path / "missing" / "x.png", img)
    with pytest.raises(bt.Error, match="directory"):
        bt.write_png(tmp_path, img)
    with pytest.raises(bt.Error, match="uint8"):
        bt.write_png(tmp_path / "f.png", img.astype(np.float32))
    with pytest.raises(bt.Error, match="shape"):
        bt.write_png(tmp_path / "f.png", np.zeros((4, 4, 2), np.uint8))
    if os.geteuid() != 0:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        with pytest.raises(bt.Error, match="permission"):
            bt.write_png(ro / "x.png", img)


def test_helpers_check_output_before_work(tmp_path):
    bad = tmp_path / "missing" / "demo.png"
    with pytest.raises(bt.Error, match="does not exist"):
        bt.demo(out=bad, triangles=10**9)  # would take forever if it did not fail first
    (tmp_path / "f.txt").write_text("")
    with pytest.raises(bt.Error, match="f.txt"):
        bt.animate(frames=1, out_dir=tmp_path / "f.txt" / "x", max_triangles=10**9)


def test_plot_writes_png(tmp_path):
    xs = [1e5, 5e5, 1e6, 2e6]
    p = line_plot(tmp_path / "plot.png", [("build ms", xs, [10, 40, 90, 200]), ("other", xs, [5, 20, 50, 90])],
                  xlabel="triangles", ylabel="ms", title="Build time",
                  series2=[("Mpeak MB", xs, [12.5, 60, 130, 250])], ylabel2="MB")
    img = _decode_png(open(p, "rb").read())
    assert img.shape[0] > 200 and img.shape[1] > 200
    assert len(np.unique(img.reshape(-1, 3), axis=0)) >= 4  # lines, text and grid were drawn
    with pytest.raises(bt.Error):
        line_plot(tmp_path / "bad.png", [("a", [1, 2], [1])])


def test_up_axis_option():
    mesh = _scene("terrain")  # flat and z-up: auto picks z
    a = bt.render(mesh, width=24, height=24, device="cpu")
    assert np.array_equal(a, bt.render(mesh, width=24, height=24, device="cpu", up="z"))
    assert not np.array_equal(a, bt.render(mesh, width=24, height=24, device="cpu", up="y"))
    with pytest.raises(bt.Error, match="up must be"):
        bt.render(mesh, width=8, height=8, up="w")


def test_mesh_passed_twice_is_accepted():
    mesh = _scene("boxes")
    a = bt.render(mesh, mesh=mesh, width=8, height=8, device="cpu")
    assert np.array_equal(a, bt.render(mesh, width=8, height=8, device="cpu"))
    with pytest.raises(bt.Error, match="pass a tree"):
        bt.render(mesh, mesh=_scene("terrain"), width=8, height=8, device="cpu")
