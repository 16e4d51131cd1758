"""Probe candidate cues with the per-track classifier before a network is trained on them.

Training three RAIST seeds costs half an hour on 2 CPU cores; the supervised track reference
(``raist.risk.supervised``, a gradient-boosted classifier on ``raist.risk.track_features``)
fits in seconds. This script fits the reference's per-track classifier as the reference does
(every track of every labelled training clip, its settings, the number of boosting iterations
with the best top-1 on ``--val-split``), with and without a group of candidate cues appended
to the track features, and reports its top-1 accuracy per cause (the share of a cause's clips
whose most probable track is a risk object; with the simulator's exact boxes, mAcc of a method
that always fires) on the splits given. A group that does not lift the classifier is unlikely
to lift a network that already reads the same tracks.

Groups:

- ``chain``: for each track, the stopped agents in the ego's path nearer to the ego than it
  (count, how much nearer the nearest is, its lateral gap, the distance to the one just
  before it), the agents moving across within 30 m of it, the stopped path agents beyond it,
  and whether it is itself a stopped path agent: who stands in a queue, and what is ahead;
- ``stood``: how long the track has stood still up to its last sighting (frame-to-frame world
  speed under 1 m/s), whether it has stood since it was first seen, and its highest speed
  before: the order of arrival at an all-way stop.

    python benchmarks/track_cue_probe.py --data data/standard-valfam \
        --splits val val_family --groups chain stood
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from raist.data.clip import Clip
from raist.data.store import ClipStore
from raist.data.vocab import AGENT_CAUSES
from raist.risk import track_features as tf
from raist.risk.supervised import risk_track_ids
from raist.risk.trees import TreeEnsemble

COL = {name: k for k, name in enumerate(tf.FEATURE_NAMES)}
#: Slower than this counts as standing [m/s].
STILL = 1.0
#: Lateral speed above which an agent moves across the ego's axes [m/s].
ACROSS = 1.5
#: Radius of the agents moving across that a track counts [m].
NEAR = 30.0


def chain_cues(clip: Clip, values: np.ndarray) -> np.ndarray:
    """The ``chain`` group (module docstring): float64 [N, 8], NaN where undefined."""
    del clip
    x, z = values[:, COL["x_key"]], values[:, COL["z_key"]]
    speed = np.nan_to_num(values[:, COL["speed_world"]], nan=0.0)
    offset = np.nan_to_num(values[:, COL["path_offset_key"]], nan=np.inf)
    known = np.isfinite(z)
    in_path = known & (np.abs(offset) < tf.LANE_HALF_WIDTH) & (np.nan_to_num(z) > 0)
    queued = in_path & (speed < STILL)
    across = known & (np.abs(np.nan_to_num(values[:, COL["vx_world"]])) > ACROSS)
    out = np.full((len(values), 8), np.nan)
    for i in np.flatnonzero(known):
        others = np.arange(len(values)) != i
        before = np.flatnonzero(queued & others & (z < z[i]))
        out[i, 0] = before.size
        if before.size:
            first, last = before[np.argmin(z[before])], before[np.argmax(z[before])]
            out[i, 1], out[i, 2] = z[i] - z[first], abs(x[i] - x[first])
            out[i, 3] = np.hypot(x[i] - x[last], z[i] - z[last])
        gap = np.hypot(x - x[i], z - z[i])
        crossing = np.flatnonzero(across & others & (z > z[i] - 2.0) & (gap < NEAR))
        out[i, 4] = crossing.size
        out[i, 5] = gap[crossing].min() if crossing.size else np.nan
        out[i, 6] = np.sum(queued & others & (z > z[i]))
        out[i, 7] = float(queued[i])
    return out


def stood_cues(clip: Clip, values: np.ndarray) -> np.ndarray:
    """The ``stood`` group (module docstring): float64 [N, 3], NaN where undefined."""
    del values
    tr, kf = clip.tracks, clip.key_frame
    dt = tf.frame_interval(clip)
    poses = tf.ego_poses(clip)
    xz = tr.position[:, :, [0, 2]].astype(np.float64)
    if poses is not None:
        xz = tf.camera_to_key_axes(xz, poses, kf, tf.CAMERA_FORWARD)
    out = np.full((tr.num_agents, 3), np.nan)
    for n in range(tr.num_agents):
        seen = np.flatnonzero(tr.present[n])
        seen = seen[seen <= kf]
        if seen.size < 2:
            continue
        step = np.linalg.norm(np.diff(xz[n, seen], axis=0), axis=1) / (np.diff(seen) * dt)
        moving = np.flatnonzero(step >= STILL)
        if moving.size == 0:
            out[n] = [(seen[-1] - seen[0]) * dt, 1.0, 0.0]
        else:
            out[n] = [(seen[-1] - seen[moving[-1] + 1]) * dt, 0.0, float(step[moving].max())]
    return out


GROUPS: dict[str, Callable[[Clip, np.ndarray], np.ndarray]] = {
    "chain": chain_cues, "stood": stood_cues,
}

#: One clip's rows: its cause (None: not a Stop clip with a risk object), the risk flag of each
#: track, and its cue arrays by group ("base": ``raist.risk.track_features``).
Row = tuple[str | None, np.ndarray, dict[str, np.ndarray]]


def rows_of(clips: Sequence[Clip], groups: Sequence[str]) -> list[Row]:
    """Per labelled clip with agents: its cause (None unless a Stop clip with a risk object),
    which tracks are risk objects, and the base features with each group's cues."""
    out = []
    for clip in clips:
        if clip.labels is None or clip.num_agents == 0:
            continue
        risk = risk_track_ids(clip)
        values = tf.track_features(clip).values
        cues = {"base": values, **{g: GROUPS[g](clip, values) for g in groups}}
        cause = clip.labels.cause if clip.labels.is_stop and risk else None
        out.append((cause, np.isin(clip.tracks.track_ids, sorted(risk)), cues))
    return out


