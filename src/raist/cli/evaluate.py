"""``raist evaluate`` and ``raist baseline``."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from raist.cli.errors import CommandError

if TYPE_CHECKING:
    from raist.data.clip import Clip


def _load_clips(data: str, split: str) -> list[Clip]:
    """The labelled clips of ``split`` in dataset ``data`` (no images), sorted by id.

    Reads a ``ClipStore`` dataset (``raist simulate``); a plain folder of clip files
    ``DATA/SPLIT/*.npz`` written by ``save_clip`` is accepted too.
    """
    import importlib.util
    from pathlib import Path

    from tqdm import tqdm

    from raist.data.clip import ClipValidationError, load_clip

    root = Path(data)
    if not root.is_dir():
        raise CommandError(f"--data {data}: no such folder; give a dataset made by raist simulate")
    folder = root / split
    plain = sorted(folder.glob("*.npz")) if folder.is_dir() else []
    store_error = ""
    if importlib.util.find_spec("raist.data.store") is not None:
        from raist.data.store import ClipStore

        try:
            store = ClipStore(root)
            ids = sorted(store.ids(split))
        except (OSError, ValueError, KeyError) as err:
            store_error = f"{err.args[0] if err.args else err}; "
        else:
            try:
                clips = [store.load(i, images=False)
                         for i in tqdm(ids, desc="loading", unit="clip")]
            except (OSError, ValueError, KeyError) as err:
                msg = err.args[0] if err.args else err
                raise CommandError(f"--data {data} --split {split}: {msg}") from None
            if not clips:
                raise CommandError(f"--data {data}: split {split!r} holds no clips")
            return clips
    if not plain:
        raise CommandError(
            f"--data {data}: {store_error}no clip files {folder}/*.npz for split {split!r}"
        )
    try:
        return [load_clip(f, images=False) for f in tqdm(plain, desc="loading", unit="clip")]
    except ClipValidationError as err:
        raise CommandError(str(err)) from None


def add_evaluate(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Declare ``raist evaluate``."""
    p = sub.add_parser("evaluate", help="score risk predictions against a dataset (Table I)")
    p.add_argument("--data", required=True, help="dataset folder")
    p.add_argument("--predictions", required=True, nargs="+",
                   help="prediction JSON-lines file(s) (raist identify / raist baseline)")
    p.add_argument("--split", default="test", help="split to evaluate (default: test)")
    p.add_argument("--json", default=None, help="write the results as JSON here")
    p.add_argument("--md", default=None, help="write the markdown table here")
    p.add_argument("--iou-plot", default=None, metavar="PNG",
                   help="draw mAcc against the IoU threshold per cause here: informative for "
                        "detected boxes (video); on simulated data the boxes come from the "
                        "true tracks and the curve is flat")
    p.set_defaults(func=_run_evaluate)


def _run_evaluate(args: argparse.Namespace) -> int:
    from raist.io import write_json, write_text
    from raist.metrics.evaluate import evaluate_predictions, format_table
    from raist.risk.predictions import PredictionFormatError, read_predictions

    preds = []
    for path in args.predictions:
        try:
            preds.extend(read_predictions(path))
        except (FileNotFoundError, PredictionFormatError) as err:
            raise CommandError(str(err)) from None
    if not preds:
        raise CommandError(f"no predictions in {' '.join(args.predictions)}")
    clips = _load_clips(args.data, args.split)
    try:
        results = evaluate_predictions(clips, preds)
    except ValueError as err:
        raise CommandError(str(err)) from None
    table = format_table(results)
    print(table, end="")
    for name, m in results["methods"].items():
        if m["n_missing"] or m["n_unknown_clips"]:
            print(f"note: {name}: {m['n_missing']} clip(s) without a prediction (counted as not "
                  f"fired), {m['n_unknown_clips']} prediction(s) for clips not in split "
                  f"{args.split!r} (ignored)")
    if args.json:
        write_json(args.json, results)
    if args.md:
        write_text(args.md, table)
    if args.iou_plot:
        from raist.viz.plots import plot_macc_vs_iou

        plot_macc_vs_iou({m: r["mAcc_by_threshold"] for m, r in results["methods"].items()},
                         args.iou_plot)
    return 0


def add_baseline(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Declare ``raist baseline``."""
    p = sub.add_parser("baseline", help="write risk predictions of a baseline (random, range)")
    p.add_argument("--data", required=True, help="dataset folder")
    p.add_argument("--split", default="test", help="split to predict (default: test)")
    p.add_argument("--method", required=True, choices=["random", "range"], help="the baseline")
    p.add_argument("--out", required=True, help="prediction JSON-lines file to write")
    p.add_argument("--seed", type=int, default=0, help="seed of the random baseline (default: 0)")
    p.set_defaults(func=_run_baseline)


def _run_baseline(args: argparse.Namespace) -> int:
    from raist.risk.baselines import run_baseline
    from raist.risk.predictions import write_predictions

    clips = _load_clips(args.data, args.split)
    preds = run_baseline(clips, args.method, seed=args.seed, progress=True)
    n = write_predictions(args.out, preds)
    fired = sum(p.fired for p in preds)
    print(f"raist baseline: {args.method}: {n} predictions ({fired} fired) -> {args.out}")
    return 0
