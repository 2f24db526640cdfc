"""Arrays in GPU memory: CuPy arrays, PyTorch tensors and other DLPack producers.

boundtree reads them where they are. A mesh built from CUDA arrays stays on the GPU: the CUDA
backend builds and traces it without uploading it (stats ``scene_upload_bytes`` is 0), and
rays given as CUDA arrays come back as hits in CUDA arrays of the same library. Host-only
work (the reference builders, invariant checks, the CPU backend) reads a host copy.

Ordering: boundtree's kernels run on the legacy default stream and return after it is
synchronised. Before a call the producer's current stream is synchronised, so arrays written
on any stream are complete when boundtree reads them.
"""

from __future__ import annotations

import numpy as np

_KDL_CUDA = 2
_KDL_CUDA_MANAGED = 13


def cuda_device_of(a) -> int | None:
    """The CUDA device id of a DLPack array in GPU memory; None for anything else."""
    if isinstance(a, np.ndarray):
        return None
    f = getattr(a, "__dlpack_device__", None)
    if f is None:
        return None
    try:
        kind, dev = f()
    except Exception:  # noqa: BLE001 - a producer that cannot say is not a GPU array
        return None
    return int(dev) if int(kind) in (_KDL_CUDA, _KDL_CUDA_MANAGED) else None


def _library(a) -> str:
    return type(a).__module__.split(".")[0]


def _torch_dtype(torch, dtype: str):
    return {"float32": torch.float32, "int32": torch.int32}[dtype]


def to_device_dtype(a, dtype: str, name: str):
    """`a` (a CUDA array) as a C-contiguous array of `dtype` ('float32' or 'uint32'), converted
    on the GPU by its own library where needed."""
    lib = _library(a)
    if lib == "cupy":
        import cupy

        return cupy.ascontiguousarray(a, dtype=dtype)
    if lib == "torch":
        import torch

        a = a.detach()  # DLPack refuses tensors that require grad
        if dtype == "uint32":
            if a.dtype == getattr(torch, "uint32", None):
                return a.contiguous()
            t = a.to(torch.int32).contiguous()
            try:
                return t.view(torch.uint32)
            except (AttributeError, RuntimeError, TypeError) as e:
                raise TypeError(f"{name}: PyTorch {torch.__version__} cannot view int32 as uint32 ({e}); "
                                "pass the indices as a CuPy or host array") from e
        return a.to(_torch_dtype(torch, dtype)).contiguous()
    if str(getattr(a, "dtype", "")) != dtype:
        raise TypeError(f"{name}: a {type(a).__name__} in GPU memory must already be {dtype} "
                        f"(got {getattr(a, 'dtype', 'an unknown dtype')}); CuPy and PyTorch arrays are converted")
    return a


def empty(like, n: int, dtype: str):
    """An uninitialised CUDA array of n elements on the device of `like`, from its library."""
    lib = _library(like)
    if lib == "torch":
        import torch

        return torch.empty(n, dtype=_torch_dtype(torch, dtype), device=like.device)
    if lib != "cupy":
        raise TypeError(f"GPU rays of type {type(like).__name__}: boundtree returns hits in CuPy or PyTorch "
                        "arrays; pass the rays as one of those (both import any DLPack array)")
    import cupy

    with cupy.cuda.Device(cuda_device_of(like)):
        return cupy.empty(n, dtype=dtype)


def synchronize(a) -> None:
    """Waits for the producer's current stream (work queued on `a` is then complete)."""
    lib = _library(a)
    if lib == "cupy":
        import cupy

        cupy.cuda.get_current_stream().synchronize()
    elif lib == "torch":
        import torch

        torch.cuda.current_stream(a.device).synchronize()


def to_host(a) -> np.ndarray:
    """A NumPy copy of a CUDA array."""
    lib = _library(a)
    if lib == "cupy":
        return a.get()
    if lib == "torch":
        import torch

        if a.dtype == getattr(torch, "uint32", None):
            return a.detach().view(torch.int32).cpu().numpy().view(np.uint32)
        return a.detach().cpu().numpy()
    raise TypeError(f"cannot copy a {type(a).__name__} from GPU memory to the host (CuPy and PyTorch arrays can be)")
