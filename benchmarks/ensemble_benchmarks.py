"""An ensemble of the networks of rows of several benchmarks, on the clips they share.

``raist benchmark --ensemble NAME=ROW,ROW`` averages rows of one report. Networks trained on
different training splits (``benchmarks/add_training_clips.py``: the same validation and test
clips, more training clips) sit in different reports; this script averages them. It reads
each member run's stored predictions (``BENCH/predictions/<row>-s<k>.<split>.jsonl``, made at
delta = 0), takes their mean as ``raist benchmark`` does (``raist.risk.ensemble.
average_predictions``: mean P(Stop), removal scores and the parts of the removal head's
blend), chooses the ensemble's own blend w on validation (``choose_head_weight``, the best
validation mean mAcc), and writes the validation and test predictions, every clip firing, for
``raist evaluate`` (which pairs them with other prediction files):

    python benchmarks/ensemble_benchmarks.py --data data/standard --name raist-both \\
        --member runs/bench-std raist --member runs/bench-chainpure raist --seeds 3 \\
        --out runs/ensembles
    raist evaluate --data data/standard --split test \\
        --predictions runs/ensembles/raist-both.test.jsonl runs/ensembles/raist-std.test.jsonl \\
        --compare raist-both raist-std

Writes OUT/NAME.val.jsonl, OUT/NAME.test.jsonl and OUT/NAME.json (the members, the chosen w and
its validation mean mAcc). ``--choose-on val val_family`` chooses w on the clips of several
validation splits pooled (e.g. ``val_family``, a split of a family that no member trained on,
``benchmarks/add_training_clips.py --split``; each member then needs its predictions of that
split beside the others'), writes those splits' predictions too, and records the mean mAcc of
the pool and each split's mAcc per cause in NAME.json. ``--no-test`` leaves the test split
out (its members need no test predictions), for a configuration that validation does not keep;
``--head-weight W`` fixes the blend instead of choosing it. Like ``raist benchmark``, it also
chooses the ensemble's operating point on validation (the best F1 with at most ``--max-false-alarm``
% false alarms: delta, epsilon and tau, ``choose_thresholds``) and writes the test
predictions decided there as OUT/NAME.test.at-val.jsonl (method ``NAME@f1``), whose F1 and
false alarms ``raist evaluate`` reports.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from common import predictions_in_order
from raist.data.clip import Clip
from raist.data.store import ClipStore
from raist.io import write_json
from raist.metrics.evaluate import evaluate_predictions
from raist.risk.ensemble import average_predictions
from raist.risk.intervention import reblend
from raist.risk.predictions import RiskPrediction, write_predictions
from raist.risk.threshold import (
    EPSILON_GRID,
    HEAD_WEIGHT_GRID,
    choose_head_weight,
    choose_thresholds,
    has_head_parts,
    with_threshold,
)

SPLITS = ("val", "test")


def member_runs(bench: Path, row: str, seeds: int) -> list[Path]:
    """The prediction-file stems of ``row``'s seeds 1 .. ``seeds`` in benchmark ``bench``."""
    return [bench / "predictions" / f"{row}-s{s}" for s in range(1, seeds + 1)]


def ensemble(clips: dict[str, list[Clip]], stems: Sequence[Path], name: str,
             choose_on: Sequence[str] = ("val",), grid: Sequence[float] = HEAD_WEIGHT_GRID
             ) -> tuple[dict[str, list[RiskPrediction]], float | None, float | None]:
    """The mean of the members' predictions on every split of ``clips``, re-blended at the w
    of ``grid`` chosen on the clips of the ``choose_on`` splits pooled (one w: fixed there).

    Returns:
        ``({split: predictions}, w, mean mAcc at w on the pooled choice splits)``; w and the
        mAcc are None when the members have no removal head.
    """
    if len(stems) < 2:
        raise ValueError(f"an ensemble needs two or more member runs, got {len(stems)}")
    out: dict[str, list[RiskPrediction]] = {}
    for split, of_split in clips.items():
        members = [predictions_in_order(Path(f"{stem}.{split}.jsonl"), of_split) for stem in stems]
        mean = average_predictions(of_split, members, delta=0.0)
        out[split] = [dataclasses.replace(p, method=name) for p in mean]
    pooled = [p for s in choose_on for p in out[s]]
    if not has_head_parts(pooled):
        return out, None, None
    weight, val_macc = choose_head_weight([c for s in choose_on for c in clips[s]], pooled, grid)
    for split, of_split in clips.items():
        out[split] = reblend(of_split, out[split], weight)
    return out, weight, val_macc


