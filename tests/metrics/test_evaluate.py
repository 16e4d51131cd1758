import numpy as np
import pytest

from raist.metrics.evaluate import (
    evaluate_predictions,
    format_table,
    gt_box,
    gt_boxes,
    gt_pair_ids,
    gt_risk_ids,
)
from tests.metrics.helpers import (
    always_right,
    always_wrong,
    hand_clip,
    name,
    pred,
    two_agent_set,
)


@pytest.fixture
def clips():
    return [
        hand_clip("cv", {1: [0, 0, 100, 100], 2: [200, 0, 300, 100]}, "crossing_vehicle", (1,)),
        # risk only as a group; track 4 absent at the key frame 2, present at frames 0 and 3
        hand_clip("ped", {3: [0, 0, 10, 10], 4: [50, 50, 60, 60]}, "crossing_pedestrian",
                  risk_groups=((3, 4),), present={4: [0, 3]}),
        hand_clip("go", {5: [0, 0, 10, 10]}, None, stop=False),
        hand_clip("sign", {6: [0, 0, 10, 10]}, "sign"),
    ]


def test_gt_ids_and_nearest_frame_box(clips):
    assert gt_risk_ids(clips[0]) == (1,)
    assert gt_risk_ids(clips[1]) == (3, 4)
    assert gt_risk_ids(clips[2]) == ()
    np.testing.assert_array_equal(gt_box(clips[1], 4), [50, 50, 60, 60])


def test_a_clip_with_single_risk_objects_and_a_group_counts_both():
    boxes = {1: [0, 0, 100, 100], 2: [200, 0, 300, 100], 3: [0, 120, 100, 200]}
    both = hand_clip("both", boxes, "congestion", risk_ids=(1,), risk_groups=((3, 2),))
    assert gt_risk_ids(both) == (1, 2, 3)
    res = evaluate_predictions([both], [pred("both", "m", True, 3, (0, 120, 100, 200))],
                               resamples=0)["methods"]["m"]
    assert res["mAcc"]["congestion"] == 100.0  # a member of the group is a risk object
    assert (res["precision"], res["recall"]) == (100.0, pytest.approx(100 / 3))


def test_nearest_frame_tie_takes_the_earlier():
    c = hand_clip("x", {1: [0, 0, 10, 10]}, "congestion", (1,), present={1: [1, 3]})
    c.tracks.boxes[0, 1] = [1, 1, 2, 2]
    c.tracks.boxes[0, 3] = [3, 3, 4, 4]
    np.testing.assert_array_equal(gt_box(c, 1), [1, 1, 2, 2])


def test_evaluate_hand_computed(clips):
    preds = [
        pred("cv", "m", True, 1, (0, 0, 72, 100), p_stop=0.9),  # IoU 0.72 -> 5/10
        pred("ped", "m", True, 4, (50, 50, 60, 60), p_stop=0.8),  # group member, IoU 1
        pred("go", "m", True, 5, (0, 0, 10, 10), p_stop=0.6),  # false alarm
        pred("sign", "m", False, p_stop=0.3),
        pred("cv", "n", False),
        pred("go", "n", True, p_stop=0.9),  # Stop predicted, but no object named
        pred("elsewhere", "n", True, 1, (0, 0, 1, 1)),
    ]
    res = evaluate_predictions(clips, preds)
    assert list(res["methods"]) == ["m", "n"]
    assert res["n_samples"] == {"crossing_vehicle": 1, "crossing_pedestrian": 1,
                                "parked_vehicle": 0, "congestion": 0}
    assert res["n_clips"] == 4 and res["n_no_risk"] == 2 and res["n_unscorable"] == 0
    m = res["methods"]["m"]
    assert m["mAcc"]["crossing_vehicle"] == pytest.approx(50.0)
    assert m["mAcc"]["crossing_pedestrian"] == pytest.approx(100.0)
    assert m["mAcc"]["parked_vehicle"] is None
    assert m["mAcc_by_threshold"]["crossing_vehicle"]["0.70"] == 100.0
    assert m["mAcc_by_threshold"]["crossing_vehicle"]["0.75"] == 0.0
    # pairs: predicted {cv:1, ped:4, go:5}, ground truth {cv:1, ped:3, ped:4}
    assert m["precision"] == pytest.approx(200 / 3)
    assert m["recall"] == pytest.approx(200 / 3)
    assert m["f1"] == pytest.approx(200 / 3)
    assert m["false_alarm"] == pytest.approx(50.0)  # fired on go, not on sign
    # Stop/Go: labels stop, stop, go, stop; P(Stop) >= 0.5 -> stop, stop, stop, go
    assert m["stop_accuracy"] == pytest.approx(50.0)
    assert m["stop_ap"] == pytest.approx(100 * (1 + 1 + 3 / 4) / 3)
    n = res["methods"]["n"]
    assert n["mAcc"]["crossing_vehicle"] == 0.0  # did not fire
    assert n["mAcc"]["crossing_pedestrian"] == 0.0  # no prediction
    assert (n["n_predictions"], n["n_missing"], n["n_unknown_clips"]) == (2, 2, 1)
    # the Go clip fired, naming nothing; naming no one where there are risk objects is F1 0
    assert n["f1"] == 0.0 and n["false_alarm"] == 0.0
    assert n["stop_accuracy"] == 0.0  # one clip with P(Stop): Go, predicted Stop


