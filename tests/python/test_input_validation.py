"""Bad arguments found by fuzzing the Python layer: each is refused with boundtree's own error
and a message that says what was wrong, instead of wrapping silently or surfacing a numpy or
nanobind error (a TypeError listing native signatures, std::bad_cast)."""

import math

import numpy as np
import pytest

import boundtree as bt
from boundtree import cli

V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
V4 = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], np.float32)


# ---- Mesh indices and vertices ----------------------------------------------------------------

@pytest.mark.parametrize("dtype", [np.int64, np.uint64])
def test_indices_above_uint32_are_refused_not_wrapped(dtype):
    with pytest.raises(bt.InvalidMeshError, match=r"triangle 1 has vertex index 4294967297, above 4294967295"):
        bt.Mesh(V4, np.array([[0, 1, 2], [0, 2**32 + 1, 3]], dtype))


def test_indices_at_the_top_of_uint32_are_kept():
    i = bt.Mesh(V, np.array([[0, 1, 2**32 - 1]], np.uint64)).indices
    assert i.dtype == np.uint32 and int(i[0, 2]) == 2**32 - 1  # validate() then says it is out of range


def test_list_indices_above_uint32_are_refused():
    with pytest.raises(bt.InvalidMeshError, match=r"triangle 0 has vertex index 1099511627776, above"):
        bt.Mesh(V, [[0, 2**40, 2]])
    with pytest.raises(bt.InvalidMeshError, match=r"triangle 0 has vertex index 1180591620717411303424"):
        bt.Mesh(V, [[0, 2**70, 2]])  # past int64: numpy makes an object array


def test_bool_indices_are_refused():
    with pytest.raises(bt.InvalidMeshError, match="indices must be integers.*bool"):
        bt.Mesh(V, np.array([[True, False, True]]))


@pytest.mark.parametrize("indices", [np.array([[0, 1, 2]], np.complex128), np.array([["0", "1", "2"]])])
def test_non_integer_index_dtypes_are_refused(indices):
    with pytest.raises(bt.InvalidMeshError, match="indices must be integers"):
        bt.Mesh(V, indices)


def test_object_indices_name_the_triangle():
    with pytest.raises(bt.InvalidMeshError, match=r"triangle 1 has a negative vertex index -1"):
        bt.Mesh(V, np.array([[0, 1, 2], [0, -1, 2]], object))
    with pytest.raises(bt.InvalidMeshError, match=r"triangle 0 has vertex index 4294967296, above"):
        bt.Mesh(V, np.array([[0, 2**32, 2]], object))
    with pytest.raises(bt.InvalidMeshError, match=r"triangle 1 has vertex index 1\.5: indices must be integers"):
        bt.Mesh(V, np.array([[0, 1, 2], [0, 1.5, 2]], object))
    m = bt.Mesh(V, np.array([[0, 1, 2]], object))
    assert m.indices.dtype == np.uint32 and m.indices.tolist() == [[0, 1, 2]]


def test_first_bad_triangle_wins_whichever_the_bound():
    i = np.array([[0, 1, 2], [0, 2**33, 2], [0, -1, 2]], np.int64)
    with pytest.raises(bt.InvalidMeshError, match=r"triangle 1 has vertex index 8589934592"):
        bt.Mesh(V, i)


def test_object_vertices_name_the_vertex():
    v = np.array([[0, 0, 0], [1, 0, "x"], [0, 1, 0]], object)
    with pytest.raises(bt.InvalidMeshError, match=r"vertex 1 has coordinate z = 'x'"):
        bt.Mesh(v, [[0, 1, 2]])
    v[1, 2] = None  # a float cast would make it NaN silently
    with pytest.raises(bt.InvalidMeshError, match=r"vertex 1 has coordinate z = None"):
        bt.Mesh(v, [[0, 1, 2]])
    v[1, 2] = 0.0
    m = bt.Mesh(v, [[0, 1, 2]])
    assert m.vertices.dtype == np.float32 and np.array_equal(m.vertices, V)


def test_bool_and_complex_vertices_are_refused():
    with pytest.raises(bt.InvalidMeshError, match="vertices must be real numbers"):
        bt.Mesh(V.astype(bool), [[0, 1, 2]])
    with pytest.raises(bt.InvalidMeshError, match="vertices must be real numbers"):
        bt.Mesh(V.astype(np.complex64), [[0, 1, 2]])


