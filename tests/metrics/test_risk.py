import numpy as np
import pytest

from raist.metrics.risk import (
    IOU_THRESHOLDS,
    FalseAlarmRate,
    MeanAccuracy,
    PairF1,
    box_iou,
)

GT = [0.0, 0.0, 100.0, 100.0]


def test_thresholds_are_the_ten_of_the_paper():
    assert IOU_THRESHOLDS == (0.5, 0.55, 0.6, 0.65, 0.7, 0.75, 0.8, 0.85, 0.9, 0.95)


def test_iou_hand_computed():
    # half-overlapping squares: intersection 50, union 150
    assert box_iou([0, 0, 10, 10], [[5, 0, 15, 10]])[0] == pytest.approx(1 / 3)
    assert box_iou([0, 0, 10, 10], [0, 0, 10, 10])[0] == 1.0
    # disjoint, touching edges, degenerate: 0
    np.testing.assert_array_equal(
        box_iou([0, 0, 10, 10], [[20, 20, 30, 30], [10, 0, 20, 10], [5, 5, 5, 5]]), [0, 0, 0]
    )
    # contained: 25 / 100
    assert box_iou([0, 0, 10, 10], [[0, 0, 5, 5]])[0] == pytest.approx(0.25)


def test_iou_rejects_bad_shapes():
    with pytest.raises(ValueError, match=r"\[K, 4\]"):
        box_iou([0, 0, 1], [[0, 0, 1, 1]])


def test_iou_072_counts_for_five_of_ten_thresholds():
    m = MeanAccuracy()
    assert m.update([0, 0, 72, 100], GT) == pytest.approx(0.72)
    r = m.compute()
    assert r.count == 1
    assert r.mean == pytest.approx(0.5)
    assert [r.by_threshold[t] for t in IOU_THRESHOLDS] == [1.0] * 5 + [0.0] * 5


def test_iou_equal_to_threshold_is_not_correct():
    m = MeanAccuracy()
    assert m.update([0, 0, 50, 100], GT) == 0.5
    assert m.compute().mean == 0.0


def test_not_fired_is_wrong_and_mean_over_samples():
    m = MeanAccuracy()
    m.update([0, 0, 72, 100], GT)  # 5/10
    m.update(GT, GT)  # IoU 1: 10/10
    m.update(None, GT)  # did not fire: 0/10
    r = m.compute()
    assert r.count == 3
    assert r.by_threshold[0.5] == pytest.approx(2 / 3)
    assert r.by_threshold[0.95] == pytest.approx(1 / 3)
    assert r.mean == pytest.approx((5 + 10 + 0) / 30)


def test_several_gt_boxes_best_match_counts():
    m = MeanAccuracy()
    m.update([200, 0, 300, 100], [GT, [200, 0, 300, 100]])
    assert m.compute().mean == 1.0


def test_empty_mean_accuracy_is_none():
    r = MeanAccuracy().compute()
    assert r.mean is None and r.count == 0


def test_pair_f1_hand_computed():
    f = PairF1()
    f.update([1], [1])  # TP
    f.update([2], [2, 3])  # TP, one missed
    f.update([5], [4])  # FP, one missed
    f.update([6], [])  # FP on a clip without a risk object
    f.update([], [7])  # missed
    r = f.compute()
    assert (r.true_positives, r.predicted, r.ground_truth) == (2, 4, 5)
    assert r.precision == pytest.approx(0.5)
    assert r.recall == pytest.approx(0.4)
    assert r.f1 == pytest.approx(2 * 0.5 * 0.4 / 0.9)


def test_pair_f1_undefined_and_zero():
    assert PairF1().compute().f1 is None
    f = PairF1()
    f.update([1], [2])
    assert f.compute().f1 == 0.0
    silent = PairF1()
    silent.update([], [2])  # risk objects, none named: recall 0, so F1 0, not undefined
    assert silent.compute().precision is None and silent.compute().f1 == 0.0


def test_false_alarm_rate():
    fa = FalseAlarmRate()
    fa.update(True, has_risk=True)  # ignored
    fa.update(True, has_risk=False)
    fa.update(False, has_risk=False)
    fa.update(False, has_risk=False)
    assert fa.count == 3
    assert fa.compute() == pytest.approx(1 / 3)
    assert FalseAlarmRate().compute() is None
