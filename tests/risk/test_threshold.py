import dataclasses

import numpy as np
import pytest

from raist.data.clip import Labels
from raist.risk.predictions import RiskPrediction
from raist.risk.threshold import choose_delta, choose_thresholds, removal_gain, with_threshold
from tests.conftest import make_clip


def _pred(clip_id, p_stop, risk_id):
    return RiskPrediction(clip_id, "raist", fired=True, p_stop=p_stop, scores={risk_id: 0.9},
                          risk_id=risk_id, risk_box=(0.0, 0.0, 1.0, 1.0), key_frame=4)


def test_with_threshold_re_decides_firing():
    p = _pred("a", 0.3, 10)
    low, high = with_threshold([p], 0.2)[0], with_threshold([p], 0.5)[0]
    assert low.fired and low.risk_id == 10
    assert not high.fired and high.risk_id is None and high.risk_box is None
    assert high.scores == p.scores  # the scores stay
    with pytest.raises(ValueError, match="higher delta"):
        with_threshold([RiskPrediction("b", "raist", fired=False, p_stop=0.1, scores={1: 0.2})],
                       0.0)


def test_choose_delta_maximises_f1():
    stop = make_clip("stop", num_agents=2, seed=0)  # Stop, risk object 10
    go = make_clip("go", num_agents=2, seed=1)
    go.labels = Labels(np.zeros(go.num_frames, np.int64))
    preds = [_pred("stop", 0.6, 10), _pred("go", 0.4, 11)]
    delta, f1 = choose_delta([stop, go], preds)
    # delta <= 0.40: the Go clip fires too (precision 1/2, F1 2/3); delta > 0.60: nothing fires
    assert delta == pytest.approx(0.45)
    assert f1 == pytest.approx(100.0)


def test_choose_delta_for_macc_takes_the_largest_delta_at_the_best_macc():
    stop = make_clip("stop", num_agents=2, seed=0)  # Stop, risk object 10 (congestion)
    go = make_clip("go", num_agents=2, seed=1)
    go.labels = Labels(np.zeros(go.num_frames, np.int64))
    from raist.metrics.evaluate import gt_box

    box = tuple(float(v) for v in gt_box(stop, 10))
    preds = [dataclasses.replace(_pred("stop", 0.6, 10), risk_box=box), _pred("go", 0.7, 11)]
    # mAcc is 100 while the Stop clip fires (delta <= 0.60), whatever the Go clip does
    delta, macc = choose_delta([stop, go], preds, objective="macc")
    assert delta == pytest.approx(0.6) and macc == pytest.approx(100.0)
    assert choose_delta([stop, go], preds, objective="f1")[0] == pytest.approx(0.05)
    with pytest.raises(ValueError, match="objective"):
        choose_delta([stop, go], preds, objective="recall")


def test_recorded_delta_picks_the_objectives_threshold():
    from raist.risk.identify import IdentifyError, recorded_delta

    record = {"delta": 0.6, "delta_macc": 0.3}
    assert recorded_delta(record, None) == 0.6
    assert recorded_delta(record, None, "macc") == 0.3
    assert recorded_delta({"delta": 0.6}, None, "macc") == 0.6  # older checkpoints
    assert recorded_delta(record, 0.9, "macc") == 0.9
    with pytest.raises(IdentifyError, match="delta_for"):
        recorded_delta(record, None, "auc")


def test_epsilon_names_nobody_when_no_removal_helps():
    # P(Go | clip) = 0.2; removing track 10 gives P(Go) = 0.9 (gain 0.7), track 11 0.25 (0.05)
    helps = dataclasses.replace(_pred("a", 0.8, 10), scores={10: 0.9, 12: 0.3})
    idle = dataclasses.replace(_pred("b", 0.8, 11), scores={11: 0.25})
    a, b = with_threshold([helps, idle], 0.5, epsilon=0.1)
    assert removal_gain(helps) == pytest.approx(0.7) and removal_gain(idle) == pytest.approx(0.05)
    assert a.fired and a.risk_id == 10
    assert b.fired and b.risk_id is None and b.risk_box is None  # Stop, but nobody named
    assert with_threshold([idle], 0.5, epsilon=0.05)[0].risk_id == 11  # gain >= epsilon
    assert with_threshold([idle], 0.5)[0].risk_id == 11  # epsilon 0: no third stage


