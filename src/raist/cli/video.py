"""``raist extract`` and the video front-end flags shared with ``raist identify --video``."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from raist.cli.errors import CommandError

if TYPE_CHECKING:
    from raist.perception.config import ExtractConfig


def add_extract(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Declare ``raist extract``."""
    p = sub.add_parser("extract", help="video -> detect, track, depth, 3-D -> clips on disk")
    p.add_argument("--video", required=True, help="input video (any container FFmpeg reads)")
    p.add_argument("--out", required=True, help="output dataset folder")
    p.add_argument("--split", default="test", help="split name recorded per clip (default: test)")
    add_front_end_flags(p)
    p.add_argument("--frames", action=argparse.BooleanOptionalAction, default=True,
                   help="store the frames in the clips")
    p.add_argument("--store-depth", action=argparse.BooleanOptionalAction, default=False,
                   help="store the depth maps in the clips")
    p.set_defaults(func=_run_extract)


def add_front_end_flags(p: argparse.ArgumentParser | argparse._ArgumentGroup, *,
                        depth_maps: bool = True) -> None:
    """Flags of the video front end (profile, decoding, detector, tracker, depth, camera).

    Flags left out keep the value of ``--profile`` (``raist.perception.config.profile_config``).
    """
    p.add_argument("--profile", choices=["accurate", "cpu"], default="accurate",
                   help="front-end settings: 'accurate' (ResNet-50 Faster R-CNN at 800 px, "
                        "DPT-Hybrid-sized depth at 384 px, MobileNetV2 embedder on 224 px crops;"
                        " default) or 'cpu' (MobileNetV3 Faster R-CNN at 320 px, "
                        "Depth-Anything-V2-Small at 196 x 350, embedder on 128 px crops)")
    p.add_argument("--fps", type=float, default=3.0, help="sampling rate [frames/s] (default: 3)")
    p.add_argument("--height", type=int, default=200, help="frame height [px] (default: 200)")
    p.add_argument("--width", type=int, default=356, help="frame width [px] (default: 356)")
    p.add_argument("--clip-len", type=int, default=20, help="frames per clip T (default: 20)")
    p.add_argument("--stride", type=int, default=20, help="frames between clips (default: 20)")
    p.add_argument("--max-seconds", type=float, default=None, help="decode at most this many s")
    p.add_argument("--detector", choices=["mobilenet", "mobilenet320", "resnet50"], default=None,
                   help="Faster R-CNN backbone (default: the profile's: resnet50 / mobilenet320)")
    p.add_argument("--detector-weights", default=None,
                   help="state dict of the detector (default: torchvision's COCO weights cache)")
    p.add_argument("--download", action=argparse.BooleanOptionalAction, default=False,
                   help="let torchvision download the detector weights when not cached")
    p.add_argument("--score-threshold", type=float, default=None,
                   help="detection score cut (default: 0.5)")
    p.add_argument("--min-size", type=int, default=None,
                   help="short side the detector resizes frames to [px] (default: torchvision's)")
    p.add_argument("--tracker", choices=["deepsort", "iou"], default="deepsort",
                   help="tracker (default: deepsort)")
    p.add_argument("--embedder", choices=["auto", "mobilenet", "histogram"], default=None,
                   help="Deep SORT appearance embedder (default: the profile's: auto / "
                        "mobilenet)")
    p.add_argument("--embedder-weights", default=None, help="MobileNetV2 embedder weights (.pt)")
    p.add_argument("--embedder-size", type=int, default=None,
                   help="side of the embedder's square crops [px] (default: 224 / 128)")
    depth = p.add_mutually_exclusive_group() if depth_maps else p
    depth.add_argument("--depth-weights", default=None,
                       help="folder of a transformers depth model (DPT / MiDaS / Depth Anything)")
    if depth_maps:
        depth.add_argument("--depth-maps", default=None,
                           help=".npy float [F, H, W] depth [m] per resampled frame (e.g. "
                                "rendered)")
    p.add_argument("--depth-output", choices=["inverse", "metric"], default=None,
                   help="what the depth model predicts (default: inverse = relative, MiDaS)")
    p.add_argument("--random-weights", action=argparse.BooleanOptionalAction, default=False,
                   help="random detector and depth networks: checks the plumbing only")
    p.add_argument("--device", default=None,
                   help="torch device of the detector and the depth network, e.g. cuda "
                        "(default: cpu)")
    cam = p.add_mutually_exclusive_group()
    cam.add_argument("--intrinsics", default=None, help="K as JSON or a 3x3 text file")
    cam.add_argument("--hfov", type=float, default=90.0,
                     help="horizontal field of view for the default K [deg] (default: 90)")


