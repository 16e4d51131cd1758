"""mAcc of the pooled agent causes in bins of a clip property, per method.

The samples are those of Table I's mAcc columns (``raist.metrics.evaluate``): clips of one of
``AGENT_CAUSES`` with a risk object or annotated risk boxes (``clip_stratum``), scored with
``MeanAccuracy`` (a clip where the method did not fire is wrong). They are grouped by a value
of the clip, such as the risk object's distance to the ego (``risk_distance``) or the number
of agents in view (``agents_in_view``), into bins ``[edges[k], edges[k + 1])`` (the last bin
includes its upper edge); each bin's mAcc pools its causes.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np

from raist.data.clip import Clip
from raist.metrics.evaluate import (
    check_unique_ids,
    clip_stratum,
    group_by_method,
    gt_boxes,
    gt_risk_ids,
)
from raist.metrics.risk import IOU_THRESHOLDS, MeanAccuracy
from raist.risk.predictions import RiskPrediction


def _nearest_present(clip: Clip, row: int) -> int:
    """The frame of track ``row`` nearest the key frame where it is present (earlier on a tie)."""
    frames = np.flatnonzero(clip.tracks.present[row])
    return int(frames[np.argmin(np.abs(frames - clip.key_frame))])


def risk_distance(clip: Clip) -> float | None:
    """Distance [position units, m in the simulator] from the ego to its nearest risk object.

    Each risk object is taken at the key frame, or at its present frame nearest to it (as its
    ground-truth box); None for a clip without a risk object.
    """
    ids = gt_risk_ids(clip) if clip.labels is not None else ()
    if not ids:
        return None
    tracks = clip.tracks
    distances = []
    for tid in ids:
        row = tracks.index_of(tid)
        distances.append(float(np.linalg.norm(tracks.position[row, _nearest_present(clip, row)])))
    return min(distances)


def agents_in_view(clip: Clip) -> int:
    """Tracks present at the key frame."""
    return int(clip.tracks.present[:, clip.key_frame].sum())


def _samples(clips: Iterable[Clip]) -> list[Clip]:
    # Table I's mAcc samples: a clip with annotated boxes is one even where no track matched them
    return [c for c in clips
            if c.labels is not None and clip_stratum(c) >= 0]


def quantile_edges(values: Sequence[float], bins: int, *, integer: bool = False) -> list[float]:
    """Bin edges at the quantiles of ``values``, rounded half up to whole units, no repeats.

    The first edge is the minimum rounded down; the last is the maximum rounded up, or for an
    ``integer`` property (a count) the maximum + 1, so that every bin of counts is
    ``[a, b)``. Ties can leave fewer than ``bins`` bins.

    Raises:
        ValueError: no values, or ``bins`` < 1.
    """
    if bins < 1:
        raise ValueError(f"bins must be >= 1, got {bins}")
    if not values:
        raise ValueError("quantile_edges: no values to bin")
    inner = np.quantile(np.asarray(values, np.float64), np.linspace(0, 1, bins + 1)[1:-1])
    edges = [float(math.floor(min(values)))]
    for q in inner:
        edge = float(math.floor(float(q) + 0.5))  # half up
        if edge > edges[-1]:
            edges.append(edge)
    top = float(max(values) + 1 if integer else math.ceil(max(values)))
    edges.append(top if top > edges[-1] else edges[-1] + 1.0)
    return edges


def macc_by_bins(
    clips: Iterable[Clip],
    predictions: Iterable[RiskPrediction],
    value: Callable[[Clip], float | None],
    edges: Sequence[float],
) -> dict[str, Any]:
    """Per bin of ``value`` and method, the mAcc (%) over the clips of the agent causes.

    Args:
        clips: labelled clips; only mAcc samples count (module docstring).
        predictions: predictions of one or several methods (one per clip and method).
        value: the clip property that is binned; a sample where it is None is left out.
        edges: increasing bin edges, at least two.

    Returns:
        ``{"edges": [...], "n": [samples per bin], "methods": {name: [pct or None per bin]}}``
        (None where a bin has no sample); methods in their order of first appearance.

    Raises:
        ValueError: fewer than two edges, or edges not increasing; two clips share an id, or a
            method predicts a clip twice (as ``evaluate_predictions``).
    """
    edges = [float(e) for e in edges]
    if len(edges) < 2 or any(b <= a for a, b in zip(edges, edges[1:], strict=False)):
        raise ValueError(f"edges must be at least two increasing values, got {edges}")
    bins: list[list[Clip]] = [[] for _ in range(len(edges) - 1)]
    samples = _samples(clips)
    check_unique_ids(samples)
    for clip in samples:
        v = value(clip)
        if v is None or not edges[0] <= v <= edges[-1]:
            continue
        k = min(int(np.searchsorted(edges, v, side="right")) - 1, len(bins) - 1)
        bins[k].append(clip)
    by_method = group_by_method(predictions)
    methods: dict[str, list[float | None]] = {}
    for name, by_clip in by_method.items():
        row: list[float | None] = []
        for members in bins:
            macc = MeanAccuracy(IOU_THRESHOLDS)
            for clip in members:
                pred = by_clip.get(clip.clip_id)
                box = pred.risk_box if pred is not None and pred.fired else None
                macc.update(box, gt_boxes(clip))
            mean = macc.compute().mean
            row.append(None if mean is None else 100.0 * mean)
        methods[name] = row
    return {"edges": edges, "n": [len(b) for b in bins], "methods": methods}


#: The demo's breakdowns: name -> (clip property, the property is a count).
BREAKDOWNS: dict[str, tuple[Callable[[Clip], float | None], bool]] = {
    "risk_distance": (risk_distance, False),
    "agents_in_view": (agents_in_view, True),
}


def breakdown_results(
    clips: Sequence[Clip],
    predictions: Sequence[RiskPrediction],
    progress: Callable[[int], object] | None = None,
    *,
    bins: int = 5,
) -> dict[str, dict[str, Any]]:
    """``macc_by_bins`` for each of ``BREAKDOWNS``, in ``bins`` quantile bins of the samples.

    ``progress`` is called with 1 after each breakdown. A breakdown without any sample is
    left out.
    """
    out: dict[str, dict[str, Any]] = {}
    samples = _samples(clips)
    for name, (value, integer) in BREAKDOWNS.items():
        values = [v for v in (value(c) for c in samples) if v is not None]
        if values:
            edges = quantile_edges(values, bins, integer=integer)
            out[name] = macc_by_bins(samples, predictions, value, edges)
        if progress is not None:
            progress(1)
    return out