def test_choose_thresholds_silences_a_stop_without_an_agent_cause():
    stop = make_clip("stop", num_agents=2, seed=0)  # Stop, risk object 10
    sign = make_clip("sign", num_agents=2, seed=1)  # a Stop that no agent causes
    sign.labels = Labels(np.ones(sign.num_frames, np.int64), cause="sign")
    preds = [dataclasses.replace(_pred("stop", 0.9, 10), scores={10: 0.8, 11: 0.1}),
             dataclasses.replace(_pred("sign", 0.9, 11), scores={11: 0.12, 10: 0.11})]
    # both fire at every delta; only epsilon in (0.02, 0.7] keeps the sign stop unnamed
    delta, epsilon, tau, f1, alarms = choose_thresholds([stop, sign], preds, grid=(0.5,))
    assert f1 == pytest.approx(100.0) and epsilon == pytest.approx(0.05) and alarms == 0.0
    assert tau == 0.0  # no prediction has a cause head's p_agent_cause: no gate tried
    assert choose_thresholds([stop, sign], preds, grid=(0.5,), epsilons=(0.0,)).value < 100.0


def test_the_cause_gate_names_nobody_where_the_cause_head_sees_no_agent_cause():
    stop = make_clip("stop", num_agents=2, seed=0)  # Stop, risk object 10
    red = make_clip("red", num_agents=2, seed=1)  # a Stop at a red light
    red.labels = Labels(np.ones(red.num_frames, np.int64), cause="red_light")
    # removals help as much in both clips (epsilon cannot tell them apart); the cause head can
    preds = [dataclasses.replace(_pred("stop", 0.9, 10), scores={10: 0.8, 11: 0.1},
                                 p_agent_cause=0.7),
             dataclasses.replace(_pred("red", 0.9, 11), scores={11: 0.8, 10: 0.1},
                                 p_agent_cause=0.25)]
    a, b = with_threshold(preds, 0.5, tau=0.3)
    assert a.risk_id == 10 and b.fired and b.risk_id is None and b.risk_box is None
    assert [p.risk_id for p in with_threshold(preds, 0.5)] == [10, 11]  # tau 0: no gate
    ungated = dataclasses.replace(preds[1], p_agent_cause=None)  # a method without a cause head
    assert with_threshold([ungated], 0.5, tau=0.9)[0].risk_id == 11
    chosen = choose_thresholds([stop, red], preds, grid=(0.5,), epsilons=(0.0, 0.5))
    assert chosen.value == pytest.approx(100.0)
    assert chosen.tau == pytest.approx(0.3) and chosen.epsilon == 0.0  # smallest tau that works
    assert choose_thresholds([stop, red], preds, grid=(0.5,), taus=(0.0,)).value < 100.0


def test_p_agent_cause_round_trips_and_is_checked():
    from raist.risk.predictions import PredictionFormatError

    p = dataclasses.replace(_pred("a", 0.8, 10), p_agent_cause=0.375)
    assert RiskPrediction.from_dict(p.to_dict()) == p
    assert "p_agent_cause" not in _pred("a", 0.8, 10).to_dict()  # written only when known
    with pytest.raises(PredictionFormatError, match="p_agent_cause"):
        RiskPrediction.from_dict({**p.to_dict(), "p_agent_cause": 1.5})
    # a float32 sum one ulp above 1 is read as 1
    assert RiskPrediction.from_dict({**p.to_dict(),
                                     "p_agent_cause": 1.0000001192092896}).p_agent_cause == 1.0


