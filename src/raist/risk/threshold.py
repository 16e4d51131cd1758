"""The thresholds of risk identification, chosen on validation clips.

Two-stage identification fires when P(Stop) >= delta and names argmax_i s_i. A third stage
names nobody when no removal helps: when the best removal raises P(Go) by less than epsilon,
``max_i s_i - P(Go | clip) < epsilon`` (a stop at a sign or a red light has no agent whose
removal lets the ego go). Such a clip still predicts Stop, but names no object. A fourth
rule, the cause gate, names nobody when the network's cause head gives the agent causes less
than tau, ``p_agent_cause < tau`` (``RiskPrediction.p_agent_cause``): RAIST learns the cause of
a stop beside Stop/Go, and a stop at a sign or a red light is one that no agent causes.
Predictions without ``p_agent_cause`` are never gated.

``identify_risk(..., delta=0.0)`` scores every clip as if it fired; ``with_threshold`` then
re-decides which clips fire and name for any (delta, epsilon, tau) without running the network
again, and ``choose_delta`` / ``choose_thresholds`` pick them on labelled clips for one of two
objectives:

- ``"f1"``: the best (clip, agent) F1. Firing more finds more risk objects, firing less avoids
  false alarms; F1 weighs both (RiskBench's view).
- ``"macc"``: the best mean over causes of mAcc (the paper's Table I). mAcc never penalises
  firing, so among the deltas that reach the best mAcc the largest is taken: the one with the
  fewest false alarms at that mAcc.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from raist.data.clip import Clip
from raist.data.vocab import AGENT_CAUSES
from raist.metrics.bootstrap import NO_AGENT
from raist.risk.predictions import RiskPrediction

#: Candidate thresholds tried by ``choose_delta``.
DELTA_GRID: tuple[float, ...] = tuple(round(float(d), 2) for d in np.arange(0.05, 0.96, 0.05))


#: Candidate values of epsilon (the least rise of P(Go) a named removal must bring).
EPSILON_GRID: tuple[float, ...] = (0.0, 0.01, 0.02, 0.05, 0.1, 0.15, 0.2, 0.3, 0.5)

#: Candidate values of tau (the least P(agent cause) of a named clip); 0: no cause gate.
TAU_GRID: tuple[float, ...] = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8)

#: Candidate blends of masking and the removal head (``raist.risk.intervention.reblend``).
HEAD_WEIGHT_GRID: tuple[float, ...] = (0.0, 0.25, 0.5, 0.75, 1.0)


def removal_gain(prediction: RiskPrediction) -> float | None:
    """``max_i s_i - P(Go | clip)``: how much the best single removal raises P(Go).

    None without scores or ``p_stop``.
    """
    if not prediction.scores or prediction.p_stop is None:
        return None
    return max(prediction.scores.values()) - (1.0 - prediction.p_stop)


def with_threshold(predictions: Sequence[RiskPrediction], delta: float,
                   epsilon: float = 0.0, tau: float = 0.0) -> list[RiskPrediction]:
    """Predictions re-decided at ``delta``, ``epsilon`` and ``tau``.

    A clip fires when ``p_stop >= delta``; a fired clip names its risk object only when
    ``removal_gain >= epsilon`` (epsilon = 0 names one on every fired clip) and, where the
    prediction has ``p_agent_cause``, when ``p_agent_cause >= tau`` (tau = 0: no gate).

    Args:
        predictions: predictions made at delta = 0 (every clip with agents names a risk object).
        delta: the new Stop threshold.
        epsilon: the least rise of P(Go) the named removal must bring (0: no third stage).
        tau: the least P(agent cause) of a named clip (0: no cause gate).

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
        gain = removal_gain(p)
        names = (fired and (epsilon <= 0.0 or (gain is not None and gain >= epsilon))
                 and (tau <= 0.0 or p.p_agent_cause is None or p.p_agent_cause >= tau))
        out.append(dataclasses.replace(
            p, fired=fired, risk_id=p.risk_id if names else None,
            risk_box=p.risk_box if names else None))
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
    chosen = choose_thresholds(clips, predictions, grid, (0.0,), objective, taus=(0.0,))
    return chosen.delta, chosen.value


