"""Risk-object identification metrics: IoU, mAcc over IoU thresholds, pair F1, false-alarm rate.

``MeanAccuracy`` is the mAcc of the paper's Table I (the evaluator of Li et al., "Who make drivers
stop?"): over all ground-truth samples of one cause, a sample is correct at threshold ``th`` when
IoU(predicted box, ground-truth box) > ``th``; a sample where the method did not fire (or gave no
box) is wrong; mAcc is the mean accuracy over ``th`` in 0.50:0.05:0.95. When a sample has several
ground-truth boxes (several risk objects, or the members of risk groups) the best match counts.

``PairF1`` and ``FalseAlarmRate`` are the object-level scores RiskBench reports: precision, recall
and F1 over (clip, agent) pairs, and the fraction of clips without a risk object where the method
fired (the evaluator counts a firing that names an object, on the clips whose label blames no
agent).

All ``compute`` methods return fractions in [0, 1] (``None`` where nothing was counted); the
evaluator turns them into percent.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

#: The 10 IoU thresholds of mAcc: 0.50, 0.55, ..., 0.95.
IOU_THRESHOLDS: tuple[float, ...] = tuple(round(0.5 + 0.05 * k, 2) for k in range(10))


def box_iou(box: np.ndarray | Iterable[float], boxes: np.ndarray | Iterable[float]) -> np.ndarray:
    """Intersection over union of one box with each of ``boxes``.

    Boxes are ``x1, y1, x2, y2`` in pixels (continuous coordinates, area = width * height). A
    degenerate box (zero area) has IoU 0 with everything.

    **Shape**: ``box`` [4], ``boxes`` [K, 4] (or [4]) -> [K].

    Raises:
        ValueError: when a box does not have 4 coordinates.
    """
    a = np.asarray(box, dtype=np.float64)
    b = np.asarray(boxes, dtype=np.float64)
    if b.ndim == 1:
        b = b[None]
    if a.shape != (4,) or b.ndim != 2 or b.shape[1] != 4:
        raise ValueError(
            f"box_iou expects a box of shape [4] and boxes of shape [K, 4], got {a.shape} and "
            f"{b.shape}"
        )
    iw = np.clip(np.minimum(a[2], b[:, 2]) - np.maximum(a[0], b[:, 0]), 0.0, None)
    ih = np.clip(np.minimum(a[3], b[:, 3]) - np.maximum(a[1], b[:, 1]), 0.0, None)
    inter = iw * ih
    area_a = max(a[2] - a[0], 0.0) * max(a[3] - a[1], 0.0)
    area_b = np.clip(b[:, 2] - b[:, 0], 0.0, None) * np.clip(b[:, 3] - b[:, 1], 0.0, None)
    union = area_a + area_b - inter
    out = np.zeros(b.shape[0], dtype=np.float64)
    ok = union > 0
    out[ok] = inter[ok] / union[ok]
    return out


@dataclass
class MAccResult:
    """The result of ``MeanAccuracy.compute``."""

    mean: float | None  # mAcc: mean of ``by_threshold``, in [0, 1]; None with no samples
    by_threshold: dict[float, float | None]  # accuracy at each IoU threshold, in [0, 1]
    count: int  # number of ground-truth samples


class MeanAccuracy:
    """mAcc of one group of samples (one cause): mean accuracy over IoU thresholds.

    Args:
        thresholds: IoU thresholds; a sample counts at ``th`` when its IoU is strictly greater.
    """

    def __init__(self, thresholds: Iterable[float] = IOU_THRESHOLDS) -> None:
        self.thresholds = tuple(float(t) for t in thresholds)
        if not self.thresholds:
            raise ValueError("MeanAccuracy needs at least one IoU threshold")
        self.reset()

    def reset(self) -> None:
        """Forget every sample."""
        self._correct = np.zeros(len(self.thresholds), dtype=np.int64)
        self._count = 0
        self.ious: list[float] = []  # best IoU per sample (0 where not fired), in update order

    def update(
        self, pred_box: np.ndarray | Iterable[float] | None, gt_boxes: np.ndarray | Iterable[float]
    ) -> float:
        """Add one ground-truth sample.

        Args:
            pred_box: the predicted box ``x1, y1, x2, y2``; ``None`` when the method did not fire
                or gave no box (the sample is wrong at every threshold).
            gt_boxes: the ground-truth box(es) ``[K, 4]`` (or one ``[4]``); the best match counts.

        Returns:
            The sample's IoU (0 when ``pred_box`` is None).

        **Shape**: ``pred_box`` [4] or None, ``gt_boxes`` [K, 4] with K >= 1.
        """
        gt = np.asarray(gt_boxes, dtype=np.float64).reshape(-1, 4)
        if gt.shape[0] == 0:
            raise ValueError("MeanAccuracy.update needs at least one ground-truth box")
        iou = 0.0 if pred_box is None else float(box_iou(pred_box, gt).max())
        self._correct += np.asarray([iou > t for t in self.thresholds], dtype=np.int64)
        self._count += 1
        self.ious.append(iou)
        return iou

    def compute(self) -> MAccResult:
        """Accuracy per threshold and their mean."""
        if self._count == 0:
            return MAccResult(None, {t: None for t in self.thresholds}, 0)
        acc = self._correct / self._count
        return MAccResult(
            float(acc.mean()),
            {t: float(a) for t, a in zip(self.thresholds, acc, strict=True)},
            self._count,
        )


@dataclass
class PRF:
    """Precision, recall and F1 as fractions (None where the denominator is 0), with counts.

    F1 = 2 TP / (predicted + ground truth): 0 when either count is 0 and the other is not.
    """

    precision: float | None
    recall: float | None
    f1: float | None
    true_positives: int
    predicted: int
    ground_truth: int


class PairF1:
    """Precision / recall / F1 over (clip, agent) pairs.

    Per clip, the predicted positive pairs are the agents the method named (its ``risk_id`` when it
    fired) and the ground-truth positive pairs are the clip's risk objects (``risk_ids`` and the
    members of ``risk_groups``). A true positive is a pair in both.
    """

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Forget every clip."""
        self._tp = 0
        self._pred = 0
        self._gt = 0

    def update(self, predicted_ids: Iterable[int], gt_ids: Iterable[int]) -> tuple[int, int, int]:
        """Add the pairs of one clip.

        Args:
            predicted_ids: track ids the method named as risk objects (empty when it did not fire).
            gt_ids: track ids of the clip's risk objects (empty for clips without one).

        Returns:
            The clip's ``(true positives, predicted, ground truth)`` pair counts.
        """
        pred = {int(i) for i in predicted_ids}
        gt = {int(i) for i in gt_ids}
        counts = (len(pred & gt), len(pred), len(gt))
        self._tp += counts[0]
        self._pred += counts[1]
        self._gt += counts[2]
        return counts

    def compute(self) -> PRF:
        """Precision = TP / predicted, recall = TP / ground truth, F1 their harmonic mean."""
        precision = self._tp / self._pred if self._pred else None
        recall = self._tp / self._gt if self._gt else None
        # F1 = 2 TP / (predicted + ground truth): 0 for a method that names no one where there are
        # risk objects, undefined only where there are neither predictions nor risk objects
        denominator = self._pred + self._gt
        f1 = 2 * self._tp / denominator if denominator else None
        return PRF(precision, recall, f1, self._tp, self._pred, self._gt)


class FalseAlarmRate:
    """Fraction of clips without a risk object where the method fired.

    The evaluator counts the clips whose label blames no agent (Go, sign, red light).
    """

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Forget every clip."""
        self._fired = 0
        self._count = 0

    def update(self, fired: bool, has_risk: bool) -> None:
        """Add one clip; clips with a risk object (``has_risk``) are ignored."""
        if has_risk:
            return
        self._count += 1
        self._fired += int(bool(fired))

    @property
    def count(self) -> int:
        """Number of clips without a risk object seen so far."""
        return self._count

    def compute(self) -> float | None:
        """Fired / clips without a risk object (None when there were none)."""
        return self._fired / self._count if self._count else None