def test_the_threshold_search_scores_as_the_evaluator_does():
    """Every (delta, epsilon, tau): the search's F1 and mean mAcc equal evaluate_predictions'."""
    from raist.metrics.evaluate import evaluate_predictions, gt_box
    from raist.risk.threshold import _NamingTable, mean_macc

    rng = np.random.default_rng(4)
    clips, preds = [], []
    for k in range(24):
        clip = make_clip(f"c{k}", num_agents=3, seed=k)  # Stop, risk object 10 (congestion)
        if k % 3 == 0:  # a stop at a sign: no agent to blame
            clip.labels = Labels(np.ones(clip.num_frames, np.int64), cause="sign")
        elif k % 3 == 1:
            clip.labels = dataclasses.replace(clip.labels, cause="crossing_vehicle")
        clips.append(clip)
        named = int(rng.choice([10, 11, 12]))
        box = tuple(float(v) for v in gt_box(clip, named)) if k % 3 else (0.0, 0.0, 1.0, 1.0)
        preds.append(dataclasses.replace(
            _pred(clip.clip_id, float(rng.random()), named), risk_box=box,
            scores={named: float(rng.random()), 13: 0.0},
            p_agent_cause=None if k == 5 else float(rng.random())))
    for k in (7, 9):  # a box-level method's records: a box, no track (7: the right box)
        box = tuple(float(v) for v in gt_box(clips[k], 10)) if k == 7 else preds[k].risk_box
        preds[k] = dataclasses.replace(preds[k], scores={}, risk_id=None, risk_box=box,
                                       p_stop=0.9)
    table = _NamingTable(clips, preds)
    for delta in (0.0, 0.3, 0.6):
        for epsilon in (0.0, 0.2):
            for tau in (0.0, 0.4, 0.8):
                method = next(iter(evaluate_predictions(
                    clips, with_threshold(preds, delta, epsilon, tau),
                    resamples=0)["methods"].values()))
                named = table.named(delta, epsilon, tau)
                assert table.value(named, "f1") == pytest.approx(method["f1"] or 0.0)
                assert table.value(named, "macc") == pytest.approx(mean_macc(method))
                assert table.false_alarm(named) == pytest.approx(method["false_alarm"])


def test_a_false_alarm_cap_takes_the_best_f1_within_it():
    clips, preds = [], []
    p_stops = (0.9, 0.8, 0.5, 0.4, 0.6, 0.7)  # 4 Stops with risk object 10, then 2 at a sign
    for k, p_stop in enumerate(p_stops):
        clip = make_clip(f"c{k}", num_agents=2, seed=k)
        if k >= 4:
            clip.labels = Labels(np.ones(clip.num_frames, np.int64), cause="sign")
        clips.append(clip)
        preds.append(dataclasses.replace(_pred(clip.clip_id, p_stop, 10), scores={10: 0.9}))
    grid = (0.35, 0.65, 0.75)
    free = choose_thresholds(clips, preds, grid=grid, epsilons=(0.0,))
    assert (free.delta, free.value, free.false_alarm) == (0.35, pytest.approx(80.0), 100.0)
    capped = choose_thresholds(clips, preds, grid=grid, epsilons=(0.0,), max_false_alarm=30.0)
    assert (capped.delta, capped.value, capped.false_alarm) == (
        0.75, pytest.approx(200 / 3), 0.0)
    none_fits = choose_thresholds(clips, preds, grid=grid[:2], epsilons=(0.0,),
                                  max_false_alarm=10.0)
    assert none_fits.delta == 0.65 and none_fits.false_alarm == pytest.approx(50.0)  # fewest


def test_a_false_alarm_cap_passes_where_no_clip_can_raise_one():
    clips = [make_clip(f"s{k}", num_agents=2, seed=k) for k in range(3)]  # all blame agent 10
    preds = [dataclasses.replace(_pred(c.clip_id, p, 10), scores={10: 0.9})
             for c, p in zip(clips, (0.9, 0.6, 0.3), strict=True)]
    grid = (0.75, 0.5, 0.25)  # the best last: a cap that skipped every point would take 0.75
    free = choose_thresholds(clips, preds, grid=grid, epsilons=(0.0,))
    capped = choose_thresholds(clips, preds, grid=grid, epsilons=(0.0,), max_false_alarm=0.0)
    assert capped.delta == free.delta == 0.25 and capped.value == pytest.approx(100.0)


