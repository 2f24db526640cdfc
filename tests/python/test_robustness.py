"""Inputs that once crashed, hung or gave wrong results: each is now a clear error or a right
answer (CPU backend; test_gpu.py covers the CUDA paths)."""

import struct

import numpy as np
import pytest

import boundtree as bt
from test_kdtree import assert_hits_match, assert_invariants

TRI = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)


def leaf_sizes(kd):
    word0 = np.asarray(kd.nodes())[:, 0]
    return (word0 >> 2)[(word0 & 3) == 3]


def down_rays(n, seed, lo=-0.1, hi=1.1, z=1.0):
    rng = np.random.default_rng(seed)
    o = np.column_stack([rng.uniform(lo, hi, n), rng.uniform(lo, hi, n), np.full(n, z)]).astype(np.float32)
    d = np.tile(np.array([[0, 0, -1]], np.float32), (n, 1))
    return o, d


# ---- the mesh changes after it was validated --------------------------------------------------

def test_trace_checks_indices_of_a_mesh_changed_after_validation():
    idx = np.array([[0, 1, 2]], np.uint32)
    m = bt.Mesh(TRI, idx)
    kd, bvh = bt.build_kdtree(m, device="cpu"), bt.build_bvh(m, device="cpu")
    idx[0, 2] = 2**31  # the Mesh reads the caller's array in place
    o, d = np.array([[0.2, 0.2, 1]], np.float32), np.array([[0, 0, -1]], np.float32)
    for trace in (lambda: kd.trace(o, d, device="cpu"), lambda: bvh.trace(o, d, device="cpu"),
                  lambda: bt.trace_bruteforce(m, o, d, device="cpu")):
        with pytest.raises(bt.InvalidMeshError, match="triangle 0 has vertex index 2147483648 out of range"):
            trace()


# ---- kd-tree large nodes whose median splits separate nothing --------------------------------

@pytest.mark.parametrize("copies,ratio", [(65, 0.25), (1000, 0.25), (300, 1.0)])
def test_coincident_triangles_end_in_a_small_tree(copies, ratio):
    # Every median split copies all of them to both sides: before the stall rule the tree grew
    # to 2^depth leaves of all copies (1000 copies did not finish). With empty_space_ratio 1
    # no empty-space cut comes first, and one-sided medians (all refs on one side) must not
    # restart the count. The triangle is tilted so that no cell is flat.
    tri = np.array([[0, 0, 0], [1, 0, 0.3], [0, 1, 0.7]], np.float32)
    m = bt.Mesh(tri, np.tile(np.array([[0, 1, 2]], np.uint32), (copies, 1)))
    kd = bt.build_kdtree(m, device="cpu", empty_space_ratio=ratio)
    assert kd.stats["references"] <= 8 * copies and kd.stats["nodes"] <= 64
    assert kd.stats["forced_leaves"] >= 1
    assert_invariants(kd, m)
    o, d = down_rays(500, seed=1)
    assert_hits_match(kd, m, o, d, "cpu")


def test_bundle_of_long_triangles_is_cut_across_after_a_stalled_split():
    # 96 long triangles along x around a thin cylinder: the cell's longest axis is x, and its
    # median cuts every triangle. The next split takes another axis and separates them.
    k = 48
    a = np.linspace(0, 2 * np.pi, k, endpoint=False)
    ring = np.column_stack([np.zeros(k), 0.01 * np.cos(a), 0.01 * np.sin(a)])
    v = np.concatenate([ring, ring + [10, 0, 0]]).astype(np.float32)
    tris = []
    for i in range(k):
        j = (i + 1) % k
        tris += [(i, j, k + j), (i, k + j, k + i)]
    m = bt.Mesh(v, np.array(tris, np.uint32))
    kd = bt.build_kdtree(m, device="cpu")
    assert leaf_sizes(kd).max() <= 64
    assert_invariants(kd, m)
    rng = np.random.default_rng(3)
    o = np.column_stack([rng.uniform(0, 10, 400), rng.uniform(-0.02, 0.02, 400), np.full(400, 1.0)]).astype(np.float32)
    d = np.tile(np.array([[0, 0, -1]], np.float32), (400, 1))
    assert_hits_match(kd, m, o, d, "cpu")


