"""Paired comparison of one row of a benchmark against a row of another, on the same clips.

``raist benchmark`` compares the rows of one report. Two reports on the same held-out clips
(the base dataset and one with more training clips, ``benchmarks/add_training_clips.py``; or
two backbones) are compared here: the runs of row A in folder A and of row B in folder B are
read from their ``predictions/``, each at the blend w and the thresholds it chose on validation
(``results.json``), and ``raist.metrics.compare.compare_seed_means`` gives the paired bootstrap
of the mean over A's runs against the mean over B's on every cell. ``--rule table1`` lets every
clip fire (delta = 0); ``--rule val`` applies each run's validation thresholds (delta, epsilon,
tau), the rule of the F1 and false-alarm columns.

    python benchmarks/compare_benchmarks.py --data data/standard --split test \
        --a runs/benchmark-varied raist --b runs/benchmark-mnv2 raist --seeds 3
    python benchmarks/compare_benchmarks.py --data data/standard \
        --a runs/benchmark raist --b runs/benchmark supervised-tracks --seeds-b 0
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from common import run_predictions
from raist.data.clip import Clip
from raist.data.store import ClipStore
from raist.metrics.compare import compare_seed_means, describe_comparison
from raist.risk.predictions import RiskPrediction


def _renamed(bench: Path, run: str, split: str, clips: list[Clip], rule: str,
             label: str) -> list[RiskPrediction]:
    """``run``'s predictions on ``split`` under ``rule``, with ``label`` as their method."""
    preds = run_predictions(bench, run, split, clips, decided=rule == "val")
    return [dataclasses.replace(p, method=label) for p in preds]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True,
                        help="a dataset holding the split of both benchmarks")
    parser.add_argument("--split", default="test")
    parser.add_argument("--a", nargs=2, required=True, metavar=("BENCH", "ROW"))
    parser.add_argument("--b", nargs=2, required=True, metavar=("BENCH", "ROW"))
    parser.add_argument("--seeds", type=int, default=3,
                        help="runs ROW/s1 .. ROW/sN; 0: ROW is one run (a method that does not "
                        "depend on the seed, e.g. supervised-tracks)")
    parser.add_argument("--seeds-b", type=int, default=None,
                        help="the same for B where it differs from A (default: --seeds), e.g. "
                        "0 to compare RAIST's seeds with the supervised reference")
    parser.add_argument("--rule", choices=("table1", "val"), default="table1")
    args = parser.parse_args(argv)
    try:
        store = ClipStore(args.data)
        clips = [store.load(cid, images=False) for cid in store.ids(args.split)]
        preds: list[RiskPrediction] = []
        sides: list[list[str]] = []
        seeds_b = args.seeds if args.seeds_b is None else args.seeds_b
        for tag, (bench, row), seeds in (("A", args.a, args.seeds), ("B", args.b, seeds_b)):
            names = []
            runs = [f"{row}/s{s}" for s in range(1, seeds + 1)] if seeds else [row]
            for run in runs:
                name = f"{tag}:{run}"
                preds += _renamed(Path(bench), run, args.split, clips, args.rule, name)
                names.append(name)
            sides.append(names)
        comparison = compare_seed_means(clips, preds, sides[0], sides[1],
                                        label_a=f"{args.a[1]} ({args.a[0]})",
                                        label_b=f"{args.b[1]} ({args.b[0]})")
    except (OSError, ValueError, KeyError) as err:
        print(f"compare_benchmarks: {err}", file=sys.stderr)
        return 2
    print(describe_comparison(comparison))
    if args.rule == "val":
        print(describe_comparison(comparison, ("f1", "false_alarm")))
    return 0


if __name__ == "__main__":
    sys.exit(main())
