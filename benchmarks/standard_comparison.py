"""RAIST variants against the baselines on the standard preset, through ``raist benchmark``.

``raist benchmark`` (``raist.bench``) trains every registered method and RAIST's ablations;
this script runs the same harness on RAIST *variants* (their own ``raist train`` flags in place
of RAIST's recipe) against random, range and the supervised track reference, to try recipes
before one becomes RAIST's. Every stage resumes as in ``raist benchmark``; every choice
(delta, epsilon) is made on the validation split and test is evaluated once.

    python benchmarks/standard_comparison.py --data data/standard --out runs/standard \
        --epochs 20 --average-from 8 --seeds 1 --variants raist-cf raist-cf-cues

Writes ``OUT/results.md``, ``OUT/results.json`` (``raist benchmark``'s: one entry per run,
``raist-cf/s1``, and the mean ± std over seeds per variant), ``OUT/timings.json`` and one
training folder per run (``OUT/raist-cf-s1``). ``--train-clips N`` adds each variant trained on
N training clips as its own row (``raist-cf-n1000``, folders ``OUT/raist-cf-n1000-s1``), the
points of a learning curve (``benchmarks/seed_summary.py`` draws it).
"""

from __future__ import annotations

import argparse
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path

#: ``raist train`` flags of every variant beside the benchmark's shared ones (the graph's
#: distance gate and position scale for metric positions).
COMMON: tuple[str, ...] = ("--distance-threshold", "40", "--position-scale", "0.05")

#: The network of ``raist demo``, trained on the simulator's verified removals.
_CF: tuple[str, ...] = ("--position-features", "--motion-features", "--category-features",
                        "--readout", "last", "--counterfactual-training",
                        "--counterfactual-others", "2", "--late-entry", "0.3")

#: The RAIST variants: the paper's training (Stop/Go, behaviour and cause labels only; risk by
#: intervention) and the counterfactual-trained network of ``raist demo`` with two changes.
VARIANTS: dict[str, tuple[str, ...]] = {
    "raist-paper": ("--no-counterfactual-training",),
    "raist-cf": _CF,
    # positions and steps in the key frame's camera frame (ego motion removed)
    "raist-cf-key": (*_CF, "--motion-frame", "key"),
    # each track's kinematic cues appended to its node features (--track-cues)
    "raist-cf-cues": (*_CF, "--track-cues"),
}

#: The rows every comparison holds beside the variants.
BASELINES: tuple[str, ...] = ("random", "range", "supervised-tracks")


def main(argv: Sequence[str] | None = None) -> int:
    """Run the comparison (see the module docstring)."""
    from raist.bench import BenchmarkConfig, BenchmarkError, run_benchmark

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", type=Path, required=True,
                   help="the dataset (simulated there with the standard preset if absent)")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--epochs", type=int, default=20)
    p.add_argument("--average-from", type=int, default=8)
    p.add_argument("--seeds", type=int, default=1, help="training seeds 1 .. N per variant")
    p.add_argument("--variants", nargs="*", default=list(VARIANTS), choices=list(VARIANTS),
                   help="RAIST variants to train (none: the baselines alone)")
    p.add_argument("--parallel", type=int, default=2, help="trainings at once (1 thread each)")
    p.add_argument("--train-clips", type=int, nargs="*", default=[],
                   help="also train each variant on these numbers of training clips (nested "
                        "subsets, raist train --train-clips), rows <variant>-n<N>: the "
                        "learning curve")
    p.add_argument("--report-only", action="store_true",
                   help="train nothing: identify and report the runs whose best.pt exists")
    args = p.parse_args(argv)
    variants = tuple((v, (*COMMON, *VARIANTS[v])) for v in args.variants)
    variants += tuple((f"{v}-n{n}", (*COMMON, *VARIANTS[v], "--train-clips", str(n)))
                      for n in args.train_clips for v in args.variants)
    cfg = BenchmarkConfig(
        out=str(args.out), data=str(args.data),
        preset=None if (args.data / "splits.json").is_file() else "standard",
        seeds=args.seeds, methods=BASELINES, ablations=(), variants=variants,
        compare=tuple(args.variants), epochs=args.epochs, average_from=args.average_from,
        parallel=args.parallel, accelerator="cpu", report_only=args.report_only,
        command=shlex.join(["python", "benchmarks/standard_comparison.py",
                            *(sys.argv[1:] if argv is None else argv)]))
    try:
        run_benchmark(cfg)
    except (BenchmarkError, ValueError) as err:
        raise SystemExit(f"standard_comparison: {err}") from None
    return 0


if __name__ == "__main__":
    sys.exit(main())
