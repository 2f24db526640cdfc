"""The `boundtree` command: help texts, a good run, and bad input exiting with status 2 and a
one-line message (never a traceback)."""

import os
import subprocess
import sys

import pytest

PYTHON_DIR = os.path.join(os.path.dirname(__file__), "..", "..", "python")


def run_cli(*args, cwd=None):
    env = dict(os.environ)
    if env.get("BOUNDTREE_CORE_PATH"):
        env["BOUNDTREE_CORE_PATH"] = os.path.abspath(env["BOUNDTREE_CORE_PATH"])  # the source tree's package, as in conftest.py
        env["PYTHONPATH"] = os.pathsep.join(p for p in (os.path.abspath(PYTHON_DIR), env.get("PYTHONPATH")) if p)
    env.setdefault("OMP_WAIT_POLICY", "passive")
    return subprocess.run([sys.executable, "-m", "boundtree", *args], capture_output=True, text=True, env=env,
                          cwd=cwd, timeout=120)


def assert_fails(r, *words):
    assert r.returncode == 2, f"exit {r.returncode}, stderr: {r.stderr}"
    assert "Traceback" not in r.stderr, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("boundtree: error: "), lines[0]
    for w in words:
        assert w in lines[0], f"{w!r} not in {lines[0]!r}"
    return lines[0]


def test_help():
    r = run_cli("--help")
    assert r.returncode == 0 and "examples:" in r.stdout
    for cmd in ("info", "build", "render", "animate", "bench", "demo"):
        assert cmd in r.stdout
        h = run_cli(cmd, "--help")
        assert h.returncode == 0 and h.stdout.startswith(f"usage: boundtree {cmd}"), h.stderr
        assert "None" not in h.stdout and "False" not in h.stdout  # no raw unset defaults
    assert "(default: 1024x1024)" in run_cli("render", "--help").stdout


def test_no_command_prints_help():
    r = run_cli()
    assert r.returncode == 2 and "usage: boundtree" in r.stdout


def test_build_and_render(tmp_path):
    js, png = tmp_path / "s.json", tmp_path / "a.png"
    r = run_cli("build", "terrain:2000", "--tree", "kd", "--memory", "64MB", "--device", "cpu", "--json", str(js))
    assert r.returncode == 0, r.stderr
    assert "digest" in r.stdout and "peak_bytes" in r.stdout and js.exists()
    r = run_cli("render", "terrain:2000", "--tree", "bvh", "--size", "16x12", "--device", "cpu", "--out", str(png))
    assert r.returncode == 0, r.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("args, words", [
    (["info", "/no/such/dir/scene.obj"], ["no such file"]),
    (["info", "missing.ply"], ["missing.ply: no such file"]),
    (["info", "nosuchscene:100"], ["neither a mesh file nor a scene name", "terrain"]),
    (["info", "terrain:abc"], ["NAME:TRIANGLES[:SEED]"]),
    (["info", "terrain:0"], ["at least 1"]),
    (["build", "terrain:1000", "--memory", "12XB"], ["unknown memory unit", "12XB"]),
    (["build", "terrain:1000", "--tree", "oak"], ["invalid choice: 'oak'"]),
    (["render", "terrain:1000", "--size", "0x5"], ["image size", "0x5"]),
    (["render", "terrain:1000", "--size", "big"], ["--size", "1024x768"]),
    (["render", "terrain:1000", "--size", "8x8", "--out", "/no/such/dir/a.png"], ["/no/such/dir", "does not exist"]),
    (["render", "terrain:1000", "--size", "8x8", "--out", "."], ["is a directory"]),
    (["build", "terrain:1000", "--json", "/no/such/dir/s.json"], ["does not exist"]),
    (["frobnicate"], ["invalid choice"]),
])
def test_bad_input_exits_2_with_one_line(args, words, tmp_path):
    assert_fails(run_cli(*args, cwd=tmp_path), *words)


def test_memory_bound_too_small_names_required_bytes():
    line = assert_fails(run_cli("build", "terrain:20000", "--tree", "kd", "--memory", "4KB", "--device", "cpu"),
                        "does not fit a memory bound", "required_bytes=")
    need = int(line.split("required_bytes=")[1].split(":")[0])
    assert need > 4096
    assert f"--memory {need}" in line
