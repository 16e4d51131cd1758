"""Throughput of the RAIST network on CPU, set against the machine's measured matmul rate.

Measures, interleaved over rounds (the machine may be shared, so only ratios within one run
are meaningful): a 1024 x 1024 float32 matmul loop (the achievable GFLOP/s), the forward pass
(eval, no_grad) and forward + backward (train) at B clips of N agents and T frames.

    .venv/bin/python benchmarks/bench_network.py --batch 32 --agents 20 --frames 20 --dim 256
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import torch
from torch.utils.flop_counter import FlopCounterMode

from common import matmul_gflops
from raist.config import ModelConfig
from raist.model import RAIST, flops_per_clip


def make_inputs(B: int, N: int, T: int, D: int, seed: int = 0) -> dict[str, torch.Tensor]:
    """Random clips in the Batch layout: agents within 15 m, 80 % presence, 30 % vulnerable."""
    gen = torch.Generator().manual_seed(seed)
    V = N + 1
    mask = torch.rand(B, T, V, generator=gen) < 0.8
    mask[:, :, 0] = True
    position = (torch.rand(B, 3, T, V, generator=gen) - 0.5) * torch.tensor([20.0, 2.0, 30.0])[
        None, :, None, None
    ]
    vulnerable = torch.rand(B, V, generator=gen) < 0.3
    vulnerable[:, 0] = False
    return dict(
        appearance=torch.randn(B, D, T, V, generator=gen) * mask[:, None],
        position=position * mask[:, None],
        mask=mask,
        vulnerable=vulnerable,
        context=torch.randn(B, D, T, generator=gen),
    )


def timed(fn: Callable[[], object], iters: int) -> float:
    """Seconds per call."""
    start = time.perf_counter()
    for _ in range(iters):
        fn()
    return (time.perf_counter() - start) / iters


PRODUCT_OPS = ("aten::mm", "aten::addmm", "aten::bmm", "aten::mkldnn_convolution")


def product_share(fn: Callable[[], object]) -> float:
    """Fraction of one call's self CPU time spent in matrix products and convolutions."""
    with torch.profiler.profile() as prof:
        fn()
    events = prof.key_averages()
    total = sum(e.self_cpu_time_total for e in events)
    products = sum(e.self_cpu_time_total for e in events if e.key in PRODUCT_OPS)
    return products / max(total, 1e-9)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=32)
    parser.add_argument("--agents", type=int, default=20)
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--dim", type=int, default=256)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--iters", type=int, default=3)
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0: default)")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    B, N, T, D = args.batch, args.agents, args.frames, args.dim
    cfg = ModelConfig(input_dim=D, hidden_dim=D)
    torch.manual_seed(0)
    model = RAIST(cfg)
    inp = make_inputs(B, N, T, D)

    one = {k: v[:1] for k, v in inp.items()}
    with FlopCounterMode(display=False) as counter, torch.no_grad():
        model.eval().forward_tensors(**one)
    counted = counter.get_total_flops()
    analytic = flops_per_clip(cfg, T, N + 1)

    def forward() -> None:
        with torch.no_grad():
            model.forward_tensors(**inp)

    opt = torch.optim.SGD(model.parameters(), lr=1e-4)

    def train_step() -> None:
        opt.zero_grad(set_to_none=True)
        out = model.forward_tensors(**inp)
        (out.stop_logits.logsumexp(1).sum() + out.goal_logits.sum()).backward()

    model.eval()
    forward()
    model.train()
    train_step()
    peak, fwd, bwd = [], [], []
    for _ in range(args.rounds):
        peak.append(matmul_gflops())
        model.eval()
        fwd.append(timed(forward, args.iters))
        model.train()
        bwd.append(timed(train_step, args.iters))
    model.eval()
    share = product_share(forward)
    peak_g = statistics.median(peak)
    fwd_s, bwd_s = statistics.median(fwd), statistics.median(bwd)
    fwd_g = analytic * B / fwd_s / 1e9
    bwd_g = 3 * analytic * B / bwd_s / 1e9  # backward ~ 2x forward's products
    print(f"torch {torch.__version__}, threads {torch.get_num_threads()}, "
          f"B={B} N={N} (V={N + 1}) T={T} D={D}, {args.rounds} rounds x {args.iters} iters")
    print(f"FLOPs/clip forward: analytic {analytic / 1e6:.1f} M, FlopCounterMode "
          f"{counted / 1e6:.1f} M ({'equal' if counted == analytic else 'DIFFERENT'})")
    print(f"matmul 1024^2 float32: {peak_g:.1f} GFLOP/s (median; range "
          f"{min(peak):.1f}-{max(peak):.1f})")
    print(f"forward (eval, no_grad): {B / fwd_s:.1f} clips/s, {fwd_s * 1e3:.1f} ms/batch, "
          f"{fwd_g:.1f} GFLOP/s = {fwd_g / peak_g:.2f} of matmul")
    print(f"forward profile: {share:.0%} of self CPU time in matmul/bmm/conv, "
          f"{1 - share:.0%} in element-wise and copy ops")
    print(f"forward+backward (train): {B / bwd_s:.1f} clips/s, {bwd_s * 1e3:.1f} ms/batch, "
          f"~{bwd_g:.1f} GFLOP/s (3x forward FLOPs) = {bwd_g / peak_g:.2f} of matmul")


if __name__ == "__main__":
    main()
