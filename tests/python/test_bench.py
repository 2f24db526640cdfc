"""The benchmark suite's smoke run: run_suite('quick', smoke=True) on the CPU writes a complete
results.json (every section, every row with every column) and a summary.md; once the builders
work, every row has numbers. Speed itself is never asserted here (DESIGN.md: speed lives in
benchmarks)."""

import json
import os

import pytest

bt = pytest.importorskip("boundtree")

EXPECTED_SECTIONS = ["table1", "table2", "table3", "fig8", "targets", "peers"]


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    from boundtree.bench import run_suite

    out = tmp_path_factory.mktemp("bench")
    res = run_suite("quick", out_dir=str(out), device="cpu", smoke=True, quiet=True)
    return out, res


def test_files_and_schema(smoke):
    out, res = smoke
    data = json.load(open(os.path.join(out, "results.json")))
    assert data["suite"] == "quick" and data["device"] == "cpu" and data["schema"] == 1
    env = data["environment"]
    for k in ("date", "python", "numpy", "cpu_model", "cpu_count", "commit", "gpu_model", "peers", "device_requested"):
        assert k in env, k
    assert set(data["sections"]) == set(EXPECTED_SECTIONS)
    for name, sec in data["sections"].items():
        keys = [c["key"] for c in sec["columns"]]
        assert sec["rows"], f"{name}: no rows"
        for r in sec["rows"]:
            missing = [k for k in keys + ["error"] if k not in r]
            assert not missing, f"{name}: row {r} lacks {missing}"
    summary = open(os.path.join(out, "summary.md")).read()
    for name in EXPECTED_SECTIONS:
        assert data["sections"][name]["title"].split(" (")[0][:20] in summary


def test_every_row_has_numbers(smoke):
    _, res = smoke
    failures = []
    for name, sec in res["sections"].items():
        keys = [c["key"] for c in sec["columns"]]
        for r in sec["rows"]:
            if r.get("expected_failure"):  # e.g. a peer not installed, a bound below the minimum
                assert r["error"], f"{name}: expected failure without a reason: {r}"
                continue
            if r.get("error"):
                failures.append(f"{name}: {r['error']}")
                continue
            empty = [k for k in keys if r.get(k) is None and not (name == "table2" and k in ("memory_limit", "slowdown"))
                     and not (name == "targets" and (k == "peak_bytes" or (k in ("host_ms", "device_value", "fetch_ms") and r.get("unit") == "Mrays/s"))) and not (k in ("paper", "same_tree"))]
            if empty:
                failures.append(f"{name}: row {r.get('scene', r.get('measure', r.get('frame')))} has no {empty}")
    assert not failures, "\n".join(failures)


def test_memory_bounds_hold(smoke):
    _, res = smoke
    for name in ("table2", "table3", "fig8"):
        for r in res["sections"][name]["rows"]:
            if r.get("error") or r.get("memory_limit") is None:
                continue
            assert r["peak_bytes"] <= r["memory_limit"], f"{name}: Mpeak {r['peak_bytes']} > bound {r['memory_limit']}"
    for r in res["sections"]["table2"]["rows"]:
        if not r.get("error") and r["bound_label"] != "unbounded":
            assert r["same_tree"] == "yes", f"PBFS tree differs from the unbounded tree at {r['bound_label']}"


def test_min_bound_search():
    from boundtree.bench.table2_bounds import find_min_bound
    from boundtree import MemoryLimitError

    need = 5_000_000

    def build(lim):
        if lim < need:
            raise MemoryLimitError("too small", required_bytes=need)

    best, tries = find_min_bound(build, 64_000_000)
    assert best == need and len(tries) <= 4


def test_repack_wheel(tmp_path):
    import zipfile

    from boundtree.bench import repack_wheel

    src = tmp_path / "demo-1.0-py3-none-any.whl"
    with zipfile.ZipFile(src, "w") as z:
        z.writestr("demo/__init__.py", "x = 1\n")
        z.writestr("demo/big.bin", b"\0" * 1000)
        z.writestr("demo-1.0.dist-info/METADATA", "Name: demo\nVersion: 1.0\n")
        z.writestr("demo-1.0.dist-info/RECORD", "stale\n")
    dst = repack_wheel.repack(str(src), str(tmp_path / "out"), ["demo/big.bin"], use_lzma=True)
    repack_wheel.verify(dst)
    with zipfile.ZipFile(dst) as z:
        assert "demo/big.bin" not in z.namelist()
        assert "demo/__init__.py," in z.read("demo-1.0.dist-info/RECORD").decode()
