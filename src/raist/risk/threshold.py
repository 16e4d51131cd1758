"""The Stop threshold delta of two-stage risk identification, chosen on validation clips.

``identify_risk(..., delta=0.0)`` scores every clip as if it fired; ``with_threshold`` then
re-decides which clips fire for any delta without running the network again, and
``choose_delta`` picks the delta with the best (clip, agent) F1 on labelled clips: firing more
finds more risk objects (mAcc never penalises firing), firing less avoids false alarms; F1
weighs both.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from raist.data.clip import Clip
from raist.risk.predictions import RiskPrediction

#: Candidate thresholds tried by ``choose_delta``.
DELTA_GRID: tuple[float, ...] = tuple(round(float(d), 2) for d in np.arange(0.05, 0.96, 0.05))


def with_threshold(predictions: Sequence[RiskPrediction], delta: float) -> list[RiskPrediction]:
    """Predictions re-decided at ``delta``: a clip fires when ``p_stop >= delta``.

    Args:
        predictions: predictions made at delta = 0 (every clip with agents names a risk object).
        delta: the new threshold.

    Raises:
        ValueError: a prediction has no ``p_stop``, or did not fire although ``p_stop >= 0``
            would (it was made at a higher delta, so its risk object is unknown).
    """
    out = []
    for p in predictions:
        if p.p_stop is None:
            raise ValueError(f"prediction for clip {p.clip_id!r} has no p_stop to threshold")
        if p.scores and p.risk_id is None:
            raise ValueError(f"prediction for clip {p.clip_id!r} was made with a higher delta; "
                             "re-run identify_risk with delta=0 before thresholding")
        fired = p.p_stop >= delta
        out.append(dataclasses.replace(
            p, fired=fired, risk_id=p.risk_id if fired else None,
            risk_box=p.risk_box if fired else None))
    return out


def choose_delta(
    clips: Sequence[Clip],
    predictions: Sequence[RiskPrediction],
    grid: Sequence[float] = DELTA_GRID,
) -> tuple[float, float]:
    """The delta in ``grid`` with the highest (clip, agent) F1 (the smallest on ties).

    Returns:
        ``(delta, f1 in percent)``.
    """
    from raist.metrics.evaluate import evaluate_predictions

    best = (grid[0], -1.0)
    for delta in grid:
        res = evaluate_predictions(clips, with_threshold(predictions, delta))
        f1 = next(iter(res["methods"].values()))["f1"] or 0.0
        if f1 > best[1]:
            best = (float(delta), float(f1))
    return best
