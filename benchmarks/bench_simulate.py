"""Throughput of `raist simulate`: rendered, labelled clips per minute.

Usage:
    .venv/bin/python benchmarks/bench_simulate.py --clips 200 --workers 2

Runs the full pipeline (SUMO episodes, counterfactual branches, rendering, labels, .npz files)
into a fresh temporary folder, once with rendering and once without, and prints clips per
minute, the wall time, the CPU seconds the run used (its processes and everything they forked)
with the throughput those imply on idle cores, the machine's load, and per-cause counts.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import tempfile
import time

from raist.sim.config import SimConfig
from raist.sim.generate import generate_dataset


def _cpu() -> float:
    me = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)  # workers and everything they forked
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def run(clips: int, workers: int, render: bool,
        seed: int) -> tuple[float, float, dict[str, object]]:
    out = tempfile.mkdtemp(prefix="bench_sim_")
    try:
        cfg = SimConfig(out=out, clips=clips, seed=seed, workers=workers, render=render)
        t0, c0 = time.perf_counter(), _cpu()
        summary = generate_dataset(cfg, progress=False)
        return time.perf_counter() - t0, _cpu() - c0, summary
    finally:
        shutil.rmtree(out, ignore_errors=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--clips", type=int, default=200)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--render", action=argparse.BooleanOptionalAction, default=True,
                   help="also time the no-render pipeline when on")
    args = p.parse_args()
    modes = [True, False] if args.render else [False]
    print(f"cores: {os.cpu_count()}, load average before: {os.getloadavg()}")
    for render in modes:
        load0 = os.getloadavg()[0]
        wall, cpu, s = run(args.clips, args.workers, render, args.seed)
        print(f"render={render}: {args.clips} clips in {wall:.1f} s = "
              f"{args.clips / wall * 60:.0f} clips/min with {args.workers} workers "
              f"(load average {load0:.1f} -> {os.getloadavg()[0]:.1f}); CPU {cpu:.1f} s = "
              f"{cpu / args.clips:.3f} CPU s per clip, i.e. "
              f"{args.clips / cpu * 60 * args.workers:.0f} clips/min on {args.workers} idle cores")
        print(f"  stop clips {s['stop_clips']}, per cause {s['per_cause']}")
        print(f"  with risk labels {s['stop_clips_with_risk']}, risk objects "
              f"{s['risk_objects']}, groups {s['risk_groups']}")


if __name__ == "__main__":
    main()
