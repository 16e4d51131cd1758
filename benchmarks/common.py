"""Helpers shared by the benchmark scripts (run them as ``python benchmarks/<script>.py``)."""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from pathlib import Path

import torch

from raist.data.clip import Clip
from raist.risk.intervention import reblend
from raist.risk.predictions import RiskPrediction, read_predictions
from raist.risk.threshold import with_threshold


def matmul_gflops(size: int = 1024, iters: int = 10) -> float:
    """Achieved GFLOP/s of a float32 square matmul loop: the machine's rate in this run."""
    a, b = torch.randn(size, size), torch.randn(size, size)
    a @ b
    start = time.perf_counter()
    for _ in range(iters):
        a @ b
    return 2 * size**3 * iters / (time.perf_counter() - start) / 1e9


def run_predictions(bench: Path, run: str, split: str, clips: Sequence[Clip], *,
                    decided: bool) -> list[RiskPrediction]:
    """The predictions of ``run`` of a ``raist benchmark`` output on ``split``, as it chose.

    Read from ``bench/predictions/<run>.<split>.jsonl`` and re-blended at the removal-head
    weight w the run chose on validation (``results.json`` ``thresholds``). With ``decided``
    they are also decided at its validation delta, epsilon and tau (the rule of the F1 and
    false-alarm columns); without, every clip fires as stored (Table I's rule).

    Raises:
        ValueError: ``decided`` and no thresholds for ``run``, naming the known runs.
    """
    thresholds = json.loads((bench / "results.json").read_text()).get("thresholds", {})
    if decided and run not in thresholds:
        raise ValueError(f"{bench}/results.json has no thresholds for run {run!r}; known: "
                         f"{', '.join(sorted(thresholds))}")
    t = thresholds.get(run, {})
    preds = read_predictions(bench / "predictions" / f"{run.replace('/', '-')}.{split}.jsonl")
    if t.get("head_weight") is not None:
        preds = reblend(clips, preds, float(t["head_weight"]))
    if decided:
        preds = with_threshold(preds, t["delta"], t.get("epsilon", 0.0), t.get("tau", 0.0))
    return preds


def predictions_in_order(path: Path, clips: Sequence[Clip]) -> list[RiskPrediction]:
    """The predictions of ``path`` for ``clips``, in their order.

    Raises:
        ValueError: the file has no prediction for a clip, naming the first.
    """
    by_clip = {p.clip_id: p for p in read_predictions(path)}
    missing = [c.clip_id for c in clips if c.clip_id not in by_clip]
    if missing:
        raise ValueError(f"{path} has no prediction for {len(missing)} clip(s) of the split, "
                         f"e.g. {missing[0]!r}; is it a prediction file of this dataset's "
                         "split, made by `raist benchmark` at delta = 0?")
    return [by_clip[c.clip_id] for c in clips]
