"""Host <-> GPU copy bandwidth of the machine gpu-check runs on, one line for host.txt: pinned
and pageable copies of 256 MB each way (medians of five), and a one-thread host memcpy, so that
the out-of-core timelines' transfer times can be read against what the link gives."""
import time

import numpy as np
import torch

N = 256 << 20


def median_gbs(copy):
    copy()
    torch.cuda.synchronize()
    times = []
    for _ in range(5):
        t = time.perf_counter()
        copy()
        torch.cuda.synchronize()
        times.append(time.perf_counter() - t)
    return N / sorted(times)[2] / 1e9


pinned = torch.empty(N, dtype=torch.uint8).pin_memory()
pageable = torch.ones(N, dtype=torch.uint8)
device = torch.empty(N, dtype=torch.uint8, device="cuda")
a, b = np.ones(N, np.uint8), np.zeros(N, np.uint8)
t = time.perf_counter()
np.copyto(b, a)
memcpy = N / (time.perf_counter() - t) / 1e9
print(
    "link GB/s (256 MB, median of 5): pinned H2D %.1f D2H %.1f; pageable H2D %.1f D2H %.1f; host memcpy 1 thread %.1f"
    % (
        median_gbs(lambda: device.copy_(pinned, non_blocking=True)),
        median_gbs(lambda: pinned.copy_(device, non_blocking=True)),
        median_gbs(lambda: device.copy_(pageable)),
        median_gbs(lambda: pageable.copy_(device)),
        memcpy,
    )
)
