"""RAIST and the baselines on the standard preset: train, identify, evaluate with intervals.

Resumable at every step: the dataset resumes, each training resumes from its ``last.ckpt``, and a
finished prediction file is not made again. Every choice (delta, epsilon for the F1 rows) is made
on the validation split; the test split is evaluated once per configuration.

    python benchmarks/standard_comparison.py --data data/standard --out runs/standard \
        --epochs 20 --average-from 8 --seeds 1

Writes ``OUT/val.md`` (the validation table every configuration was tried on), ``OUT/results.md``
and ``OUT/results.json`` (the test table with 95 % intervals, paired comparisons against range and
the supervised track reference) and ``OUT/timings.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

#: ``raist train`` flags shared by every RAIST variant (CPU-sized: the small 3-D CNN at its
#: seeded initialisation, no static-scene context, D = 64).
COMMON = ["--backbone", "small", "--backbone-weights", "none", "--no-context", "--feature-seed",
          "1", "--hidden-dim", "64", "--distance-threshold", "40", "--position-scale", "0.05",
          "--dropout", "0.3", "--weight-decay", "1e-4", "--batch-size", "16", "--size-pool", "8"]

#: The RAIST variants: the paper's training (Stop/Go, behaviour and cause labels only; risk by
#: intervention) and the counterfactual-trained network of ``raist demo``.
VARIANTS: dict[str, list[str]] = {
    "raist-paper": ["--no-counterfactual-training"],
    "raist-cf": ["--position-features", "--motion-features", "--category-features",
                 "--readout", "last", "--counterfactual-training",
                 "--counterfactual-others", "2", "--late-entry", "0.3"],
    # the same with positions and steps in the key frame's camera frame (ego motion removed)
    "raist-cf-key": ["--position-features", "--motion-features", "--category-features",
                     "--readout", "last", "--counterfactual-training",
                     "--counterfactual-others", "2", "--late-entry", "0.3",
                     "--motion-frame", "key"],
    # the counterfactual-trained network with each track's kinematic cues (--track-cues)
    "raist-cf-cues": ["--position-features", "--motion-features", "--category-features",
                      "--readout", "last", "--counterfactual-training",
                      "--counterfactual-others", "2", "--late-entry", "0.3",
                      "--track-cues"],
}


def _raist(*args: str, threads: int = 2, log: Path | None = None) -> subprocess.Popen[bytes]:
    env = {**os.environ, "OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads)}
    cmd = [sys.executable, "-c", "import sys; from raist.cli import main; sys.exit(main())",
           *args]
    out = open(log, "ab") if log else None  # noqa: SIM115 - closed by the caller's wait
    return subprocess.Popen(cmd, env=env, stdout=out, stderr=subprocess.STDOUT)


def _wait(procs: Sequence[subprocess.Popen[bytes]], what: str) -> None:
    for p in procs:
        if p.wait() != 0:
            raise SystemExit(f"{what}: {p.args!r} exited {p.returncode}")


def _features(data: Path) -> float:
    """Extract (or find cached) the small CNN's features of every clip; return seconds."""
    from raist.data.store import ClipStore
    from raist.features.cache import build_extractor
    from raist.features.config import FeatureConfig
    from raist.features.dataset import default_cache_dir, load_with_features

    t0 = time.perf_counter()
    cfg = FeatureConfig(backbone="small", weights=None, context=False, seed=1)
    store = ClipStore(data)
    extractor = build_extractor(cfg, default_cache_dir(data), progress=False)
    load_with_features(store, store.ids(), extractor, desc="features")
    return time.perf_counter() - t0


def run_name(variant: str, seed: int, clips: int | None = None) -> str:
    """The run folder (and method name) of a training: ``raist-cf-s1``, ``raist-cf-n1000-s1``."""
    return f"{variant}-s{seed}" if clips is None else f"{variant}-n{clips}-s{seed}"


def _renamed(src: Path, dst: Path, method: str) -> None:
    from raist.risk.predictions import read_predictions, write_predictions

    write_predictions(dst, [dataclasses.replace(p, method=method) for p in read_predictions(src)])


