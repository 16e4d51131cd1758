"""Annotated risk-object boxes matched to the tracks of a clip, by IoU at the annotated frame.

The risk-object lists of Li et al. give a box per risk object, not a track; raist's risk labels
are track ids. ``match_boxes`` links the two, with these rules:

* **Frame.** A box is compared with the tracks *present at its frame* (the clip's key frame,
  the frame the list names). A track absent there is not a candidate, even if it is present at
  a neighbouring frame.
* **Threshold.** A box and a track are a candidate pair when the IoU of the box with the
  track's box at that frame is at least ``MatchConfig.iou_threshold`` (default 0.5, the usual
  detection criterion, and the lowest threshold of the paper's mAcc).
* **One to one, best first.** Pairs are taken greedily in order of decreasing IoU; a box takes
  at most one track and a track at most one box. Ties of IoU go to the box listed first, then
  to the smaller track id. So when two boxes want one track, the one that overlaps it more gets
  it and the other is matched to its next candidate, if any.
* **Misses.** A box left without a track is a miss, never dropped: it stays in the clip's
  ``meta["risk_boxes"]`` with ``None`` as its track id, its reason is counted
  (``MISS_REASONS``: no track present at the frame, best IoU below the threshold, or its only
  candidates were taken by boxes that overlap them more), and the evaluator scores it against
  the annotated box (no track can be named for it).

``annotate_clip`` writes the result into a clip: ``labels.risk_ids`` = the matched track ids
(sorted, unique), and in ``meta``: ``risk_boxes`` (the annotated boxes x1, y1, x2, y2 [px] at the
clip's resolution), ``risk_box_track_ids`` (a track id or null per box), ``risk_box_iou`` (the
matched IoU, or the best IoU with any present track for a miss; 0 when none is present) and
``risk_box_frame`` (the frame of the boxes).
"""

from __future__ import annotations

import dataclasses
from collections import Counter
from dataclasses import dataclass

import numpy as np

from raist.data.clip import Clip, ClipValidationError, proper_boxes

#: Why a box has no track: nothing present at its frame, every present track overlaps it less
#: than the threshold, or its candidates were matched to boxes that overlap them more.
MISS_REASONS: tuple[str, ...] = ("no_track_at_frame", "below_threshold", "taken")


@dataclass(frozen=True)
class MatchConfig:
    """How annotated boxes are matched to tracks (see the module docstring)."""

    iou_threshold: float = 0.5  # least IoU of an annotated box with a track's box [0, 1]

    def __post_init__(self) -> None:
        if not 0.0 < self.iou_threshold <= 1.0:
            raise ValueError(f"MatchConfig.iou_threshold: expected a value in (0, 1], got "
                             f"{self.iou_threshold}; 0.5 is the usual choice")


@dataclass(frozen=True)
class BoxMatch:
    """The match of one annotated box.

    Attributes:
        track_id: the matched track, or None for a miss.
        iou: IoU with the matched track; for a miss, the best IoU with any present track
            (0 when none is present).
        reason: None when matched, else one of ``MISS_REASONS``.
    """

    track_id: int | None
    iou: float
    reason: str | None = None