def top1(train: list[Row], val: list[Row], evaluated: dict[str, list[Row]],
         group: str | None) -> dict[str, dict[str, float]]:
    """Top-1 (%) per split and cause of the reference's classifier on base [+ group] cues."""
    from raist.risk.supervised import SupervisedTracksConfig, _fit_trees  # the reference's

    def design(cues: dict[str, np.ndarray]) -> np.ndarray:
        return np.hstack([cues["base"]] + ([cues[group]] if group else []))

    def scores(trees: TreeEnsemble, rows: list[Row]) -> dict[str, float]:
        hits: dict[str, list[bool]] = {}
        for cause, flags, cues in rows:
            if cause is not None:
                hits.setdefault(cause, []).append(
                    bool(flags[int(np.argmax(trees.predict_proba(design(cues))))]))
        return {c: 100.0 * float(np.mean(h)) for c, h in hits.items()}

    cfg = SupervisedTracksConfig()
    full = _fit_trees(np.concatenate([design(c) for _, _, c in train]),
                      np.concatenate([f for _, f, _ in train]), cfg)

    def val_top1(k: int) -> float:
        hits = [bool(f[int(np.argmax(full.head(k).predict_proba(design(c))))])
                for cause, f, c in val if cause is not None]
        return float(np.mean(hits)) if hits else 0.0

    chosen = full.head(max(cfg.iterations, key=lambda k: (val_top1(k), -k)))
    return {split: scores(chosen, rows) for split, rows in evaluated.items()}


def main(argv: Sequence[str] | None = None) -> int:
    """Print one table per split: top-1 per cause with the base cues and with each group."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", type=Path, required=True)
    p.add_argument("--train-split", default="train")
    p.add_argument("--val-split", default="val",
                   help="the split the boosting iterations are chosen on (default: val)")
    p.add_argument("--splits", nargs="+", default=["val"])
    p.add_argument("--groups", nargs="+", default=list(GROUPS), choices=list(GROUPS))
    args = p.parse_args(argv)
    store = ClipStore(args.data)

    def load(split: str) -> list[Row]:
        return rows_of([store.load(i, images=False) for i in store.ids(split)], args.groups)

    train, val = load(args.train_split), load(args.val_split)
    evaluated = {s: val if s == args.val_split else load(s) for s in args.splits}
    table = {g: top1(train, val, evaluated, None if g == "base" else g)
             for g in ["base", *args.groups]}
    for split in args.splits:
        n = {c: sum(1 for cause, _, _ in evaluated[split] if cause == c) for c in AGENT_CAUSES}
        print(f"\n{split}: top-1 (%) of the reference's per-track classifier trained on "
              f"{args.train_split}, iterations chosen on {args.val_split}\n")
        print("| cues | " + " | ".join(AGENT_CAUSES) + " |")
        print("|---|" + ":-:|" * len(AGENT_CAUSES))
        for group, by_split in table.items():
            cells = [f"{by_split[split].get(c, float('nan')):.1f}" for c in AGENT_CAUSES]
            print(f"| {'base' if group == 'base' else 'base + ' + group} | "
                  + " | ".join(cells) + " |")
        print("| *n clips* | " + " | ".join(str(n[c]) for c in AGENT_CAUSES) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
