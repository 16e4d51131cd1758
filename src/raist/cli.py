"""The ``raist`` command: subcommands only; it fills the config dataclasses and calls the library.

Each subcommand has an ``_add_<name>`` function that declares its flags and a ``_run_<name>``
function that builds configs from the parsed flags and calls into the package.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from typing import TYPE_CHECKING

from raist import __version__

if TYPE_CHECKING:
    from raist.data.clip import Clip
    from raist.perception.config import ExtractConfig


class CommandError(Exception):
    """A user-facing error: printed as one line, exit status 2, no traceback."""


# --------------------------------------------------------------------------- demo


def _add_demo(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("demo", help="simulate, train, identify and evaluate on a small benchmark")
    p.add_argument("--out", default="runs/demo", help="output folder (default: runs/demo)")
    p.add_argument("--quick", action=argparse.BooleanOptionalAction, default=False,
                   help="tiny version (about a minute), as the tests run it")
    p.add_argument("--clips", type=int, default=None, help="simulated clips (default: 360)")
    p.add_argument("--epochs", type=int, default=None, help="training epochs (default: 30)")
    p.add_argument("--seed", type=int, default=None, help="master seed (default: 1)")
    p.add_argument("--workers", type=int, default=None, help="simulation processes (default: 2)")
    p.set_defaults(func=_run_demo)


def _run_demo(args: argparse.Namespace) -> int:
    import dataclasses

    from raist.config import DemoConfig
    from raist.demo import QUICK, run_demo, summarize_beats

    cfg = QUICK if args.quick else DemoConfig()
    overrides = {k: getattr(args, k) for k in ("clips", "epochs", "seed", "workers")
                 if getattr(args, k) is not None}
    cfg = dataclasses.replace(cfg, **overrides)
    command = "raist demo" + (" --quick" if args.quick else "") + "".join(
        f" --{k} {v}" for k, v in overrides.items()) + (
        f" --out {args.out}" if args.out != "runs/demo" else "")
    try:
        results = run_demo(cfg, args.out, command=command)
    except (ValueError, OSError, KeyError) as err:
        raise CommandError(str(err)) from None
    beats = summarize_beats(results)
    if beats:
        wins = [c for c, ok in beats.items() if ok]
        print(f"RAIST beats random and range on mAcc for {len(wins)}/{len(beats)} causes"
              + (f" ({', '.join(wins)})" if wins else ""))
    return 0


# --------------------------------------------------------------------------- train / identify


def _add_train(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    from raist.config import ModelConfig, TrainConfig
    from raist.features.config import FeatureConfig

    m, t, f = ModelConfig(), TrainConfig(), FeatureConfig()
    p = sub.add_parser("train", help="train RAIST on a dataset (Stop/Go, behaviour, cause)")
    p.add_argument("--data", required=True, help="dataset folder (raist simulate / extract)")
    p.add_argument("--out", required=True, help="run folder (a rerun resumes it)")
    p.add_argument("--train-split", default="train", help="training split (default: train)")
    p.add_argument("--val-split", default="val", help="validation split (default: val)")
    g = p.add_argument_group("features")
    g.add_argument("--backbone", default=f.backbone, choices=["s3d", "small"],
                   help=f"video backbone (default: {f.backbone})")
    g.add_argument("--backbone-weights", default=f.weights,
                   help="'kinetics' (torchvision cache), a .pth path, or 'none' "
                        f"(default: {f.weights})")
    g.add_argument("--context", action=argparse.BooleanOptionalAction, default=True,
                   help="static-scene context: inpainting + ResNet-18 (default: on)")
    g.add_argument("--context-weights", default=f.context_weights,
                   help=f"'imagenet', a .pth path, or 'none' (default: {f.context_weights})")
    g.add_argument("--cache-dir", default=None, help="feature cache (default: DATA/features)")
    g.add_argument("--feature-device", default="cpu", help="device of feature extraction")
    g = p.add_argument_group("model")
    g.add_argument("--hidden-dim", type=int, default=m.hidden_dim, help="D (default: 256)")
    g.add_argument("--layers", type=int, default=m.num_layers, help="ST-GCN layers (default: 3)")
    g.add_argument("--distance-threshold", type=float, default=m.distance_threshold,
                   help="mu, in position units (paper: 3 in relative depth)")
    g.add_argument("--temporal-kernel", type=int, default=m.temporal_kernel, help="tau")
    for name in ("temporal_conv", "vulnerability_weights", "fourier_mapping", "distance_gate"):
        g.add_argument(f"--{name.replace('_', '-')}", dest=name,
                       action=argparse.BooleanOptionalAction, default=True,
                       help=f"{name.replace('_', ' ')} (default: on; off for ablations)")
    g = p.add_argument_group("training")
    g.add_argument("--epochs", type=int, default=t.epochs, help=f"(default: {t.epochs})")
    g.add_argument("--batch-size", type=int, default=t.batch_size,
                   help=f"(default: {t.batch_size})")
    g.add_argument("--lr", type=float, default=t.learning_rate, help="Adam learning rate")
    g.add_argument("--class-weighting", action=argparse.BooleanOptionalAction, default=True,
                   help="inverse-frequency class weights (default: on)")
    g.add_argument("--seed", type=int, default=t.seed, help="(default: 0)")
    g.add_argument("--accelerator", default=t.accelerator, help="Lightning accelerator")
    g.add_argument("--devices", default=t.devices, help="Lightning devices, e.g. 4 or 0,1")
    g.add_argument("--strategy", default=t.strategy, help="Lightning strategy, e.g. ddp")
    g.add_argument("--precision", default=t.precision, help="Lightning precision")
    g.add_argument("--resume", action=argparse.BooleanOptionalAction, default=True,
                   help="continue from OUT/checkpoints/last.ckpt when present (default: on)")
    p.set_defaults(func=_run_train)


def _none(value: str | None) -> str | None:
    return None if value in (None, "none", "None", "") else value


def _run_train(args: argparse.Namespace) -> int:
    from raist.config import ModelConfig, TrainConfig
    from raist.data.store import ClipStore
    from raist.features.cache import build_extractor
    from raist.features.config import FeatureConfig
    from raist.features.dataset import default_cache_dir, load_with_features
    from raist.features.weights import WeightsUnavailableError
    from raist.train.run import fit

    feature_cfg = FeatureConfig(
        backbone=args.backbone, weights=_none(args.backbone_weights), context=args.context,
        context_weights=_none(args.context_weights), seed=args.seed, device=args.feature_device)
    model_cfg = ModelConfig(
        hidden_dim=args.hidden_dim, num_layers=args.layers,
        distance_threshold=args.distance_threshold, temporal_kernel=args.temporal_kernel,
        temporal_conv=args.temporal_conv, context=args.context,
        vulnerability_weights=args.vulnerability_weights,
        fourier_mapping=args.fourier_mapping, distance_gate=args.distance_gate)
    train_cfg = TrainConfig(
        epochs=args.epochs, batch_size=args.batch_size, learning_rate=args.lr,
        class_weighting=args.class_weighting, seed=args.seed, accelerator=args.accelerator,
        devices=args.devices, strategy=args.strategy, precision=args.precision)
    try:
        store = ClipStore(args.data)
        extractor = build_extractor(feature_cfg, args.cache_dir or default_cache_dir(args.data),
                                    progress=False)
        train = load_with_features(store, store.ids(args.train_split), extractor, desc="train")
        val = load_with_features(store, store.ids(args.val_split), extractor, desc="val")
        record = {"data": str(args.data), "features": feature_cfg.as_dict()}
        result = fit(train, val, args.out, model_cfg, train_cfg, record=record,
                     resume=args.resume)
    except (WeightsUnavailableError, ValueError, KeyError, FileNotFoundError) as err:
        raise CommandError(err.args[0] if err.args else str(err)) from None
    print(f"raist train: best validation loss {result.best_val_loss:.4f}; "
          f"model {result.best_model}; {result.clips_per_second:.1f} training clips/s")
    return 0


def _add_identify(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    from raist.config import RiskConfig

    r = RiskConfig()
    p = sub.add_parser("identify", help="find the risk object of each Stop clip (causal test)")
    p.add_argument("--ckpt", required=True, help="model file (RUN/best.pt) or Lightning .ckpt")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--data", help="dataset folder")
    src.add_argument("--video", help="a dashcam video: writes an annotated video to --out")
    p.add_argument("--split", default="test", help="split of --data (default: test)")
    p.add_argument("--out", required=True, help="PRED.jsonl (with --data) or OUT.mp4 (--video)")
    p.add_argument("--delta", type=float, default=None,
                   help="Stop threshold (default: the one chosen on validation by raist train, "
                        f"else {r.delta})")
    p.add_argument("--groups", action=argparse.BooleanOptionalAction, default=r.groups,
                   help="also try risk groups (default: on)")
    p.add_argument("--cache-dir", default=None, help="feature cache (default: DATA/features)")
    p.add_argument("--feature-weights", default=None,
                   help="override the backbone weights recorded in the checkpoint")
    _add_front_end_flags(p.add_argument_group("video front end (with --video)"))
    p.set_defaults(func=_run_identify)


def _run_identify(args: argparse.Namespace) -> int:
    from raist.risk.identify import IdentifyError, identify_dataset, identify_video

    try:
        if args.video:
            from raist.perception.errors import PerceptionError
            from raist.perception.extract import build_front_end

            cfg = _front_end_config(args)
            try:
                front = build_front_end(
                    cfg, detector_weights=args.detector_weights, allow_download=args.download,
                    random_weights=args.random_weights, tracker=args.tracker,
                    depth_weights=args.depth_weights, depth_maps=args.depth_maps)
            except (PerceptionError, ValueError) as err:
                raise CommandError(str(err)) from None
            summary = identify_video(args.ckpt, args.video, args.out, cfg, front,
                                     intrinsics_file=args.intrinsics, delta=args.delta,
                                     groups=args.groups, feature_weights=args.feature_weights)
        else:
            summary = identify_dataset(args.ckpt, args.data, args.split, args.out,
                                       delta=args.delta, groups=args.groups,
                                       cache_dir=args.cache_dir,
                                       feature_weights=args.feature_weights)
    except IdentifyError as err:
        raise CommandError(str(err)) from None
    print(f"raist identify: {summary}")
    return 0


# --------------------------------------------------------------------------- evaluate / baseline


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


def _add_evaluate(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("evaluate", help="score risk predictions against a dataset (Table I)")
    p.add_argument("--data", required=True, help="dataset folder")
    p.add_argument("--predictions", required=True, nargs="+",
                   help="prediction JSON-lines file(s) (raist identify / raist baseline)")
    p.add_argument("--split", default="test", help="split to evaluate (default: test)")
    p.add_argument("--json", default=None, help="write the results as JSON here")
    p.add_argument("--md", default=None, help="write the markdown table here")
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
    return 0


def _add_baseline(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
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


# --------------------------------------------------------------------------- extract


def _add_extract(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("extract", help="video -> detect, track, depth, 3-D -> clips on disk")
    p.add_argument("--video", required=True, help="input video (any container FFmpeg reads)")
    p.add_argument("--out", required=True, help="output dataset folder")
    p.add_argument("--split", default="test", help="split name recorded per clip (default: test)")
    _add_front_end_flags(p)
    p.add_argument("--frames", action=argparse.BooleanOptionalAction, default=True,
                   help="store the frames in the clips")
    p.add_argument("--store-depth", action=argparse.BooleanOptionalAction, default=False,
                   help="store the depth maps in the clips")
    p.set_defaults(func=_run_extract)


def _add_front_end_flags(p: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """Flags of the video front end (decoding, detector, tracker, depth, camera)."""
    p.add_argument("--fps", type=float, default=3.0, help="sampling rate [frames/s] (default: 3)")
    p.add_argument("--height", type=int, default=200, help="frame height [px] (default: 200)")
    p.add_argument("--width", type=int, default=356, help="frame width [px] (default: 356)")
    p.add_argument("--clip-len", type=int, default=20, help="frames per clip T (default: 20)")
    p.add_argument("--stride", type=int, default=20, help="frames between clips (default: 20)")
    p.add_argument("--max-seconds", type=float, default=None, help="decode at most this many s")
    p.add_argument("--detector", choices=["mobilenet", "resnet50"], default="resnet50",
                   help="Faster R-CNN backbone (default: resnet50)")
    p.add_argument("--detector-weights", default=None,
                   help="state dict of the detector (default: torchvision's COCO weights cache)")
    p.add_argument("--download", action=argparse.BooleanOptionalAction, default=False,
                   help="let torchvision download the detector weights when not cached")
    p.add_argument("--score-threshold", type=float, default=0.5, help="detection score cut")
    p.add_argument("--min-size", type=int, default=None,
                   help="short side the detector resizes frames to [px] (default: torchvision's)")
    p.add_argument("--tracker", choices=["deepsort", "iou"], default="deepsort",
                   help="tracker (default: deepsort)")
    p.add_argument("--embedder", choices=["auto", "mobilenet", "histogram"], default="auto",
                   help="Deep SORT appearance embedder (default: auto)")
    p.add_argument("--embedder-weights", default=None, help="MobileNetV2 embedder weights (.pt)")
    depth = p.add_mutually_exclusive_group()
    depth.add_argument("--depth-weights", default=None,
                       help="folder of a transformers depth model (DPT / MiDaS / Depth Anything)")
    depth.add_argument("--depth-maps", default=None,
                       help=".npy float [F, H, W] depth [m] per resampled frame (e.g. rendered)")
    p.add_argument("--depth-output", choices=["inverse", "metric"], default="inverse",
                   help="what the depth model predicts (default: inverse = relative, MiDaS)")
    p.add_argument("--random-weights", action=argparse.BooleanOptionalAction, default=False,
                   help="random detector and depth networks: checks the plumbing only")
    cam = p.add_mutually_exclusive_group()
    cam.add_argument("--intrinsics", default=None, help="K as JSON or a 3x3 text file")
    cam.add_argument("--hfov", type=float, default=90.0,
                     help="horizontal field of view for the default K [deg] (default: 90)")


def _front_end_config(args: argparse.Namespace) -> ExtractConfig:
    """The ``ExtractConfig`` of the flags added by ``_add_front_end_flags``."""
    from raist.perception.config import (
        DepthConfig,
        DetectorConfig,
        ExtractConfig,
        TrackerConfig,
        VideoConfig,
    )

    return ExtractConfig(
        video=VideoConfig(fps=args.fps, height=args.height, width=args.width,
                          clip_len=args.clip_len, stride=args.stride, hfov_deg=args.hfov,
                          max_seconds=args.max_seconds),
        detector=DetectorConfig(arch=args.detector, score_threshold=args.score_threshold,
                                min_size=args.min_size),
        tracker=TrackerConfig(embedder=args.embedder, embedder_weights=args.embedder_weights),
        depth=DepthConfig(output=args.depth_output),
        include_frames=getattr(args, "frames", True),
        include_depth=getattr(args, "store_depth", False),
    )


def _run_extract(args: argparse.Namespace) -> int:
    from raist.perception.errors import PerceptionError
    from raist.perception.extract import (
        build_front_end,
        clips_from_video,
        resolve_intrinsics,
        write_dataset,
    )
    from raist.perception.video import read_video

    cfg = _front_end_config(args)
    try:
        front = build_front_end(cfg, detector_weights=args.detector_weights,
                                allow_download=args.download, random_weights=args.random_weights,
                                tracker=args.tracker, depth_weights=args.depth_weights,
                                depth_maps=args.depth_maps)
        detector, tracker, depth = front.detector, front.tracker, front.depth
        video = read_video(args.video, cfg.video)
        K = resolve_intrinsics(video, cfg, intrinsics_file=args.intrinsics)
        clips = clips_from_video(video, cfg, detector, tracker, depth, K)
    except (PerceptionError, ValueError) as err:
        raise CommandError(str(err)) from None
    info = {"source": "video", "source_video": str(args.video), "fps": args.fps,
            "height": args.height, "width": args.width, "clip_len": args.clip_len,
            "stride": args.stride, "detector": args.detector, "tracker": args.tracker,
            "embedder": getattr(tracker, "embedder_name", None), "depth_units": depth.units,
            "random_weights": args.random_weights, "split": args.split,
            "intrinsics": K.tolist()}
    manifest = write_dataset(clips, args.out, info, split=args.split)
    agents = sum(c.num_agents for c in clips)
    embedder = getattr(tracker, "embedder_name", None)
    print(f"raist extract: {len(clips)} clips, {agents} tracks in all, tracker {args.tracker}"
          + (f" ({embedder} embedder)" if embedder else "")
          + f", depth in {depth.units} units -> {manifest}")
    return 0


# --------------------------------------------------------------------------- simulate


def _add_simulate(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("simulate", help="make a simulated SUMO dataset with causal risk labels")
    p.add_argument("--out", required=True, help="dataset folder (created; a rerun resumes it)")
    p.add_argument("--clips", type=int, default=200, help="clips in the dataset (default: 200)")
    p.add_argument("--seed", type=int, default=0, help="master seed (default: 0)")
    p.add_argument("--mix", default=None,
                   help="template weights, e.g. crossing_vehicle=2,crossing_pedestrian=2,"
                        "parked_vehicle=1,congestion=1,sign=1,red_light=1,go=2")
    p.add_argument("--family", action="append", default=None,
                   help="network family to use (repeatable; default: all)")
    p.add_argument("--test-family", action="append", default=None,
                   help="family held out as the test split (repeatable)")
    p.add_argument("--workers", type=int, default=None,
                   help="simulation processes (default: one per CPU core)")
    p.add_argument("--shard", default="0/1", help="i/n: make only clips with index %% n == i")
    p.add_argument("--render", action=argparse.BooleanOptionalAction, default=True,
                   help="render RGB, depth and instance frames (default: on)")
    p.set_defaults(func=_run_simulate)


def _run_simulate(args: argparse.Namespace) -> int:
    from raist.sim.config import SimConfig, parse_mix
    from raist.sim.generate import SimulationError, generate_dataset

    try:
        i, _, n = args.shard.partition("/")
        shard = (int(i), int(n))
    except ValueError:
        raise CommandError(f"--shard must look like i/n (e.g. 0/4), got {args.shard!r}") from None
    try:
        cfg = SimConfig(out=args.out, clips=args.clips, seed=args.seed,
                        families=tuple(args.family or ()),
                        test_families=tuple(args.test_family or ()),
                        workers=args.workers or len(os.sched_getaffinity(0)), shard=shard,
                        render=args.render)
        if args.mix is not None:
            cfg.mix = parse_mix(args.mix)
        summary = generate_dataset(cfg)
    except (ValueError, SimulationError) as err:
        raise CommandError(str(err)) from None
    print(f"raist simulate: {summary['clips']} clips in {args.out} "
          f"({summary['stop_clips']} Stop/Deviate)")
    for key in ("per_cause", "per_template", "per_class", "stop_clips_with_risk"):
        items = ", ".join(f"{k}={v}" for k, v in summary[key].items())
        print(f"  {key.replace('_', ' ')}: {items}")
    print(f"  labelled risk objects: {summary['risk_objects']} "
          f"(+{summary['risk_groups']} groups; {summary['risk_out_of_view']} out of view)")
    return 0


# --------------------------------------------------------------------------- show


def _add_show(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("show", help="draw a clip: frames, boxes, risk object, bird's-eye view")
    p.add_argument("dataset", metavar="DIR", help="dataset folder (written by raist simulate)")
    p.add_argument("--clip", required=True, help="clip id (see the dataset's manifest.jsonl)")
    p.add_argument("--out", required=True, help="PNG file to write")
    p.add_argument("--frames", type=int, default=4,
                   help="evenly spaced frames to draw; the key frame is added (default: 4)")
    p.set_defaults(func=_run_show)


def _run_show(args: argparse.Namespace) -> int:
    from raist.data.clip import ClipValidationError
    from raist.data.store import ClipStore
    from raist.viz.show import show_clip

    if args.frames < 1:
        raise CommandError(f"--frames must be >= 1, got {args.frames}")
    try:
        store = ClipStore(args.dataset)
    except (FileNotFoundError, ValueError) as err:
        raise CommandError(str(err)) from None
    try:
        clip = store.load(args.clip)
    except KeyError:
        ids = store.ids()
        known = ", ".join(ids[:5]) + (f", ... ({len(ids)} in all)" if len(ids) > 5 else "")
        raise CommandError(f"clip {args.clip!r} is not in {args.dataset}; known ids: "
                           f"{known or 'none'}") from None
    except (FileNotFoundError, ClipValidationError) as err:
        raise CommandError(str(err)) from None
    try:
        path = show_clip(clip, args.out, frames=args.frames)
    except (OSError, ValueError) as err:
        raise CommandError(str(err)) from None
    print(f"raist show: {clip.clip_id} -> {path}")
    return 0


# --------------------------------------------------------------------------- main


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand."""
    parser = argparse.ArgumentParser(
        prog="raist",
        description="Risk-aware driving-scene understanding with spatio-temporal traffic graphs.",
    )
    parser.add_argument("--version", action="version", version=f"raist {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_demo(sub)
    _add_train(sub)
    _add_identify(sub)
    _add_simulate(sub)
    _add_evaluate(sub)
    _add_baseline(sub)
    _add_extract(sub)
    _add_show(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``raist`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except CommandError as err:
        print(f"raist {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"raist {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
