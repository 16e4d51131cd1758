"""The risk-identification evaluator: joins predictions with ground-truth clips, renders Table I.

Ground truth per clip (``Clip.labels``):

- the risk objects are ``labels.risk_ids``; a clip that has only ``labels.risk_groups`` takes the
  members of all its groups (naming any member of a group counts as finding the risk);
- a ground-truth box is the risk object's box at ``labels.key_frame``, or, where the object is not
  present there, at the nearest frame where it is (the earlier one on a tie);
- mAcc samples are the clips whose ``labels.cause`` is one of ``AGENT_CAUSES`` and that have a risk
  object; a clip without a prediction, where the method did not fire, or without a box, is wrong;
- (clip, agent) pairs for precision / recall / F1 and the false-alarm rate use every clip given
  (Go clips and sign / red-light stops are the clips without a risk object); a false alarm is
  a clip without a risk object where the method fired and named an object (a fired clip
  without agents predicts Stop but names nothing);
- Stop/Go accuracy (P(Stop) >= 0.5) and AP use the clips whose prediction has a ``p_stop``.

All reported numbers are percent.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from raist.data.clip import Clip
from raist.data.vocab import AGENT_CAUSES
from raist.metrics.behaviour import BinaryStats
from raist.metrics.risk import IOU_THRESHOLDS, FalseAlarmRate, MeanAccuracy, PairF1
from raist.risk.predictions import RiskPrediction

#: Column titles of the four causes in Table I.
CAUSE_TITLES: dict[str, str] = {
    "crossing_vehicle": "Crossing Vehicle",
    "crossing_pedestrian": "Crossing Pedestrian",
    "parked_vehicle": "Parked Vehicle",
    "congestion": "Congestion",
}

#: Display names of known methods in the table (others are shown as written).
METHOD_TITLES: dict[str, str] = {
    "random": "Random Selection",
    "range": "Range",
    "raist": "RAIST (ours)",
    "raist@f1": "RAIST (ours), delta for F1",
}


def gt_risk_ids(clip: Clip) -> tuple[int, ...]:
    """Track ids of the clip's risk objects: ``risk_ids``, else the members of ``risk_groups``."""
    lab = _labels(clip)
    if lab.risk_ids:
        return tuple(lab.risk_ids)
    return tuple(sorted({i for g in lab.risk_groups for i in g}))


def gt_box(clip: Clip, track_id: int) -> np.ndarray:
    """Box of ``track_id`` at the key frame, or at the nearest frame where the track is present.

    **Shape**: -> [4] (``x1, y1, x2, y2`` in pixels, float64).
    """
    tr = clip.tracks
    row = tr.index_of(track_id)
    frames = np.flatnonzero(tr.present[row])
    kf = clip.key_frame
    t = int(frames[np.argmin(np.abs(frames - kf))])  # argmin takes the earlier frame on a tie
    return tr.boxes[row, t].astype(np.float64)


def _labels(clip: Clip) -> Any:
    if clip.labels is None:
        raise ValueError(
            f"clip {clip.clip_id!r} has no labels; evaluate on a labelled split (e.g. --split test)"
        )
    return clip.labels


def _pct(x: float | None) -> float | None:
    return None if x is None else 100.0 * x


def _group_by_method(
    predictions: Iterable[RiskPrediction],
) -> dict[str, dict[str, RiskPrediction]]:
    out: dict[str, dict[str, RiskPrediction]] = {}
    for p in predictions:
        per_clip = out.setdefault(p.method, {})
        if p.clip_id in per_clip:
            raise ValueError(
                f"method {p.method!r} has two predictions for clip {p.clip_id!r}; keep one per clip"
            )
        per_clip[p.clip_id] = p
    return out


def _evaluate_method(clips: Sequence[Clip], by_clip: dict[str, RiskPrediction]) -> dict[str, Any]:
    macc = {cause: MeanAccuracy(IOU_THRESHOLDS) for cause in AGENT_CAUSES}
    pairs, false_alarm, stop = PairF1(), FalseAlarmRate(), BinaryStats(0.5)
    for clip in clips:
        lab = _labels(clip)
        pred = by_clip.get(clip.clip_id)
        fired = pred is not None and pred.fired
        ids = gt_risk_ids(clip)
        if lab.cause in macc and ids:
            box = pred.risk_box if pred is not None and fired else None
            macc[lab.cause].update(box, np.stack([gt_box(clip, i) for i in ids]))
        named = [pred.risk_id] if pred is not None and fired and pred.risk_id is not None else []
        pairs.update(named, ids)
        false_alarm.update(bool(named), bool(ids))  # an alarm names an object
        if pred is not None and pred.p_stop is not None:
            stop.update([pred.p_stop], [lab.is_stop])
    results = {cause: m.compute() for cause, m in macc.items()}
    prf = pairs.compute()
    known = {c.clip_id for c in clips}
    return {
        "mAcc": {cause: _pct(r.mean) for cause, r in results.items()},
        "mAcc_by_threshold": {
            cause: {f"{t:.2f}": _pct(a) for t, a in r.by_threshold.items()}
            for cause, r in results.items()
        },
        "f1": _pct(prf.f1),
        "precision": _pct(prf.precision),
        "recall": _pct(prf.recall),
        "false_alarm": _pct(false_alarm.compute()),
        "stop_accuracy": _pct(stop.accuracy()),
        "stop_ap": _pct(stop.average_precision()),
        "n_predictions": sum(1 for cid in by_clip if cid in known),
        "n_missing": sum(1 for cid in known if cid not in by_clip),
        "n_unknown_clips": sum(1 for cid in by_clip if cid not in known),
    }


