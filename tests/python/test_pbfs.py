"""PBFS kd-tree builds through the Python API: tree == unbounded tree under any admissible
bound, Mpeak <= Mbound, rollback, clipped-slot reuse and growth, typed memory errors."""

import numpy as np
import pytest

import boundtree as bt
from scenes_util import build_kd as build
from scenes_util import full, mesh, soup  # noqa: F401 (fixtures)


def same_measures(t, full):
    """The stats summed as the stages finish nodes: exact sums, so equal in any schedule."""
    for k in ("sah_cost", "leaves", "empty_leaves", "depth"):
        assert t.stats[k] == full.stats[k], k


def test_deterministic(mesh, full):
    assert build(mesh).digest() == full.digest()
    assert full.stats.backend == "cpu"
    assert full.stats.memory_limit == 0  # unbounded, as asked
    assert full.stats.peak_bytes <= full.stats.reserved_bytes
    # ...and it is a measured high-water mark that holds the finished tree (it counts in Mpeak),
    # not an estimate that could leave parts out.
    assert full.stats.peak_bytes >= full.nodes().nbytes + full.leaf_indices().nbytes
    assert abs(full.sah_cost() - full.stats.sah_cost) <= 1e-9 * full.sah_cost()
    # Time per stage, as the stats promise (values not judged: a test does not time).
    for k in ("build_ms", "large_stage_ms", "small_stage_ms", "setup_ms", "copy_out_ms"):
        assert full.stats[k] >= 0, k


def test_bound_sweep_same_tree(mesh, full):
    peak = full.stats.peak_bytes
    # Smallest bound that works, by bisection.
    lo, hi = peak // 20, peak
    while hi - lo > peak // 32:
        mid = (lo + hi) // 2
        try:
            t = build(mesh, mid)
            assert t.digest() == full.digest()
            hi = mid
        except bt.MemoryLimitError:
            lo = mid
    stages = []
    for bound in [peak * 3 // 4, peak // 2, peak // 3, hi]:
        if bound < hi:
            continue
        t = build(mesh, bound)
        assert t.digest() == full.digest(), bound
        assert t.stats.peak_bytes <= bound
        same_measures(t, full)
        stages.append(t.stats.small_node_stages)
    assert stages == sorted(stages)
    assert stages[-1] > full.stats.small_node_stages


def test_rollback_forced(mesh, full):
    bound = full.stats.peak_bytes * 2 // 3
    t = build(mesh, bound, freeze_estimator=True, small_root_overhead_bytes=1)
    assert t.stats.rollbacks > 0
    assert t.digest() == full.digest()
    assert t.stats.peak_bytes <= bound
    same_measures(t, full)  # a rolled-back stage's nodes are not counted twice


def test_slot_reuse_and_growth():
    m = soup(4000, seed=3, slivers=800)
    ref = build(m)
    bounded = build(m, int(ref.stats.peak_bytes * 0.6))
    assert bounded.digest() == ref.digest()
    assert bounded.stats.clipped_slots_peak < bounded.stats.clipped_slots_used
    grown = build(m, clipped_slot_factor=1.0)
    assert grown.stats.clipped_slot_grows > 0
    assert grown.digest() == ref.digest()


def test_out_of_slots_under_a_bound_runs_a_small_stage_and_keeps_the_tree():
    """Slots too few (1.0 n) for a scene of large, much-clipped triangles, under bounds near its
    minimum: where more slots do not fit beside the pending roots, a small node stage frees
    some instead (clipped_slot_stages), and the tree is the unbounded one within the bound."""
    m = soup(3000, seed=2, size=0.3)
    ref = build(m)
    with pytest.raises(bt.MemoryLimitError) as e:
        build(m, 4096, clipped_slot_factor=1.0)
    need = e.value.required_bytes
    slot_stages = 0
    for f in (1.0, 1.1, 1.2, 1.3, 1.5):
        t = build(m, int(need * f), clipped_slot_factor=1.0)
        assert t.digest() == ref.digest() and t.stats.peak_bytes <= int(need * f)
        assert t.stats.clipped_slots_used > 1.0 * 3000  # more than the static slots held
        slot_stages += t.stats.clipped_slot_stages
    assert slot_stages > 0
    assert ref.stats.clipped_slot_stages == 0  # unbounded: the slots grow instead


def test_bound_too_small_reports_what_works():
    m = soup(600, seed=4, slivers=20)
    with pytest.raises(bt.MemoryLimitError) as e:
        build(m, 64 * 1024)
    need = e.value.required_bytes
    assert need > 64 * 1024
    assert build(m, need).digest() == build(m).digest()


def test_fault_injection_typed_errors():
    m = soup(400, seed=5, slivers=10)
    n = build(m).stats.pool_allocations
    for k in range(0, n, 9):  # every index: tests/cpp/test_kd_build.cpp
        with pytest.raises(bt.MemoryLimitError):
            build(m, fail_allocation=k)


def test_empty_and_degenerate():
    t = build(bt.Mesh(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint32)))
    assert len(t.nodes()) == 1
    v = np.float32([[0, 0, 0], [1, 1, 1], [2, 2, 2]])
    t = build(bt.Mesh(v, np.uint32([[0, 1, 2]])))
    assert len(t.nodes()) == 1 and t.stats.degenerate == 1


def test_progress_reported(mesh):
    seen = []
    build(mesh, progress=lambda phase, f: seen.append((phase, f)))
    assert seen and seen[-1] == ("kd-tree", 1.0)
    assert all(0.0 <= f <= 1.0 for _, f in seen)


def test_large_node_sah_bins_same_tree_under_bounds(mesh):
    """The binned-SAH large-node split (an option beyond the paper's spatial median) keeps the
    PBFS property: any admissible bound gives the unbounded tree, within the bound."""
    full = build(mesh, large_node_sah_bins=16)
    assert full.stats.large_node_sah_bins == 16
    assert full.digest() != build(mesh).digest()  # the option changes the splits
    assert abs(full.sah_cost() - full.stats.sah_cost) <= 1e-9 * full.sah_cost()
    for frac in (0.75, 0.5):
        bound = int(full.stats.peak_bytes * frac)
        try:
            t = build(mesh, bound, large_node_sah_bins=16)
        except bt.MemoryLimitError as e:
            bound = e.required_bytes
            t = build(mesh, bound, large_node_sah_bins=16)
        assert t.digest() == full.digest(), frac
        assert t.stats.peak_bytes <= bound
    t = build(mesh, full.stats.peak_bytes * 2 // 3, large_node_sah_bins=16, freeze_estimator=True,
              small_root_overhead_bytes=1)
    assert t.stats.rollbacks > 0 and t.digest() == full.digest()


def test_large_node_sah_bins_rejects_one_bin(mesh):
    with pytest.raises(bt.Error, match="large_node_sah_bins"):
        build(mesh, large_node_sah_bins=1)