def test_ragged_lists_are_a_shape_error():
    with pytest.raises(bt.InvalidMeshError, match="indices must have shape"):
        bt.Mesh(V, [[0, 1, 2], [0, 1]])


# ---- memory_limit -------------------------------------------------------------------------------

@pytest.mark.parametrize("limit", [0.5, 1.9, 2.5, 1e6 + 0.5, 1234.49])
def test_numbers_and_strings_round_alike(limit):
    assert bt.parse_memory(limit) == bt.parse_memory(repr(limit)) == math.floor(limit + 0.5)


def test_numpy_floats_are_numbers():
    assert bt.parse_memory(np.float32(1.5)) == 2 and bt.parse_memory(np.float64(1e6)) == 10**6


@pytest.mark.parametrize("limit", [0.3, 0.49, 1e-9, np.float64(0.3), "0.4"])
def test_bounds_below_one_byte_are_refused(limit):
    with pytest.raises(bt.Error, match="0 bytes"):
        bt.parse_memory(limit)


@pytest.mark.parametrize("limit", [2**63, 2**64, 2**70, 1e30, np.uint64(2**64 - 1), 9.3e18])
def test_bounds_past_int64_are_too_large(limit):
    with pytest.raises(bt.Error, match="too large"):
        bt.parse_memory(limit)


def test_bound_too_large_is_an_error_before_the_build():
    m = bt.Mesh(V, [[0, 1, 2]])
    for build in (bt.build_kdtree, bt.build_bvh):
        with pytest.raises(bt.Error, match="too large"):
            build(m, memory_limit=2**64, device="cpu")
        with pytest.raises(bt.Error, match="0 bytes"):
            build(m, memory_limit=0.25, device="cpu")


@pytest.mark.parametrize("limit", ["", "   ", "\t"])
def test_empty_string_is_not_unbounded(limit):
    with pytest.raises(bt.Error, match="empty string.*None"):
        bt.parse_memory(limit)


@pytest.mark.parametrize("limit", [True, False, np.bool_(True)])
def test_bools_are_not_byte_counts(limit):
    with pytest.raises(bt.Error, match="memory_limit must be"):
        bt.parse_memory(limit)


@pytest.mark.parametrize("limit", ["-5MB", "-0.5", -3, -2.5])
def test_negative_bounds_say_positive(limit):
    with pytest.raises(bt.Error, match="positive"):
        bt.parse_memory(limit)


@pytest.mark.parametrize("limit, value", [
    ("1.5GB", 3 << 29), ("10kB", 10 << 10), ("5M", 5 << 20), (np.int64(8192), 8192), ("2TB", 2 << 40),
    (4096, 4096), (None, 0), ("none", 0), ("unbounded", 0), (2**63 - 1, 2**63 - 1), (1e6, 10**6),
])
def test_accepted_bounds_still_work(limit, value):
    assert bt.parse_memory(limit) == value


# ---- procedural scenes and the animation --------------------------------------------------------

@pytest.mark.parametrize("triangles", [1e30, 2**64, 2**40, 1.5, math.inf, math.nan, -1, True, "100"])
def test_scene_triangle_counts_are_checked(triangles):
    with pytest.raises(bt.Error, match=r"triangles must be an integer, at least 1 and at most 1,000,000,000"):
        bt.scene("terrain", triangles)


@pytest.mark.parametrize("seed", [-1, 2**64, 0.5, None])
def test_scene_seeds_are_checked(seed):
    with pytest.raises(bt.Error, match=r"seed must be an integer, at least 0"):
        bt.scene("terrain", 100, seed)


def test_scene_takes_whole_floats_and_large_seeds():
    assert bt.scene("soup", 2e3).num_triangles == 2000
    assert bt.scene("soup", 10, seed=2**64 - 1).num_triangles == 10


@pytest.mark.parametrize("spec, words", [
    ("terrain:1e30", ["'terrain:1e30'", "triangles", "1e+30"]),
    ("terrain:inf", ["'terrain:inf'", "triangles"]),
    ("terrain:1.5", ["'terrain:1.5'", "triangles"]),
    ("terrain:100:-1", ["'terrain:100:-1'", "seed", "-1"]),
    ("terrain:100:1e30", ["'terrain:100:1e30'", "seed"]),
    ("terrain:1000:1:2", ["'terrain:1000:1:2'", "NAME:TRIANGLES[:SEED]", "3 fields"]),
])
def test_scene_specs_are_checked(spec, words):
    with pytest.raises(bt.Error) as e:
        bt.resolve_scene(spec)
    for w in words:
        assert w in str(e.value)


