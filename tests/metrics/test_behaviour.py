import numpy as np
import pytest
import torch

from raist.metrics.behaviour import (
    BinaryStats,
    MeanAveragePrecision,
    MulticlassAccuracy,
    average_precision,
)

PROBS = np.array(
    [[0.7, 0.2, 0.1], [0.3, 0.6, 0.1], [0.2, 0.3, 0.5], [0.1, 0.5, 0.4]], dtype=np.float32
)
TARGET = np.array([0, 1, 2, 0])


def test_ap_hand_computed_ranking():
    # ranked labels 1 0 1 0 1: precision at each positive 1, 2/3, 3/5
    ap = average_precision([0.9, 0.8, 0.7, 0.6, 0.5], [1, 0, 1, 0, 1])
    assert ap == pytest.approx((1 + 2 / 3 + 3 / 5) / 3)


def test_ap_ties_enter_together():
    # threshold 0.9: P=1, R=1/2; threshold 0.5 takes both tied samples: P=2/3, R=1
    assert average_precision([0.9, 0.5, 0.5], [1, 1, 0]) == pytest.approx(0.5 + 0.5 * 2 / 3)
    # order inside a tie must not matter
    assert average_precision([0.5, 0.9, 0.5], [0, 1, 1]) == pytest.approx(0.5 + 0.5 * 2 / 3)


def test_ap_edge_cases():
    assert average_precision([0.1, 0.2], [1, 1]) == 1.0
    assert average_precision([0.1, 0.2], [0, 0]) is None
    assert average_precision([0.9, 0.1], [0, 1]) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="scores"):
        average_precision([0.1, 0.2], [1])


def test_map_hand_computed_and_tensor_api():
    m = MeanAveragePrecision(3)
    m.update(torch.from_numpy(PROBS[:2]), torch.from_numpy(TARGET[:2]))
    m.update(PROBS[2:], TARGET[2:])
    # class 0: ranked 1 0 0 1 -> 0.5 * 1 + 0.5 * 2/4; classes 1 and 2 rank their positive first
    assert m.per_class() == pytest.approx([0.75, 1.0, 1.0])
    assert m.compute() == pytest.approx((0.75 + 1 + 1) / 3)


def test_map_skips_classes_without_positives():
    m = MeanAveragePrecision(4)
    m.update(np.c_[PROBS, np.zeros(4)], TARGET)
    assert m.per_class()[3] is None
    assert m.compute() == pytest.approx((0.75 + 1 + 1) / 3)
    with pytest.raises(ValueError, match=r"\[B, 4\]"):
        m.update(PROBS, TARGET)


def test_multiclass_accuracy():
    acc = MulticlassAccuracy()
    acc.update(torch.from_numpy(PROBS), torch.from_numpy(TARGET))
    assert acc.compute() == pytest.approx(3 / 4)
    assert MulticlassAccuracy().compute() is None


def test_binary_stats_stop_go():
    b = BinaryStats(0.5)
    b.update([0.9, 0.4], [True, True])
    b.update(np.array([0.6, 0.2]), np.array([False, False]))
    assert b.count == 4
    assert b.accuracy() == pytest.approx(0.5)
    assert b.average_precision() == pytest.approx(0.5 + 0.5 * 2 / 3)


def test_bfloat16_tensors_are_read():
    probs = torch.from_numpy(PROBS).to(torch.bfloat16)  # as a bf16-mixed training step gives them
    acc = MulticlassAccuracy()
    acc.update(probs, torch.from_numpy(TARGET))
    assert acc.compute() == pytest.approx(3 / 4)
    m = MeanAveragePrecision(3)
    m.update(probs, torch.from_numpy(TARGET))
    assert m.per_class() == pytest.approx([0.75, 1.0, 1.0])
    b = BinaryStats(0.5)
    b.update(torch.tensor([0.9, 0.4], dtype=torch.bfloat16), torch.tensor([True, True]))
    assert b.accuracy() == pytest.approx(0.5)