# ---- out-of-core BVH: the bound an error names works ------------------------------------------

@pytest.mark.parametrize("n", [100, 5000, 20000])
def test_out_of_core_required_bytes_is_a_bound_that_builds(n):
    m = bt.scene("soup", n)
    with pytest.raises(bt.MemoryLimitError) as e:
        bt.build_bvh(m, device="cpu", memory_limit=4096, out_of_core=True)
    need = e.value.required_bytes
    t = bt.build_bvh(m, device="cpu", memory_limit=need, out_of_core=True)
    assert t.stats.peak_bytes <= need
    assert t.digest() == bt.build_bvh(m, device="cpu").digest()


# ---- large coordinates and tiny directions -----------------------------------------------------

@pytest.mark.parametrize("scale", [1e6, 1e13, 1e17])
def test_hits_at_large_coordinates(scale):
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.5]], np.float32) * np.float32(scale)
    m = bt.Mesh(v, np.array([[0, 1, 2]], np.uint32))
    o = np.array([[0.25, 0.25, 1.0]], np.float32) * np.float32(scale)
    d = np.array([[0, 0, -1]], np.float32)
    want = scale * (1.0 - 0.125)  # the plane z = y / 2 at y = 0.25 scale
    for tree in (bt.build_kdtree(m, device="cpu"), bt.build_bvh(m, device="cpu")):
        t, prim = tree.trace(o, d, device="cpu")
        assert prim[0] == 0 and np.isfinite(t[0]) and t[0] == pytest.approx(want, rel=1e-5)
    t, prim = bt.trace_bruteforce(m, o, d, device="cpu")
    assert prim[0] == 0 and t[0] == pytest.approx(want, rel=1e-5)


def test_coordinates_beyond_the_supported_range_are_an_error():
    m = bt.Mesh(TRI * np.float32(1e19), np.array([[0, 1, 2]], np.uint32))
    with pytest.raises(bt.InvalidMeshError, match="triangle 0 uses vertex 1 whose coordinate x is 1e.19.*at most 1e18"):
        bt.build_bvh(m, device="cpu")


def test_a_direction_too_short_for_a_float_t_is_a_miss_everywhere():
    m = bt.Mesh(TRI, np.array([[0, 1, 2]], np.uint32))
    o, d = np.array([[0.2, 0.2, 1]], np.float32), np.array([[0, 0, -1e-42]], np.float32)
    for t, prim in (bt.build_kdtree(m, device="cpu").trace(o, d, device="cpu"),
                    bt.build_bvh(m, device="cpu").trace(o, d, device="cpu"), bt.trace_bruteforce(m, o, d, device="cpu")):
        assert prim[0] == -1 and t[0] == np.inf


# ---- options -----------------------------------------------------------------------------------

@pytest.mark.parametrize("build,key,value,message", [
    (bt.build_bvh, "bins", 1.5, "bins must be an integer"),
    (bt.build_bvh, "bins", -1, "bins must be an integer in 0..4294967295, got -1"),
    (bt.build_bvh, "overlap_transfers", "x", "overlap_transfers must be True or False"),
    (bt.build_bvh, "method", 3, "method must be a string"),
    (bt.build_bvh, "morton_levels", 64, "morton_levels must be at most 63"),
    (bt.build_kdtree, "traversal_cost", "1", "traversal_cost must be a finite number"),
    (bt.build_kdtree, "traversal_cost", float("inf"), "traversal_cost must be a finite number"),
    (bt.build_kdtree, "intersection_cost", 1e300, "intersection_cost finite and > 0"),
    (bt.build_kdtree, "exact_leaf_references", 0, "exact_leaf_references must be True or False"),
    (bt.build_kdtree, "max_depth", 61, "max_depth must be at most 60"),
    (bt.build_kdtree, "empty_space_ratio", 2.0, r"empty_space_ratio must be in \[0, 1\]"),
    (bt.build_kdtree, "clipped_slot_factor", 1e30, r"clipped_slot_factor must be in \[1, 16\]"),
    (bt.build_kdtree, "small_root_overhead_bytes", -5, r"small_root_overhead_bytes must be in \[0, 1e9\]"),
])
def test_wrong_option_values_name_the_option(build, key, value, message):
    m = bt.Mesh(TRI, np.array([[0, 1, 2]], np.uint32))
    with pytest.raises(bt.Error, match=message):
        build(m, device="cpu", **{key: value})