def test_scene_spec_with_a_float_count_still_works():
    assert bt.resolve_scene("soup:2e3:4").num_triangles == 2000


@pytest.mark.parametrize("kw, word", [({"max_triangles": -5}, "max_triangles"), ({"max_triangles": 2}, "max_triangles"),
                                      ({"max_triangles": 1e30}, "max_triangles"), ({"seed": -1}, "seed")])
def test_animation_arguments_are_checked(kw, word, tmp_path):
    with pytest.raises(bt.Error, match=f"{word} must be an integer"):
        bt.animate(frames=1, out_dir=tmp_path, device="cpu", quiet=True, **{"max_triangles": 300, **kw})
    assert not (tmp_path / "frame_000.png").exists()


# ---- trace arguments ----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def kd():
    return bt.build_kdtree(bt.Mesh(V, [[0, 1, 2]]), device="cpu")


RAY_O = np.array([[0.2, 0.2, -1]], np.float32)
RAY_D = np.array([[0, 0, 1]], np.float32)


@pytest.mark.parametrize("origins, directions, word, shape", [
    (np.zeros((3, 2), np.float32), np.ones((2, 3), np.float32), "origins", "(3, 2)"),  # was 2 rays
    (np.zeros((1, 2, 3), np.float32), np.ones((1, 2, 3), np.float32), "origins", "(1, 2, 3)"),  # was flattened
    (np.zeros((4, 2), np.float32), np.ones((4, 2), np.float32), "origins", "(4, 2)"),  # was numpy's reshape error
    (np.zeros((4, 3), np.float32), np.ones((4, 4), np.float32), "directions", "(4, 4)"),
    (np.zeros(6, np.float32), np.ones(6, np.float32), "origins", "(6,)"),
    (np.float32(0), np.float32(1), "origins", "()"),
])
def test_rays_must_be_n_by_3(kd, origins, directions, word, shape):
    for trace in (kd.trace, lambda o, d, **kw: bt.trace_bruteforce(kd.mesh, o, d, **kw)):
        with pytest.raises(bt.Error) as e:
            trace(origins, directions, device="cpu")
        assert f"{word} must have shape (N, 3)" in str(e.value) and shape in str(e.value)


def test_one_ray_and_lists_still_work(kd):
    t, prim = kd.trace(RAY_O[0], RAY_D[0], device="cpu")
    assert t.shape == (1,) and prim.tolist() == [0]
    t, prim = kd.trace(RAY_O.tolist(), RAY_D.tolist(), device="cpu")
    assert prim.tolist() == [0] and t[0] == pytest.approx(1.0)


@pytest.mark.parametrize("device", [None, 0, ["cpu", 1]])
def test_trace_device_must_be_a_name(kd, device):
    with pytest.raises(bt.Error, match="device must be a string"):
        kd.trace(RAY_O, RAY_D, device=device)
    with pytest.raises(bt.Error, match="device must be a string"):
        bt.trace_bruteforce(kd.mesh, RAY_O, RAY_D, device=device)


def test_trace_device_list_as_the_builds_take_it(kd):
    assert kd.trace(RAY_O, RAY_D, device=["cpu"])[1].tolist() == [0]


@pytest.mark.parametrize("any_hit", ["no", "False", 0, 1, None, np.int64(1)])
def test_any_hit_must_be_a_bool(kd, any_hit):
    with pytest.raises(bt.Error, match="any_hit must be True or False"):
        kd.trace(RAY_O, RAY_D, any_hit=any_hit, device="cpu")
    with pytest.raises(bt.Error, match="any_hit must be True or False"):
        bt.trace_bruteforce(kd.mesh, RAY_O, RAY_D, any_hit=any_hit, device="cpu")


def test_any_hit_takes_numpy_bools(kd):
    assert kd.trace(RAY_O, RAY_D, any_hit=np.bool_(True), device="cpu")[1].tolist() == [0]


# ---- Mesh.bounds ---------------------------------------------------------------------------------

def test_bounds_docstring_says_what_the_box_is():
    doc = bt.Mesh.bounds.__doc__
    assert "all vertices" not in doc and "degenerate" in doc and "lo > hi" in doc


