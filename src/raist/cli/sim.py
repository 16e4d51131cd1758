"""``raist simulate`` and ``raist show``."""

from __future__ import annotations

import argparse
import os
from typing import Any

from raist.cli.errors import CommandError


def add_simulate(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Declare ``raist simulate``."""
    from raist.sim.network import DEFAULT_FAMILIES, FAMILIES

    p = sub.add_parser("simulate", help="make a simulated SUMO dataset with causal risk labels")
    p.add_argument("--out", required=True, help="dataset folder (created; a rerun resumes it)")
    p.add_argument("--preset", choices=("demo", "standard", "large"), default=None,
                   help="settings of a named benchmark (see docs/dataset.md): demo (1000 clips, "
                        "the data of raist demo), standard (the benchmark of record), large "
                        "(for --shard i/n on many machines); the flags below override it")
    p.add_argument("--clips", type=int, default=None,
                   help="clips in the dataset (default: 200, or the preset's)")
    p.add_argument("--seed", type=int, default=None, help="master seed (default: 0, or the "
                                                          "preset's)")
    p.add_argument("--networks-per-family", type=int, default=None,
                   help="distinct road networks per family (default: 16, or the preset's)")
    p.add_argument("--test-networks-per-family", type=int, default=None,
                   help="networks of each non-test family held out for the test split "
                        "(default: 0, or the preset's)")
    p.add_argument("--mix", default=None,
                   help="template weights, e.g. crossing_vehicle=2,crossing_pedestrian=2,"
                        "parked_vehicle=1,congestion=1,sign=1,red_light=1,go=2")
    p.add_argument("--family", action="append", default=None,
                   help=f"network family to use (repeatable; one of {', '.join(FAMILIES)}; "
                        f"default: {', '.join(DEFAULT_FAMILIES)}; 'varied' randomises the layout "
                        "and 'town' has short blocks for validation; both are drawn only "
                        "when named)")
    p.add_argument("--test-family", action="append", default=None,
                   help="family held out as the test split (repeatable)")
    p.add_argument("--workers", type=int, default=None,
                   help="simulation processes (default: one per CPU core)")
    p.add_argument("--shard", default="0/1", help="i/n: make only clips with index %% n == i")
    p.add_argument("--render", action=argparse.BooleanOptionalAction, default=True,
                   help="render RGB, depth and instance frames (default: on)")
    p.add_argument("--queued-lead", type=float, default=None, metavar="P",
                   help="share of crossing_vehicle clips where a car ahead of the ego meets the "
                        "crossing traffic first and the ego queues behind it, a chain whose root "
                        "is the crossing vehicle (default: 0)")
    p.set_defaults(func=_run_simulate)


def _run_simulate(args: argparse.Namespace) -> int:
    from raist.sim.config import SimConfig, parse_mix, preset_config
    from raist.sim.generate import SimulationError, generate_dataset

    try:
        i, _, n = args.shard.partition("/")
        shard = (int(i), int(n))
    except ValueError:
        raise CommandError(f"--shard must look like i/n (e.g. 0/4), got {args.shard!r}") from None
    fields: dict[str, Any] = {
        "out": args.out, "workers": args.workers or len(os.sched_getaffinity(0)),
        "shard": shard, "render": args.render}
    for name in ("clips", "seed", "networks_per_family", "test_networks_per_family",
                 "queued_lead"):
        if getattr(args, name) is not None:
            fields[name] = getattr(args, name)
    if args.family is not None:
        fields["families"] = tuple(args.family)
    if args.test_family is not None:
        fields["test_families"] = tuple(args.test_family)
    try:
        if args.mix is not None:
            fields["mix"] = parse_mix(args.mix)
        cfg = (preset_config(args.preset, **fields) if args.preset
               else SimConfig(**fields))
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


def add_merge_shards(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Declare ``raist merge-shards``."""
    p = sub.add_parser("merge-shards",
                       help="merge the shards of a simulated dataset and write its splits")
    p.add_argument("dataset", metavar="DIR",
                   help="dataset folder (on a shared file system, the one every shard wrote to)")
    p.add_argument("sources", metavar="SRC", nargs="*",
                   help="shard folders made on other machines, copied into DIR")
    p.set_defaults(func=_run_merge_shards)


def _run_merge_shards(args: argparse.Namespace) -> int:
    from raist.sim.generate import SimulationError
    from raist.sim.merge import merge_shards

    try:
        summary = merge_shards(args.dataset, args.sources)
    except (OSError, ValueError, SimulationError) as err:
        raise CommandError(str(err)) from None
    print(f"raist merge-shards: {summary['clips']} clips from {summary['shards']} manifest(s) "
          f"in {args.dataset} ({summary['copied']} files copied); splits.json written")
    return 0


# --------------------------------------------------------------------------- show


def add_show(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Declare ``raist show``."""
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