def has_head_parts(predictions: Sequence[RiskPrediction]) -> bool:
    """Whether some prediction kept the parts of a removal-head blend (it can be re-blended)."""
    return any("frees" in p.extra and "masked" in p.extra for p in predictions)


def choose_head_weight(clips: Sequence[Clip], predictions: Sequence[RiskPrediction],
                       grid: Sequence[float] = HEAD_WEIGHT_GRID) -> tuple[float, float]:
    """The blend w in ``grid`` with the best mean mAcc on ``clips`` at delta = 0.

    Ties go to the smallest w (the most weight on masking). Predictions without the parts of
    a blend give ``(0.0, their mean mAcc)``.

    Returns:
        ``(w, mean mAcc in percent)``.
    """
    from raist.risk.intervention import reblend

    if not has_head_parts(predictions):
        grid = (0.0,)
    best = (float(grid[0]), -1.0)
    for weight in grid:
        blended = with_threshold(reblend(clips, predictions, weight), 0.0)
        table = _NamingTable(clips, blended)
        value = table.value(table.named(0.0, 0.0, 0.0), "macc")
        if value > best[1]:
            best = (float(weight), value)
    return best


class Thresholds(NamedTuple):
    """What ``choose_thresholds`` chose, the objective's value and the false alarms there (%)."""

    delta: float
    epsilon: float
    tau: float
    value: float
    false_alarm: float = float("nan")


def choose_thresholds(
    clips: Sequence[Clip],
    predictions: Sequence[RiskPrediction],
    grid: Sequence[float] = DELTA_GRID,
    epsilons: Sequence[float] = EPSILON_GRID,
    objective: str = "f1",
    taus: Sequence[float] = TAU_GRID,
    max_false_alarm: float | None = None,
) -> Thresholds:
    """The (delta, epsilon, tau) that maximises ``objective`` on ``clips``.

    Ties go to the smallest delta, epsilon and tau for ``"f1"``; for ``"macc"`` (which never
    gains from naming fewer) to the largest delta and the smallest epsilon and tau. ``taus``
    are tried only when some prediction has ``p_agent_cause``.

    ``max_false_alarm`` (percent) keeps only the thresholds whose false alarms on ``clips``
    (the share of the clips that blame no agent where one is named) are at most that: the
    operating point "the best F1 with at most so many false alarms". Where no threshold of the
    grids gets there, the one with the fewest false alarms is taken (ties: the best objective).
    """
    if objective not in DELTA_OBJECTIVES:
        raise ValueError(f"delta objective: expected one of {DELTA_OBJECTIVES}, got {objective!r}")
    if not any(p.p_agent_cause is not None for p in predictions):
        taus = (0.0,)
    table = _NamingTable(clips, predictions)
    nan = float("nan")
    best = Thresholds(float(grid[0]), float(epsilons[0]), float(taus[0]), -1.0, nan)
    fewest = best  # the fewest false alarms, for a cap that no threshold reaches
    for tau in taus:
        for epsilon in epsilons:
            for delta in grid:
                named = table.named(delta, epsilon, tau)
                value, alarms = table.value(named, objective), table.false_alarm(named)
                here = Thresholds(float(delta), float(epsilon), float(tau), value, alarms)
                if fewest.value < 0 or alarms < fewest.false_alarm or (
                        alarms == fewest.false_alarm and value > fewest.value):
                    fewest = here
                if max_false_alarm is not None and alarms > max_false_alarm:
                    continue  # NaN (no clip that blames no agent) passes: nothing to alarm on
                tie = value == best.value and _tie_key(here, objective) < _tie_key(best, objective)
                if value > best.value or tie:
                    best = here
    return best if best.value >= 0 else fewest


def _tie_key(chosen: Thresholds, objective: str) -> tuple[float, float, float]:
    """The lower key wins a tie of the objective, whatever the order of the grids.

    The smallest tau, then epsilon, then delta ("macc": the largest delta).
    """
    delta = -chosen.delta if objective == "macc" else chosen.delta
    return (chosen.tau, chosen.epsilon, delta)


