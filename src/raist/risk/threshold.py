"""The Stop threshold delta of two-stage risk identification, chosen on validation clips.

``identify_risk(..., delta=0.0)`` scores every clip as if it fired; ``with_threshold`` then
re-decides which clips fire for any delta without running the network again, and
``choose_delta`` picks a delta on labelled clips for one of two objectives:

- ``"f1"``: the best (clip, agent) F1. Firing more finds more risk objects, firing less avoids
  false alarms; F1 weighs both (RiskBench's view).
- ``"macc"``: the best mean over causes of mAcc (the paper's Table I). mAcc never penalises
  firing, so among the deltas that reach the best mAcc the largest is taken: the one with the
  fewest false alarms at that mAcc.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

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


#: What ``choose_delta`` can maximise.
DELTA_OBJECTIVES: tuple[str, ...] = ("f1", "macc")


def mean_macc(method_result: dict[str, Any]) -> float:
    """Mean over the causes with samples of a method's mAcc (percent; 0 without samples)."""
    values = [v for v in method_result["mAcc"].values() if v is not None]
    return float(np.mean(values)) if values else 0.0


def choose_delta(
    clips: Sequence[Clip],
    predictions: Sequence[RiskPrediction],
    grid: Sequence[float] = DELTA_GRID,
    objective: str = "f1",
) -> tuple[float, float]:
    """The delta in ``grid`` that maximises ``objective`` on ``clips`` (see the module docstring).

    Ties go to the smallest delta for ``"f1"`` and to the largest for ``"macc"``.

    Returns:
        ``(delta, the objective's value in percent)``.
    """
    from raist.metrics.evaluate import evaluate_predictions

    if objective not in DELTA_OBJECTIVES:
        raise ValueError(f"delta objective: expected one of {DELTA_OBJECTIVES}, got {objective!r}")
    best = (float(grid[0]), -1.0)
    for delta in grid:
        res = evaluate_predictions(clips, with_threshold(predictions, delta))
        method = next(iter(res["methods"].values()))
        value = float(method["f1"] or 0.0) if objective == "f1" else mean_macc(method)
        if value > best[1] or (objective == "macc" and value == best[1]):
            best = (float(delta), value)
    return best