def test_fired_without_box_is_wrong(clips):
    res = evaluate_predictions(clips, [pred("cv", "m", True, 1, None)])
    assert res["methods"]["m"]["mAcc"]["crossing_vehicle"] == 0.0


def test_predictions_of_another_split_are_an_error(clips):
    with pytest.raises(ValueError, match="another split"):
        evaluate_predictions(clips, [pred("nope", "m", True)])
    with pytest.raises(ValueError, match="method 'stale' .* another split"):  # one of two
        evaluate_predictions(clips, [pred("cv", "m", True), pred("nope", "stale", True)])
    with pytest.raises(ValueError, match="two predictions"):
        evaluate_predictions(clips, [pred("cv", "m", True), pred("cv", "m", False)])


def test_format_table_layout(clips):
    res = evaluate_predictions(clips, [pred("cv", "random", True, 1, (0, 0, 72, 100))])
    table = format_table(res)
    lines = table.splitlines()
    assert lines[0] == ("| Method | Crossing Vehicle | Crossing Pedestrian | Parked Vehicle | "
                        "Congestion | F1 (%) | False alarm (%) |")
    # one sample per cause: every resample holds the same clips
    assert lines[2] == ("| Random Selection | 50.0 [50.0, 50.0] | 0.0 [0.0, 0.0] | – | – | "
                        "50.0 [50.0, 50.0] | 0.0 [0.0, 0.0] |")
    assert lines[3] == "| *n samples* | 1 | 1 | 0 | 0 |  | 2 |"
    assert "95 % bootstrap interval (1000 resamples" in table
    assert "no visible risk object" not in table
    plain = format_table(evaluate_predictions(clips, [pred("cv", "random", True, 1, None)],
                                              resamples=0))
    assert plain.splitlines()[2] == "| Random Selection | 0.0 | 0.0 | – | – | 50.0 | 0.0 |"
    assert "bootstrap" not in plain


def test_a_method_right_everywhere_has_degenerate_intervals():
    clips = two_agent_set(per_cause=(3, 4, 1, 2))
    m = evaluate_predictions(clips, always_right(clips))["methods"]["right"]
    assert m["mAcc_ci"] == {cause: [100.0, 100.0] for cause in m["mAcc"]}
    assert m["f1_ci"] == [100.0, 100.0]
    assert m["false_alarm"] == 0.0 and m["false_alarm_ci"] == [0.0, 0.0]
    w = evaluate_predictions(clips, always_wrong(clips))["methods"]["wrong"]
    assert w["mAcc_ci"] == {cause: [0.0, 0.0] for cause in w["mAcc"]}
    assert w["f1_ci"] == [0.0, 0.0] and w["false_alarm_ci"] == [100.0, 100.0]


