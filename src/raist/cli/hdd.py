"""``raist hdd prepare``: an HDD copy to a clip dataset (``raist.perception.hdd_prepare``)."""

from __future__ import annotations

import argparse
from collections import Counter

from raist.cli.errors import CommandError
from raist.cli.video import add_front_end_flags, front_end_config


def add_hdd(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Declare ``raist hdd`` and its subcommands."""
    p = sub.add_parser("hdd", help="the Honda Research Institute Driving Dataset")
    hdd = p.add_subparsers(dest="hdd_command", required=True, metavar="SUBCOMMAND")
    q = hdd.add_parser("prepare", help="HDD sessions -> clips with labels and matched risk ids")
    q.add_argument("--root", required=True, help="the HDD copy (layout: docs/hdd.md)")
    q.add_argument("--out", required=True, help="dataset folder to write (a rerun resumes it)")
    q.add_argument("--shard", default="0/1", metavar="I/N",
                   help="make the sessions at positions I, I + N, ... (default: 0/1, all)")
    q.add_argument("--quick", action=argparse.BooleanOptionalAction, default=False,
                   help="a plumbing check: at most 2 sessions per split, 60 s of each")
    q.add_argument("--layout", default=None, metavar="FILE.json",
                   help="settings of the copy: HDDLayout / HDDLabelMap fields (docs/hdd.md)")
    q.add_argument("--match-iou", type=float, default=0.5,
                   help="least IoU of an annotated box with a track at its frame (default: 0.5)")
    q.add_argument("--val-sessions", type=int, default=10,
                   help="training sessions held out for validation (default: 10)")
    q.add_argument("--split-seed", type=int, default=0,
                   help="seed of the choice of validation sessions (default: 0)")
    q.add_argument("--max-sessions", type=int, default=None,
                   help="at most this many sessions of each split (default: all)")
    q.add_argument("--grid", action=argparse.BooleanOptionalAction, default=True,
                   help="also cut a clip every --stride frames (default: on)")
    q.add_argument("--detections", default=None, metavar="DIR",
                   help="per-session detection csv files DIR/<session>.csv "
                        "(frame,x1,y1,x2,y2,score,category) used instead of the detector; "
                        "rows scored below --score-threshold are skipped")
    add_front_end_flags(q.add_argument_group("video front end"), depth_maps=False)
    q.set_defaults(func=_run_prepare)


def _shard(text: str) -> tuple[int, int]:
    try:
        i, n = (int(x) for x in text.split("/"))
    except ValueError:
        raise CommandError(f"--shard: expected I/N (e.g. 0/4), got {text!r}") from None
    if not (n >= 1 and 0 <= i < n):
        raise CommandError(f"--shard: expected 0 <= I < N, got {text!r}")
    return i, n


def _run_prepare(args: argparse.Namespace) -> int:
    import dataclasses
    from pathlib import Path

    from raist.data.hdd import DEFAULT_LABELS, DEFAULT_LAYOUT, HDDFormatError
    from raist.data.hdd_settings import load_settings
    from raist.data.risk_match import MatchConfig
    from raist.perception.errors import PerceptionError
    from raist.perception.extract import FrontEnd, build_front_end
    from raist.perception.hdd_prepare import (
        QUICK_MAX_SECONDS,
        QUICK_MAX_SESSIONS,
        HDDPrepareConfig,
        prepare_dataset,
    )

    if not Path(args.root).is_dir():
        raise CommandError(f"--root {args.root}: no such folder; give the folder that holds "
                           "HDD's release (its splits/, camera/, ... folders; docs/hdd.md)")
    shard = _shard(args.shard)
    front_cfg = front_end_config(args)
    max_seconds = args.max_seconds if args.max_seconds is not None else (
        QUICK_MAX_SECONDS if args.quick else None)
    front_cfg = dataclasses.replace(front_cfg, video=dataclasses.replace(front_cfg.video,
                                                                         max_seconds=None))
    try:
        layout, labels = (load_settings(args.layout) if args.layout
                          else (DEFAULT_LAYOUT, DEFAULT_LABELS))
        cfg = HDDPrepareConfig(
            front=front_cfg, profile=args.profile, layout=layout, labels=labels,
            match=MatchConfig(iou_threshold=args.match_iou), val_sessions=args.val_sessions,
            split_seed=args.split_seed, grid_clips=args.grid, max_seconds=max_seconds,
            max_sessions=args.max_sessions if args.max_sessions is not None else (
                QUICK_MAX_SESSIONS if args.quick else None))
    except (HDDFormatError, ValueError) as err:
        raise CommandError(str(err)) from None
    def make_front() -> FrontEnd:
        try:
            return build_front_end(front_cfg, detector_weights=args.detector_weights,
                                   allow_download=args.download,
                                   random_weights=args.random_weights, tracker=args.tracker,
                                   depth_weights=args.depth_weights,
                                   detector=args.detections is None, progress=False)
        except (PerceptionError, ValueError) as err:
            raise CommandError(str(err)) from None

    models = {"detector": front_cfg.detector.arch,
              "detector_weights": None if args.random_weights else (
                  args.detector_weights or "torchvision cache"),
              "detections": args.detections, "tracker": args.tracker,
              "embedder": front_cfg.tracker.embedder,
              "embedder_weights": args.embedder_weights,
              "depth_weights": None if args.random_weights else args.depth_weights,
              "random_weights": args.random_weights}
    try:
        summary = prepare_dataset(args.root, args.out, cfg, make_front, models=models,
                                  shard=shard, detections=args.detections,
                                  intrinsics_file=args.intrinsics)
    except (HDDFormatError, PerceptionError, ValueError, OSError) as err:
        raise CommandError(str(err)) from None
    m = summary.matches
    print(f"raist hdd prepare: {len(summary.made)} sessions made, {len(summary.resumed)} "
          f"resumed, {len(summary.failed)} could not be used; {summary.clips} clips -> "
          f"{summary.manifest}")
    print(f"  risk boxes: {m.get('boxes', 0)} annotated, {m.get('matched', 0)} matched to a "
          f"track (IoU >= {args.match_iou}), {m.get('missed', 0)} without a track "
          f"({m.get('no_track_at_frame', 0)} no track at the frame, "
          f"{m.get('below_threshold', 0)} below the threshold, {m.get('taken', 0)} taken by a "
          "better-overlapping box)")
    if summary.unused:
        kinds = Counter(u.what for u in summary.unused)
        print("  not used (details in " + str(summary.manifest.parent if summary.manifest
                                              else args.out) + "/report*.json): "
              + ", ".join(f"{n} {w}" for w, n in kinds.items()))
        for u in summary.unused[:20]:
            print(f"    {u.what} {u.item}: {u.reason}")
        if len(summary.unused) > 20:
            print(f"    ... and {len(summary.unused) - 20} more")
    return 0
