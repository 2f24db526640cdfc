"""Workers (docs/multi-gpu.md): kd-tree small node stages cut into per-worker shares, BVH
phase 2 batches handed to workers, and multi-device strings. On one device the workers run one
after another; the tree must not depend on their number. The BVH out-of-core case with 1/2/3
workers is test_bvh.py::test_workers_identical (not repeated here)."""

import numpy as np
import pytest

import boundtree as bt
from conftest import gpu_available
from scenes_util import build_kd as kd
from scenes_util import full, mesh, soup  # noqa: F401 (fixtures)


def test_kd_default_is_one_worker(mesh, full):
    assert full.stats.workers == 1
    assert full.stats.small_node_shares == full.stats.small_node_stages
    assert kd(mesh, workers=1).digest() == full.digest()


def test_kd_unbounded_workers_identical(mesh, full):
    for w in (1, 2, 3):
        t = kd(mesh, workers=w)
        assert t.digest() == full.digest(), w
        assert t.stats.workers == w
        # Unbounded, everything pending fits one stage: it is cut into w shares.
        assert t.stats.small_node_shares == w * t.stats.small_node_stages


@pytest.mark.parametrize("frac", [0.75, 0.5])
def test_kd_bounded_workers_identical(mesh, full, frac):
    bound = int(full.stats.peak_bytes * frac)
    shares = {}
    for w in (1, 2, 3):
        t = kd(mesh, bound, workers=w)
        assert t.digest() == full.digest(), (frac, w)
        assert t.stats.peak_bytes <= bound
        assert t.stats.small_node_stages > 1  # the bound forces several small node stages
        assert t.stats.workers == w
        shares[w] = t.stats.small_node_shares
    assert shares[3] > shares[1]


def test_kd_share_rollback(mesh, full):
    # A frozen, far too small estimator: stages do not fit, are rolled back and halved; with
    # several workers the shares are cut smaller, so rollbacks may not be needed at all. Every
    # tree must still equal the unbounded one.
    rollbacks = 0
    for w in (1, 2, 3):
        for frac in (0.5, 0.6, 2 / 3):
            bound = int(full.stats.peak_bytes * frac)
            t = kd(mesh, bound, workers=w, freeze_estimator=True, small_root_overhead_bytes=1)
            assert t.digest() == full.digest(), (w, frac)
            assert t.stats.peak_bytes <= bound
            rollbacks += t.stats.rollbacks
    assert rollbacks > 0


def test_kd_slivers_clipped_workers_identical():
    m = soup(3000, seed=3, slivers=600)
    ref = kd(m)
    bound = int(ref.stats.peak_bytes * 0.6)
    digests = {kd(m, bound, workers=w).digest() for w in (1, 2, 3)}
    assert digests == {ref.digest()}


def test_kd_too_small_bound_same_error_for_workers(mesh, full):
    with pytest.raises(bt.MemoryLimitError) as e1:
        kd(mesh, 64 * 1024)
    with pytest.raises(bt.MemoryLimitError) as e3:
        kd(mesh, 64 * 1024, workers=3)
    assert e3.value.required_bytes == e1.value.required_bytes


def test_bvh_workers_stat_phase1_on_host():
    # test_bvh.py::test_workers_identical covers phase 1 on the device; here the bound is so
    # small that phase 1 runs on the host and only the batches use the pool.
    m = soup(20000, seed=2)
    kw = dict(device="cpu", memory_limit="2MB", out_of_core=True, splitting_nodes=64)
    ref = bt.build_bvh(m, device="cpu")
    for w in (2, 3):
        t = bt.build_bvh(m, workers=w, **kw)
        assert t.stats.out_of_core == 1 and t.stats.phase1_on_host == 1 and t.stats.batches > 1
        assert t.stats.workers == w and t.stats.peak_bytes <= 2 * 2**20
        assert t.digest() == ref.digest()
        for k in ("sah_cost", "leaves", "references", "depth", "degenerate", "nodes"):
            assert t.stats[k] == ref.stats[k], k  # phase 1's root box from the host pass


@pytest.mark.parametrize("w", [0, -1])
def test_bad_worker_counts(mesh, w):
    with pytest.raises(bt.Error):
        kd(mesh, workers=w)
    with pytest.raises(bt.Error):
        bt.build_bvh(mesh, device="cpu", workers=w)


BAD_DEVICES = ["tpu", "cuda:", "cuda:x", "cuda:-1", "cuda:1", "cuda:0,cuda:0", "cuda:0,", "cuda:0,cuda:2",
               "cuda:0;cuda:1", "CUDA:all", "cuda:all,cuda:0", ["cuda:0", 3], []]


@pytest.mark.parametrize("device", BAD_DEVICES, ids=repr)
def test_bad_device_strings(mesh, device):
    for build in (bt.build_kdtree, bt.build_bvh):
        with pytest.raises(bt.Error) as e:
            build(mesh, device=device)
        assert not isinstance(e.value, bt.BackendError), e.value


@pytest.mark.skipif(gpu_available(), reason="checks the CPU-only behaviour")
@pytest.mark.parametrize("device", ["cuda:all", "cuda:0,cuda:1", "cuda:0, cuda:1", ["cuda:0", "cuda:1"], "cuda"])
def test_multi_device_without_gpu_is_backend_error(mesh, device):
    for build in (bt.build_kdtree, bt.build_bvh):
        with pytest.raises(bt.BackendError) as e:
            build(mesh, device=device)
        msg = str(e.value)
        assert "CUDA" in msg and "device='cpu'" in msg
        if isinstance(device, str) and device != "cuda":
            assert device in msg


def test_cpu_and_auto_still_accepted(mesh, full):
    assert bt.build_kdtree(mesh, device="cpu").digest() == full.digest()
    if not gpu_available():
        assert bt.build_kdtree(mesh, device="auto").digest() == full.digest()


@pytest.mark.skipif(not gpu_available(), reason="needs a CUDA device")
def test_cuda_all_on_gpu_machine(mesh):
    one = bt.build_kdtree(mesh, device="cuda")
    every = bt.build_kdtree(mesh, device="cuda:all")
    assert every.digest() == one.digest()
    n = every.stats.workers
    assert n >= 1
    assert bt.build_kdtree(mesh, device="cuda:0").stats.workers == 1
    b1 = bt.build_bvh(mesh, device="cuda", memory_limit="2MB", out_of_core=True, splitting_nodes=64)
    bn = bt.build_bvh(mesh, device="cuda:all", memory_limit="2MB", out_of_core=True, splitting_nodes=64)
    assert bn.stats.workers == n and bn.digest() == b1.digest()
    with pytest.raises(bt.Error):
        bt.build_kdtree(mesh, device="cuda:all", workers=n + 1)
    with pytest.raises(bt.BackendError):
        bt.build_kdtree(mesh, device=",".join(f"cuda:{k}" for k in range(n + 1)))
