"""``raist evaluate`` and ``raist baseline``."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from raist.cli.errors import CommandError, check_outputs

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
    p.add_argument("--compare", nargs=2, metavar=("A", "B"), default=None,
                   help="paired bootstrap of method A against method B (names as in the "
                        "predictions files): per cause, F1 and false alarm, A - B with its 95 %% "
                        "interval and whether A beats B")
    p.add_argument("--resamples", type=int, default=1000,
                   help="bootstrap resamples of the 95 %% intervals (default: 1000; 0: none)")
    p.add_argument("--seed", type=int, default=0, help="seed of the bootstrap (default: 0)")
    p.add_argument("--iou-plot", default=None, metavar="PNG",
                   help="draw mAcc against the IoU threshold per cause here: informative for "
                        "detected boxes (video); on simulated data the boxes come from the "
                        "true tracks and the curve is flat")
    p.set_defaults(func=_run_evaluate)


def _run_evaluate(args: argparse.Namespace) -> int:
    from raist.io import write_json, write_text
    from raist.metrics.compare import compare_methods, format_comparison
    from raist.metrics.evaluate import evaluate_predictions, format_table
    from raist.risk.predictions import PredictionFormatError, read_predictions

    check_outputs(json=args.json, md=args.md, iou_plot=args.iou_plot)
    preds = []
    for path in args.predictions:
        try:
            preds.extend(read_predictions(path))
        except (FileNotFoundError, PredictionFormatError) as err:
            raise CommandError(str(err)) from None
    if not preds:
        raise CommandError(f"no predictions in {' '.join(args.predictions)}")
    if args.resamples < 0 or (args.compare and args.resamples < 1):
        raise CommandError(f"--resamples: expected a number of bootstrap resamples >= "
                           f"{1 if args.compare else 0}"
                           f"{' (--compare needs them)' if args.compare else ''}, got "
                           f"{args.resamples}; the default is 1000")
    if args.compare:
        names = list(dict.fromkeys(p.method for p in preds))
        missing = [m for m in args.compare if m not in names]
        if missing:
            raise CommandError(f"--compare: no predictions of method(s) {missing}; the "
                               f"predictions files hold {names}")
    clips = _load_clips(args.data, args.split)
    try:
        results = evaluate_predictions(clips, preds, resamples=args.resamples, seed=args.seed)
        if args.compare:
            results["comparison"] = compare_methods(clips, preds, *args.compare,
                                                    seed=args.seed, resamples=args.resamples)
    except ValueError as err:
        raise CommandError(str(err)) from None
    table = format_table(results)
    print(table, end="")
    for name, m in results["methods"].items():
        if m["n_missing"] or m["n_unknown_clips"]:
            print(f"note: {name}: {m['n_missing']} clip(s) without a prediction (counted as not "
                  f"fired), {m['n_unknown_clips']} prediction(s) for clips not in split "
                  f"{args.split!r} (ignored)")
    if args.compare:
        comparison = format_comparison(results["comparison"])
        print("\n" + comparison, end="")
        table += "\n" + comparison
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
    from raist.risk.baselines import BASELINES

    p = sub.add_parser("baseline", help="write risk predictions of a baseline "
                                        f"({', '.join(BASELINES)})")
    p.add_argument("--data", required=True, help="dataset folder")
    p.add_argument("--split", default="test", help="split to predict (default: test)")
    p.add_argument("--method", required=True, choices=list(BASELINES), help="the baseline")
    p.add_argument("--out", required=True, help="prediction JSON-lines file to write")
    p.add_argument("--seed", type=int, default=0,
                   help="seed of the random baseline and of the classifiers (default: 0)")
    p.add_argument("--name", default=None,
                   help="method name written in the predictions (default: --method)")
    t = p.add_argument_group("trained baselines (supervised-tracks)")
    t.add_argument("--train-split", default="train",
                   help="split of --data to train on (default: train)")
    t.add_argument("--val-split", default="val",
                   help="split of --data to choose iterations and thresholds on (default: val)")
    t.add_argument("--delta", type=float, default=None,
                   help="Stop threshold on P(Stop) (default: chosen on --val-split)")
    t.add_argument("--epsilon", type=float, default=None,
                   help="a fired clip names no one below this track probability "
                        "(default: chosen on --val-split)")
    t.add_argument("--delta-for", default="f1", choices=["f1", "macc"],
                   help="validation objective of the thresholds (default: f1)")
    t.add_argument("--negatives", default="all", choices=["all", "stop"],
                   help="negatives of the track classifier: every other track of every training "
                        "clip (default), or only those of clips with a risk object")
    t.add_argument("--world-frame", action=argparse.BooleanOptionalAction, default=True,
                   help="compensate track motion for the ego's motion where the clips have "
                        "ego poses (default: on; off: camera-frame motion)")
    t.add_argument("--ego-intent", action=argparse.BooleanOptionalAction, default=False,
                   help="the track classifier also reads the ego's intended manoeuvre at the "
                        "next junction (raist.data.intent: the clip's meta 'ego_intent', else "
                        "the turn of its tactical-behaviour label), as RAIST's --ego-intent "
                        "(default: off; with --load the saved model's own setting applies)")
    t.add_argument("--save", default=None, metavar="MODEL.npz",
                   help="write the trained model here")
    t.add_argument("--load", default=None, metavar="MODEL.npz",
                   help="use this saved model instead of training one")
    p.set_defaults(func=_run_baseline)


def _check_baseline_splits(args: argparse.Namespace) -> None:
    """Refuse a trained baseline that learns or chooses on test, or scores its training clips.

    It learns on --train-split and chooses on --val-split.
    """
    if args.method != "supervised-tracks":
        return
    if args.load is None:
        if args.train_split == args.split:
            raise CommandError(f"--train-split {args.train_split} is the split predicted: the "
                               "classifier would be scored on the clips it learnt; train on "
                               "another split (default: train)")
        if args.train_split == "test":
            raise CommandError("--train-split test: the test split is read once, for the "
                               "scores; train on train")
    if args.val_split == "test" and (args.load is None or args.delta is None
                                     or args.epsilon is None):
        raise CommandError("--val-split test: iterations and thresholds are chosen on "
                           "validation, never on the test split; choose on val")


def _run_baseline(args: argparse.Namespace) -> int:
    import dataclasses

    from raist.risk.baselines import BaselineContext, run_baseline
    from raist.risk.predictions import write_predictions
    from raist.risk.supervised import SupervisedTracksConfig

    check_outputs(out=args.out, save=args.save)
    _check_baseline_splits(args)
    clips = _load_clips(args.data, args.split)
    ctx = BaselineContext(
        seed=args.seed, train=lambda: _load_clips(args.data, args.train_split),
        val=lambda: _load_clips(args.data, args.val_split), delta=args.delta,
        epsilon=args.epsilon, model_in=args.load, model_out=args.save, progress=True,
        supervised=SupervisedTracksConfig(seed=args.seed, negatives=args.negatives,
                                          delta_for=args.delta_for,
                                          world_frame=args.world_frame,
                                          ego_intent=args.ego_intent))
    try:
        preds = run_baseline(clips, args.method, context=ctx)
    except (ValueError, FileNotFoundError) as err:
        raise CommandError(str(err)) from None
    if args.name:
        preds = [dataclasses.replace(p, method=args.name) for p in preds]
    n = write_predictions(args.out, preds)
    fired = sum(p.fired for p in preds)
    named = sum(p.risk_id is not None for p in preds)
    print(f"raist baseline: {args.method}: {n} predictions ({fired} fired, {named} name a risk "
          f"object) -> {args.out}")
    if preds and "delta" in preds[0].extra:
        print(f"  thresholds: delta = {preds[0].extra['delta']}, epsilon = "
              f"{preds[0].extra['epsilon']}")
    camera = sum(1 for p in preds if p.extra.get("world_frame") is False)
    if camera:
        print(f"  note: {camera} clip(s) have motion features in the camera frame, not "
              "compensated for the ego's motion (no ego pose meta.ego_xy, or a model trained "
              "with --no-world-frame)")
    if args.save:
        print(f"  model -> {args.save}")
    return 0


def add_fit_release(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Declare ``raist fit-release``."""
    p = sub.add_parser("fit-release",
                       help="learn who drives on when an agent is removed, from a simulated "
                            "dataset's counterfactual branches (raist identify --release-model)")
    p.add_argument("--data", required=True, nargs="+",
                   help="dataset folder(s) simulated with branch records (raist simulate)")
    p.add_argument("--out", required=True, metavar="MODEL.npz", help="model file to write")
    p.add_argument("--train-split", default="train",
                   help="split of each --data to fit on (default: train)")
    p.add_argument("--val-split", default="val",
                   help="split of each --data to choose the iterations on (default: val)")
    p.add_argument("--release", type=float, default=None, metavar="M",
                   help="a queued road user is released when it drives at least M metres "
                        "farther without the removed agent (default: 1)")
    p.add_argument("--threshold", type=float, default=None,
                   help="release where the model's probability is at least this (default: "
                        "0.5; raist identify --release-threshold overrides it)")
    p.set_defaults(func=_run_fit_release)


def _run_fit_release(args: argparse.Namespace) -> int:
    import dataclasses
    import json

    from raist.risk.release import ReleaseConfig, fit_release

    check_outputs(out=args.out)

    cfg = ReleaseConfig()
    if args.release is not None:
        cfg = dataclasses.replace(cfg, release=args.release)
    if args.threshold is not None:
        if not 0.0 <= args.threshold <= 1.0:
            raise CommandError(f"--threshold {args.threshold}: give a probability in [0, 1]")
        cfg = dataclasses.replace(cfg, threshold=args.threshold)
    train = [c for d in args.data for c in _load_clips(d, args.train_split)]
    val = [c for d in args.data for c in _load_clips(d, args.val_split)]
    try:
        model = fit_release(train, val, cfg, progress=True)
    except ValueError as err:
        raise CommandError(str(err)) from None
    model.save(args.out)
    shown = {k: v for k, v in model.record.items() if k != "config"}
    print(f"raist fit-release: wrote {args.out}\n{json.dumps(shown, indent=1)}")
    return 0