def test_intervals_contain_the_estimate_and_repeat_with_the_seed():
    clips = two_agent_set(per_cause=(10, 8, 6, 12), no_agent=(None, "sign") * 5)
    # right on every third clip; on no-agent clips it names agent 2 on every other one
    preds = [name(c, "m", None if c.clip_id.startswith("none") and k % 2 else
                  1 if k % 3 == 0 else 2) for k, c in enumerate(clips)]
    res = evaluate_predictions(clips, preds, seed=7)
    m = res["methods"]["m"]
    assert res["bootstrap"] == {"resamples": 1000, "seed": 7, "confidence": 0.95}
    cells = [(m["mAcc"][c], m["mAcc_ci"][c]) for c in m["mAcc"]]
    cells += [(m["f1"], m["f1_ci"]), (m["false_alarm"], m["false_alarm_ci"])]
    for value, (lo, hi) in cells:
        assert lo < value < hi
        assert lo >= 0.0 and hi <= 100.0
    assert m["false_alarm"] == 50.0
    assert evaluate_predictions(clips, preds, seed=7) == res
    few = [evaluate_predictions(clips, preds, seed=s, resamples=20)["methods"]["m"]
           for s in (7, 8)]
    assert few[0]["mAcc"] == few[1]["mAcc"] == m["mAcc"]
    assert few[0]["mAcc_ci"] != few[1]["mAcc_ci"]
    none = evaluate_predictions(clips, preds, resamples=0)["methods"]["m"]
    assert none["f1_ci"] is None and set(none["mAcc_ci"].values()) == {None}
    with pytest.raises(ValueError, match="resamples"):
        evaluate_predictions(clips, preds, resamples=-1)


def test_false_alarms_count_only_clips_that_blame_no_agent():
    # Go, a Stop without a cause, sign, red light; and two agent-cause clips without a risk id
    clips = two_agent_set(per_cause=(1, 0, 0, 0), no_agent=(None, "sign", "red_light"),
                          unscorable=2)
    clips.append(hand_clip("stop-none", {1: [0, 0, 100, 100]}, None))
    preds = [name(c, "m", 1 if c.clip_id in ("none-0", "unscorable-0", "unscorable-1")
                  else None) for c in clips]
    preds[0] = name(clips[0], "m", 1)  # the crossing vehicle, right
    res = evaluate_predictions(clips, preds)
    assert res["n_no_risk"] == 4 and res["n_unscorable"] == 2 and res["n_clips"] == 7
    assert res["n_samples"]["crossing_vehicle"] == 1
    m = res["methods"]["m"]
    assert m["false_alarm"] == 25.0  # the Go clip, of Go, stop without cause, sign, red light
    assert m["mAcc"]["crossing_vehicle"] == 100.0  # the unscorable clips are no samples
    # pairs: the crossing vehicle (TP) and the Go clip (FP); the unscorable clips are left out
    assert (m["precision"], m["recall"]) == (50.0, 100.0)
    assert "2 clip(s) with an agent cause but no visible risk object" in format_table(res)


def test_annotated_boxes_are_the_ground_truth():
    # track 1's detected box is [0, 0, 100, 100]; the annotated box is [0, 0, 100, 80]
    matched = hand_clip("cv", {1: [0, 0, 100, 100], 2: [200, 0, 300, 100]}, "crossing_vehicle",
                        (1,))
    matched.meta.update(risk_boxes=[[0, 0, 100, 80]], risk_box_track_ids=[1])
    # an annotated box that no track matched: an mAcc sample and a ground-truth pair all the same
    missed = hand_clip("pv", {3: [0, 0, 10, 10]}, "parked_vehicle")
    missed.meta.update(risk_boxes=[[100, 100, 150, 150]], risk_box_track_ids=[None])
    assert gt_pair_ids(missed) == (-1,) and gt_pair_ids(matched) == (1,)
    np.testing.assert_array_equal(gt_boxes(missed), [[100, 100, 150, 150]])
    preds = [pred("cv", "m", True, 1, (0, 0, 100, 100)), pred("pv", "m", True, 3, (0, 0, 10, 10))]
    res = evaluate_predictions([matched, missed], preds)
    assert res["n_samples"]["parked_vehicle"] == 1 and res["n_unscorable"] == 0
    m = res["methods"]["m"]
    # IoU 0.8 with the annotated box: right at 0.50 .. 0.75 (6 of 10 thresholds)
    assert m["mAcc"]["crossing_vehicle"] == pytest.approx(60.0)
    assert m["mAcc"]["parked_vehicle"] == 0.0
    # pairs: predicted {cv:1, pv:3}, ground truth {cv:1, pv:unmatched box}
    assert m["precision"] == pytest.approx(50.0) and m["recall"] == pytest.approx(50.0)


