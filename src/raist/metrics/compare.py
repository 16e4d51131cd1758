"""Paired comparison of two methods on the same clips: does A beat B beyond the bootstrap noise?

``compare_methods`` scores both methods per clip (``raist.metrics.evaluate``) and draws the
stratified resamples of ``raist.metrics.bootstrap`` once, for both: each resample gives the
difference A - B of every cell of Table I, and the 95 % percentile interval of those
differences decides. A beats B on a cell when the interval excludes zero on A's side (above
zero for mAcc and F1, below zero for the false-alarm rate, where lower is better); B beats A
when it excludes zero on B's side; otherwise they tie. Pairing removes the variance that both
methods share (the same hard clips in a resample), so it separates methods that two unpaired
intervals, overlapping, would not.

A cell with fewer than ``MIN_SAMPLES`` samples gets no verdict: a resample of a handful of
clips is nearly always the same clips, so the percentile interval of a few clips that all
favour A is a single point, [+100, +100] for one clip, however little it proves.

``describe_comparison`` writes the one sentence that reads such a comparison, citing the
intervals; ``format_comparison`` renders it as a small markdown table.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from raist.data.clip import Clip
from raist.data.vocab import AGENT_CAUSES
from raist.metrics.bootstrap import (
    CONFIDENCE,
    NO_AGENT,
    RESAMPLES,
    UNSCORABLE,
    Bootstrap,
    percentile_interval,
)
from raist.metrics.evaluate import (
    CAUSE_TITLES,
    METHOD_TITLES,
    clip_stratum,
    group_by_method,
    score_method,
)
from raist.risk.predictions import RiskPrediction

#: Fewest samples of a cell (clips of the cause; F1 pairs' clips; no-agent clips) for a verdict.
MIN_SAMPLES = 10

#: Cells compared after the causes, with their titles and whether lower is better.
OTHER_CELLS: dict[str, tuple[str, bool]] = {
    "f1": ("F1", False),
    "false_alarm": ("False alarm", True),
}


def _verdict(ci: list[float] | None, lower_is_better: bool, n: int) -> str | None:
    """``"a"``, ``"b"`` or ``"tie"`` from the interval of A - B; None without enough samples."""
    if ci is None or n < MIN_SAMPLES:
        return None
    above, below = ci[0] > 0.0, ci[1] < 0.0
    if not (above or below):
        return "tie"
    return "a" if above != lower_is_better else "b"


def compare_methods(
    clips: Iterable[Clip],
    predictions: Iterable[RiskPrediction],
    a: str,
    b: str,
    *,
    seed: int = 0,
    resamples: int = RESAMPLES,
) -> dict[str, Any]:
    """Paired bootstrap of method ``a`` against method ``b`` on the same ``clips``.

    Args:
        clips: the labelled clips of the evaluated set.
        predictions: predictions holding (at least) methods ``a`` and ``b``.
        a: method name, as in the predictions.
        b: method name, as in the predictions.
        seed: seed of the bootstrap (the same seed as ``evaluate_predictions`` draws the same
            resamples).
        resamples: number of bootstrap resamples.

    Returns:
        ``{"a": a, "b": b, "resamples", "seed": int, "confidence": float, "cells": {cell: {"a",
        "b", "diff": pct, "ci": [lo, hi], "winner": "a" | "b" | "tie" | None, "n": int}}}``
        with one cell per cause of ``AGENT_CAUSES``, then ``"f1"`` and ``"false_alarm"``;
        ``diff`` is a - b in percentage points. A cell undefined for either method has ``None``
        values; ``winner`` is None there and where ``n`` < ``MIN_SAMPLES``.

    Raises:
        ValueError: when ``a`` or ``b`` has no prediction, or as ``evaluate_predictions``.
    """
    return compare_seed_means(clips, predictions, [a], [b], seed=seed, resamples=resamples)


def compare_seed_means(
    clips: Iterable[Clip],
    predictions: Iterable[RiskPrediction],
    a: Sequence[str],
    b: Sequence[str],
    *,
    label_a: str | None = None,
    label_b: str | None = None,
    seed: int = 0,
    resamples: int = RESAMPLES,
) -> dict[str, Any]:
    """Paired bootstrap of the mean over runs ``a`` against the mean over runs ``b``.

    ``a`` and ``b`` name the runs of two methods (e.g. ``["raist/s1", "raist/s2"]``, one per
    training seed); every cell of a side is the mean of its runs' cells, on the point
    estimate and on every resample (``Bootstrap.mean_differences``: one draw of the clips for
    all runs). With one run a side it is ``compare_methods``.

    Returns:
        ``compare_methods``' schema, with ``"a"`` = ``label_a`` (default: ``a[0]``) and
        ``"b"`` = ``label_b``; a cell undefined for any run of a side has ``None`` values.

    Raises:
        ValueError: an empty side, a run without predictions, or as ``evaluate_predictions``.
    """
    clip_list = list(clips)
    grouped = group_by_method(predictions)
    for side, runs in (("a", a), ("b", b)):
        if not runs:
            raise ValueError(f"compare: side {side} names no run; give the method name of each "
                             "run (seed) to average")
    for name in (*a, *b):
        if name not in grouped:
            raise ValueError(f"compare: method {name!r} has no prediction; the predictions hold "
                             f"{sorted(grouped)}")
    strata = np.array([clip_stratum(c) for c in clip_list], dtype=np.int64)
    boot = Bootstrap(strata, resamples, seed)
    scored = {name: score_method(clip_list, grouped[name]) for name in dict.fromkeys((*a, *b))}
    for name, (point, _) in scored.items():
        if clip_list and point["n_predictions"] == 0:
            raise ValueError(f"compare: no prediction of method {name!r} matches a clip of the "
                             f"evaluated set; were its predictions made on another split?")
    diffs = boot.mean_differences([scored[n][1] for n in a], [scored[n][1] for n in b])
    counts = {cause: int(np.sum(strata == k)) for k, cause in enumerate(AGENT_CAUSES)}
    n_pairs = int(np.sum(strata != UNSCORABLE))
    cells: dict[str, dict[str, Any]] = {}
    for cell in (*AGENT_CAUSES, *OTHER_CELLS):
        if cell in counts:
            lower, n = False, counts[cell]
        else:
            lower = OTHER_CELLS[cell][1]
            n = n_pairs if cell == "f1" else int(np.sum(strata == NO_AGENT))
        va, vb = (_mean_point([scored[name][0] for name in side], cell) for side in (a, b))
        ci = percentile_interval(diffs[cell]) if va is not None and vb is not None else None
        interval = None if ci is None else [100.0 * ci[0], 100.0 * ci[1]]
        cells[cell] = {"a": va, "b": vb,
                       "diff": None if interval is None or va is None or vb is None
                       else va - vb,
                       "ci": interval, "winner": _verdict(interval, lower, n), "n": n}
    return {"a": label_a or a[0], "b": label_b or b[0], "resamples": int(resamples),
            "seed": int(seed), "confidence": CONFIDENCE, "cells": cells}


def _mean_point(points: Sequence[dict[str, Any]], cell: str) -> float | None:
    """The mean over runs of one cell's point estimate (percent); None if any run lacks it."""
    values = [p["mAcc"][cell] if cell in p["mAcc"] else p[cell] for p in points]
    if any(v is None for v in values):
        return None
    return values[0] if len(values) == 1 else float(np.mean(values))