def test_bounds_leave_out_degenerate_triangles_and_unused_vertices():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 5, 5], [-3, 0, 0], [-2, 0, 0]], np.float32)
    m = bt.Mesh(v, [[0, 1, 2], [4, 5, 4]])  # vertex 3 unused; 4 and 5 only in a degenerate triangle
    lo, hi = m.bounds
    assert lo.tolist() == [0, 0, 0] and hi.tolist() == [1, 1, 0]
    klo, khi = bt.build_kdtree(m, device="cpu").bounds()
    assert np.array_equal(lo, np.float32(klo)) and np.array_equal(hi, np.float32(khi))


@pytest.mark.parametrize("indices", [[[0, 1, 2]], np.zeros((0, 3), np.uint32)])
def test_bounds_of_a_mesh_without_area_are_the_empty_box(indices):
    m = bt.Mesh(np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0]], np.float32), indices)  # collinear
    lo, hi = m.bounds
    f = np.finfo(np.float32).max
    assert (lo == f).all() and (hi == -f).all() and (lo > hi).all()
    klo, khi = bt.build_kdtree(m, device="cpu").bounds()
    assert np.array_equal(lo, np.float32(klo)) and np.array_equal(hi, np.float32(khi))


# ---- the command line ----------------------------------------------------------------------------

def one_line_failure(capsys, argv, *words, status=2):
    assert cli.main(argv) == status
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("boundtree: error: "), err
    for w in words:
        assert w in lines[0], f"{w!r} not in {lines[0]!r}"
    return lines[0]


@pytest.mark.parametrize("argv, words", [
    (["build", "terrain:100", "--memory", "-5MB"], ["positive", "-5MB"]),  # was argparse's "expected one argument"
    (["build", "terrain:100", "--memory=-5MB"], ["positive", "-5MB"]),
    (["render", "terrain:100", "--memory", "-1.5GB"], ["positive", "-1.5GB"]),
    (["build", "terrain:100", "--memory", "-5"], ["positive"]),
    (["build", "terrain:100", "--memory", ""], ["empty string"]),
    (["build", "terrain:100", "--memory", "0.25"], ["0 bytes"]),
    (["build", "terrain:100", "--memory", "18446744073709551616"], ["too large"]),
])
def test_cli_bad_memory_bound(capsys, argv, words, monkeypatch):
    # The bound is checked before the scene is made.
    monkeypatch.setattr(bt, "resolve_scene", lambda spec: pytest.fail("scene made before the bound was checked"))
    one_line_failure(capsys, argv + ["--device", "cpu"], *words)


@pytest.mark.parametrize("spec, words", [
    ("terrain:1e30", ["triangles", "1,000,000,000"]),
    ("terrain:100:-1", ["seed", "-1"]),
    ("terrain:1000:1:2", ["NAME:TRIANGLES[:SEED]"]),
    ("terrain:inf", ["triangles"]),
])
def test_cli_bad_scene_specs(capsys, spec, words):
    one_line_failure(capsys, ["info", spec], spec, *words)


def test_cli_animate_bad_max_triangles(capsys, tmp_path):
    one_line_failure(capsys, ["animate", "--frames", "1", "--max-triangles", "-5", "--device", "cpu",
                              "--out", str(tmp_path)], "max_triangles", "-5")


def test_cli_out_of_memory_while_loading_is_one_line(capsys, tmp_path, monkeypatch):
    path = tmp_path / "huge.off"
    path.write_text("OFF\n4000000000 4000000000 0\n")

    def load_mesh(p):
        raise MemoryError("std::bad_alloc")  # what a loader trusting that header would raise

    monkeypatch.setattr(bt.mesh, "load_mesh", load_mesh)
    one_line_failure(capsys, ["info", str(path)], "out of memory", "'info'", "std::bad_alloc")


def test_cli_good_memory_bound_still_builds(capsys):
    assert cli.main(["build", "terrain:200", "--memory", "64MB", "--device", "cpu"]) == 0
    assert "digest" in capsys.readouterr().out


@pytest.mark.parametrize("key,value", [("tmin", None), ("tmax", "1"), ("tmin", True)])
def test_trace_bounds_must_be_real_numbers(key, value):
    m = bt.Mesh(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32), np.array([[0, 1, 2]], np.uint32))
    kd = bt.build_kdtree(m, device="cpu")
    o, d = np.array([[0.2, 0.2, 1]], np.float32), np.array([[0, 0, -1]], np.float32)
    with pytest.raises(bt.Error, match=f"{key} must be a real number"):
        kd.trace(o, d, device="cpu", **{key: value})
    t, prim = kd.trace(o, d, device="cpu", tmin=np.float32(0), tmax=np.float64(5))
    assert prim[0] == 0
