"""RAIST's removal scores combined with a supervised track reference, on validation splits.

The supervised reference (``raist baseline --method supervised-tracks``) is told the risk
objects and scores each track from hand-made track numbers; RAIST scores each track by
removing it. Where they err on different clips, a combination of the two would name the risk
object more often than either. This script measures two combinations, every choice on the
validation splits given (pooled, as ``ensemble_benchmarks.py --choose-on`` pools them):

- **a blend**: ``s_i = (1 - a) s_i(RAIST) + a q_i`` for each ``a`` of ``--grid``, with ``q_i``
  the mean probability of the reference files given; with ``--rank``, the same over each
  clip's ranks of the two scores (0 for the lowest track, 1 for the highest), so the scales of
  the two do not matter;
- **a stacker** (``--stack``): a gradient-boosted classifier of "track i is the risk object"
  over numbers of RAIST's outputs for the track (the masking score, the removal head's and
  their blend, each with its rank in the clip, its gap to the clip's best and its margin over
  the clip's second best; P(Stop); the clip's track count), with ``q_i`` too
  (``--stack-reference``) and the track's ``track_features`` row and the ego's intent
  (``--stack-tracks``). It is fitted and scored out of fold, the folds being networks
  (``meta.network``, ``--folds``): every clip is scored by a stacker that saw no clip of its
  network, so its figure is a validation estimate of a stacker fitted on all of them.

The predictions must keep the parts of a removal-head blend (``raist identify`` at delta = 0,
or ``ensemble_benchmarks.py``); ``--predictions STEM`` reads ``STEM.<split>.jsonl``, and each
``--reference STEM`` the same. Every clip fires (Table I's rule); the table gives the mean
mAcc of the pooled clips and each split's mAcc per cause, the input's first:

    python benchmarks/score_stacking.py --data data/standard-intent-valfam \\
        --splits val val_family --predictions runs/more/raist-intent-varied-ens6-qr \\
        --reference runs/stack/sup-std runs/stack/sup-var --stack --out runs/stack/stacking.json

``--write STEM --write-splits val test`` writes the predictions of the blend that ranks first on
the pooled splits (the first of the grid on a tie, so a = 0 where nothing beats the input) as
``STEM.<split>.jsonl``, method ``--name``, for ``raist evaluate`` to read test once; the
stacker writes none.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from sklearn.ensemble import HistGradientBoostingClassifier

from common import predictions_in_order
from ensemble_benchmarks import macc_per_cause
from raist.data.clip import Clip
from raist.data.store import ClipStore
from raist.io import write_json
from raist.metrics.evaluate import gt_risk_ids
from raist.risk.intervention import decide, head_parts
from raist.risk.predictions import RiskPrediction, write_predictions
from raist.risk.supervised import design
from raist.risk.track_features import track_features

BLEND_GRID: tuple[float, ...] = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.8, 1.0)
#: Settings of the stacker's trees (fixed; no early stopping, so a fit is deterministic).
STACKER = {"max_iter": 200, "learning_rate": 0.05, "max_leaf_nodes": 15,
           "min_samples_leaf": 40, "l2_regularization": 1.0, "random_state": 0}


@dataclasses.dataclass(frozen=True)
class Scored:
    """One clip with RAIST's prediction and the reference's mean track probabilities."""

    clip: Clip
    prediction: RiskPrediction
    reference: dict[int, float]
    split: str


def _ranks(values: np.ndarray) -> np.ndarray:
    """Each value's rank in [0, 1]: 0 the lowest, 1 the highest (0 for a single value); equal
    values are ranked in track order."""
    order = np.argsort(values, kind="stable")
    ranks = np.empty(len(values))
    ranks[order] = np.arange(len(values))
    return ranks / max(len(values) - 1, 1)


def blended(item: Scored, a: float, *, rank: bool = False) -> RiskPrediction:
    """RAIST's prediction of ``item`` with scores ``(1 - a) s + a q``, decided at delta = 0."""
    ids = item.clip.tracks.track_ids.tolist()
    p = item.prediction
    s = np.array([p.scores[t] for t in ids], np.float64)
    q = np.array([item.reference.get(t, 0.0) for t in ids], np.float64)
    if rank and ids:
        s, q = _ranks(s), _ranks(q)
    scores = {t: float(v) for t, v in zip(ids, (1.0 - a) * s + a * q, strict=True)}
    return _decided(item, scores)


