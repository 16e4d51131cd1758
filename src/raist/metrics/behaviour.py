"""Behaviour metrics: accuracy and average precision for Stop/Go and tactical behaviour (goal).

The classes take arrays (numpy arrays or torch tensors, converted to numpy) so that a training
loop can feed a batch at a time: ``update(probs [B, C], target [B])``. ``compute`` returns fractions
in [0, 1].

Average precision is the area under the precision-recall curve with step (all-points)
interpolation, the way scikit-learn's ``average_precision_score`` defines it:
``AP = sum_n (R_n - R_{n-1}) P_n`` over the distinct score thresholds taken from the highest down,
samples with equal scores entering together.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def _to_numpy(x: Any, name: str) -> np.ndarray:
    """A numpy copy of an array-like or a torch tensor (detached, on the CPU)."""
    if hasattr(x, "detach"):
        x = x.detach().cpu()
        try:
            x = x.numpy()
        except TypeError:  # a dtype numpy lacks (bfloat16, as under bf16-mixed precision)
            x = x.float().numpy()
    arr = np.asarray(x)
    if arr.dtype == object:
        raise TypeError(f"{name}: expected a numeric array or tensor, got {type(x).__name__}")
    return arr


def average_precision(scores: Any, labels: Any) -> float | None:
    """Area under the precision-recall curve (step interpolation over distinct thresholds).

    Args:
        scores: confidence of the positive class per sample (higher = more positive).
        labels: 1 / True for positives, 0 / False for negatives.

    Returns:
        AP in [0, 1]; ``None`` when there is no positive sample (AP is undefined).

    **Shape**: ``scores`` [S], ``labels`` [S].

    Raises:
        ValueError: when the shapes differ or a score is not finite.
    """
    s = _to_numpy(scores, "scores").astype(np.float64).reshape(-1)
    y = _to_numpy(labels, "labels").reshape(-1).astype(bool)
    if s.shape != y.shape:
        raise ValueError(f"average_precision: {s.size} scores but {y.size} labels")
    if not np.isfinite(s).all():
        raise ValueError("average_precision: scores must be finite (got NaN/inf)")
    positives = int(y.sum())
    if positives == 0:
        return None
    order = np.argsort(-s, kind="stable")
    s, y = s[order], y[order]
    # the last index of each run of equal scores is where a threshold takes all of them in
    last = np.r_[np.flatnonzero(np.diff(s) != 0), s.size - 1]
    tp = np.cumsum(y)[last]
    fp = (last + 1) - tp
    precision = tp / (tp + fp)
    recall = tp / positives
    return float(np.sum(np.diff(np.r_[0.0, recall]) * precision))


class MulticlassAccuracy:
    """Top-1 accuracy of class probabilities (or logits) against integer targets."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Forget every sample."""
        self._correct = 0
        self._count = 0

    def update(self, probs: Any, target: Any) -> None:
        """Add a batch.

        **Shape**: ``probs`` [B, C], ``target`` [B] (class indices in [0, C)).
        """
        p = _to_numpy(probs, "probs")
        t = _to_numpy(target, "target").reshape(-1).astype(np.int64)
        if p.ndim != 2 or p.shape[0] != t.shape[0]:
            raise ValueError(
                f"MulticlassAccuracy.update: expected probs [B, C] and target [B], got "
                f"{p.shape} and {t.shape}"
            )
        self._correct += int((p.argmax(axis=1) == t).sum())
        self._count += int(t.shape[0])

    def compute(self) -> float | None:
        """Correct / samples (None before any sample)."""
        return self._correct / self._count if self._count else None


class MeanAveragePrecision:
    """Per-class AP (one class against the rest) and their mean (mAP).

    Classes without a positive sample have no AP (``None``) and are left out of the mean.

    Args:
        num_classes: C.
    """

    def __init__(self, num_classes: int) -> None:
        if num_classes < 1:
            raise ValueError(f"num_classes must be >= 1, got {num_classes}")
        self.num_classes = num_classes
        self.reset()

    def reset(self) -> None:
        """Forget every sample."""
        self._probs: list[np.ndarray] = []
        self._target: list[np.ndarray] = []

    def update(self, probs: Any, target: Any) -> None:
        """Add a batch.

        **Shape**: ``probs`` [B, C] (any monotone score per class), ``target`` [B].
        """
        p = _to_numpy(probs, "probs").astype(np.float64)
        t = _to_numpy(target, "target").reshape(-1).astype(np.int64)
        if p.ndim != 2 or p.shape[1] != self.num_classes or p.shape[0] != t.shape[0]:
            raise ValueError(
                f"MeanAveragePrecision.update: expected probs [B, {self.num_classes}] and target "
                f"[B], got {p.shape} and {t.shape}"
            )
        if t.size and (t.min() < 0 or t.max() >= self.num_classes):
            raise ValueError(
                f"MeanAveragePrecision.update: target values must be in [0, {self.num_classes}), "
                f"got {sorted(set(t.tolist()))}"
            )
        self._probs.append(p)
        self._target.append(t)

    def per_class(self) -> list[float | None]:
        """AP of each class (None for a class with no positive sample)."""
        if not self._probs:
            return [None] * self.num_classes
        p = np.concatenate(self._probs)
        t = np.concatenate(self._target)
        return [average_precision(p[:, c], t == c) for c in range(self.num_classes)]

    def compute(self) -> float | None:
        """mAP: the mean of the defined per-class APs (None when none is defined)."""
        aps = [a for a in self.per_class() if a is not None]
        return float(np.mean(aps)) if aps else None


class BinaryStats:
    """Accuracy and AP of a binary score, e.g. P(Stop) against the Stop/Go label.

    Args:
        threshold: a sample is predicted positive when its score is >= ``threshold``.
    """

    def __init__(self, threshold: float = 0.5) -> None:
        self.threshold = threshold
        self.reset()

    def reset(self) -> None:
        """Forget every sample."""
        self._scores: list[np.ndarray] = []
        self._labels: list[np.ndarray] = []

    def update(self, scores: Any, labels: Any) -> None:
        """Add a batch.

        **Shape**: ``scores`` [B] (probability of the positive class), ``labels`` [B] (bool).
        """
        s = _to_numpy(scores, "scores").astype(np.float64).reshape(-1)
        y = _to_numpy(labels, "labels").reshape(-1).astype(bool)
        if s.shape != y.shape:
            raise ValueError(f"BinaryStats.update: {s.size} scores but {y.size} labels")
        self._scores.append(s)
        self._labels.append(y)

    @property
    def count(self) -> int:
        """Number of samples seen."""
        return int(sum(s.size for s in self._scores))

    def accuracy(self) -> float | None:
        """Fraction of samples whose thresholded score equals the label."""
        if self.count == 0:
            return None
        s = np.concatenate(self._scores)
        y = np.concatenate(self._labels)
        return float(((s >= self.threshold) == y).mean())

    def average_precision(self) -> float | None:
        """AP of the score for the positive class (None without a positive sample)."""
        if self.count == 0:
            return None
        return average_precision(np.concatenate(self._scores), np.concatenate(self._labels))
