"""GPU-array input checked without a GPU: arrays that say they are in CUDA memory (DLPack
device type 2) are never copied silently or mixed with host arrays."""

import numpy as np
import pytest

import boundtree as bt
from boundtree import arrays


class CudaLooking:
    """Claims CUDA memory through __dlpack_device__ and cannot be exported."""

    def __init__(self, a, device=0):
        self.a, self.shape, self.dtype, self._device = a, a.shape, a.dtype, device

    def __dlpack_device__(self):
        return (2, self._device)

    def __dlpack__(self, stream=None):
        raise BufferError("not really on a GPU")


def test_device_detection():
    assert arrays.cuda_device_of(np.zeros((3, 3), np.float32)) is None
    assert arrays.cuda_device_of([1, 2, 3]) is None
    assert arrays.cuda_device_of(CudaLooking(np.zeros((1, 3)), device=1)) == 1


def test_mesh_refuses_mixed_host_and_gpu_arrays():
    m = bt.scene("terrain", triangles=200)
    with pytest.raises(bt.InvalidMeshError, match="vertices are in cuda:0 but indices in host memory"):
        bt.Mesh(CudaLooking(m.vertices), m.indices)
    with pytest.raises(bt.InvalidMeshError, match="vertices are in host memory but indices in cuda:1"):
        bt.Mesh(m.vertices, CudaLooking(m.indices, device=1))
    with pytest.raises(bt.InvalidMeshError, match=r"shape \(N, 3\)"):
        bt.Mesh(CudaLooking(m.vertices.reshape(-1)), CudaLooking(m.indices))


def test_rays_refuse_mixed_host_and_gpu_arrays():
    m = bt.scene("terrain", triangles=200)
    bvh = bt.build_bvh(m, device="cpu")
    o = np.zeros((4, 3), np.float32)
    with pytest.raises(bt.Error, match="must both be host arrays or both GPU arrays"):
        bvh.trace(CudaLooking(o), o, device="cpu")


def test_host_mesh_to_host_is_itself():
    m = bt.scene("terrain", triangles=200)
    assert not m.on_device and m.device is None and m.to_host() is m
