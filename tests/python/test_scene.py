"""Mesh loading, validation and procedural scenes through the Python API."""

import os
import re
import struct

import numpy as np
import pytest

import boundtree
from boundtree.mesh import _core

from conftest import SCENES_DIR, shared_scenes


def index_counts():
    path = os.path.join(SCENES_DIR, "INDEX.md")
    counts = {}
    with open(path) as f:
        for line in f:
            m = re.match(r"\|\s*(\S+\.(?:obj|ply|stl|off))\s*\|\s*([\d,]+)\s*\|", line)
            if m:
                counts[m.group(1)] = int(m.group(2).replace(",", ""))
    return counts


@pytest.mark.skipif(not shared_scenes(), reason="no shared scenes")
def test_shared_scenes_match_index_counts():
    counts = index_counts()
    assert set(counts) == set(shared_scenes())
    for name, n in counts.items():
        mesh = boundtree.load_mesh(os.path.join(SCENES_DIR, name))
        assert mesh.num_triangles == n, name
        assert mesh.vertices.dtype == np.float32 and mesh.vertices.shape[1] == 3
        assert mesh.indices.dtype == np.uint32 and mesh.indices.shape == (n, 3)
        report = mesh.validate()
        assert report["triangles"] == n
        assert int(mesh.indices.max()) < mesh.num_vertices


def write(tmp_path, name, content):
    p = tmp_path / name
    p.write_bytes(content if isinstance(content, bytes) else content.encode())
    return str(p)


def test_small_files_of_each_format(tmp_path):
    obj = write(tmp_path, "q.obj", "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1/1/1 2/1/1 3/1/1 4/1/1\nf -4 -3 -2\n")
    m = boundtree.load_mesh(obj)
    assert m.indices.tolist() == [[0, 1, 2], [0, 2, 3], [0, 1, 2]]
    off = write(tmp_path, "q.off", "OFF\n# c\n4 1 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n")
    assert boundtree.load_mesh(off).indices.tolist() == [[0, 1, 2], [0, 2, 3]]
    header = b"solid but binary".ljust(80, b" ") + struct.pack("<I", 2)
    quad = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)]
    body = b"".join(struct.pack("<12fH", 0, 0, 1, *quad[a], *quad[b], *quad[c], 0) for a, b, c in [(0, 1, 2), (0, 2, 3)])
    m = boundtree.load_mesh(write(tmp_path, "q.stl", header + body))
    assert m.num_vertices == 4 and m.indices.tolist() == [[0, 1, 2], [0, 2, 3]]
    ply = (
        b"ply\nformat binary_big_endian 1.0\nelement vertex 3\nproperty double x\nproperty double y\n"
        b"property double z\nproperty uchar alpha\nelement face 1\nproperty list uchar ushort vertex_indices\nend_header\n"
        + b"".join(struct.pack(">dddB", *v, 1) for v in quad[:3])
        + struct.pack(">BHHH", 3, 0, 1, 2)
    )
    m = boundtree.load_mesh(write(tmp_path, "q.ply", ply))
    assert m.indices.tolist() == [[0, 1, 2]]
    assert m.vertices.tolist() == [list(map(float, v)) for v in quad[:3]]


@pytest.mark.parametrize(
    "name,content,parts",
    [
        ("bad.obj", "v 0 0 0\nv 1 0 0\nv 1 x 0\nf 1 2 3\n", ["bad.obj", "line 3", "bad number 'x'"]),
        ("bad.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n", ["line 6", "vertex index 7 out of range"]),
        (
            "bad.ply",
            "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
            "element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n",
            ["line 13", "out of range"],
        ),
        (
            "trunc.ply",
            b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
            b"property float z\nend_header\n" + b"\0" * 30,
            ["truncated binary PLY", "byte offset"],
        ),
        ("trunc.stl", b"x" * 80 + struct.pack("<I", 3) + b"\0" * 60, ["truncated binary STL", "3 triangles"]),
        ("empty.obj", "", ["empty"]),
        ("m.xyz", "v 0 0 0\n", ["unknown mesh format"]),
    ],
)
def test_bad_files_raise_invalid_mesh_error(tmp_path, name, content, parts):
    path = write(tmp_path, name, content)
    with pytest.raises(boundtree.InvalidMeshError) as e:
        boundtree.load_mesh(path)
    for p in parts:
        assert p in str(e.value)