def _decided(item: Scored, scores: dict[int, float]) -> RiskPrediction:
    p = item.prediction
    out = decide(item.clip, p.p_stop, scores, p.groups, 0.0, p_agent_cause=p.p_agent_cause)
    return dataclasses.replace(out, method=p.method)


def stacker_rows(item: Scored, *, reference: bool, tracks: bool) -> np.ndarray:
    """The stacker's input rows of ``item``'s tracks, float64 [N, F] (module docstring).

    Raises:
        ValueError: the prediction kept no parts of a removal-head blend.
    """
    parts = head_parts(item.prediction)
    if parts is None:
        raise ValueError(f"the prediction of clip {item.clip.clip_id!r} kept no masked and "
                         "head scores; identify with the removal head at delta = 0")
    ids = item.clip.tracks.track_ids.tolist()
    cols = []
    for values in (parts[0], parts[1], item.prediction.scores):
        v = np.array([values[t] for t in ids], np.float64)
        second = np.sort(v)[-2] if len(v) > 1 else 0.0
        cols += [v, _ranks(v), v.max() - v, v - second]
    cols += [np.full(len(ids), float(item.prediction.p_stop or 0.0)),
             np.full(len(ids), float(len(ids)))]
    if reference:
        cols.append(np.array([item.reference.get(t, 0.0) for t in ids], np.float64))
    X = np.stack(cols, axis=1)
    if tracks:
        X = np.concatenate([X, design(item.clip, track_features(item.clip), True)], axis=1)
    return X


def network_folds(items: Sequence[Scored], folds: int, seed: int = 0) -> np.ndarray:
    """Fold index of every item, int [len(items)]: networks dealt to folds in a seeded order.

    Raises:
        ValueError: fewer networks than folds.
    """
    networks = np.array([str(it.clip.meta.get("network", it.clip.clip_id)) for it in items])
    names = sorted(set(networks))
    if len(names) < folds:
        raise ValueError(f"{len(names)} network(s) for {folds} folds; give fewer --folds")
    order = np.random.default_rng(seed).permutation(len(names))
    fold_of = {names[i]: k % folds for k, i in enumerate(order)}
    return np.array([fold_of[n] for n in networks])


def cross_fitted(items: Sequence[Scored], folds: int, *, reference: bool, tracks: bool
                 ) -> list[RiskPrediction]:
    """Every item's prediction re-scored by a stacker fitted on the other folds' clips.

    A stacker learns from the clips with a risk object (their tracks: positive the risk
    objects, negative the others); clips without tracks keep their prediction.
    """
    rows = [stacker_rows(it, reference=reference, tracks=tracks)
            if it.clip.tracks.num_agents else None for it in items]
    labels = [np.array([t in set(gt_risk_ids(it.clip)) for t in it.clip.tracks.track_ids],
                       np.float64) if it.clip.labels is not None else None for it in items]
    fold = network_folds(items, folds)
    out: list[RiskPrediction | None] = [None] * len(items)
    for k in range(folds):
        fit = [i for i in range(len(items)) if fold[i] != k and rows[i] is not None
               and labels[i] is not None and labels[i].any()]
        model = HistGradientBoostingClassifier(**STACKER)
        model.fit(np.concatenate([rows[i] for i in fit]), np.concatenate([labels[i] for i in fit]))
        for i in np.flatnonzero(fold == k):
            if rows[i] is None:
                out[i] = items[i].prediction
                continue
            prob = model.predict_proba(rows[i])[:, 1]
            ids = items[i].clip.tracks.track_ids.tolist()
            out[i] = _decided(items[i], {t: float(v) for t, v in zip(ids, prob, strict=True)})
    return [p for p in out if p is not None]


def summary(items: Sequence[Scored], predictions: Sequence[RiskPrediction]) -> dict[str, Any]:
    """Mean mAcc of the pooled clips over the causes they hold, and each split's mAcc per
    cause (percent; None for a cause without clips)."""
    clips = [it.clip for it in items]
    pooled = macc_per_cause(clips, predictions)
    scored = [v for v in pooled.values() if v is not None]
    out: dict[str, Any] = {"pooled_mean": float(np.mean(scored)) if scored else float("nan"),
                           "pooled": pooled}
    for split in dict.fromkeys(it.split for it in items):
        keep = [i for i, it in enumerate(items) if it.split == split]
        out[split] = macc_per_cause([clips[i] for i in keep], [predictions[i] for i in keep])
    return out


