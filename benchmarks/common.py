"""Helpers shared by the benchmark scripts (run them as ``python benchmarks/<script>.py``)."""

from __future__ import annotations

import time

import torch


def matmul_gflops(size: int = 1024, iters: int = 10) -> float:
    """Achieved GFLOP/s of a float32 square matmul loop: the machine's rate in this run."""
    a, b = torch.randn(size, size), torch.randn(size, size)
    a @ b
    start = time.perf_counter()
    for _ in range(iters):
        a @ b
    return 2 * size**3 * iters / (time.perf_counter() - start) / 1e9