def test_missing_file(tmp_path):
    with pytest.raises(boundtree.InvalidMeshError, match="no such file"):
        boundtree.load_mesh(str(tmp_path / "nope.obj"))
    with pytest.raises(boundtree.InvalidMeshError, match="No such file"):
        _core.load_mesh(str(tmp_path / "nope.obj"))


def test_nan_coordinate_names_the_triangle(tmp_path):
    m = boundtree.load_mesh(write(tmp_path, "nan.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nv nan 0 0\nf 1 2 3\nf 1 2 4\n"))
    with pytest.raises(boundtree.InvalidMeshError, match="triangle 1"):
        m.validate()


def test_mesh_constructor_dtypes_and_shapes():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float64)
    for dt in (np.int32, np.uint32, np.int64):
        m = boundtree.Mesh(v, np.array([[0, 1, 2]], dt))
        assert m.indices.dtype == np.uint32 and m.vertices.dtype == np.float32
        assert m.validate()["triangles"] == 1
    with pytest.raises(boundtree.InvalidMeshError, match="shape"):
        boundtree.Mesh(v[:, :2], np.array([[0, 1, 2]]))
    with pytest.raises(boundtree.InvalidMeshError, match="shape"):
        boundtree.Mesh(v, np.array([0, 1, 2]))
    with pytest.raises(boundtree.InvalidMeshError, match="negative"):
        boundtree.Mesh(v, np.array([[0, -1, 2]], np.int32))
    with pytest.raises(boundtree.InvalidMeshError, match="integers"):
        boundtree.Mesh(v, np.array([[0.0, 1.0, 2.0]]))
    with pytest.raises(boundtree.InvalidMeshError, match="out of range"):
        boundtree.Mesh(v, np.array([[0, 1, 3]], np.uint32)).validate()


@pytest.mark.parametrize("name", ["terrain", "instances", "soup", "slivers"])
def test_scenes(name):
    assert name in boundtree.scene_names()
    for n in (1, 2, 10, 1000):
        m = boundtree.scene(name, n, seed=3)
        assert m.num_triangles == n
        m.validate()
    a, b, c = (boundtree.scene(name, 5000, seed=s) for s in (1, 1, 2))
    assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.indices, b.indices)
    assert not np.array_equal(a.vertices, c.vertices)
    assert np.isfinite(a.vertices).all()
    lo, hi = a.bounds
    assert (lo > -30).all() and (hi < 130).all() and (hi - lo).max() > 20


def test_scene_errors_and_resolve():
    with pytest.raises(boundtree.Error, match="unknown scene"):
        boundtree.scene("nope", 10)
    with pytest.raises(boundtree.Error, match="at least 1"):
        boundtree.scene("terrain", 0)
    with pytest.raises(boundtree.Error, match="unknown scene"):
        _core.make_scene("nope", 10, 0)
    assert boundtree.mesh.resolve_scene("soup:500:2").num_triangles == 500


def test_animation_frames():
    frames, max_t = 12, 30000
    counts = []
    for f in range(frames):
        v, i = _core.make_animation_frame(f, frames, max_t, 1)
        assert v.dtype == np.float32 and v.shape[1] == 3 and i.dtype == np.uint32 and i.shape[1] == 3
        counts.append(i.shape[0])
    assert abs(counts[0] - 0.08 * max_t) < 0.01 * max_t
    assert counts[-1] == max_t
    assert all(b > a for a, b in zip(counts, counts[1:]))
    v1, _ = _core.make_animation_frame(frames - 1, frames, max_t, 1)
    v2, _ = _core.make_animation_frame(frames - 1, frames, max_t, 1)
    assert np.array_equal(v1, v2)
    with pytest.raises(boundtree.Error):
        _core.make_animation_frame(frames, frames, max_t, 1)
