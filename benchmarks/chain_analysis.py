"""Chains of interactions: who each method names when a stopped car queues ahead of the ego.

In a crossing-vehicle clip the ego often waits behind a car that waits for the crossing one.
The label is the root of the chain (removing the crossing car frees the queued car and the ego,
removing the queued car does not), while the queued car is the nearest agent in the ego's path.
This script finds the clips of a cause that have such a *queued blocker* (a vehicle that is not
a risk object, present at the key frame, within ``--lane`` metres of the ego's straight path,
closer than ``--ahead`` metres and slower than ``--still`` m/s in the world frame;
``raist.risk.track_features``) and reports, per method, how often it names the true risk
object (top-1 track id) and how often it names the blocker, on the clips with and without one.

    python benchmarks/chain_analysis.py --data data/standard --split test \
        --predictions runs/standard/range.test.jsonl runs/standard/raist-cf-s1.test.jsonl

``--head-weight W`` first blends the scores of predictions that kept the parts of a removal-head
blend again at W (``raist.risk.intervention.reblend``; 0: masking alone), so that one file shows
what masking and the head each name.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from raist.data.clip import Clip
from raist.data.store import ClipStore
from raist.data.vocab import AGENT_CAUSES, CATEGORIES
from raist.io import atomic_write
from raist.metrics.evaluate import gt_risk_ids
from raist.risk.intervention import reblend
from raist.risk.predictions import RiskPrediction, read_predictions
from raist.risk.track_features import stopped_in_path

#: Category indices of motor vehicles (car, motorcycle, bus, truck).
VEHICLES = frozenset(CATEGORIES.index(c) for c in ("car", "motorcycle", "bus", "truck"))


def queued_blockers(clip: Clip, *, lane: float = 2.0, ahead: float = 15.0,
                    still: float = 1.0) -> list[int]:
    """Track ids of the clip's non-risk vehicles that stand in the ego's path just ahead."""
    risk = set(gt_risk_ids(clip))
    ids = clip.tracks.track_ids.tolist()
    rows = stopped_in_path(clip, lane=lane, ahead=ahead, still=still, categories=VEHICLES)
    return [ids[row] for row in rows if ids[row] not in risk]


def chain_clips(clips: Sequence[Clip], **blocker: float) -> list[str]:
    """Ids of the Stop clips with an agent cause and a queued blocker (a chain's root is the
    risk object), in order."""
    return [c.clip_id for c in clips
            if c.labels is not None and c.labels.cause in AGENT_CAUSES and gt_risk_ids(c)
            and queued_blockers(c, **blocker)]


def analyse(clips: Sequence[Clip], predictions: Sequence[RiskPrediction], cause: str,
            **blocker: float) -> tuple[dict[str, dict[str, float]], int, int]:
    """Per method: named-risk and named-blocker rates on the clips of ``cause`` with a blocker,
    and the named-risk rate on those without; with the two clip counts."""
    of_cause = [c for c in clips if c.labels is not None and c.labels.cause == cause
                and gt_risk_ids(c)]
    blockers = {c.clip_id: queued_blockers(c, **blocker) for c in of_cause}
    by_method: dict[str, dict[str, RiskPrediction]] = {}
    for p in predictions:
        by_method.setdefault(p.method, {})[p.clip_id] = p
    chain = [c for c in of_cause if blockers[c.clip_id]]
    plain = [c for c in of_cause if not blockers[c.clip_id]]

    def named(preds: dict[str, RiskPrediction], group: Sequence[Clip],
              ids_of: Callable[[Clip], Sequence[int]]) -> float:
        hits = [preds[c.clip_id].risk_id in ids_of(c) for c in group if c.clip_id in preds]
        return 100.0 * float(np.mean(hits)) if hits else float("nan")

    def blockers_of(c: Clip) -> Sequence[int]:
        return blockers[c.clip_id]

    table: dict[str, dict[str, float]] = {}
    for method, preds in by_method.items():
        table[method] = {
            "risk_with_blocker": named(preds, chain, gt_risk_ids),
            "blocker_with_blocker": named(preds, chain, blockers_of),
            "risk_without_blocker": named(preds, plain, gt_risk_ids),
        }
    return table, len(chain), len(plain)


def main(argv: Sequence[str] | None = None) -> int:
    """Print the table (module docstring)."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", type=Path, required=True)
    p.add_argument("--split", nargs="+", default=["test"], help="split(s) of --data")
    p.add_argument("--predictions", type=Path, nargs="+", default=[])
    p.add_argument("--write-ids", type=Path, default=None, metavar="FILE",
                   help="write the ids of the split's clips with a chain (a Stop clip with an "
                        "agent cause and a queued blocker), one per line, instead of the table "
                        "(e.g. for benchmarks/add_training_clips.py --extra-ids)")
    p.add_argument("--head-weight", type=float, default=None, metavar="W",
                   help="blend the removal-head parts of the predictions again at W first "
                        "(0: masking alone, 1: the head alone; default: as written)")
    p.add_argument("--cause", default="crossing_vehicle")
    p.add_argument("--lane", type=float, default=2.0, help="half width of the path [m]")
    p.add_argument("--ahead", type=float, default=15.0, help="at most this far ahead [m]")
    p.add_argument("--still", type=float, default=1.0, help="slower than this [m/s]")
    args = p.parse_args(argv)
    store = ClipStore(args.data)
    clips = [store.load(i, images=False) for split in args.split for i in store.ids(split)]
    split = "+".join(args.split)
    if args.write_ids is not None:
        ids = chain_clips(clips, lane=args.lane, ahead=args.ahead, still=args.still)
        with atomic_write(args.write_ids, "w") as f:
            f.write("".join(f"{cid}\n" for cid in ids))
        print(f"{len(ids)} of {len(clips)} clips of {split} have a chain -> {args.write_ids}")
        return 0
    if not args.predictions:
        p.error("give --predictions (the table) or --write-ids")
    preds = [q for path in args.predictions for q in read_predictions(path)]
    if args.head_weight is not None:
        if not 0.0 <= args.head_weight <= 1.0:
            p.error(f"--head-weight must be in [0, 1], got {args.head_weight}")
        preds = reblend(clips, [q for q in preds if q.clip_id in {c.clip_id for c in clips}],
                        args.head_weight)
    table, n_chain, n_plain = analyse(clips, preds, args.cause, lane=args.lane,
                                      ahead=args.ahead, still=args.still)
    print(f"{args.cause} clips of {split}: {n_chain} with a queued blocker "
          f"(|x| < {args.lane:g} m, 0 < z < {args.ahead:g} m, world speed < {args.still:g} "
          f"m/s), {n_plain} without\n")
    print("| Method | names the risk object (with blocker) | names the blocker (with blocker) "
          "| names the risk object (without) |")
    print("|---|:-:|:-:|:-:|")
    for method, row in table.items():
        print(f"| {method} | {row['risk_with_blocker']:.1f} | {row['blocker_with_blocker']:.1f} "
              f"| {row['risk_without_blocker']:.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