def _title(name: str) -> str:
    return METHOD_TITLES.get(name, name)


def _cell_title(cell: str) -> str:
    return CAUSE_TITLES.get(cell) or OTHER_CELLS.get(cell, (cell, False))[0]


def _signed(x: float) -> str:
    return f"{x:+.1f}"


def _value(x: float | None) -> str:
    return "–" if x is None else f"{x:.1f}"


def _diff(c: dict[str, Any]) -> str:
    """``+2.6 [-5.1, +10.3]``: the difference and its interval."""
    return f"{_signed(c['diff'])} [{_signed(c['ci'][0])}, {_signed(c['ci'][1])}]"


def _cited(cell: str, c: dict[str, Any]) -> str:
    return f"{_cell_title(cell)} ({_diff(c)})"


def _join(items: Sequence[str]) -> str:
    if len(items) <= 1:
        return "".join(items)
    return ", ".join(items[:-1]) + " and " + items[-1]


def describe_comparison(comparison: dict[str, Any], cells: Sequence[str] = AGENT_CAUSES) -> str:
    """One sentence that reads a comparison of ``compare_methods`` truthfully, citing intervals.

    For example: "RAIST (ours) beats Range on Crossing Pedestrian (+7.5 [+1.9, +13.2]) and ties
    on Crossing Vehicle (+2.6 [-5.1, +10.3]) (mAcc difference in points, paired 95 % bootstrap
    intervals over 1000 resamples; a win needs an interval that excludes zero)."

    Args:
        comparison: the output of ``compare_methods``.
        cells: the cells the sentence reads (default: the four causes' mAcc).
    """
    a, b = _title(comparison["a"]), _title(comparison["b"])
    table = comparison["cells"]
    groups: dict[str, list[str]] = {"a": [], "b": [], "tie": [], "none": [], "few": []}
    for cell in cells:
        c = table[cell]
        if c["ci"] is None:
            groups["none"].append(_cell_title(cell))
        elif c["winner"] is None:
            count = f"{c['n']} sample{'' if c['n'] == 1 else 's'}"
            groups["few"].append(f"{_cell_title(cell)} ({_diff(c)}, {count})")
        else:
            groups[c["winner"]].append(_cited(cell, c))
    clauses = []
    if groups["a"]:
        clauses.append(f"beats {b} on {_join(groups['a'])}")
    if groups["b"]:
        clauses.append(f"loses to {b} on {_join(groups['b'])}")
    against = {"tie": f" with {b}", "few": f" against {b}", "none": f" with {b}"}
    if groups["tie"]:
        clauses.append(f"ties{'' if clauses else against['tie']} on {_join(groups['tie'])}")
    if groups["few"]:
        clauses.append(f"has too few samples for a verdict{'' if clauses else against['few']} "
                       f"(fewer than {MIN_SAMPLES}) on {_join(groups['few'])}")
    if groups["none"]:
        clauses.append(f"cannot be compared{'' if clauses else against['none']} on "
                       f"{_join(groups['none'])} (no samples)")
    what = ("mAcc difference" if all(c in AGENT_CAUSES for c in cells) else "difference")
    pct = round(100 * comparison["confidence"])
    return (f"{a} {_join(clauses)} ({what} in points, paired {pct} % bootstrap intervals over "
            f"{comparison['resamples']} resamples; a win needs an interval that excludes "
            f"zero).")


def format_comparison(comparison: dict[str, Any]) -> str:
    """The comparison as a markdown table (one row per cell) followed by its sentence."""
    a, b = comparison["a"], comparison["b"]
    pct = round(100 * comparison["confidence"])
    lines = [f"| Cell | {a} | {b} | {a} − {b} [{pct} % paired interval] | Verdict |",
             "|---|:-:|:-:|:-:|---|"]
    for cell, c in comparison["cells"].items():
        lower = OTHER_CELLS.get(cell, ("", False))[1]
        diff = "–" if c["ci"] is None else _diff(c)
        verdict = {"a": f"{a} beats {b}", "b": f"{b} beats {a}", "tie": "ties",
                   None: f"too few samples (< {MIN_SAMPLES})"}[c["winner"]]
        if c["ci"] is None:
            verdict = "no samples"
        title = _cell_title(cell) + (" (lower is better)" if lower else "")
        lines.append(f"| {title} (n={c['n']}) | {_value(c['a'])} | {_value(c['b'])} | {diff} | "
                     f"{verdict} |")
    return "\n".join(lines) + "\n\n" + describe_comparison(comparison) + "\n"
