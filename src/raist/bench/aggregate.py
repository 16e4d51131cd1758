"""From the runs' predictions to the benchmark's numbers: thresholds, evaluation, seed means.

Two rules make each method's rows (``docs/../PROTOCOL.md``, "Numbers"):

- ``every clip`` (Table I's rule): the predictions at delta = 0; every clip with agents fires
  and names one, as random and range do, so the mAcc columns compare which object each method
  names;
- ``f1``: the (delta, epsilon, tau) with the best F1 on the validation split, chosen per run
  (``raist.risk.threshold.choose_thresholds``; epsilon only for methods whose scores are
  removals, ``MethodSpec.removal_scores``, tau only for those whose predictions carry a cause
  head's ``p_agent_cause``), applied to its test predictions. Methods without a
  P(Stop) (random, range) have no such row.

Every run is an entry of ``evaluate_predictions``' schema (``results["methods"]``, names
``raist/s1`` and ``raist@f1/s1``). A row's aggregate over its runs is the mean and the standard
deviation (ddof = 1) of each cell over the seeds, and the 95 % bootstrap interval of that mean
(``Bootstrap.mean_distribution``: one draw of the test clips for all seeds, so the interval
holds the clips' noise; the std is the seeds'). Comparisons of RAIST (or other lead rows)
against each other row are paired bootstraps of those means
(``raist.metrics.compare.compare_seed_means``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np

from raist.bench.config import Row, Run
from raist.data.clip import Clip
from raist.data.vocab import AGENT_CAUSES
from raist.metrics.bootstrap import Bootstrap, percentile_interval
from raist.metrics.compare import compare_seed_means
from raist.metrics.evaluate import (
    clip_stratum,
    evaluate_predictions,
    group_by_method,
    score_method,
)
from raist.risk.predictions import RiskPrediction

#: The rules of a method's rows: name suffix ("" for every clip) and description.
RULES: dict[str, str] = {
    "": "every clip fires (delta = 0)",
    "@f1": ("delta, epsilon and tau chosen for the best validation F1 (with at most "
            "``max_false_alarm`` % validation false alarms when the benchmark caps them)"),
}

#: Cells of Table I besides the causes' mAcc.
OTHER_CELLS: tuple[str, ...] = ("f1", "false_alarm")


def entry_name(run: Run, rule: str) -> str:
    """The name of ``run``'s entry under ``rule``: ``raist/s1``, ``raist@f1/s1``, ``range``."""
    base = run.row.name + rule
    return base if run.seed is None else f"{base}/s{run.seed}"


def threshold_runs(
    runs: Sequence[Run],
    val: Sequence[Clip],
    predictions: dict[str, dict[str, list[RiskPrediction]]],
    max_false_alarm: float | None = None,
) -> tuple[dict[str, list[RiskPrediction]], dict[str, dict[str, float]]]:
    """Each run with a P(Stop) at its validation-F1 thresholds, on test.

    Args:
        runs: the runs.
        val: the labelled validation clips.
        predictions: ``{split: {run name: predictions at delta 0}}`` for "val" and "test".
        max_false_alarm: the most validation false alarms (percent) a choice may have
            (``choose_thresholds``); None: no cap.

    Returns:
        ``({entry name: test predictions}, {run name: {"delta", "epsilon", "tau",
        "val_f1", "val_false_alarm"}})``.
    """
    from raist.methods import get_method
    from raist.risk.threshold import EPSILON_GRID, choose_thresholds, with_threshold

    chosen: dict[str, dict[str, float]] = {}
    out: dict[str, list[RiskPrediction]] = {}
    for run in runs:
        scored = predictions["val"][run.name]
        if not scored or any(p.p_stop is None for p in scored):
            continue
        removals = get_method(run.row.method).removal_scores
        best = choose_thresholds(val, scored, epsilons=EPSILON_GRID if removals else (0.0,),
                                 objective="f1", max_false_alarm=max_false_alarm)
        chosen[run.name] = {"delta": best.delta, "epsilon": best.epsilon, "tau": best.tau,
                            "val_f1": best.value, "val_false_alarm": best.false_alarm}
        name = entry_name(run, "@f1")
        out[name] = [dataclasses.replace(p, method=name) for p in
                     with_threshold(predictions["test"][run.name], best.delta, best.epsilon,
                                    best.tau)]
    return out, chosen


