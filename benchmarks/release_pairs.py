"""Who waits for whom in the simulator's branches: the pairs a learned queue release would learn.

Each counterfactual branch of a clip records how far every other candidate vehicle drove from
the fork frame F to the key frame K, and the unchanged world the same
(``meta["counterfactual"]["branches"][i]["moved"]`` and ``["factual_moved"]``,
``docs/dataset.md``). A vehicle k that stood (drove less than ``--stood`` metres from F to K in
the unchanged world) is *released* by agent j when, in the branch that removed j alone, it
drove at least ``--release`` metres farther. Per cause of the Stop clips, this prints how many
vehicles stood, the share that some single removal releases, and the share of those whose
releaser is one of the clip's risk objects (a chain: the risk object holds the vehicle that
holds the ego). Datasets simulated before these records existed have none and are refused.

    python benchmarks/release_pairs.py --data data/moves
"""

from __future__ import annotations

import argparse
import statistics
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from raist.data.clip import Clip
from raist.data.store import ClipStore
from raist.data.vocab import AGENT_CAUSES
from raist.risk.release import has_records, release_label


def released_pairs(meta: dict[str, Any], *, stood: float = 1.0,
                   release: float = 1.0) -> dict[str, list[str]]:
    """For every vehicle that stood from F to K: the SUMO ids whose removal alone released it.

    Empty when the clip has no branch records (no counterfactual search, or an older dataset).
    """
    if not has_records(meta):
        return {}
    cf = meta["counterfactual"]
    factual = cf["factual_moved"]
    out: dict[str, list[str]] = {k: [] for k, metres in factual.items() if metres < stood}
    for branch in cf.get("branches", []):
        if len(branch["removed"]) != 1:
            continue
        (j,) = branch["removed"]
        for k in branch.get("moved", {}):
            if k in out and release_label(branch["moved"], factual, k, release) == 1:
                out[k].append(j)
    return out


def summarise(clips: Sequence[Clip], *, stood: float, release: float) -> dict[str, list[int]]:
    """Per cause: [clips with records, stood vehicles, released, released by a risk object]."""
    table: dict[str, list[int]] = {}
    for clip in clips:
        if clip.labels is None or clip.labels.cause not in AGENT_CAUSES or not has_records(
                clip.meta):
            continue
        pairs = released_pairs(clip.meta, stood=stood, release=release)
        risk = set(clip.meta.get("risk_sumo_ids", []))
        row = table.setdefault(clip.labels.cause, [0, 0, 0, 0])
        row[0] += 1
        row[1] += len(pairs)
        row[2] += sum(bool(by) for by in pairs.values())
        row[3] += sum(bool(set(by) & risk) for by in pairs.values())
    return table


def _share(k: int, of: int) -> str:
    return f"{k} ({100 * k / of:.0f} %)" if of else str(k)


def main(argv: Sequence[str] | None = None) -> int:
    """Print the table (module docstring)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", type=Path, required=True)
    p.add_argument("--split", nargs="+", default=None, help="split(s) (default: every clip)")
    p.add_argument("--stood", type=float, default=1.0,
                   help="a vehicle stood when it drove less than this from F to K [m]")
    p.add_argument("--release", type=float, default=1.0,
                   help="released: at least this much farther in the branch [m]")
    args = p.parse_args(argv)
    store = ClipStore(args.data)
    ids = (store.ids() if args.split is None
           else [i for split in args.split for i in store.ids(split)])
    clips = [store.load(i, images=False) for i in ids]
    table = summarise(clips, stood=args.stood, release=args.release)
    window = [c.key_frame - int(c.meta["counterfactual"]["fork_frame"]) for c in clips
              if c.labels is not None and c.labels.cause in AGENT_CAUSES
              and has_records(c.meta) and "fork_frame" in c.meta["counterfactual"]]
    if not table:
        print(f"release_pairs: no Stop clip of {args.data} has branch records (moved, "
              "factual_moved); simulate it again with this version of raist", file=sys.stderr)
        return 2
    print(f"Stop clips of {args.data} with an agent cause; stood: < {args.stood:g} m from F to "
          f"K; released: >= {args.release:g} m farther without one agent\n")
    if window:
        print(f"F to K: {statistics.median(window):g} frames at the median, {min(window)} to "
              f"{max(window)}\n")
    print("| cause | clips | vehicles that stood | released by some removal "
          "| released by a risk object |")
    print("|---|:-:|:-:|:-:|:-:|")
    for cause, (n, stood_n, rel, by_risk) in sorted(table.items()):
        print(f"| {cause} | {n} | {stood_n} | {_share(rel, stood_n)} "
              f"| {_share(by_risk, stood_n)} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
