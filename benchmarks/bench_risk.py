"""Risk identification speed on CPU: batched removals vs a per-track loop, against the FLOP floor.

Per clip of N agents, risk identification needs N + 1 forwards (the clip and each removal).
The floor is ``flops_per_clip(config, T, N + 1) * (N + 1)`` divided by the matmul rate measured
in the same run (a 1024 x 1024 float32 matmul loop). The batched removals of ``identify_risk``
reuse the clip's forward (``raist.model.reuse``: the products are recomputed only at the
entries a removal reaches), so they can run below this floor of N + 1 full forwards; the loop
runs full forwards of the rebuilt clips. Rounds interleave the three measurements because the
machine may be shared; only ratios within one run are meaningful.

    .venv/bin/python benchmarks/bench_risk.py --clips 4 --agents 20 --frames 20 --dim 256
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch

from common import matmul_gflops
from raist.config import ModelConfig
from raist.data.batch import collate
from raist.data.clip import Clip, Features, Labels, Tracks
from raist.model import RAIST, flops_per_clip
from raist.risk import identify_risk, removal_scores_looped


def make_clip(clip_id: str, N: int, T: int, D: int, rng: np.random.Generator) -> Clip:
    """A synthetic clip: agents within 15 m, present 80 % of the frames."""
    present = rng.random((N, T)) < 0.8
    present[:, 0] = True
    position = np.stack([rng.uniform(-10, 10, (N, T)), rng.uniform(-1, 1, (N, T)),
                         rng.uniform(2, 30, (N, T))], -1).astype(np.float32)
    x1 = rng.uniform(0, 300, (N, T))
    boxes = np.stack([x1, x1 * 0.3, x1 + 20, x1 * 0.3 + 40], -1).astype(np.float32)
    tracks = Tracks(np.arange(N, dtype=np.int64), rng.integers(0, 6, N), boxes, present, position)
    feats = Features(rng.normal(size=(N, T, D)).astype(np.float32),
                     rng.normal(size=(T, D)).astype(np.float32),
                     rng.normal(size=(T, D)).astype(np.float32))
    K = np.array([[178, 0, 178], [0, 178, 100], [0, 0, 1]], np.float32)
    return Clip(clip_id, K, tracks, np.full(T, 5.0, np.float32),
                Labels(np.ones(T, np.int64), cause="congestion"), feats)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clips", type=int, default=4)
    parser.add_argument("--agents", type=int, default=20)
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--dim", type=int, default=256)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0: default)")
    parser.add_argument("--mu", type=float, default=ModelConfig.distance_threshold,
                        help="distance gate threshold (the clips' agents lie within 15 m)")
    parser.add_argument("--no-gate", action="store_true", help="distance gate off")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    M, N, T, D = args.clips, args.agents, args.frames, args.dim
    rng = np.random.default_rng(0)
    clips = [make_clip(f"c{i}", N, T, D, rng) for i in range(M)]
    cfg = ModelConfig(input_dim=D, hidden_dim=D, distance_threshold=args.mu,
                      distance_gate=not args.no_gate)
    torch.manual_seed(0)
    model = RAIST(cfg).eval()

    def batched(groups: bool) -> float:
        start = time.perf_counter()
        identify_risk(model, clips, delta=0.0, groups=groups, batch_size=64)
        return (time.perf_counter() - start) / M

    def looped() -> float:
        start = time.perf_counter()
        with torch.no_grad():
            for clip in clips:
                model(collate([clip]))  # stage 1
                removal_scores_looped(model, clip)
        return (time.perf_counter() - start) / M

    batched(False)
    looped()
    peak, fast, grouped, slow = [], [], [], []
    for _ in range(args.rounds):
        peak.append(matmul_gflops())
        fast.append(batched(False))
        grouped.append(batched(True))
        slow.append(looped())
    peak_g = statistics.median(peak)
    fast_s, grouped_s, slow_s = (statistics.median(x) for x in (fast, grouped, slow))
    floor_s = flops_per_clip(cfg, T, N + 1) * (N + 1) / (peak_g * 1e9)
    print(f"torch {torch.__version__}, threads {torch.get_num_threads()}, "
          f"{M} clips, N={N} T={T} D={D}, mu={'off' if args.no_gate else args.mu}, "
          f"{args.rounds} rounds (medians)")
    print(f"matmul 1024^2 float32: {peak_g:.1f} GFLOP/s (range {min(peak):.1f}-{max(peak):.1f})")
    print(f"FLOP floor (N + 1 forwards): {floor_s * 1e3:.1f} ms/clip")
    print(f"batched removals (identify_risk, groups off): {fast_s * 1e3:.1f} ms/clip "
          f"= {fast_s / floor_s:.2f}x floor")
    print(f"batched removals + 10 groups (identify_risk default): {grouped_s * 1e3:.1f} ms/clip")
    print(f"per-track loop (rebuilt clips): {slow_s * 1e3:.1f} ms/clip "
          f"= {slow_s / floor_s:.2f}x floor; loop / batched = {slow_s / fast_s:.2f}")


if __name__ == "__main__":
    main()