class _NamingTable:
    """The objectives of ``evaluate_predictions`` for any set of clips that name their object.

    At any thresholds a clip either names the risk object of its delta = 0 prediction or names
    nobody (not fired, or held back by epsilon or tau), and F1 and mAcc depend on nothing else.
    So one ``score_method`` pass at delta = 0 gives every clip's scores when it names; a
    clip that names nobody scores accuracy 0 and no predicted pair. The objectives are then
    sums over clips, the same numbers as ``evaluate_predictions(clips, with_threshold(...))``
    at a small fraction of its cost.
    """

    def __init__(self, clips: Sequence[Clip], predictions: Sequence[RiskPrediction]) -> None:
        from raist.metrics.evaluate import group_by_method, score_method

        if not clips:
            raise ValueError("no labelled clips to choose thresholds on; give the validation "
                             "clips the predictions were made on")
        base = with_threshold(predictions, 0.0)  # checks them; every clip fires
        methods = group_by_method(base)
        if len(methods) > 1:
            raise ValueError(f"predictions of several methods {list(methods)}; choose the "
                             "thresholds of one method at a time")
        by_clip = next(iter(methods.values()), {})
        _, scores = score_method(clips, by_clip)
        self.stratum, self.accuracy = scores.stratum, scores.accuracy
        self.tp, self.npred = scores.true_positives, scores.predicted
        self.ngt = scores.ground_truth
        preds = [by_clip.get(c.clip_id) for c in clips]
        nan = float("nan")
        self.p_stop = np.array([nan if p is None or p.p_stop is None else p.p_stop
                                for p in preds])
        gains = [None if p is None else removal_gain(p) for p in preds]
        self.gain = np.array([nan if g is None else g for g in gains])
        self.p_agent = np.array([nan if p is None or p.p_agent_cause is None
                                 else p.p_agent_cause for p in preds])
        # a track named (F1 pairs, false alarms); a box alone (e.g. a box-level method) still
        # scores mAcc where its clip names, as in the evaluator
        self.names_track = np.array([p is not None and p.risk_id is not None for p in preds],
                                    bool)
        self.names_any = self.names_track | np.array(
            [p is not None and p.risk_box is not None for p in preds], bool)
        self.causes = [np.flatnonzero(self.stratum == k) for k in range(len(AGENT_CAUSES))]
        self.no_agent = np.flatnonzero(self.stratum == NO_AGENT)

    def named(self, delta: float, epsilon: float, tau: float) -> np.ndarray:
        """Which clips name their object at these thresholds (``with_threshold``'s rule)."""
        out = self.names_any & (self.p_stop >= delta)
        if epsilon > 0.0:
            out &= self.gain >= epsilon  # NaN (no gain) compares False: nobody named
        if tau > 0.0:
            out &= np.isnan(self.p_agent) | (self.p_agent >= tau)
        return out

    def false_alarm(self, named: np.ndarray) -> float:
        """False alarms (percent) when the clips ``named`` name their object.

        NaN without a clip that blames no agent.
        """
        rows = self.no_agent
        alarms = named & self.names_track  # an alarm names a track
        return 100.0 * float(np.mean(alarms[rows])) if rows.size else float("nan")

    def value(self, named: np.ndarray, objective: str) -> float:
        """The objective (percent) when the clips ``named`` name their object."""
        if objective == "f1":
            tp, npred = int(self.tp[named].sum()), int(self.npred[named].sum())
            ngt = int(self.ngt.sum())
            if not npred or not ngt:
                return 0.0
            precision, recall = tp / npred, tp / ngt
            return 0.0 if precision + recall == 0 else 100.0 * (
                2 * precision * recall / (precision + recall))
        accuracy = np.where(named, self.accuracy, 0.0)
        values = [100.0 * float(np.mean(accuracy[rows])) for rows in self.causes if rows.size]
        return float(np.mean(values)) if values else 0.0
