"""mAcc per network family and cause: where a benchmark's test split is hard.

The standard preset's test split holds a whole family (``suburb``) that no training clip uses
and unseen networks of the others; its validation split holds networks of the training
families only. A gap between validation and test is therefore partly a gap between families.
This script scores each run of a ``raist benchmark`` output by Table I's rule (every clip
fires, the run's blend w as chosen on validation) on one split, per family (``clip.meta
["family"]``) and cause, and prints the mean over the runs given (the seeds of one row) with
the sample counts. ``raist benchmark`` reports the same on test for its own rows; this script
reads any runs of a finished benchmark, on either split.

    python benchmarks/macc_by_family.py --bench runs/benchmark --data data/standard \
        --split test --runs raist/s1 raist/s2 raist/s3

``--predictions FILE ...`` scores prediction files instead (e.g. an ensemble across
benchmarks written by ``ensemble_benchmarks.py``), every clip firing as stored.
"""

from __future__ import annotations

import argparse
import sys
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from common import run_predictions
from raist.bench.aggregate import family_of
from raist.data.clip import Clip
from raist.data.store import ClipStore
from raist.data.vocab import AGENT_CAUSES
from raist.metrics.evaluate import gt_boxes, gt_risk_ids
from raist.metrics.risk import IOU_THRESHOLDS, MeanAccuracy
from raist.risk.predictions import RiskPrediction, read_predictions


def macc_by_family(bench: Path, clips: Sequence[Clip],
                   run: str, split: str) -> dict[tuple[str, str], tuple[int, float]]:
    """{(family, cause): (samples, mAcc %)} of ``run`` on ``clips`` (those of ``split``)."""
    preds = run_predictions(bench, run, split, clips, decided=False)
    return family_table(clips, preds, f"{bench}: run {run}", split)


def family_table(clips: Sequence[Clip], predictions: Sequence[RiskPrediction], source: str,
                 split: str) -> dict[tuple[str, str], tuple[int, float]]:
    """{(family, cause): (samples, mAcc %)} of ``predictions`` (from ``source``) on ``clips``."""
    by_clip = {p.clip_id: p for p in predictions}
    cells: dict[tuple[str, str], MeanAccuracy] = defaultdict(lambda: MeanAccuracy(IOU_THRESHOLDS))
    for clip in clips:
        if clip.labels is None or clip.labels.cause not in AGENT_CAUSES or not gt_risk_ids(clip):
            continue
        pred = by_clip.get(clip.clip_id)
        if pred is None:
            raise ValueError(f"{source} has no prediction for clip {clip.clip_id} "
                             f"of the {split} split")
        cells[(family_of(clip), str(clip.labels.cause))].update(
            pred.risk_box if pred.fired else None, gt_boxes(clip))
    out = {}
    for key, macc in sorted(cells.items()):
        result = macc.compute()
        out[key] = (result.count, 100.0 * float(result.mean or 0.0))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bench", type=Path, help="a raist benchmark --out")
    parser.add_argument("--data", type=Path, required=True, help="its dataset")
    parser.add_argument("--split", default="test")
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--runs", nargs="+",
                        help="runs of --bench averaged into one row, e.g. raist/s1 raist/s2")
    source.add_argument("--predictions", nargs="+", type=Path,
                        help="prediction files of the split averaged into one row instead")
    args = parser.parse_args(argv)
    if args.runs and args.bench is None:
        parser.error("--runs names runs of a benchmark: give its folder with --bench")
    try:
        store = ClipStore(args.data)
        clips = [store.load(cid, images=False) for cid in store.ids(args.split)]
        if args.runs:
            tables = [macc_by_family(args.bench, clips, run, args.split) for run in args.runs]
        else:
            tables = [family_table(clips, read_predictions(path), str(path), args.split)
                      for path in args.predictions]
    except (OSError, ValueError, KeyError) as err:
        print(f"macc_by_family: {err}", file=sys.stderr)
        return 2
    families = sorted({fam for t in tables for fam, _ in t})
    names = args.runs or [str(path) for path in args.predictions]
    print(f"{', '.join(names)} on {args.split} (mean over the runs; n samples)\n")
    print("| family | " + " | ".join(AGENT_CAUSES) + " |")
    print("|---|" + ":-:|" * len(AGENT_CAUSES))
    for fam in families:
        cells = []
        for cause in AGENT_CAUSES:
            got = [t[(fam, cause)] for t in tables if (fam, cause) in t]
            cells.append(f"{np.mean([m for _, m in got]):.1f} (n {got[0][0]})" if got else "-")
        print(f"| {fam} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