def test_malformed_annotated_boxes_name_the_field():
    c = hand_clip("cv", {1: [0, 0, 10, 10]}, "crossing_vehicle", (1,))
    c.meta["risk_boxes"] = [[0, 0, 10]]
    with pytest.raises(ValueError, match="meta.risk_boxes"):
        gt_boxes(c)


@pytest.mark.parametrize("p_stop", [float("nan"), 1.5, -0.1])
def test_a_p_stop_that_is_no_probability_names_the_method_and_the_clip(clips, p_stop):
    preds = [pred("cv", "m", True, 1, (0, 0, 100, 100), p_stop=0.9),
             pred("go", "m", False, p_stop=p_stop)]  # e.g. a diverged driving model, a logit
    with pytest.raises(ValueError, match="method 'm', clip 'go': field 'p_stop'"):
        evaluate_predictions(clips, preds, resamples=0)


def test_a_negative_seed_is_named(clips):
    with pytest.raises(ValueError, match="seed: expected a bootstrap seed >= 0, got -1"):
        evaluate_predictions(clips, [pred("cv", "m", False)], seed=-1)
    with pytest.raises(ValueError, match="seed: expected a bootstrap seed >= 0, got -1"):
        evaluate_predictions(clips, [pred("cv", "m", False)], seed=-1, resamples=0)


def test_a_reversed_annotated_box_is_named_not_scored_as_a_miss():
    # x2 < x1: the box has no area, so every method would score 0 on the clip
    c = hand_clip("cv", {1: [0, 0, 10, 10]}, "crossing_vehicle", (1,))
    c.meta.update(risk_boxes=[[10, 0, 0, 10]], risk_box_track_ids=[1])
    with pytest.raises(ValueError, match=r"clip 'cv': field 'meta.risk_boxes' .*x1 <= x2"):
        evaluate_predictions([c], [pred("cv", "m", True, 1, (0, 0, 10, 10))], resamples=0)


@pytest.mark.parametrize("track_ids", [None, [1, None], 3])
def test_malformed_annotated_track_ids_name_the_field(track_ids):
    c = hand_clip("cv", {1: [0, 0, 10, 10]}, "crossing_vehicle", (1,))
    c.meta.update(risk_boxes=[[0, 0, 10, 10]], risk_box_track_ids=track_ids)
    with pytest.raises(ValueError, match=r"clip 'cv': field 'meta.risk_box_track_ids' expected "
                                         r"a list of 1 track ids"):
        evaluate_predictions([c], [pred("cv", "m", True, 1, (0, 0, 10, 10))], resamples=0)


def test_a_clip_that_blames_no_agent_has_no_pairs_whatever_it_carries(clips):
    # a sign clip whose risk list boxed something: track 6 as a risk id, and a box of no track
    sign = hand_clip("sign", {6: [0, 0, 10, 10]}, "sign", (6,))
    sign.meta["risk_boxes"] = [[0, 0, 10, 10], [40, 40, 50, 50]]
    sign.meta["risk_box_track_ids"] = [6, None]
    assert gt_pair_ids(sign) == ()
    both = [clips[0], sign]
    preds = [pred("cv", "m", True, 1, (0, 0, 100, 100)), pred("sign", "m", True, 6, (0, 0, 10, 10))]
    m = evaluate_predictions(both, preds, resamples=0)["methods"]["m"]
    # one true pair (cv); naming track 6 on the sign clip is an alarm, not a found pair
    assert m["precision"] == pytest.approx(50.0) and m["recall"] == pytest.approx(100.0)
    assert m["false_alarm"] == pytest.approx(100.0)