def evaluate_predictions(
    clips: Iterable[Clip], predictions: Iterable[RiskPrediction]
) -> dict[str, Any]:
    """Evaluate every method found in ``predictions`` against the labelled ``clips``.

    Predictions of clips not among ``clips`` are ignored (counted in ``n_unknown_clips``); clips
    without a prediction count as not fired (counted in ``n_missing``).

    Returns:
        ``{"methods": {NAME: {"mAcc": {cause: pct}, "mAcc_by_threshold": {cause: {"0.50": pct,
        ...}}, "f1", "precision", "recall", "false_alarm", "stop_accuracy", "stop_ap": pct,
        "n_predictions", "n_missing", "n_unknown_clips": int}}, "n_samples": {cause: int},
        "n_clips": int, "n_no_risk": int}``; a percentage is ``None`` where it is undefined (e.g. no
        sample of a cause). Methods keep their order of first appearance.

    Raises:
        ValueError: when a clip has no labels, two clips share an id, a method predicts a clip
            twice, or no prediction matches any clip.
    """
    clip_list = list(clips)
    ids = [c.clip_id for c in clip_list]
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})
        raise ValueError(f"clip ids must be unique, repeated: {dup[:5]}")
    grouped = _group_by_method(predictions)
    methods = {name: _evaluate_method(clip_list, by_clip) for name, by_clip in grouped.items()}
    if clip_list and grouped and all(m["n_predictions"] == 0 for m in methods.values()):
        some = next(iter(next(iter(grouped.values()))))
        raise ValueError(
            f"no prediction matches a clip of the evaluated set (e.g. prediction clip {some!r}, "
            f"data clip {ids[0]!r}); were the predictions made on another split?"
        )
    n_samples = {cause: 0 for cause in AGENT_CAUSES}
    n_no_risk = 0
    for clip in clip_list:
        has = bool(gt_risk_ids(clip))
        cause = _labels(clip).cause
        if has and cause in n_samples:
            n_samples[cause] += 1
        n_no_risk += int(not has)
    return {"methods": methods, "n_samples": n_samples, "n_clips": len(clip_list),
            "n_no_risk": n_no_risk}


#: ``evaluate_predictions`` under the name that says what it takes first.
evaluate_clips = evaluate_predictions


def _fmt(x: float | None) -> str:
    return "–" if x is None else f"{x:.1f}"


def format_table(results: dict[str, Any]) -> str:
    """The paper's Table I as markdown: rows = methods, mAcc (%) per cause, then F1 and false alarm.

    The last row gives the number of ground-truth samples per cause (and of clips without a risk
    object, under the false-alarm column).
    """
    causes = list(AGENT_CAUSES)
    header = ["Method", *(CAUSE_TITLES.get(c, c) for c in causes), "F1 (%)", "False alarm (%)"]
    rule = "|" + "|".join(["---"] + [":-:"] * (len(header) - 1)) + "|"
    lines = ["| " + " | ".join(header) + " |", rule]
    for name, m in results["methods"].items():
        cells = [METHOD_TITLES.get(name, name), *(_fmt(m["mAcc"].get(c)) for c in causes),
                 _fmt(m["f1"]), _fmt(m["false_alarm"])]
        lines.append("| " + " | ".join(cells) + " |")
    n = results["n_samples"]
    lines.append("| " + " | ".join(
        ["*n samples*", *(str(n.get(c, 0)) for c in causes), "", str(results.get("n_no_risk", ""))]
    ) + " |")
    lines.append("")
    lines.append(
        "mAcc (%): mean accuracy over IoU thresholds 0.50:0.05:0.95 per cause (a sample counts "
        "when IoU > threshold; no detection = wrong). F1 over (clip, agent) pairs; false alarm = "
        "clips without a risk object where the method named one."
    )
    return "\n".join(lines) + "\n"