def macc_per_cause(clips: Sequence[Clip], predictions: Sequence[RiskPrediction]
                   ) -> dict[str, float | None]:
    """mAcc per cause (percent) of predictions that all fire, without intervals."""
    result = evaluate_predictions(clips, predictions, resamples=0)
    (method,) = result["methods"].values()
    return dict(method["mAcc"])


def _split_ids(store: ClipStore, split: str) -> list[str]:
    ids = store.ids(split)
    if not ids:
        raise ValueError(f"the dataset has no clip in split {split!r}")
    return ids


def at_validation_thresholds(val: Sequence[Clip], preds: dict[str, list[RiskPrediction]],
                              name: str, max_false_alarm: float | None
                              ) -> tuple[list[RiskPrediction], dict[str, float]]:
    """The test predictions decided at the thresholds of the best validation F1.

    Returns:
        ``(test predictions named NAME@f1, {"delta", "epsilon", "tau", "val_f1",
        "val_false_alarm"})``.
    """
    best = choose_thresholds(val, preds["val"], epsilons=EPSILON_GRID, objective="f1",
                             max_false_alarm=max_false_alarm)
    decided = with_threshold(preds["test"], best.delta, best.epsilon, best.tau)
    chosen = {"delta": best.delta, "epsilon": best.epsilon, "tau": best.tau,
              "val_f1": best.value, "val_false_alarm": best.false_alarm}
    return [dataclasses.replace(p, method=f"{name}@f1") for p in decided], chosen


def main(argv: Sequence[str] | None = None) -> int:
    """Write the ensemble's predictions (module docstring)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", type=Path, required=True,
                   help="the dataset whose val and test splits every member identified")
    p.add_argument("--member", nargs=2, action="append", required=True,
                   metavar=("BENCH", "ROW"), help="a benchmark folder and one of its network "
                   "rows; every seed of the row joins (repeatable)")
    p.add_argument("--seeds", type=int, default=3, help="seeds 1 .. N of each member row")
    p.add_argument("--name", required=True, help="the method name written into the predictions")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--choose-on", nargs="+", default=["val"], metavar="SPLIT",
                   help="the validation split(s) whose clips, pooled, choose the blend w "
                        "(default: val; e.g. val val_family); the operating point stays on val")
    p.add_argument("--head-weight", type=float, default=None, metavar="W",
                   help="fix the blend at W instead of choosing it (e.g. 0: masking alone)")
    p.add_argument("--no-test", action="store_true",
                   help="validation only: read and write no test predictions and choose no "
                        "operating point (for a configuration that validation does not keep)")
    p.add_argument("--max-false-alarm", type=float, default=15.0,
                   help="the most validation false alarms (percent) of the operating point "
                        "(default: 15, as raist benchmark's)")
    args = p.parse_args(argv)
    try:
        store = ClipStore(args.data)
        if "test" in args.choose_on:
            raise ValueError("--choose-on: the test split cannot choose anything; give "
                             "validation splits")
        splits = list(dict.fromkeys([*(("val",) if args.no_test else SPLITS),
                                     *args.choose_on]))
        clips = {s: [store.load(cid, images=False) for cid in _split_ids(store, s)]
                 for s in splits}
        stems = [stem for bench, row in args.member
                 for stem in member_runs(Path(bench), row, args.seeds)]
        grid = HEAD_WEIGHT_GRID if args.head_weight is None else (args.head_weight,)
        preds, weight, val_macc = ensemble(clips, stems, args.name, args.choose_on, grid)
        decided, thresholds = ([], {}) if args.no_test else at_validation_thresholds(
            clips["val"], preds, args.name, args.max_false_alarm)
    except (OSError, ValueError, KeyError) as err:
        print(f"ensemble_benchmarks: {err}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    for split in splits:
        write_predictions(args.out / f"{args.name}.{split}.jsonl", preds[split])
    if not args.no_test:
        write_predictions(args.out / f"{args.name}.test.at-val.jsonl", decided)
    info: dict[str, Any] = {"name": args.name, "data": str(args.data),
                            "members": [str(s) for s in stems], "head_weight": weight,
                            "val_mean_macc": val_macc, "thresholds": thresholds}
    if args.choose_on != ["val"]:
        info["chosen_on"] = args.choose_on
        info["macc"] = {s: macc_per_cause(clips[s], preds[s]) for s in args.choose_on}
    write_json(args.out / f"{args.name}.json", info)
    shown = ("no removal head" if weight is None else
             f"w = {weight:g}, mean mAcc {val_macc:.2f} on {' + '.join(args.choose_on)}")
    print(f"{args.name}: {len(stems)} networks, {shown} -> "
          f"{args.out}/{args.name}.{{{','.join(splits)}}}.jsonl")
    return 0


if __name__ == "__main__":
    sys.exit(main())