def load(store: ClipStore, splits: Sequence[str], stem: Path,
         references: Sequence[Path]) -> list[Scored]:
    """The clips of ``splits`` with the predictions of ``stem`` and the mean of ``references``."""
    items = []
    for split in splits:
        clips = [store.load(cid, images=False) for cid in store.ids(split)]
        if not clips:
            raise ValueError(f"the dataset has no clip in split {split!r}")
        preds = predictions_in_order(Path(f"{stem}.{split}.jsonl"), clips)
        refs = [predictions_in_order(Path(f"{r}.{split}.jsonl"), clips) for r in references]
        for c, clip in enumerate(clips):
            ids = clip.tracks.track_ids.tolist()
            mean = {t: float(np.mean([r[c].scores.get(t, 0.0) for r in refs])) for t in ids}
            items.append(Scored(clip, preds[c], mean if refs else {}, split))
    return items


def _row(name: str, result: dict[str, Any], splits: Sequence[str]) -> str:
    cells = [f"{result['pooled_mean']:.2f}"]
    for split in splits:
        cells += [f"{v:.1f}" if v is not None else "-" for v in result[split].values()]
    return f"| {name} | " + " | ".join(cells) + " |"


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", type=Path, required=True, help="dataset folder")
    p.add_argument("--splits", nargs="+", default=["val"], help="validation splits, pooled")
    p.add_argument("--predictions", type=Path, required=True,
                   help="stem of RAIST's prediction files (STEM.<split>.jsonl)")
    p.add_argument("--reference", type=Path, nargs="+", default=[],
                   help="stems of the reference's prediction files, averaged")
    p.add_argument("--grid", type=float, nargs="+", default=list(BLEND_GRID),
                   help="blend weights a of the reference")
    p.add_argument("--rank", action="store_true", help="blend the ranks of the scores too")
    p.add_argument("--stack", action="store_true", help="also the cross-fitted stacker")
    p.add_argument("--folds", type=int, default=5, help="network folds of the stacker")
    p.add_argument("--out", type=Path, help="JSON file of every row")
    p.add_argument("--write", type=Path, metavar="STEM",
                   help="write the best blend's predictions as STEM.<split>.jsonl")
    p.add_argument("--write-splits", nargs="+", default=["val", "test"], metavar="SPLIT")
    p.add_argument("--name", default="raist+reference", help="method name of --write")
    args = p.parse_args(argv)
    if args.write is not None and not args.reference:
        p.error("--write writes a blend with the reference: give --reference")
    try:
        items = load(ClipStore(args.data), args.splits, args.predictions, args.reference)
        rows: dict[str, dict[str, Any]] = {
            "input": summary(items, [it.prediction for it in items])}
        blends = {f"{'rank ' if rank else ''}blend a = {a:g}": (a, rank)
                  for rank in ([False, True] if args.rank else [False]) for a in args.grid
                  if args.reference}
        for name, (a, rank) in blends.items():
            rows[name] = summary(items, [blended(it, a, rank=rank) for it in items])
        if args.stack:
            variants = [(False, False), (False, True)]
            if args.reference:
                variants += [(True, False), (True, True)]
            for reference, tracks in variants:
                name = "stacker" + (" + reference" if reference else "") + (
                    " + track numbers" if tracks else "")
                rows[name] = summary(items, cross_fitted(items, args.folds, reference=reference,
                                                         tracks=tracks))
        best = None
        if args.write is not None:
            best = max(blends, key=lambda name: rows[name]["pooled_mean"])
            weight, rank = blends[best]
            store = ClipStore(args.data)
            for split in args.write_splits:
                written = [dataclasses.replace(blended(it, weight, rank=rank), method=args.name)
                           for it in load(store, [split], args.predictions, args.reference)]
                write_predictions(Path(f"{args.write}.{split}.jsonl"), written)
    except (OSError, ValueError, KeyError) as err:
        print(f"score_stacking: {err}", file=sys.stderr)
        return 2
    if best is not None:
        print(f"best on the pooled splits: {best}; predictions -> {args.write}.<split>.jsonl\n")
    causes = list(rows["input"][args.splits[0]])
    print("| scores | pooled mean | " + " | ".join(
        f"{s} {c}" for s in args.splits for c in causes) + " |")
    print("|---|" + ":-:|" * (1 + len(causes) * len(args.splits)))
    for name, result in rows.items():
        print(_row(name, result, args.splits))
    if args.out is not None:
        write_json(args.out, {"predictions": str(args.predictions),
                              "reference": [str(r) for r in args.reference],
                              "splits": args.splits, "folds": args.folds, "written": best,
                              "rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