def blend_runs(
    runs: Sequence[Run],
    clips: dict[str, list[Clip]],
    predictions: dict[str, dict[str, list[RiskPrediction]]],
) -> tuple[dict[str, dict[str, list[RiskPrediction]]], dict[str, float]]:
    """Each run with a removal head re-blended at the w of its best validation mean mAcc.

    ``raist.risk.threshold.choose_head_weight`` on "val" at delta = 0; then the run's val and
    test predictions are re-blended at that w (``raist.risk.intervention.reblend``). Runs
    without the head are left as they are.

    Returns:
        ``({split: {run name: predictions}}, {run name: w})`` (only the runs with a head in
        the second).
    """
    from raist.risk.intervention import reblend
    from raist.risk.threshold import choose_head_weight, has_head_parts

    out = {split: dict(by_run) for split, by_run in predictions.items()}
    chosen: dict[str, float] = {}
    for run in runs:
        scored = predictions["val"].get(run.name)
        if not scored or not has_head_parts(scored):
            continue
        weight, _ = choose_head_weight(clips["val"], scored)
        chosen[run.name] = weight
        for split in ("val", "test"):
            if run.name in out[split]:
                out[split][run.name] = reblend(clips[split], out[split][run.name], weight)
    return out, chosen


def ensemble_runs(
    rows: Sequence[Row],
    runs: Sequence[Run],
    clips: dict[str, list[Clip]],
    predictions: dict[str, dict[str, list[RiskPrediction]]],
    *,
    per_row: bool = True,
    joint: Sequence[tuple[str, tuple[str, ...]]] = (),
) -> tuple[list[Row], list[Run], dict[str, dict[str, list[RiskPrediction]]]]:
    """The table with, after each network row of several seeded runs, their ensemble.

    The ensemble row ``<row>-ens`` has one run whose predictions on every split are the mean
    of its row's runs' predictions at delta = 0 (``raist.risk.ensemble.average_predictions``:
    the mean P(Stop), removal scores and, with a removal head, the mean parts of its blend,
    so ``blend_runs`` chooses the ensemble's own w). Rows without a network (random) and rows
    with fewer than two runs predicted on every split get none. ``per_row`` False leaves
    those out.

    ``joint`` adds, after the rows, ensembles across rows: ``(name, (row, ...))`` averages
    every seed's network of each of those rows (one method, e.g. RAIST's recipe and a
    variant of it), as one run ``name``.

    Returns:
        ``(rows, runs, predictions)`` with the ensemble rows, their runs and their
        predictions added (the arguments are not changed).

    Raises:
        ValueError: a run that has no prediction for one of the clips of a split.
    """
    from raist.methods import get_method
    from raist.risk.ensemble import average_predictions

    out_rows: list[Row] = []
    out_runs = list(runs)
    out = {split: dict(by_run) for split, by_run in predictions.items()}

    def predicted(of: Sequence[Row]) -> list[Run]:
        return [r for r in runs if r.row in of and r.seed is not None
                and all(r.name in by_run for by_run in predictions.values())]

    def add(ens: Row, members: list[Run]) -> None:
        out_rows.append(ens)
        out_runs.append(Run(ens, None))
        for split, by_run in predictions.items():
            member_preds = []
            for r in members:
                by_clip = {p.clip_id: p for p in by_run[r.name]}
                missing = [c.clip_id for c in clips[split] if c.clip_id not in by_clip]
                if missing:
                    raise ValueError(f"ensemble {ens.name}: run {r.name} has no {split} "
                                     f"prediction for {len(missing)} clip(s), e.g. "
                                     f"{missing[0]!r}; identify that run again")
                member_preds.append([by_clip[c.clip_id] for c in clips[split]])
            out[split][ens.name] = [dataclasses.replace(p, method=ens.name) for p in
                                    average_predictions(clips[split], member_preds, delta=0.0)]

    for row in rows:
        out_rows.append(row)
        mine = predicted([row])
        if not per_row or len(mine) < 2 or get_method(row.method).network is None:
            continue
        add(dataclasses.replace(row, name=f"{row.name}-ens", seeded=False,
                                ensemble_of=(row.name,),
                                title=f"{row.title}, ensemble of {len(mine)} seeds"), mine)
    by_name = {row.name: row for row in rows}
    for name, sources in joint:
        unknown = [s for s in sources if s not in by_name]
        if unknown:
            raise ValueError(f"ensemble {name}: no row {', '.join(map(repr, unknown))} in "
                             f"this table; its rows: {' '.join(by_name)}")
        of = [by_name[s] for s in sources]
        methods = {r.method for r in of}
        if len(methods) > 1 or get_method(of[0].method).network is None:
            raise ValueError(f"ensemble {name}: its rows must be network rows of one method, "
                             f"got {', '.join(f'{r.name} ({r.method})' for r in of)}")
        mine = predicted(of)
        if len(mine) < 2:
            raise ValueError(f"ensemble {name}: the rows {', '.join(sources)} have "
                             f"{len(mine)} seeded run(s) predicted on every split; it needs "
                             "two or more")
        add(dataclasses.replace(of[0], name=name, seeded=False, ensemble_of=tuple(sources),
                                flags=(), title=f"ensemble of {len(mine)} networks "
                                f"({', '.join(sources)})"), mine)
    return out_rows, out_runs, out


