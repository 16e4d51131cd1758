"""Training throughput on CPU: clips/s of ``raist.train.run.fit`` (Lightning) vs the bare step.

The bare step is forward + backward + Adam on the plain network, batch by batch; the fit figure
adds Lightning (logging, validation, checkpoints) and the collation of clips into batches. Both
are measured in one run on the same synthetic clips, so their ratio is the trainer's overhead.

    .venv/bin/python benchmarks/bench_train.py --clips 256 --agents 20 --frames 20 --dim 256

``--processes`` measures instead how to train the networks of an ensemble on this machine: two
``fit`` calls one after the other with all threads, against two at once in their own processes
with one thread each (``raist.demo.fit_in_processes``, what ``raist demo`` does).
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time

import numpy as np
import torch

from bench_risk import make_clip
from raist.config import ModelConfig, TrainConfig
from raist.data.batch import collate
from raist.model import RAIST, flops_per_clip
from raist.train.run import fit


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--clips", type=int, default=256)
    parser.add_argument("--agents", type=int, default=20)
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--dim", type=int, default=256)
    parser.add_argument("--batch", type=int, default=32)
    parser.add_argument("--epochs", type=int, default=2)
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    parser.add_argument("--processes", action="store_true",
                        help="compare two sequential fits with two fits in parallel processes")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(0)
    clips = [make_clip(f"c{i}", args.agents, args.frames, args.dim, rng) for i in range(args.clips)]
    cfg = ModelConfig(input_dim=args.dim, hidden_dim=args.dim)
    if args.processes:
        compare_processes(clips, cfg, args)
        return
    torch.manual_seed(0)
    model = RAIST(cfg).train()
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    batches = [collate(clips[i : i + args.batch]) for i in range(0, len(clips), args.batch)]
    start = time.perf_counter()
    for _ in range(args.epochs):
        for batch in batches:
            out = model(batch)
            loss = torch.nn.functional.cross_entropy(out.stop_logits, batch.stop)
            opt.zero_grad()
            loss.backward()
            opt.step()
    bare = args.clips * args.epochs / (time.perf_counter() - start)
    train_cfg = TrainConfig(epochs=args.epochs, batch_size=args.batch, accelerator="cpu",
                            devices="1", progress_bar=False)
    val = clips[: args.batch]
    with tempfile.TemporaryDirectory() as tmp:
        result = fit(clips, val, tmp, cfg, dataclasses.replace(train_cfg))
    gflop = 3 * flops_per_clip(cfg, args.frames, args.agents + 1) / 1e9
    print(f"B={args.batch} N={args.agents} T={args.frames} D={args.dim} threads={args.threads}")
    print(f"bare step (forward+backward+Adam): {bare:.1f} clips/s ({bare * gflop:.1f} GFLOP/s)")
    print(f"raist fit (Lightning, incl. validation and checkpoints): "
          f"{result.clips_per_second:.1f} clips/s = {result.clips_per_second / bare:.2f} of bare")


def compare_processes(clips: list, cfg: ModelConfig, args: argparse.Namespace) -> None:
    """Two fits one after the other (all threads) vs two at once (one thread each)."""
    from pathlib import Path

    from raist.demo import fit_in_processes

    train_cfg = TrainConfig(epochs=args.epochs, batch_size=args.batch, accelerator="cpu",
                            devices="1", progress_bar=False)
    val = clips[: args.batch]
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        for k in range(2):
            fit(clips, val, Path(tmp) / f"seq{k}", cfg, dataclasses.replace(train_cfg, seed=k))
        sequential = time.perf_counter() - start
        start = time.perf_counter()
        fit_in_processes([(clips, val, Path(tmp) / f"par{k}", cfg,
                           dataclasses.replace(train_cfg, seed=k), {}) for k in range(2)], 2)
        parallel = time.perf_counter() - start
    print(f"B={args.batch} N={args.agents} T={args.frames} D={args.dim} "
          f"clips={len(clips)} epochs={args.epochs}")
    print(f"two fits one after the other, {args.threads} threads: {sequential:.1f} s")
    print(f"two fits at once, one thread each (process start included): {parallel:.1f} s "
          f"= {parallel / sequential:.2f} of sequential")


if __name__ == "__main__":
    main()
