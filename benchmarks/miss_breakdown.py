"""Where a method misses the risk object of one cause: its hit rate per kind of clip.

For the clips of ``--cause`` that have a risk object, this script reads the named track (top-1,
every clip firing as stored) and groups the clips by what the risk object and the scene look
like, from ``raist.risk.track_features`` and the clip's meta:

- ``present at the key frame``: whether the risk object is still tracked at the key frame (a
  crossing car that held the ego earlier may have left the view by then);
- ``distance``: the risk object's distance from the camera at its last frame (under 15 m,
  15-25 m, 25 m and more);
- ``moving``: its speed in the world frame at its last frame above 1 m/s (undefined for a
  track seen once);
- ``tracks``: how many tracks the clip has (up to 5, 6-9, 10 and more);
- ``intent``: the turn of the ego's route at its junction (``meta.ego_intent``);
- ``queued car named``: among the misses, whether the named track is a vehicle queued in the
  ego's path ahead (``chain_analysis.queued_blockers``), the chain error of that script.

    python benchmarks/miss_breakdown.py --data data/standard-intent-valfam \\
        --split val_family --cause crossing_vehicle \\
        --predictions runs/more/raist-intent-varied-ens6-qr.val_family.jsonl

Each row prints hits / clips and the hit rate. It reads validation splits to choose what to
work on; the buckets are descriptive, not a metric of record (mAcc is ``raist evaluate``'s).
"""

from __future__ import annotations

import argparse
import sys
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from chain_analysis import queued_blockers
from raist.data.clip import Clip
from raist.data.store import ClipStore
from raist.data.vocab import AGENT_CAUSES
from raist.metrics.evaluate import gt_risk_ids
from raist.risk.predictions import RiskPrediction, read_predictions
from raist.risk.track_features import track_features

#: Distance bands of the risk object [m]: (upper bound, label).
DISTANCE_BANDS: tuple[tuple[float, str], ...] = (
    (15.0, "under 15 m"), (25.0, "15-25 m"), (float("inf"), "25 m and more"))
#: Bands of the clip's track count: (upper bound, label).
TRACK_BANDS: tuple[tuple[float, str], ...] = (
    (6, "up to 5"), (10, "6-9"), (float("inf"), "10 and more"))
#: World-frame speed above which the risk object counts as moving [m/s].
MOVING_SPEED = 1.0


def _band(value: float, bands: Sequence[tuple[float, str]]) -> str:
    """The label of the first band whose bound ``value`` is below ("undefined" for NaN)."""
    return next((label for bound, label in bands if value < bound), "undefined")


def clip_buckets(clip: Clip, named: int | None) -> dict[str, str]:
    """{bucket kind: bucket} of one clip with a risk object, ``named`` being the named track."""
    tf = track_features(clip)
    ids = clip.tracks.track_ids.tolist()
    row = ids.index(gt_risk_ids(clip)[0])
    speed = float(tf.column("speed_world")[row])
    out = {
        "present at the key frame": "yes" if tf.column("present_at_key")[row] > 0 else "no",
        "distance": _band(float(tf.column("distance")[row]), DISTANCE_BANDS),
        "moving": ("undefined" if not np.isfinite(speed)
                   else "yes" if speed > MOVING_SPEED else "no"),
        "tracks": _band(len(ids), TRACK_BANDS),
        "intent": str(clip.meta.get("ego_intent", "unknown")),
    }
    if named not in gt_risk_ids(clip):
        out["queued car named"] = "yes" if named in queued_blockers(clip) else "no"
    return out


def breakdown(clips: Sequence[Clip], predictions: Sequence[RiskPrediction], cause: str
              ) -> dict[tuple[str, str], tuple[int, int]]:
    """{(bucket kind, bucket): (hits, clips)} over the clips of ``cause`` with a risk object.

    The "queued car named" kind counts the misses only: (clips with the queued car named, 0)
    for "yes", and so on, its second number being unused.

    Raises:
        ValueError: a clip of the cause has no prediction.
    """
    by_clip = {p.clip_id: p for p in predictions}
    table: dict[tuple[str, str], list[int]] = defaultdict(lambda: [0, 0])
    for clip in clips:
        if clip.labels is None or clip.labels.cause != cause or not gt_risk_ids(clip):
            continue
        pred = by_clip.get(clip.clip_id)
        if pred is None:
            raise ValueError(f"no prediction for clip {clip.clip_id!r}; predict every clip "
                             "of the split")
        named = pred.risk_id if pred.fired else None
        hit = named in gt_risk_ids(clip)
        table[("all", "all")][0] += hit
        table[("all", "all")][1] += 1
        for kind, bucket in clip_buckets(clip, named).items():
            cell = table[(kind, bucket)]
            if kind == "queued car named":
                cell[0] += 1
            else:
                cell[0] += hit
                cell[1] += 1
    return {key: (hits, n) for key, (hits, n) in sorted(table.items())}


def format_breakdown(table: dict[tuple[str, str], tuple[int, int]]) -> str:
    """The table as markdown."""
    lines = ["| kind | bucket | hits / clips | hit rate |", "|---|---|:-:|:-:|"]
    misses = table[("all", "all")][1] - table[("all", "all")][0]
    for (kind, bucket), (hits, n) in table.items():
        if kind == "queued car named":
            lines.append(f"| {kind} (of the {misses} misses) | {bucket} | {hits} | - |")
        else:
            lines.append(f"| {kind} | {bucket} | {hits} / {n} | {100.0 * hits / n:.1f} |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True, help="dataset folder")
    parser.add_argument("--split", default="val")
    parser.add_argument("--cause", default="crossing_vehicle", choices=AGENT_CAUSES)
    parser.add_argument("--predictions", type=Path, required=True,
                        help="a prediction file of the split (one method)")
    args = parser.parse_args(argv)
    try:
        store = ClipStore(args.data)
        clips = [store.load(cid, images=False) for cid in store.ids(args.split)]
        table = breakdown(clips, read_predictions(args.predictions), args.cause)
    except (OSError, ValueError, KeyError) as err:
        print(f"miss_breakdown: {err}", file=sys.stderr)
        return 2
    if not table:
        print(f"miss_breakdown: the {args.split} split has no {args.cause} clip with a risk "
              "object", file=sys.stderr)
        return 2
    print(f"{args.predictions} on {args.split}, {args.cause}\n")
    print(format_breakdown(table))
    return 0


if __name__ == "__main__":
    sys.exit(main())
