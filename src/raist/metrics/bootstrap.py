"""Bootstrap confidence intervals of Table I's cells, from per-clip scores.

The evaluator turns each method's predictions into ``ClipScores``: one row per evaluated clip
with its stratum, its accuracy over the IoU thresholds (an mAcc sample), its (clip, agent) pair
counts (F1) and its alarm flag (false-alarm rate). Every cell of Table I is a function of those
arrays (``cell_values``), so a resample of the clips is a gather of the arrays.

**Resampling.** ``Bootstrap`` draws the clips of the evaluated set with replacement, stratified:
the clips of each cause, the clips where no agent is to blame (Go, sign, red light) and the
unscorable clips are each resampled within themselves, so every resample keeps the number of
samples per cause, and of false-alarm clips, of the benchmark. One resample is an index array
``idx`` of N clip positions where ``idx[j]`` lies in clip j's stratum, so that every per-stratum
mask of the original clips holds for the resample too. The draws depend only on the strata, the
number of resamples and the seed: every method evaluated on the same clips with the same seed
sees the same resamples, which is what a paired comparison needs.

**Intervals.** Percentile intervals: the 2.5th and 97.5th percentiles (linear interpolation)
of a cell over the resamples. A resample where the cell is undefined (F1 without a named pair
or without a ground-truth pair) is left out; a cell undefined on every resample has no
interval (``None``).

All values are fractions in [0, 1], as in ``raist.metrics.risk``; the evaluator turns them into
percent.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from raist.data.vocab import AGENT_CAUSES

#: Stratum of a clip where no agent is to blame (Go, sign, red light): the false-alarm clips.
NO_AGENT = -1

#: Stratum of a clip whose cause is an agent but that names no visible risk object.
UNSCORABLE = -2

#: Resamples of Table I's intervals.
RESAMPLES = 1000

#: Confidence of the intervals.
CONFIDENCE = 0.95

#: Largest number of gathered entries (resamples x clips) held at once.
_CHUNK_ENTRIES = 1 << 21


@dataclass(eq=False)
class ClipScores:
    """Per-clip scores of one method on the evaluated clips, in the clips' order.

    **Shape**: every field is [N] (N clips).
    """

    stratum: np.ndarray  # int64: index in AGENT_CAUSES of an mAcc sample, NO_AGENT or UNSCORABLE
    accuracy: np.ndarray  # float64: share of the IoU thresholds th with IoU > th (samples; else 0)
    true_positives: np.ndarray  # int64: named agents that are risk objects
    predicted: np.ndarray  # int64: named agents (0 or 1)
    ground_truth: np.ndarray  # int64: risk objects of the clip
    alarm: np.ndarray  # bool: the method named an object

    def __post_init__(self) -> None:
        n = self.stratum.shape
        for name in ("accuracy", "true_positives", "predicted", "ground_truth", "alarm"):
            if getattr(self, name).shape != n:
                raise ValueError(f"ClipScores.{name}: expected shape {n} (one value per clip), "
                                 f"got {getattr(self, name).shape}")

    @property
    def num_clips(self) -> int:
        """N."""
        return int(self.stratum.shape[0])


def cell_values(scores: ClipScores, idx: np.ndarray) -> dict[str, np.ndarray]:
    """Table I's cells on each resample ``idx`` of the clips (fractions, NaN where undefined).

    Args:
        scores: per-clip scores.
        idx: clip positions per resample; ``idx[:, j]`` must lie in clip j's stratum (as
            ``Bootstrap`` draws them); ``np.arange(N)[None]`` gives the point estimates.

    Returns:
        ``{cause: mAcc, "f1": F1, "false_alarm": rate}`` for each cause of ``AGENT_CAUSES``,
        each [B]. F1 uses the mAcc samples and the no-agent clips (not the unscorable ones).

    **Shape**: ``idx`` [B, N] -> each value [B].
    """
    b = idx.shape[0]
    out: dict[str, np.ndarray] = {}
    for k, cause in enumerate(AGENT_CAUSES):
        cols = idx[:, scores.stratum == k]  # (B, n_k)
        out[cause] = (scores.accuracy[cols].mean(axis=1) if cols.shape[1]
                      else np.full(b, np.nan))
    pairs = idx[:, scores.stratum != UNSCORABLE]  # (B, n_pairs)
    tp = scores.true_positives[pairs].sum(axis=1)
    pred = scores.predicted[pairs].sum(axis=1)
    gt = scores.ground_truth[pairs].sum(axis=1)
    f1 = np.full(b, np.nan)
    ok = (pred + gt) > 0  # F1 = 2 TP / (predicted + gt), as PairF1; 0 for a resample naming no one
    f1[ok] = 2.0 * tp[ok] / (pred[ok] + gt[ok])
    out["f1"] = f1
    no_agent = idx[:, scores.stratum == NO_AGENT]  # (B, n_no_agent)
    out["false_alarm"] = (scores.alarm[no_agent].mean(axis=1) if no_agent.shape[1]
                          else np.full(b, np.nan))
    return out


def percentile_interval(
    values: np.ndarray, confidence: float = CONFIDENCE
) -> tuple[float, float] | None:
    """The central ``confidence`` percentile interval of ``values``, NaNs left out.

    Returns:
        ``(lo, hi)``, or None when every value is NaN (or there are none).
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence: expected a fraction in (0, 1), got {confidence}")
    v = np.asarray(values, dtype=np.float64)
    v = v[~np.isnan(v)]
    if v.size == 0:
        return None
    tail = 50.0 - 50.0 * confidence  # percent in each tail (2.5 for 0.95)
    lo, hi = np.percentile(v, [tail, 100.0 - tail])
    return float(lo), float(hi)


