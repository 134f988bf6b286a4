"""The machine a figure was taken on: its cores, torch's threads and the float32 matmul rate.

Every benchmark record and the budget curve carry :func:`machine`, so that a time can be compared only
with times from a machine of the same rate (a laptop's rate varies twofold with its power plan).
"""
from __future__ import annotations

import os
import time

import torch


def matmul_gflops(size: int = 1024, repeat: int = 5) -> float:
    """The best of ``repeat`` float32 ``size`` x ``size`` matrix products, in GFLOP/s (2 n^3 per product)."""
    a = torch.randn(size, size, generator=torch.Generator().manual_seed(0))
    a @ a
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        a @ a
        best = min(best, time.perf_counter() - t)
    return 2 * size ** 3 / best / 1e9


def machine() -> dict:
    """Cores, torch and its threads, and the best float32 1024^2 matrix-product rate of five (GFLOP/s)."""
    # the cores this process may use (fewer than cpu_count under taskset, as on a shared machine)
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {"cpu_count": os.cpu_count(), "cpus_usable": usable,
            "torch": torch.__version__, "torch_threads": torch.get_num_threads(),
            "matmul_gflops_per_s": round(matmul_gflops(repeat=5), 1)}
