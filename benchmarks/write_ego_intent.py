"""A simulated dataset with each clip's route intent in its meta, for runs made before it was.

``raist simulate`` writes ``meta.ego_intent`` (``raist.data.intent``): the turn of the ego's
route at its junction, "left", "right" or "straight", which a navigation system knows however
far the junction still is. Datasets simulated before it lack it, and ``clip_intent`` then falls
back to the tactical-behaviour label, which says "cruising" (so "straight") whenever the ego is
more than 35 m before the junction, also where its route turns there. This script writes a
copy of such a dataset whose clips carry the intent, computed exactly as the simulator does
(``raist.sim.labels.route_intent``) from each clip's ``meta.route``, ``meta.junction`` and the
network files of the dataset. The networks, the feature caches (whose entries depend on the
frames and tracks only, so they stay valid) and the manifest and splits are hard-linked; each
clip is rewritten once, atomically, so an interrupted run resumes where it stopped.

    python benchmarks/write_ego_intent.py --data data/standard --out data/standard-intent
"""

from __future__ import annotations

import argparse
import collections
import sys
from collections.abc import Sequence
from pathlib import Path

from tqdm.auto import tqdm

from raist.data.clipfile import load_clip, save_clip
from raist.data.intent import intent_from_goal
from raist.data.store import ClipStore, all_manifests
from raist.io import link_or_copy
from raist.sim.labels import junction_edges, route_intent
from raist.sim.netinfo import NetInfo

#: Files of a dataset folder linked as they are, beside its manifests.
TOP_FILES = ("dataset.json", "splits.json")


def write(data: Path, out: Path, *, progress: bool = True) -> collections.Counter[tuple[str, str]]:
    """Write the copy (module docstring); count (label's intent, route's intent) per clip.

    Raises:
        ValueError: ``out`` is ``data``, a clip without ``meta.route``, ``meta.junction`` or
            ``meta.network`` (not a simulated clip), or a network file that is missing.
    """
    if out.resolve() == data.resolve():
        raise ValueError(f"--out {out} must be a new folder, not --data")
    store = ClipStore(data)
    for name in TOP_FILES:
        if (data / name).is_file():
            link_or_copy(data / name, out / name)
    for manifest in all_manifests(data):  # one, or one per shard of a sharded run
        link_or_copy(manifest, out / manifest.relative_to(data))
    for sub in ("networks", "features"):
        if (data / sub).is_dir():
            for src in (data / sub).rglob("*"):
                if src.is_file():
                    link_or_copy(src, out / src.relative_to(data))
    nets: dict[str, NetInfo] = {}
    counts: collections.Counter[tuple[str, str]] = collections.Counter()
    rows = store.entries()
    for row in tqdm(rows, desc="clips", unit="clip", disable=not progress):
        target = out / row["path"]
        done = target.is_file()
        clip = load_clip(target if done else data / row["path"], images=not done)
        meta = clip.meta
        missing = [k for k in ("route", "junction", "network") if k not in meta]
        if missing:
            raise ValueError(f"clip {clip.clip_id}: meta has no {missing}; only clips of "
                             "`raist simulate` carry the route this script reads")
        if meta["network"] not in nets:
            path = data / "networks" / f"{meta['network']}.net.xml"
            if not path.is_file():
                raise ValueError(f"{path} is missing: the dataset's networks/ folder must "
                                 "hold the network of every clip")
            nets[meta["network"]] = NetInfo.load_cached(path)
        net = nets[meta["network"]]
        intent = route_intent(net, *junction_edges(meta["route"], meta["junction"], net))
        if not done:
            meta["ego_intent"] = intent
            save_clip(clip, target)
        label = intent_from_goal(clip.labels.goal) if clip.labels is not None else "none"
        counts[(label, intent)] += 1
    return counts


def main(argv: Sequence[str] | None = None) -> int:
    """Write the copy and print how often the route's intent differs from the label's."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", type=Path, required=True, help="a dataset of raist simulate")
    p.add_argument("--out", type=Path, required=True, help="the new dataset folder")
    args = p.parse_args(argv)
    try:
        counts = write(args.data, args.out)
    except (ValueError, FileNotFoundError) as err:
        print(f"write_ego_intent: {err}", file=sys.stderr)
        return 2
    total = sum(counts.values())
    differ = sum(n for (label, route), n in counts.items() if label != route)
    print(f"{total} clips -> {args.out}; the route's intent differs from the label's in "
          f"{differ}:")
    for (label, route), n in sorted(counts.items()):
        print(f"  label {label:8s} route {route:8s} {n}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