def pairwise_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of every box of ``a`` with every box of ``b`` (0 where a union is empty).

    **Shape**: ``a`` [K, 4], ``b`` [N, 4] (x1, y1, x2, y2) -> float64 [K, N].
    """
    a = np.asarray(a, np.float64).reshape(-1, 4)
    b = np.asarray(b, np.float64).reshape(-1, 4)
    w = np.clip(np.minimum(a[:, None, 2], b[None, :, 2]) - np.maximum(a[:, None, 0], b[None, :, 0]),
                0.0, None)
    h = np.clip(np.minimum(a[:, None, 3], b[None, :, 3]) - np.maximum(a[:, None, 1], b[None, :, 1]),
                0.0, None)
    inter = w * h  # (K, N)
    area_a = np.clip(a[:, 2] - a[:, 0], 0, None) * np.clip(a[:, 3] - a[:, 1], 0, None)
    area_b = np.clip(b[:, 2] - b[:, 0], 0, None) * np.clip(b[:, 3] - b[:, 1], 0, None)
    union = area_a[:, None] + area_b[None, :] - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


def match_boxes(
    boxes: np.ndarray,
    track_ids: np.ndarray,
    track_boxes: np.ndarray,
    present: np.ndarray,
    config: MatchConfig = MatchConfig(),
) -> list[BoxMatch]:
    """Match annotated boxes to the tracks present at their frame (rules: module docstring).

    Args:
        boxes: the annotated boxes x1, y1, x2, y2 [px], in list order.
        track_ids: the clip's track ids.
        track_boxes: each track's box at the annotated frame [px] (ignored where not present).
        present: whether each track is present at that frame.
        config: the IoU threshold.

    Returns:
        One ``BoxMatch`` per annotated box, in the order of ``boxes``.

    Raises:
        ValueError: an annotated box that is not finite or has x2 < x1 or y2 < y1.

    **Shape**: ``boxes`` [K, 4], ``track_ids`` [N], ``track_boxes`` [N, 4], ``present`` [N].
    """
    boxes = np.asarray(boxes, np.float64).reshape(-1, 4)
    bad = ~proper_boxes(boxes)
    if bad.any():  # a NaN box would have no IoU and read as "taken"
        k = int(np.flatnonzero(bad)[0])
        raise ValueError(f"annotated box {k} expected finite x1, y1, x2, y2 [px] with x1 <= x2 "
                         f"and y1 <= y2, got {boxes[k].tolist()}; fix or drop it")
    ids = np.asarray(track_ids, np.int64).reshape(-1)
    rows = np.flatnonzero(np.asarray(present, bool).reshape(-1))
    K = boxes.shape[0]
    if rows.size == 0:
        return [BoxMatch(None, 0.0, "no_track_at_frame") for _ in range(K)]
    iou = pairwise_iou(boxes, np.asarray(track_boxes, np.float64).reshape(-1, 4)[rows])  # (K, M)
    cand_ids = ids[rows]
    # best first: IoU descending, then box order, then track id (np.lexsort: last key first)
    k_idx, m_idx = np.nonzero(iou >= config.iou_threshold)
    order = np.lexsort((cand_ids[m_idx], k_idx, -iou[k_idx, m_idx]))
    taken_box: dict[int, int] = {}
    used_tracks: set[int] = set()
    for o in order:
        k, m = int(k_idx[o]), int(m_idx[o])
        if k in taken_box or m in used_tracks:
            continue
        taken_box[k] = m
        used_tracks.add(m)
    out = []
    for k in range(K):
        if k in taken_box:
            m = taken_box[k]
            out.append(BoxMatch(int(cand_ids[m]), float(iou[k, m])))
        else:
            best = float(iou[k].max())
            reason = "below_threshold" if best < config.iou_threshold else "taken"
            out.append(BoxMatch(None, best, reason))
    return out


def annotate_clip(clip: Clip, boxes: np.ndarray, config: MatchConfig = MatchConfig(),
                  *, frame: int | None = None) -> tuple[Clip, list[BoxMatch]]:
    """A copy of ``clip`` whose risk labels come from annotated boxes (module docstring).

    Args:
        clip: a labelled clip (its ``labels`` are kept, except ``risk_ids``).
        boxes: the annotated boxes x1, y1, x2, y2 [px] at the clip's resolution.
        config: the IoU threshold.
        frame: the frame of the boxes (default: the clip's key frame).

    Returns:
        The annotated clip and the match of every box.

    Raises:
        ClipValidationError: the clip has no labels, or ``frame`` is outside it.

    **Shape**: ``boxes`` [K, 4].
    """
    if clip.labels is None:
        raise ClipValidationError(f"clip {clip.clip_id!r}: field 'labels' expected Labels to "
                                  "hold the risk ids, got None; label the clip first")
    t = clip.key_frame if frame is None else int(frame)
    if not 0 <= t < clip.num_frames:
        raise ClipValidationError(f"clip {clip.clip_id!r}: risk-box frame expected in [0, "
                                  f"{clip.num_frames}), got {t}")
    tr = clip.tracks
    boxes = np.asarray(boxes, np.float64).reshape(-1, 4)
    matches = match_boxes(boxes, tr.track_ids, tr.boxes[:, t], tr.present[:, t], config)
    risk_ids = tuple(sorted({m.track_id for m in matches if m.track_id is not None}))
    meta = {**clip.meta,
            "risk_boxes": [[round(float(v), 3) for v in b] for b in boxes],
            "risk_box_track_ids": [m.track_id for m in matches],
            "risk_box_iou": [round(m.iou, 6) for m in matches],
            "risk_box_frame": t}
    labels = dataclasses.replace(clip.labels, risk_ids=risk_ids)
    return dataclasses.replace(clip, labels=labels, meta=meta), matches


class MatchCounts:
    """Counts of matched and missed boxes over many clips (``update`` / ``compute``)."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Forget every box."""
        self._boxes = 0
        self._matched = 0
        self._misses: Counter[str] = Counter()

    def update(self, matches: list[BoxMatch]) -> None:
        """Add the matches of one clip."""
        self._boxes += len(matches)
        for m in matches:
            if m.track_id is None:
                self._misses[m.reason or "below_threshold"] += 1
            else:
                self._matched += 1

    def compute(self) -> dict[str, int]:
        """``{"boxes", "matched", "missed", <each of MISS_REASONS>}``."""
        missed = self._boxes - self._matched
        return {"boxes": self._boxes, "matched": self._matched, "missed": missed,
                **{r: int(self._misses[r]) for r in MISS_REASONS}}