def main(argv: Sequence[str] | None = None) -> int:
    """Run the comparison (see the module docstring)."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", type=Path, required=True)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--epochs", type=int, default=20)
    p.add_argument("--average-from", type=int, default=8)
    p.add_argument("--seeds", type=int, default=1, help="training seeds 1 .. N per variant")
    p.add_argument("--variants", nargs="*", default=list(VARIANTS),
                   help="RAIST variants to train (none: the baselines alone)")
    p.add_argument("--parallel", type=int, default=2, help="trainings at once (1 thread each)")
    p.add_argument("--train-clips", type=int, nargs="*", default=[],
                   help="also train each variant on these numbers of training clips (nested "
                        "subsets, raist train --train-clips): the learning curve")
    p.add_argument("--report-only", action="store_true",
                   help="train nothing: identify and report the runs whose best.pt exists")
    args = p.parse_args(argv)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    timings_path = out / "timings.json"
    timings: dict[str, float] = (json.loads(timings_path.read_text())
                                 if timings_path.is_file() else {})

    if not (args.data / "splits.json").is_file():
        _wait([_raist("simulate", "--preset", "standard", "--out", str(args.data),
                      "--workers", "2")], "simulate")
    if args.variants and not args.report_only and "features_s" not in timings:
        timings["features_s"] = _features(args.data)

    sizes: list[int | None] = [None, *args.train_clips]
    runs = [(v, s, n) for n in sizes for v in args.variants for s in range(1, args.seeds + 1)]
    if args.report_only:
        runs = [r for r in runs if (out / run_name(*r) / "best.pt").is_file()]
    todo = [r for r in runs if not (out / run_name(*r) / "best.pt").is_file()]
    while todo:
        batch, todo = todo[:args.parallel], todo[args.parallel:]
        t0 = time.perf_counter()
        procs = [_raist("train", "--data", str(args.data), "--out", str(out / run_name(v, s, n)),
                        "--seed", str(s), "--epochs", str(args.epochs),
                        "--average-from", str(args.average_from), *COMMON, *VARIANTS[v],
                        *([] if n is None else ["--train-clips", str(n)]),
                        threads=1, log=out / f"{run_name(v, s, n)}.log") for v, s, n in batch]
        _wait(procs, "train")
        for r in batch:
            timings[f"train_{run_name(*r)}_s"] = time.perf_counter() - t0
        (timings_path).write_text(json.dumps(timings, indent=2) + "\n")

    preds: dict[str, dict[str, Path]] = {"val": {}, "test": {}}
    for split in ("val", "test"):
        model = out / "supervised-tracks.npz"
        jobs: dict[str, list[str]] = {
            "range": ["--method", "range"], "random": ["--method", "random"],
            # the reference at its validation-F1 thresholds (trained once, then loaded), and
            # firing on every clip for the mAcc columns, as range and random do
            "supervised-tracks@f1": ["--method", "supervised-tracks", "--name",
                                     "supervised-tracks@f1",
                                     *(["--load", str(model)] if model.is_file()
                                       else ["--save", str(model)])],
            "supervised-tracks": ["--method", "supervised-tracks", "--name",
                                  "supervised-tracks", "--load", str(model), "--delta", "0",
                                  "--epsilon", "0"],
        }
        for method, flags in jobs.items():
            path = out / f"{method}.{split}.jsonl"
            if not path.is_file():
                proc = _raist("baseline", "--data", str(args.data), "--split", split,
                              "--out", str(path), *flags, log=out / "baseline.log")
                if proc.wait() != 0:
                    print(f"baseline {method} unavailable (see {out / 'baseline.log'})")
                    continue
            preds[split][method] = path
        for r in runs:
            name = run_name(*r)
            raw = out / f"{name}.{split}.raw.jsonl"
            if not raw.is_file():
                t0 = time.perf_counter()
                _wait([_raist("identify", "--ckpt", str(out / name / "best.pt"), "--data",
                              str(args.data), "--split", split, "--out", str(raw), "--delta",
                              "0")], "identify")
                timings[f"identify_{name}_{split}_s"] = time.perf_counter() - t0
            preds[split][name] = out / f"{name}.{split}.jsonl"
            _renamed(raw, preds[split][name], name)
    timings_path.write_text(json.dumps(timings, indent=2) + "\n")
    report(args.data, out, preds, [run_name(*r) for r in runs])
    return 0


def report(data: Path, out: Path, preds: dict[str, dict[str, Path]], raist_runs: list[str],
           ) -> None:
    """Validation table, F1 rows at the validation thresholds, the test table and comparisons."""
    from raist.data.store import ClipStore
    from raist.io import write_json, write_text
    from raist.metrics.compare import compare_methods, describe_comparison
    from raist.metrics.evaluate import evaluate_predictions, format_table
    from raist.risk.predictions import read_predictions
    from raist.risk.threshold import choose_thresholds, with_threshold

    store = ClipStore(data)
    clips = {s: [store.load(i, images=False) for i in store.ids(s)] for s in ("val", "test")}
    loaded = {s: {m: read_predictions(p) for m, p in preds[s].items()} for s in preds}
    chosen: dict[str, Any] = {}
    for name in raist_runs:
        delta, eps, f1 = choose_thresholds(clips["val"], loaded["val"][name], objective="f1")
        chosen[name] = {"delta": delta, "epsilon": eps, "val_f1": f1}
        for s in ("val", "test"):
            loaded[s][f"{name}@f1"] = [dataclasses.replace(p, method=f"{name}@f1")
                                       for p in with_threshold(loaded[s][name], delta, eps)]
    sections = []
    results: dict[str, Any] = {"thresholds": chosen}
    for s in ("val", "test"):
        every = [p for m in loaded[s].values() for p in m]
        res = evaluate_predictions(clips[s], every, resamples=1000, seed=0)
        results[s] = res
        sections.append(f"## {s} split ({len(clips[s])} clips)\n\n{format_table(res)}")
    sentences = []
    pairs = [(name, ref) for name in raist_runs for ref in ("range", "supervised-tracks")]
    pairs += [("supervised-tracks", "range"), ("range", "random")]
    for name, ref in pairs:
        if name in loaded["test"] and ref in loaded["test"]:
            cmp = compare_methods(clips["test"], [*loaded["test"][name], *loaded["test"][ref]],
                                  name, ref, seed=0, resamples=1000)
            results.setdefault("comparisons", {})[f"{name} vs {ref}"] = cmp
            sentences.append("- " + describe_comparison(cmp))
    thresholds = ("Thresholds of the `@f1` rows (chosen on validation F1): "
                  + ", ".join(f"{n}: delta {c['delta']:.2f}, epsilon {c['epsilon']:.2f}"
                              for n, c in chosen.items()) + "\n\n") if chosen else ""
    body = ("# Methods on the standard preset\n\n" + thresholds
            + "\n".join(sections) + "\n## Paired comparisons on test\n\n"
            + "\n".join(sentences) + "\n")
    write_text(out / "results.md", body)
    write_json(out / "results.json", results)
    print(body)


if __name__ == "__main__":
    sys.exit(main())