def _check_device(device: str) -> None:
    """Raise ``CommandError`` unless ``device`` names a torch device this machine has."""
    import torch

    try:
        named = torch.device(device)
    except (RuntimeError, ValueError):
        raise CommandError(f"--device {device!r} is not a torch device; use e.g. cpu, cuda or "
                           "cuda:1") from None
    if named.type == "cuda" and not torch.cuda.is_available():
        raise CommandError(f"--device {device!r}: no CUDA GPU is available here; use --device "
                           "cpu")
    if named.type == "cuda" and named.index is not None:
        count = torch.cuda.device_count()
        if named.index >= count:
            raise CommandError(f"--device {device!r}: this machine has {count} CUDA GPU(s), "
                               f"cuda:0 to cuda:{count - 1}")


def _check_read_flags(args: argparse.Namespace) -> None:
    """Raise ``CommandError`` for a front-end flag that the other flags leave unread."""
    embedder = [flag for flag, value in (
        ("--embedder", args.embedder), ("--embedder-weights", args.embedder_weights),
        ("--embedder-size", args.embedder_size)) if value is not None]
    if args.tracker == "iou" and embedder:
        raise CommandError(f"{', '.join(embedder)}: the appearance embedder is Deep SORT's, "
                           "and --tracker iou matches boxes alone; leave them out or use "
                           "--tracker deepsort")
    if args.embedder == "histogram" and args.embedder_weights is not None:
        raise CommandError("--embedder-weights are the MobileNetV2 embedder's, and --embedder "
                           "histogram reads none; leave them out or use --embedder mobilenet")
    if getattr(args, "depth_maps", None) is not None and args.depth_output is not None:
        raise CommandError(f"--depth-output {args.depth_output} says what a depth network "
                           "predicts, and --depth-maps are given depths in metres; leave it out")


def front_end_config(args: argparse.Namespace) -> ExtractConfig:
    """The ``ExtractConfig`` of the flags added by ``add_front_end_flags``."""
    import dataclasses

    from raist.perception.config import VideoConfig, profile_config, replace_nested

    _check_read_flags(args)
    base = profile_config(args.profile)
    try:
        video = VideoConfig(fps=args.fps, height=args.height, width=args.width,
                            clip_len=args.clip_len, stride=args.stride, hfov_deg=args.hfov,
                            max_seconds=args.max_seconds)
    except ValueError as err:
        raise CommandError(str(err)) from None
    if args.device is not None:
        _check_device(args.device)
    if args.intrinsics is not None:  # a bad file is named before the video is decoded
        from raist.perception.errors import IntrinsicsError
        from raist.perception.video import read_intrinsics

        try:
            read_intrinsics(args.intrinsics)
        except IntrinsicsError as err:
            raise CommandError(str(err)) from None
    try:
        cfg = replace_nested(
            base,
            detector={"arch": args.detector, "score_threshold": args.score_threshold,
                      "min_size": args.min_size, "device": args.device},
            tracker={"embedder": args.embedder, "embedder_weights": args.embedder_weights,
                     "embedder_size": args.embedder_size},
            depth={"output": args.depth_output, "device": args.device})
    except ValueError as err:
        raise CommandError(str(err)) from None
    return dataclasses.replace(cfg, video=video, include_frames=getattr(args, "frames", True),
                               include_depth=getattr(args, "store_depth", False))


def _run_extract(args: argparse.Namespace) -> int:
    from raist.io import error_message
    from raist.perception.errors import PerceptionError
    from raist.perception.extract import (
        build_front_end,
        check_dataset_folder,
        clips_from_video,
        resolve_intrinsics,
        write_dataset,
    )
    from raist.perception.video import read_video

    cfg = front_end_config(args)
    try:
        check_dataset_folder(args.out)  # before the work, which may take hours
    except ValueError as err:
        raise CommandError(f"--out: {err}") from None
    except OSError as err:
        raise CommandError(f"--out: {error_message(err)}") from None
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
            "stride": args.stride, "profile": args.profile, "detector": cfg.detector.arch,
            "tracker": args.tracker,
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
