"""The risk-identification evaluator: joins predictions with ground-truth clips, renders Table I.

Ground truth per clip (``Clip.labels``):

- the risk objects are ``labels.risk_ids`` and the members of every group of
  ``labels.risk_groups`` (naming any member of a group counts as finding the risk);
- a ground-truth box is the risk object's box at ``labels.key_frame``, or, where the object is not
  present there, at the nearest frame where it is (the earlier one on a tie);
- a clip with annotated boxes (``meta["risk_boxes"]``, HDD's risk-object lists matched to tracks
  by ``raist.data.risk_match``) uses those boxes instead: mAcc is then the IoU of the named track's
  detected box with the annotated box. Such a clip is an mAcc sample even where no track matched
  an annotated box (it cannot be found, so it counts as wrong unless a named box overlaps it), and
  each annotated box without a track is a ground-truth (clip, agent) pair that no method can hit.

Each clip falls in one of three kinds (``clip_stratum``):

- an **mAcc sample** of its cause: ``labels.cause`` is one of ``AGENT_CAUSES`` and the clip has a
  risk object; a sample without a prediction, where the method did not fire, or without a box,
  is wrong;
- a **no-agent clip**: the label says no agent is to blame (a Go clip, cause None, or a stop for
  a ``sign`` or a ``red_light``). These are the denominator of the false-alarm rate; a false
  alarm is a no-agent clip where the method fired and named an object (a fired clip without
  agents predicts Stop but names nothing);
- an **unscorable clip**: an agent cause, but no risk id or group (its risk objects were out of
  view). Its label does not say which object to name, so it is in no mAcc column and not in the
  false-alarm rate, and it is left out of the F1 pairs too (any object named there would count
  as a false positive of a ground truth that the label cannot give). It is counted in
  ``n_unscorable``.

(clip, agent) pairs for precision / recall / F1 use the mAcc samples and the no-agent clips.
Stop/Go accuracy (P(Stop) >= 0.5) and AP use every clip whose prediction has a ``p_stop``,
unscorable ones included (their Stop label is sound).

Every mAcc, F1 and false-alarm cell has a 95 % bootstrap interval (``raist.metrics.bootstrap``:
the evaluated clips resampled with replacement, stratified by kind and cause, 1000 resamples,
seed 0 unless told otherwise). All reported numbers are percent.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from raist.data.clip import Clip, proper_boxes
from raist.data.vocab import AGENT_CAUSES
from raist.metrics.behaviour import BinaryStats
from raist.metrics.bootstrap import (
    CONFIDENCE,
    NO_AGENT,
    RESAMPLES,
    UNSCORABLE,
    Bootstrap,
    ClipScores,
    percentile_interval,
)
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
    "supervised-tracks": "Supervised tracks (reference)",
    "supervised-tracks-intent": "Supervised tracks given the ego's intent (reference)",
    "li2020": "Li et al. (2020)",
    "attention-selector": "Object-level Attention Selector",
    "raist-paper": "RAIST as the paper trains it",
}


def gt_risk_ids(clip: Clip) -> tuple[int, ...]:
    """Track ids of the clip's risk objects: ``risk_ids`` and the members of ``risk_groups``.

    ``risk_ids`` come first, in their order, then the group members not among them, sorted.
    """
    lab = _labels(clip)
    singles = tuple(lab.risk_ids)
    members = sorted({i for g in lab.risk_groups for i in g} - set(singles))
    return singles + tuple(members)


def annotated_boxes(clip: Clip) -> np.ndarray | None:
    """The clip's annotated risk boxes (``meta["risk_boxes"]``), or None where it has none.

    **Shape**: -> [K, 4] (``x1, y1, x2, y2`` in pixels, float64), K >= 1.

    Raises:
        ValueError: naming the clip when ``meta.risk_boxes`` is not a list of 4 finite numbers
            per box with x1 <= x2 and y1 <= y2.
    """
    raw = clip.meta.get("risk_boxes")
    if not raw:
        return None
    try:
        boxes = np.asarray(raw, dtype=np.float64)
    except (TypeError, ValueError):
        boxes = np.zeros((0,))
    if boxes.ndim != 2 or boxes.shape[1] != 4 or not proper_boxes(boxes).all():
        # a reversed box has no area: no method could ever overlap it
        raise ValueError(f"clip {clip.clip_id!r}: field 'meta.risk_boxes' expected a list of "
                         f"[x1, y1, x2, y2] pixel boxes with x1 <= x2 and y1 <= y2, got "
                         f"{raw!r:.80}; fix or drop it")
    return boxes


def gt_boxes(clip: Clip) -> np.ndarray:
    """The ground-truth boxes of a clip: its annotated boxes, else its risk objects' boxes.

    **Shape**: -> [K, 4] (float64); K = 0 for a clip without a risk object.
    """
    boxes = annotated_boxes(clip)
    if boxes is not None:
        return boxes
    ids = gt_risk_ids(clip)
    return np.stack([gt_box(clip, i) for i in ids]) if ids else np.zeros((0, 4))


def gt_pair_ids(clip: Clip) -> tuple[int, ...]:
    """Ground-truth ids of the clip's (clip, agent) pairs.

    They are the risk ids, and one id per annotated box without a track (negative, so that no
    named track equals it). A clip whose cause blames no agent (Go, sign, red light) has none,
    whatever boxes it carries (e.g. a risk list's box of the sign): naming an agent there is a
    false alarm, never a found pair.

    Raises:
        ValueError: naming the clip when ``meta.risk_box_track_ids`` is not a list of one track
            id or null per annotated box.
    """
    if _labels(clip).cause not in AGENT_CAUSES:
        return ()
    ids = gt_risk_ids(clip)
    boxes = annotated_boxes(clip)
    if boxes is None:
        return ids
    matched = clip.meta.get("risk_box_track_ids", [])
    if not isinstance(matched, list | tuple) or (matched and len(matched) != len(boxes)):
        raise ValueError(f"clip {clip.clip_id!r}: field 'meta.risk_box_track_ids' expected a "
                         f"list of {len(boxes)} track ids or nulls (one per box of "
                         f"'meta.risk_boxes'), got {matched!r:.80}; match the boxes again "
                         "with raist.data.risk_match.annotate_clip")
    unmatched = sum(1 for t in matched if t is None)
    return ids + tuple(-1 - k for k in range(unmatched))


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
            f"clip {clip.clip_id!r} has no labels: only clips with labels can be scored (a "
            "simulated dataset's, or HDD's with its risk lists; clips extracted from a video "
            "have none)"
        )
    return clip.labels


def _pct(x: float | None) -> float | None:
    return None if x is None else 100.0 * x


def group_by_method(
    predictions: Iterable[RiskPrediction],
) -> dict[str, dict[str, RiskPrediction]]:
    """``{method: {clip id: prediction}}``, methods in their order of first appearance."""
    out: dict[str, dict[str, RiskPrediction]] = {}
    for p in predictions:
        per_clip = out.setdefault(p.method, {})
        if p.clip_id in per_clip:
            raise ValueError(
                f"method {p.method!r} has two predictions for clip {p.clip_id!r}; keep one per clip"
            )
        per_clip[p.clip_id] = p
    return out


def clip_stratum(clip: Clip) -> int:
    """The kind of a clip (see the module docstring).

    Returns:
        The index of its cause in ``AGENT_CAUSES`` for an mAcc sample, ``NO_AGENT`` for a clip
        where no agent is to blame, ``UNSCORABLE`` for an agent cause without a risk object.
    """
    cause = _labels(clip).cause
    if cause not in AGENT_CAUSES:
        return NO_AGENT
    scorable = bool(gt_risk_ids(clip)) or annotated_boxes(clip) is not None
    return AGENT_CAUSES.index(cause) if scorable else UNSCORABLE


def check_unique_ids(clips: Sequence[Clip]) -> None:
    """Raise ValueError naming the repeated ids when two of ``clips`` share an id.

    A clip counted twice would weigh twice in every cell and pass a paired comparison's least
    number of samples that the split does not hold.
    """
    ids = [c.clip_id for c in clips]
    if len(set(ids)) != len(ids):
        counts = Counter(ids)
        dup = sorted(i for i, k in counts.items() if k > 1)
        raise ValueError(f"clip ids must be unique, repeated: {dup[:5]}")


def score_method(
    clips: Sequence[Clip], by_clip: dict[str, RiskPrediction]
) -> tuple[dict[str, Any], ClipScores]:
    """The point estimates of one method and its per-clip scores, in one pass.

    Args:
        clips: the labelled clips of the evaluated set.
        by_clip: the method's predictions by clip id.

    Returns:
        The method's entry of ``evaluate_predictions`` without intervals, and its
        ``ClipScores`` (in the order of ``clips``).
    """
    check_unique_ids(clips)
    thresholds = np.asarray(IOU_THRESHOLDS)
    macc = {cause: MeanAccuracy(IOU_THRESHOLDS) for cause in AGENT_CAUSES}
    pairs, false_alarm, stop = PairF1(), FalseAlarmRate(), BinaryStats(0.5)
    n = len(clips)
    stratum = np.empty(n, dtype=np.int64)
    accuracy = np.zeros(n, dtype=np.float64)
    tp, npred, ngt = (np.zeros(n, dtype=np.int64) for _ in range(3))
    alarm = np.zeros(n, dtype=bool)
    for j, clip in enumerate(clips):
        lab = _labels(clip)
        pred = by_clip.get(clip.clip_id)
        if pred is not None and pred.p_stop is not None:
            if not (np.isfinite(pred.p_stop) and 0.0 <= pred.p_stop <= 1.0):
                raise ValueError(f"method {pred.method!r}, clip {clip.clip_id!r}: field 'p_stop' "
                                 f"expected None or a probability in [0, 1], got {pred.p_stop}")
            stop.update([pred.p_stop], [lab.is_stop])
        stratum[j] = kind = clip_stratum(clip)
        if kind == UNSCORABLE:
            continue
        fired = pred is not None and pred.fired
        ids = gt_pair_ids(clip)
        if kind >= 0:
            box = pred.risk_box if pred is not None and fired else None
            iou = macc[lab.cause].update(box, gt_boxes(clip))
            accuracy[j] = float(np.mean(iou > thresholds))
        named = [pred.risk_id] if pred is not None and fired and pred.risk_id is not None else []
        tp[j], npred[j], ngt[j] = pairs.update(named, ids)
        alarm[j] = bool(named)  # an alarm names an object
        false_alarm.update(alarm[j], has_risk=kind != NO_AGENT)
    results = {cause: m.compute() for cause, m in macc.items()}
    prf = pairs.compute()
    known = {c.clip_id for c in clips}
    point = {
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
    return point, ClipScores(stratum, accuracy, tp, npred, ngt, alarm)


def _interval(values: np.ndarray) -> list[float] | None:
    ci = percentile_interval(values)
    return None if ci is None else [100.0 * ci[0], 100.0 * ci[1]]


def _evaluate_method(
    clips: Sequence[Clip], by_clip: dict[str, RiskPrediction], boot: Bootstrap | None
) -> dict[str, Any]:
    out, scores = score_method(clips, by_clip)
    cells = boot.distribution(scores) if boot is not None else None
    out["mAcc_ci"] = {cause: None if cells is None else _interval(cells[cause])
                      for cause in AGENT_CAUSES}
    out["f1_ci"] = None if cells is None else _interval(cells["f1"])
    out["false_alarm_ci"] = None if cells is None else _interval(cells["false_alarm"])
    return out


def evaluate_predictions(
    clips: Iterable[Clip],
    predictions: Iterable[RiskPrediction],
    *,
    resamples: int = RESAMPLES,
    seed: int = 0,
) -> dict[str, Any]:
    """Evaluate every method found in ``predictions`` against the labelled ``clips``.

    Predictions of clips not among ``clips`` are ignored (counted in ``n_unknown_clips``); clips
    without a prediction count as not fired (counted in ``n_missing``).

    Args:
        clips: the labelled clips of the evaluated set.
        predictions: the predictions of one or more methods.
        resamples: bootstrap resamples of the 95 % intervals; 0 gives no intervals (faster,
            e.g. for choosing a threshold).
        seed: seed of the bootstrap.

    Returns:
        ``{"methods": {NAME: {"mAcc": {cause: pct}, "mAcc_ci": {cause: [lo, hi]},
        "mAcc_by_threshold": {cause: {"0.50": pct, ...}}, "f1", "precision", "recall",
        "false_alarm", "stop_accuracy", "stop_ap": pct, "f1_ci", "false_alarm_ci": [lo, hi],
        "n_predictions", "n_missing", "n_unknown_clips": int}}, "n_samples": {cause: int},
        "n_clips": int, "n_no_risk": int (the no-agent clips, the false-alarm denominator),
        "n_unscorable": int, "bootstrap": {"resamples", "seed": int, "confidence": float}}``;
        a percentage or an interval is ``None`` where it is undefined (e.g. no sample of a
        cause, or ``resamples=0``). Methods keep their order of first appearance.

    Raises:
        ValueError: when a clip has no labels, two clips share an id, a method predicts a clip
            twice, no prediction of some method matches a clip (predictions of another split), a
            ``p_stop`` is not finite, or ``resamples`` or ``seed`` is negative.
    """
    clip_list = list(clips)
    ids = [c.clip_id for c in clip_list]
    check_unique_ids(clip_list)
    if resamples < 0:
        raise ValueError(f"resamples: expected a number of bootstrap resamples >= 0 (0: no "
                         f"intervals), got {resamples}")
    if int(seed) < 0:  # checked with resamples=0 too: the results record the seed
        raise ValueError(f"seed: expected a bootstrap seed >= 0, got {seed}")
    strata = np.array([clip_stratum(c) for c in clip_list], dtype=np.int64)
    boot = Bootstrap(strata, resamples, seed) if resamples else None
    grouped = group_by_method(predictions)
    methods = {name: _evaluate_method(clip_list, by_clip, boot)
               for name, by_clip in grouped.items()}
    stale = [name for name, m in methods.items() if m["n_predictions"] == 0]
    if clip_list and stale:
        some = next(iter(grouped[stale[0]]))
        raise ValueError(
            f"no prediction of method {stale[0]!r} matches a clip of the evaluated set (e.g. "
            f"prediction clip {some!r}, data clip {ids[0]!r}); were its predictions made on "
            "another split?"
        )
    return {
        "methods": methods,
        "n_samples": {cause: int(np.sum(strata == k)) for k, cause in enumerate(AGENT_CAUSES)},
        "n_clips": len(clip_list),
        "n_no_risk": int(np.sum(strata == NO_AGENT)),
        "n_unscorable": int(np.sum(strata == UNSCORABLE)),
        "bootstrap": {"resamples": int(resamples), "seed": int(seed), "confidence": CONFIDENCE},
    }


#: ``evaluate_predictions`` under the name that says what it takes first.
evaluate_clips = evaluate_predictions


def _fmt(x: float | None, ci: Sequence[float] | None = None) -> str:
    if x is None:
        return "–"
    return f"{x:.1f}" if ci is None else f"{x:.1f} [{ci[0]:.1f}, {ci[1]:.1f}]"


def format_table(results: dict[str, Any]) -> str:
    """The paper's Table I as markdown: rows = methods, mAcc (%) per cause, then F1 and false alarm.

    A cell with an interval reads ``53.8 [41.0, 66.7]`` (the 95 % bootstrap interval). The last
    row gives the number of mAcc samples per cause (and of no-agent clips, under the false-alarm
    column); the note under the table counts the unscorable clips.
    """
    causes = list(AGENT_CAUSES)
    header = ["Method", *(CAUSE_TITLES.get(c, c) for c in causes), "F1 (%)", "False alarm (%)"]
    rule = "|" + "|".join(["---"] + [":-:"] * (len(header) - 1)) + "|"
    lines = ["| " + " | ".join(header) + " |", rule]
    for name, m in results["methods"].items():
        ci = m.get("mAcc_ci") or {}
        cells = [METHOD_TITLES.get(name, name),
                 *(_fmt(m["mAcc"].get(c), ci.get(c)) for c in causes),
                 _fmt(m["f1"], m.get("f1_ci")), _fmt(m["false_alarm"], m.get("false_alarm_ci"))]
        lines.append("| " + " | ".join(cells) + " |")
    n = results["n_samples"]
    lines.append("| " + " | ".join(
        ["*n samples*", *(str(n.get(c, 0)) for c in causes), "", str(results.get("n_no_risk", ""))]
    ) + " |")
    lines.append("")
    boot = results.get("bootstrap") or {}
    intervals = (
        f" [lo, hi]: 95 % bootstrap interval ({boot['resamples']} resamples of the clips, "
        f"stratified by cause, seed {boot['seed']})."
        if boot.get("resamples") else ""
    )
    unscorable = results.get("n_unscorable", 0)
    lines.append(
        "mAcc (%): mean accuracy over IoU thresholds 0.50:0.05:0.95 per cause (a sample counts "
        "when IoU > threshold; no detection = wrong). F1 over (clip, agent) pairs; false alarm = "
        "clips whose label blames no agent (Go, sign, red light) where the method named one."
        + intervals
        + (f" {unscorable} clip(s) with an agent cause but no visible risk object are in no "
           "column." if unscorable else "")
    )
    return "\n".join(lines) + "\n"
