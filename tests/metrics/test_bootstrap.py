import numpy as np
import pytest

from raist.data.vocab import AGENT_CAUSES
from raist.metrics.bootstrap import (
    NO_AGENT,
    UNSCORABLE,
    Bootstrap,
    ClipScores,
    cell_values,
    percentile_interval,
)
from raist.metrics.evaluate import evaluate_predictions, group_by_method, score_method
from tests.metrics.helpers import always_right, always_wrong, name, two_agent_set


def mixed(clips, method="mixed"):
    """Right on clips whose index is a multiple of 3, wrong on the others, silent on no-agent."""
    return [name(c, method, None if c.clip_id.startswith("none") and k % 2 else
                 1 if k % 3 == 0 else 2) for k, c in enumerate(clips)]


def test_resamples_stay_in_their_stratum_and_repeat_with_the_seed():
    strata = np.array([0, 0, 0, 1, 1, NO_AGENT, UNSCORABLE, 0])
    boot = Bootstrap(strata, resamples=50, seed=3)
    idx = np.concatenate(list(boot.indices()))
    assert idx.shape == (50, 8)
    np.testing.assert_array_equal(strata[idx], np.broadcast_to(strata, (50, 8)))
    assert set(idx[:, 0]) == {0, 1, 2, 7}  # a draw of the four clips of stratum 0
    np.testing.assert_array_equal(idx[:, 5], 5)  # a stratum of one clip
    np.testing.assert_array_equal(np.concatenate(list(boot.indices())), idx)
    again = np.concatenate(list(Bootstrap(strata, resamples=50, seed=3).indices()))
    np.testing.assert_array_equal(again, idx)
    other = np.concatenate(list(Bootstrap(strata, resamples=50, seed=4).indices()))
    assert not np.array_equal(other, idx)


def test_cells_on_the_identity_resample_are_the_point_estimates():
    clips = two_agent_set(per_cause=(4, 3, 0, 5), unscorable=2)
    preds = mixed(clips) + always_wrong(clips)
    res = evaluate_predictions(clips, preds, resamples=0)
    for method, by_clip in group_by_method(preds).items():
        point, scores = score_method(clips, by_clip)
        cells = cell_values(scores, np.arange(len(clips))[None])
        m = res["methods"][method]
        assert point == {k: v for k, v in m.items() if not k.endswith("_ci")}
        for cause in AGENT_CAUSES:
            if m["mAcc"][cause] is None:
                assert np.isnan(cells[cause][0])
            else:
                assert 100 * cells[cause][0] == pytest.approx(m["mAcc"][cause])
        assert 100 * cells["f1"][0] == pytest.approx(m["f1"])
        assert 100 * cells["false_alarm"][0] == pytest.approx(m["false_alarm"])


def test_f1_is_zero_naming_no_one_and_undefined_without_pairs():
    scores = ClipScores(np.array([0, NO_AGENT]), np.zeros(2), np.zeros(2, np.int64),
                        np.array([0, 1]), np.array([1, 0]), np.array([False, True]))
    idx = np.array([[0, 1], [0, 1]])
    cells = cell_values(scores, idx)
    assert cells["f1"].tolist() == [0.0, 0.0]  # one named pair, one ground-truth pair, no TP
    assert cells["false_alarm"].tolist() == [1.0, 1.0]
    silent = ClipScores(np.array([0]), np.zeros(1), np.zeros(1, np.int64), np.zeros(1, np.int64),
                        np.ones(1, np.int64), np.zeros(1, bool))
    cells = cell_values(silent, np.zeros((3, 1), np.int64))
    assert cells["f1"].tolist() == [0.0, 0.0, 0.0]  # a risk object, no one named: recall 0
    assert np.isnan(cells["false_alarm"]).all() and np.isnan(cells["parked_vehicle"]).all()
    empty = ClipScores(np.array([NO_AGENT]), np.zeros(1), np.zeros(1, np.int64),
                       np.zeros(1, np.int64), np.zeros(1, np.int64), np.zeros(1, bool))
    assert np.isnan(cell_values(empty, np.zeros((2, 1), np.int64))["f1"]).all()  # no pairs


def test_percentile_interval():
    assert percentile_interval(np.arange(101.0)) == (2.5, 97.5)
    assert percentile_interval(np.array([np.nan, 1.0, 1.0])) == (1.0, 1.0)
    assert percentile_interval(np.array([np.nan])) is None
    assert percentile_interval(np.arange(11.0), confidence=0.8) == (1.0, 9.0)
    with pytest.raises(ValueError, match="confidence"):
        percentile_interval(np.arange(3.0), confidence=95)


def test_bad_inputs_are_named():
    with pytest.raises(ValueError, match="resamples"):
        Bootstrap(np.zeros(3, np.int64), resamples=0)
    with pytest.raises(ValueError, match="ClipScores.accuracy"):
        ClipScores(np.zeros(2, np.int64), np.zeros(3), *(np.zeros(2, np.int64),) * 3,
                   np.zeros(2, bool))
    scores = ClipScores(np.zeros(2, np.int64), np.zeros(2), *(np.zeros(2, np.int64),) * 3,
                        np.zeros(2, bool))
    with pytest.raises(ValueError, match="same clips"):
        Bootstrap(np.array([0, 1])).distribution(scores)


def test_differences_of_a_method_with_itself_are_zero():
    clips = two_agent_set(per_cause=6)
    _, scores = score_method(clips, group_by_method(mixed(clips))["mixed"])
    boot = Bootstrap(scores.stratum, resamples=200, seed=1)
    for key, diff in boot.differences(scores, scores).items():
        np.testing.assert_array_equal(diff, 0.0, err_msg=key)
    dist = boot.distribution(scores)
    assert {k: v.shape for k, v in dist.items()} == {k: (200,) for k in dist}


def test_the_mean_over_runs_is_the_mean_of_their_cells_on_every_resample():
    clips = two_agent_set(per_cause=(6, 5, 0, 7))
    grouped = group_by_method(mixed(clips) + always_wrong(clips) + always_right(clips))
    scores = [score_method(clips, grouped[m])[1] for m in ("mixed", "wrong", "right")]
    boot = Bootstrap(scores[0].stratum, resamples=120, seed=4)
    one = boot.mean_distribution(scores[:1])
    for key, values in boot.distribution(scores[0]).items():
        np.testing.assert_array_equal(one[key], values, err_msg=key)
    mean = boot.mean_distribution(scores)
    dists = [boot.distribution(s) for s in scores]
    for key in mean:
        np.testing.assert_allclose(mean[key], np.mean([d[key] for d in dists], axis=0),
                                   err_msg=key)
    # right and wrong on every mAcc sample: their mean is 0.5 on every resample
    np.testing.assert_array_equal(boot.mean_distribution(scores[1:])["congestion"], 0.5)
    assert np.isnan(mean["parked_vehicle"]).all()  # no sample of that cause
    diff = boot.mean_differences(scores[2:], scores[1:])  # right - mean(wrong, right)
    np.testing.assert_array_equal(diff["crossing_vehicle"], 0.5)
    plain = boot.differences(scores[0], scores[1])
    paired = boot.mean_differences(scores[:1], scores[1:2])
    for key in plain:
        np.testing.assert_array_equal(paired[key], plain[key], err_msg=key)
    with pytest.raises(ValueError, match="no run"):
        boot.mean_distribution([])
    with pytest.raises(ValueError, match="b holds no run"):
        boot.mean_differences(scores, [])