def spread(values: Sequence[float | None]) -> dict[str, Any]:
    """``{"mean", "std", "values"}`` over the seeds (None where any run lacks the value)."""
    if not values or any(v is None for v in values):
        return {"mean": None, "std": None, "values": list(values)}
    arr = np.asarray(values, dtype=np.float64)
    return {"mean": float(arr.mean()), "std": float(arr.std(ddof=1)) if arr.size > 1 else None,
            "values": [float(v) for v in arr]}


def aggregate_rows(
    rows: Sequence[Row],
    runs: Sequence[Run],
    clips: Sequence[Clip],
    predictions: Sequence[RiskPrediction],
    results: dict[str, Any],
    *,
    resamples: int,
    seed: int,
) -> dict[str, dict[str, Any]]:
    """Every (row, rule) over its runs: the mean, std and interval of each cell (module doc).

    Args:
        rows: the table's rows.
        runs: their runs.
        clips: the labelled clips the results are on.
        predictions: every entry's predictions on ``clips``.
        results: ``evaluate_predictions(clips, predictions)``.
        resamples: bootstrap resamples of the intervals (0: none).
        seed: their seed.

    Returns:
        ``{row name + rule: {"row", "title", "rule", "runs": [entry names], "seeds",
        "mAcc": {cause: cell}, "f1": cell, "false_alarm": cell}}`` with ``cell = {"mean",
        "std", "values", "ci"}`` (percent), in row order, the rules of each row together.
    """
    grouped = group_by_method(predictions)
    strata = np.array([clip_stratum(c) for c in clips], dtype=np.int64)
    boot = Bootstrap(strata, resamples, seed) if resamples else None
    out: dict[str, dict[str, Any]] = {}
    for row in rows:
        mine = [r for r in runs if r.row == row]
        for rule in RULES:
            names = [entry_name(r, rule) for r in mine if entry_name(r, rule) in grouped]
            if not names:
                continue
            points = [results["methods"][n] for n in names]
            dist = (boot.mean_distribution([score_method(clips, grouped[n])[1] for n in names])
                    if boot is not None else None)

            def cell(values: list[float | None], key: str,
                     dist: dict[str, np.ndarray] | None = dist) -> dict[str, Any]:
                over = spread(values)
                ci = (percentile_interval(dist[key])
                      if dist is not None and over["mean"] is not None else None)
                over["ci"] = None if ci is None else [100.0 * ci[0], 100.0 * ci[1]]
                return over

            out[row.name + rule] = {
                "row": row.name, "title": row.title, "rule": rule or "every clip",
                "runs": names, "seeds": [r.seed for r in mine if entry_name(r, rule) in names],
                "mAcc": {c: cell([p["mAcc"][c] for p in points], c) for c in AGENT_CAUSES},
                **{k: cell([p[k] for p in points], k) for k in OTHER_CELLS},
            }
    return out


def family_of(clip: Clip) -> str:
    """The network family a simulated clip was made on (``meta["family"]``; "unknown")."""
    return str(clip.meta.get("family", "unknown"))


def by_family(
    rows: Sequence[Row],
    runs: Sequence[Run],
    clips: Sequence[Clip],
    predictions: Sequence[RiskPrediction],
) -> dict[str, Any]:
    """Table I's rule per network family: each row's seed-mean mAcc per family and cause.

    A benchmark's test split can hold a family that no training or validation clip uses (the
    standard preset's ``suburb``); its validation numbers then say nothing about it. Without
    intervals (the cells are small); the counts say how small.

    Returns:
        ``{"families": [name], "n_samples": {family: {cause: int}}, "rows": {row name:
        {"title", "mAcc": {family: {cause: pct or None}}}}}``, empty when the clips hold fewer
        than two families.
    """
    families = sorted({family_of(c) for c in clips})
    if len(families) < 2:
        return {}
    out: dict[str, Any] = {"families": families, "n_samples": {}, "rows": {}}
    for row in rows:
        out["rows"][row.name] = {"title": row.title, "mAcc": {}}
    for family in families:
        mine = [c for c in clips if family_of(c) == family]
        ids = {c.clip_id for c in mine}
        results = evaluate_predictions(mine, [p for p in predictions if p.clip_id in ids],
                                       resamples=0)
        out["n_samples"][family] = results["n_samples"]
        for row in rows:
            names = [entry_name(r, "") for r in runs if r.row == row]
            points = [results["methods"][n]["mAcc"] for n in names if n in results["methods"]]
            out["rows"][row.name]["mAcc"][family] = {
                c: spread([p[c] for p in points])["mean"] if points else None
                for c in AGENT_CAUSES}
    return out


