"""Wall time of ``raist demo`` per stage, and of ``make demo`` from a fresh clone.

Runs the demo in its own process, as a user would, into a new temporary folder, then reads the
stage times the demo writes (``OUT/timings.json``: simulate, features, train, identify,
evaluate, pictures) and prints them as a markdown table with the total wall time, the CPU time
of the demo's processes and the machine's load average (a shared machine inflates the wall
time; the CPU time says by how much).

    .venv/bin/python benchmarks/bench_demo.py --quick          # raist demo --quick
    .venv/bin/python benchmarks/bench_demo.py                  # raist demo
    .venv/bin/python benchmarks/bench_demo.py --fresh-clone    # git clone + make demo
    .venv/bin/python benchmarks/bench_demo.py --parts runs/demo  # the speed-ups, interleaved

``--fresh-clone`` clones the repository's committed HEAD into the temporary folder and times
``make demo`` there: the virtual environment is created and the pinned dependencies are
installed (pip's cache, if any, is used) before the demo runs; the venv's share is the total
minus the stages.

``--parts DEMO_FOLDER`` measures, on a finished demo's clips, what made the feature and
training stages faster, each against the plain computation in interleaved rounds (ratios
within one run): feature extraction of 48 clips with the batch norms of the small CNN folded
into its convolutions or not (both with the loading of the next chunk in the background), and
40 training steps of the demo's network on its training items in shuffled batches or in
size-pooled batches (``--size-pool 8``), in CPU seconds of this process.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STAGES = ("simulate", "features", "train", "identify", "evaluate", "pictures")


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def run(command: list[str], cwd: Path, env: dict[str, str], log: Path) -> tuple[float, float]:
    """Run ``command``; returns (wall s, CPU s of it and its children). Output goes to ``log``."""
    cpu, start = _children_cpu(), time.perf_counter()
    with log.open("w") as handle:
        done = subprocess.run(command, cwd=cwd, env=env, stdout=handle, stderr=subprocess.STDOUT)
    wall = time.perf_counter() - start
    if done.returncode != 0:
        sys.exit(f"{' '.join(command)} failed ({done.returncode}); see {log}")
    return wall, _children_cpu() - cpu


def table(timings: dict[str, float], wall: float, cpu: float, label: str) -> str:
    """The stage times as markdown rows."""
    rows = ["| stage | wall (s) | share |", "|---|---:|---:|"]
    for stage in STAGES:
        if stage in timings:
            rows.append(f"| {stage} | {timings[stage]:.1f} | {timings[stage] / wall:.0%} |")
    rest = wall - sum(timings.values())
    rows.append(f"| {label} | {rest:.1f} | {rest / wall:.0%} |")
    rows.append(f"| **total** | **{wall:.1f}** ({wall / 60:.1f} min) | |")
    rows.append(f"| CPU time of all processes | {cpu:.1f} | {cpu / wall:.2f} cores busy |")
    return "\n".join(rows)


def parts(folder: Path, rounds: int) -> None:
    """Interleaved CPU times of the feature and training speed-ups (module docstring)."""
    import dataclasses

    import numpy as np
    import torch

    from raist.config import DemoConfig
    from raist.data.batch import collate
    from raist.data.store import ClipStore
    from raist.demo import feature_config, model_config, train_config
    from raist.features.backbones import SmallVideoCNN
    from raist.features.cache import FeatureExtractor, build_extractor
    from raist.features.dataset import load_with_features
    from raist.train.module import (
        CounterfactualDataset,
        HiddenFramesDataset,
        class_weights,
        item_agents,
        module_from_configs,
    )
    from raist.train.sampler import PooledBatchSampler

    cfg = DemoConfig(ensemble=1)
    store = ClipStore(folder / "data")
    ids = store.ids()[:48]
    train = load_with_features(store, store.ids("train"), build_extractor(
        feature_config(cfg), folder / "data" / "features", progress=False), progress=False)
    items = HiddenFramesDataset(CounterfactualDataset(train, seed=1, others_per_clip=2),
                                late_entry=0.3, seed=1)
    order = np.random.default_rng(0).permutation(len(items))[:40 * 16]
    shuffled = [collate([items[int(i)] for i in order[k : k + 16]])
                for k in range(0, len(order), 16)]
    pooled_sampler = PooledBatchSampler(lambda i: item_agents(items, i), len(items), 16, 8, 1)
    pooled = [collate([items[i] for i in b]) for b in pooled_sampler.batches()[:40]]
    model_cfg = dataclasses.replace(model_config(cfg), input_dim=train[0].features.dim)
    module = module_from_configs(model_cfg, train_config(cfg), class_weights(train, model_cfg),
                                 {})
    optimiser = torch.optim.Adam(module.parameters(), lr=1e-3)

    def steps(batches: list) -> None:
        for batch in batches:
            loss = module.losses(batch)["loss"]
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()

    def features(fold: bool) -> None:
        backbone = SmallVideoCNN(seed=cfg.seed, fold_batch_norm=fold).freeze()
        load_with_features(store, ids, FeatureExtractor(backbone), progress=False)

    tasks = {"features, plain trunk": lambda: features(False),
             "features, folded batch norm": lambda: features(True),
             "train steps, shuffled batches": lambda: steps(shuffled),
             "train steps, size-pooled batches": lambda: steps(pooled)}
    times: dict[str, list[float]] = {name: [] for name in tasks}
    steps(shuffled[:3])  # warm-up
    for _ in range(rounds):
        for name, task in tasks.items():
            start = time.process_time()
            task()
            times[name].append(time.process_time() - start)
    print(f"{folder}: torch threads {torch.get_num_threads()}, {rounds} rounds, load average "
          f"{os.getloadavg()[0]:.1f}; padded nodes per batch: shuffled "
          f"{np.mean([b.mask.shape[-1] for b in shuffled]):.1f}, pooled "
          f"{np.mean([b.mask.shape[-1] for b in pooled]):.1f}")
    print("| part | CPU s per round (median) | per unit |\n|---|---:|---:|")
    for name, values in times.items():
        median = float(np.median(values))
        unit = f"{median / len(ids):.3f} s / clip" if name.startswith("features") else \
            f"{median / 40:.3f} s / step"
        print(f"| {name} | {median:.2f} | {unit} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="time raist demo --quick")
    parser.add_argument("--fresh-clone", action="store_true",
                        help="time make demo in a fresh clone (venv included)")
    parser.add_argument("--keep", default=None,
                        help="work in this folder (kept) instead of a temporary one")
    parser.add_argument("--parts", default=None, metavar="DEMO_FOLDER",
                        help="time the feature and training speed-ups on a finished demo")
    parser.add_argument("--rounds", type=int, default=3, help="rounds of --parts")
    args = parser.parse_args()
    if args.parts:
        parts(Path(args.parts), args.rounds)
        return
    work = Path(args.keep or tempfile.mkdtemp(prefix="bench-demo-"))
    work.mkdir(parents=True, exist_ok=True)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "OMP_NUM_THREADS")}
    load_before = os.getloadavg()[0]
    if args.fresh_clone:
        clone = work / "raist"
        subprocess.run(["git", "clone", "--quiet", str(ROOT), str(clone)], check=True)
        make = ["make", "demo"] if not args.quick else ["make", "demo", "DEMO_ARGS=--quick"]
        wall, cpu = run(make, clone, env, work / "make-demo.log")
        out = clone / "runs" / "demo"
        label, what = "venv and imports", f"`make demo` in a fresh clone of {clone}"
    else:
        out = work / "demo"
        src = str(ROOT / "src")
        env["PYTHONPATH"] = src
        command = [sys.executable, "-c", "import sys; from raist.cli import main; "
                   "sys.exit(main())", "demo", "--out", str(out)]
        if args.quick:
            command.append("--quick")
        wall, cpu = run(command, ROOT, env, work / "demo.log")
        label, what = "imports and start-up", f"`raist demo{' --quick' if args.quick else ''}`"
    timings = json.loads((out / "timings.json").read_text())
    print(f"{what}: {os.cpu_count()} CPUs, load average {load_before:.1f} before and "
          f"{os.getloadavg()[0]:.1f} after; log in {work}")
    print(table(timings, wall, cpu, label))


if __name__ == "__main__":
    main()
