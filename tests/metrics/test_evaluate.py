import numpy as np
import pytest

from raist.data.clip import Clip, Labels, Tracks
from raist.data.vocab import STIMULI
from raist.metrics.evaluate import evaluate_predictions, format_table, gt_box, gt_risk_ids
from raist.risk.predictions import RiskPrediction

T = 4
K = np.array([[178, 0, 178], [0, 178, 100], [0, 0, 1]], np.float32)


def hand_clip(clip_id, boxes, cause=None, risk_ids=(), risk_groups=(), present=None,
              stop=True):
    """Tracks with ids 1..N and a fixed box each (boxes: {id: [x1, y1, x2, y2]})."""
    ids = sorted(boxes)
    N = len(ids)
    arr = np.zeros((N, T, 4), np.float32)
    for n, i in enumerate(ids):
        arr[n] = boxes[i]
    pres = np.ones((N, T), bool)
    for i, frames in (present or {}).items():
        pres[ids.index(i)] = False
        pres[ids.index(i), frames] = True
        arr[ids.index(i), ~pres[ids.index(i)]] = np.nan
    stim = np.zeros(T, np.int64)
    if stop:
        stim[2:] = STIMULI.index("stop")  # from the key frame on
    tracks = Tracks(
        track_ids=np.array(ids, np.int64), category=np.full(N, 2, np.int64), boxes=arr,
        present=pres, position=np.ones((N, T, 3), np.float32),
    )
    labels = Labels(stim, cause=cause, risk_ids=risk_ids, risk_groups=risk_groups, key_frame=2)
    return Clip(clip_id, K, tracks, np.zeros(T, np.float32), labels)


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


def pred(clip_id, method, fired, risk_id=None, box=None, p_stop=None):
    return RiskPrediction(clip_id, method, fired, p_stop=p_stop, risk_id=risk_id, risk_box=box)


def test_gt_ids_and_nearest_frame_box(clips):
    assert gt_risk_ids(clips[0]) == (1,)
    assert gt_risk_ids(clips[1]) == (3, 4)
    assert gt_risk_ids(clips[2]) == ()
    np.testing.assert_array_equal(gt_box(clips[1], 4), [50, 50, 60, 60])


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
    assert res["n_clips"] == 4 and res["n_no_risk"] == 2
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
    assert n["f1"] is None and n["false_alarm"] == 0.0  # the Go clip fired, naming nothing
    assert n["stop_accuracy"] == 0.0  # one clip with P(Stop): Go, predicted Stop


def test_fired_without_box_is_wrong(clips):
    res = evaluate_predictions(clips, [pred("cv", "m", True, 1, None)])
    assert res["methods"]["m"]["mAcc"]["crossing_vehicle"] == 0.0


def test_predictions_of_another_split_are_an_error(clips):
    with pytest.raises(ValueError, match="another split"):
        evaluate_predictions(clips, [pred("nope", "m", True)])
    with pytest.raises(ValueError, match="two predictions"):
        evaluate_predictions(clips, [pred("cv", "m", True), pred("cv", "m", False)])


def test_format_table_layout(clips):
    res = evaluate_predictions(clips, [pred("cv", "random", True, 1, (0, 0, 72, 100))])
    table = format_table(res)
    lines = table.splitlines()
    assert lines[0] == ("| Method | Crossing Vehicle | Crossing Pedestrian | Parked Vehicle | "
                        "Congestion | F1 (%) | False alarm (%) |")
    assert lines[2] == "| Random Selection | 50.0 | 0.0 | – | – | 50.0 | 0.0 |"
    assert lines[3] == "| *n samples* | 1 | 1 | 0 | 0 |  | 2 |"