def row_label(row: dict[str, Any]) -> str:
    """A row's title in the comparisons' sentences."""
    return row["title"] + ("" if row["rule"] == "every clip" else ", delta for F1")


def compare_rows(
    aggregate: dict[str, dict[str, Any]],
    clips: Sequence[Clip],
    predictions: Sequence[RiskPrediction],
    *,
    resamples: int,
    seed: int,
    leads: Sequence[str] = ("raist",),
) -> dict[str, dict[str, Any]]:
    """Paired comparisons of each lead row's seed mean against every other row's, per rule.

    Two leads are compared once (the first named against the second).

    Returns:
        ``{"raist vs li2020": compare_seed_means(...), "raist@f1 vs li2020@f1": ...}``, the
        sides labelled with the rows' titles and ``"rule"`` added; empty without a lead row or
        without resamples.
    """
    if not resamples:
        return {}
    out = {}
    for k, lead in enumerate(leads):
        for rule in RULES:
            a = aggregate.get(lead + rule)
            if a is None:
                continue
            for key, b in aggregate.items():
                if (b["row"] in leads[:k + 1]
                        or (b["rule"] == "every clip") != (rule == "")):
                    continue
                cmp = compare_seed_means(clips, predictions, a["runs"], b["runs"],
                                         label_a=row_label(a), label_b=row_label(b), seed=seed,
                                         resamples=resamples)
                out[f"{lead + rule} vs {key}"] = {**cmp, "rule": a["rule"]}
    return out


def evaluate_benchmark(
    rows: Sequence[Row],
    runs: Sequence[Run],
    clips: dict[str, list[Clip]],
    predictions: dict[str, dict[str, list[RiskPrediction]]],
    *,
    resamples: int,
    seed: int,
    leads: Sequence[str] = ("raist",),
    max_false_alarm: float | None = None,
) -> dict[str, Any]:
    """Thresholds on validation, then test evaluated once: the whole results dictionary.

    Args:
        rows: the table's rows.
        runs: their runs.
        clips: the labelled "val" and "test" clips.
        predictions: ``{split: {run name: predictions at delta 0}}``.
        resamples: bootstrap resamples of the test intervals and comparisons.
        seed: their seed.
        leads: the rows compared with every other row.
        max_false_alarm: the cap of the validation false alarms of the thresholds
            (``threshold_runs``); None: none.

    Returns:
        ``evaluate_predictions``' schema of the test split with one entry per run and rule,
        plus ``"aggregate"`` (``aggregate_rows``), ``"comparisons"`` (``compare_rows``),
        ``"thresholds"`` (per run; ``"head_weight"``, the blend of a run with a removal head,
        chosen on validation mAcc by ``blend_runs``), ``"by_family"`` (``by_family``, on
        test) and ``"validation"``: the same on
        validation at delta = 0 (the entries and their aggregate, without intervals).
    """
    predictions, weights = blend_runs(runs, clips, predictions)
    at_f1, thresholds = threshold_runs(runs, clips["val"], predictions,
                                       max_false_alarm=max_false_alarm)
    for name, weight in weights.items():
        thresholds.setdefault(name, {})["head_weight"] = weight
    predictions_at_zero = [p for preds in predictions["test"].values() for p in preds]
    test = predictions_at_zero + [p for preds in at_f1.values() for p in preds]
    results = evaluate_predictions(clips["test"], test, resamples=resamples, seed=seed)
    aggregate = aggregate_rows(rows, runs, clips["test"], test, results, resamples=resamples,
                               seed=seed)
    val_preds = [p for preds in predictions["val"].values() for p in preds]
    val = evaluate_predictions(clips["val"], val_preds, resamples=0)
    val["aggregate"] = aggregate_rows(rows, runs, clips["val"], val_preds, val, resamples=0,
                                      seed=seed)
    return {**results, "aggregate": aggregate, "thresholds": thresholds,
            "max_false_alarm": max_false_alarm,
            "by_family": by_family(rows, runs, clips["test"], predictions_at_zero),
            "comparisons": compare_rows(aggregate, clips["test"], test,
                                        resamples=resamples, seed=seed, leads=leads),
            "validation": val}