def test_a_given_epsilon_is_the_rule_delta_is_chosen_with():
    from raist.risk.identify import tuning_grids
    from raist.risk.threshold import EPSILON_GRID, TAU_GRID

    assert tuning_grids("f1", 0.1, True) == ((0.1,), TAU_GRID)
    assert tuning_grids("f1", None, True) == (EPSILON_GRID, TAU_GRID)
    assert tuning_grids("f1", None, False) == ((0.0,), TAU_GRID)
    assert tuning_grids("macc", 0.1, True) == ((0.1,), (0.0,))
    assert tuning_grids("macc", None, True) == ((0.0,), (0.0,))
    # two Stop clips whose risk object 10 frees the ego (P(Stop) 0.9 and 0.3) and three stops at
    # a sign where no removal helps (P(Stop) 0.5, the best removal raises P(Go) by 0.02)
    clips, preds = [], []
    for i, p_stop in enumerate((0.9, 0.3)):
        clips.append(make_clip(f"stop{i}", num_agents=2, seed=i))
        preds.append(_pred(f"stop{i}", p_stop, 10))
    for i in range(3):
        sign = make_clip(f"sign{i}", num_agents=2, seed=2 + i)
        sign.labels = Labels(np.ones(sign.num_frames, np.int64), cause="sign")
        clips.append(sign)
        preds.append(dataclasses.replace(_pred(f"sign{i}", 0.5, 11), scores={11: 0.52}))
    # without the third stage the best delta leaves the second stop out (F1 2/3); with epsilon
    # 0.1 every clip may fire, the signs naming no one (F1 100)
    alone = choose_thresholds(clips, preds, epsilons=(0.0,), taus=(0.0,))
    assert alone.delta == pytest.approx(0.55) and alone.value == pytest.approx(200 / 3)
    epsilons, taus = tuning_grids("f1", 0.1, True)
    chosen = choose_thresholds(clips, preds, epsilons=epsilons, taus=taus)
    assert chosen.delta == pytest.approx(0.05) and chosen.epsilon == pytest.approx(0.1)
    assert chosen.value == pytest.approx(100.0) and chosen.false_alarm == 0.0


def test_ties_follow_the_rule_whatever_the_order_of_the_grid():
    from raist.metrics.evaluate import gt_box

    stop = make_clip("stop", num_agents=2, seed=0)  # Stop, risk object 10 (congestion)
    go = make_clip("go", num_agents=2, seed=1)
    go.labels = Labels(np.zeros(go.num_frames, np.int64))
    box = tuple(float(v) for v in gt_box(stop, 10))
    preds = [dataclasses.replace(_pred("stop", 0.6, 10), risk_box=box), _pred("go", 0.4, 11)]
    # mAcc is 100 for every delta <= 0.60: the largest, 0.6, whatever the grid's order
    assert choose_delta([stop, go], preds, grid=(0.6, 0.3, 0.05), objective="macc")[0] == 0.6
    assert choose_delta([stop, go], preds, grid=(0.05, 0.3, 0.6), objective="macc")[0] == 0.6
    # F1 is 100 for 0.40 < delta <= 0.60: the smallest, 0.45, whatever the grid's order
    assert choose_delta([stop, go], preds, grid=(0.5, 0.45), objective="f1")[0] == 0.45
    assert choose_delta([stop, go], preds, grid=(0.45, 0.5), objective="f1")[0] == 0.45


def test_thresholds_need_clips_and_one_method():
    stop = make_clip("stop", num_agents=2, seed=0)
    with pytest.raises(ValueError, match="no labelled clips"):
        choose_thresholds([], [])
    other = dataclasses.replace(_pred("stop", 0.2, 11), method="other")
    with pytest.raises(ValueError, match="several methods"):
        choose_thresholds([stop], [_pred("stop", 0.6, 10), other])