class Bootstrap:
    """Stratified resamples of N clips with replacement (see the module docstring).

    Args:
        strata: the stratum of each clip (``ClipScores.stratum``), [N].
        resamples: number of resamples B (>= 1).
        seed: seed of the ``numpy.random.Generator`` that draws them.
    """

    def __init__(self, strata: np.ndarray, resamples: int = RESAMPLES, seed: int = 0) -> None:
        if resamples < 1:
            raise ValueError(f"resamples: expected a number of bootstrap resamples >= 1, got "
                             f"{resamples}; use 1000 (the default) for 95 % intervals")
        if int(seed) < 0:
            raise ValueError(f"seed: expected a bootstrap seed >= 0, got {seed}")
        self.strata = np.asarray(strata, dtype=np.int64)
        self.resamples = int(resamples)
        self.seed = int(seed)
        self._members = [np.flatnonzero(self.strata == s) for s in np.unique(self.strata)]

    def indices(self) -> Iterator[np.ndarray]:
        """The resamples, in chunks; every call yields the same ones.

        **Shape**: yields [b, N] int64 chunks, b summing to ``resamples``.
        """
        rng = np.random.default_rng(self.seed)
        n = self.strata.shape[0]
        step = max(1, _CHUNK_ENTRIES // max(n, 1))
        for start in range(0, self.resamples, step):
            b = min(step, self.resamples - start)
            idx = np.empty((b, n), dtype=np.int64)
            for members in self._members:
                idx[:, members] = members[rng.integers(0, members.size, size=(b, members.size))]
            yield idx

    def distribution(self, scores: ClipScores) -> dict[str, np.ndarray]:
        """Every cell of ``cell_values`` on every resample.

        **Shape**: -> each value [resamples].
        """
        self._check(scores)
        chunks = [cell_values(scores, idx) for idx in self.indices()]
        return {key: np.concatenate([c[key] for c in chunks]) for key in chunks[0]}

    def differences(self, a: ClipScores, b: ClipScores) -> dict[str, np.ndarray]:
        """Paired differences a - b of every cell, the same resample for both.

        **Shape**: -> each value [resamples].
        """
        self._check(a)
        self._check(b)
        chunks = []
        for idx in self.indices():
            va, vb = cell_values(a, idx), cell_values(b, idx)
            chunks.append({key: va[key] - vb[key] for key in va})
        return {key: np.concatenate([c[key] for c in chunks]) for key in chunks[0]}

    def mean_distribution(self, runs: Sequence[ClipScores]) -> dict[str, np.ndarray]:
        """Every cell of ``cell_values`` averaged over ``runs`` (e.g. seeds), on every resample.

        Each resample draws the clips once for all runs, so the interval of the mean over
        seeds holds both the clips' noise and what the seeds share. A cell undefined for one
        run on a resample is undefined (NaN) for the mean there. ``mean_distribution([s])`` is
        ``distribution(s)``.

        **Shape**: -> each value [resamples].
        """
        return self._means(runs, ())

    def mean_differences(self, a: Sequence[ClipScores],
                         b: Sequence[ClipScores]) -> dict[str, np.ndarray]:
        """Paired differences mean(a) - mean(b) of every cell, the same resample for all runs.

        ``mean_differences([a], [b])`` is ``differences(a, b)``.

        **Shape**: -> each value [resamples].
        """
        if not b:
            raise ValueError("mean_differences: b holds no run; give the ClipScores of each "
                             "run (seed) of method b")
        return self._means(a, b)

    def _means(self, a: Sequence[ClipScores], b: Sequence[ClipScores]) -> dict[str, np.ndarray]:
        if not a:
            raise ValueError("Bootstrap: no run to average; give the ClipScores of each run "
                             "(seed) of the method")
        for scores in (*a, *b):
            self._check(scores)
        chunks = []
        for idx in self.indices():
            mean_a = _mean_cells([cell_values(s, idx) for s in a])
            if b:
                mean_b = _mean_cells([cell_values(s, idx) for s in b])
                mean_a = {key: mean_a[key] - mean_b[key] for key in mean_a}
            chunks.append(mean_a)
        return {key: np.concatenate([c[key] for c in chunks]) for key in chunks[0]}

    def _check(self, scores: ClipScores) -> None:
        if not np.array_equal(scores.stratum, self.strata):
            raise ValueError("ClipScores.stratum: expected the strata the Bootstrap was built on "
                             "(the same clips in the same order); build one Bootstrap per clip set")


def _mean_cells(cells: Sequence[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """The mean over runs of each cell, per resample (NaN where any run's cell is NaN)."""
    return {key: np.mean(np.stack([c[key] for c in cells]), axis=0) for key in cells[0]}