def test_numpy_scalars_are_option_values():
    m = bt.scene("soup", 500)
    a = bt.build_bvh(m, device="cpu", bins=np.int64(16), traversal_cost=np.float32(1.0), profile=np.bool_(False))
    assert a.digest() == bt.build_bvh(m, device="cpu", bins=16).digest()


# ---- files -------------------------------------------------------------------------------------

def test_load_tree_of_a_directory_is_an_error(tmp_path):
    with pytest.raises(bt.Error, match="not a regular file"):
        bt.load_tree(tmp_path)


def test_a_damaged_tree_file_is_an_error_and_version_1_files_still_load(tmp_path):
    m = bt.scene("soup", 2000)
    bvh = bt.build_bvh(m, device="cpu")
    p = tmp_path / "t.bt"
    bvh.save(p)
    data = bytearray(p.read_bytes())
    name_len = struct.unpack_from("<I", data, 16)[0]
    at = 20 + name_len  # version, body length, checksum
    assert struct.unpack_from("<I", data, at)[0] == 2
    body = at + 4 + 8 + 8
    for offset in (body + 3, len(data) - 5, body + (len(data) - body) // 2):
        bad = bytearray(data)
        bad[offset] ^= 0x10
        (tmp_path / "bad.bt").write_bytes(bytes(bad))
        with pytest.raises(bt.Error, match="damaged"):
            bt.load_tree(tmp_path / "bad.bt")
    # Two flipped sign bits (the root box's lo.y and hi.x floats, body bytes 15 and 23): a
    # product-only checksum cancels them.
    bad = bytearray(data)
    bad[body + 15] ^= 0x80
    bad[body + 23] ^= 0x80
    (tmp_path / "bad.bt").write_bytes(bytes(bad))
    with pytest.raises(bt.Error, match="damaged"):
        bt.load_tree(tmp_path / "bad.bt")
    # The same file as version 1 wrote it: no checksum.
    v1 = data[:at] + struct.pack("<I", 1) + data[at + 4:at + 12] + data[body:]
    (tmp_path / "v1.bt").write_bytes(bytes(v1))
    assert bt.load_tree(tmp_path / "v1.bt", m).digest() == bvh.digest()


def test_huge_numbers_in_mesh_files_are_not_read_as_zero(tmp_path):
    p = tmp_path / "big.obj"
    p.write_text("v 0 0 0\nv 1e999 0 0\nv 0 1 0\nf 1 2 3\n")
    with pytest.raises(bt.InvalidMeshError, match="coordinate x is inf"):
        bt.build_bvh(bt.load_mesh(p), device="cpu")
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 1e-999\nf 1 2 3\n")
    assert bt.load_mesh(p).vertices[2, 2] == 0.0
    # The magnitude is the digits' and the exponent's together.
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0." + "0" * 400 + "1e5\nf 1 2 3\n")
    assert bt.load_mesh(p).vertices[2, 2] == 0.0
    p.write_text("v 0 0 0\nv 1" + "0" * 400 + "e-5 0 0\nv 0 1 0\nf 1 2 3\n")
    with pytest.raises(bt.InvalidMeshError, match="coordinate x is inf"):
        bt.build_bvh(bt.load_mesh(p), device="cpu")


def test_header_counts_larger_than_the_file_are_an_error(tmp_path):
    off = tmp_path / "big.off"
    off.write_text("OFF\n3 1000000000000 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
    with pytest.raises(bt.Error, match="OFF header declares"):
        bt.load_mesh(off)
    ply = tmp_path / "big.ply"
    ply.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 4000000000\nproperty float x\n"
                    b"property float y\nproperty float z\nend_header\n" + b"\0" * 36)
    with pytest.raises(bt.Error, match="truncated binary PLY: its header declares records of at least 48000000000 bytes, but the body has 36"):
        bt.load_mesh(ply)
