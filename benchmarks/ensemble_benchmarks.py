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

Writes OUT/NAME.val.jsonl, OUT/NAME.test.jsonl and OUT/NAME.json (the members, the chosen w
and its validation mean mAcc).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from raist.data.clip import Clip
from raist.data.store import ClipStore
from raist.io import write_json
from raist.risk.ensemble import average_predictions
from raist.risk.intervention import reblend
from raist.risk.predictions import RiskPrediction, read_predictions, write_predictions
from raist.risk.threshold import choose_head_weight, has_head_parts

SPLITS = ("val", "test")


def member_runs(bench: Path, row: str, seeds: int) -> list[Path]:
    """The prediction-file stems of ``row``'s seeds 1 .. ``seeds`` in benchmark ``bench``."""
    return [bench / "predictions" / f"{row}-s{s}" for s in range(1, seeds + 1)]


def _in_order(path: Path, clips: Sequence[Clip]) -> list[RiskPrediction]:
    by_clip = {p.clip_id: p for p in read_predictions(path)}
    missing = [c.clip_id for c in clips if c.clip_id not in by_clip]
    if missing:
        raise ValueError(f"{path} has no prediction for {len(missing)} clip(s) of the split, "
                         f"e.g. {missing[0]!r}; is it a prediction file of this dataset's "
                         "split, made by `raist benchmark` at delta = 0?")
    return [by_clip[c.clip_id] for c in clips]


def ensemble(clips: dict[str, list[Clip]], stems: Sequence[Path],
             name: str) -> tuple[dict[str, list[RiskPrediction]], float | None, float | None]:
    """The mean of the members' predictions on every split, re-blended at the w chosen on val.

    Returns:
        ``({split: predictions}, w, validation mean mAcc at w)``; w and the mAcc are None when
        the members have no removal head.
    """
    if len(stems) < 2:
        raise ValueError(f"an ensemble needs two or more member runs, got {len(stems)}")
    out: dict[str, list[RiskPrediction]] = {}
    for split in SPLITS:
        members = [_in_order(Path(f"{stem}.{split}.jsonl"), clips[split]) for stem in stems]
        mean = average_predictions(clips[split], members, delta=0.0)
        out[split] = [dataclasses.replace(p, method=name) for p in mean]
    if not has_head_parts(out["val"]):
        return out, None, None
    weight, val_macc = choose_head_weight(clips["val"], out["val"])
    for split in SPLITS:
        out[split] = reblend(clips[split], out[split], weight)
    return out, weight, val_macc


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
    args = p.parse_args(argv)
    try:
        store = ClipStore(args.data)
        clips = {s: [store.load(cid, images=False) for cid in store.ids(s)] for s in SPLITS}
        stems = [stem for bench, row in args.member
                 for stem in member_runs(Path(bench), row, args.seeds)]
        preds, weight, val_macc = ensemble(clips, stems, args.name)
    except (OSError, ValueError, KeyError) as err:
        print(f"ensemble_benchmarks: {err}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    for split in SPLITS:
        write_predictions(args.out / f"{args.name}.{split}.jsonl", preds[split])
    info: dict[str, Any] = {"name": args.name, "data": str(args.data),
                            "members": [str(s) for s in stems], "head_weight": weight,
                            "val_mean_macc": val_macc}
    write_json(args.out / f"{args.name}.json", info)
    shown = "no removal head" if weight is None else f"w = {weight:g}, val mean mAcc {val_macc:.2f}"
    print(f"{args.name}: {len(stems)} networks, {shown} -> "
          f"{args.out}/{args.name}.{{val,test}}.jsonl")
    return 0


if __name__ == "__main__":
    sys.exit(main())
