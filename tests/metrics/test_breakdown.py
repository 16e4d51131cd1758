import numpy as np
import pytest

from raist.data.clip import Clip, Labels, Tracks
from raist.data.vocab import STIMULI
from raist.metrics.breakdown import (
    agents_in_view,
    breakdown_results,
    macc_by_bins,
    quantile_edges,
    risk_distance,
)
from raist.risk.predictions import RiskPrediction

T = 4
K = np.array([[178, 0, 178], [0, 178, 100], [0, 0, 1]], np.float32)
BOX = [0.0, 0.0, 10.0, 10.0]


def scene(clip_id, depths, cause="congestion", risk=(1,), present=None):
    """Tracks 1..N straight ahead at ``depths`` [m], each with a 10 px box 20 px apart."""
    N = len(depths)
    boxes = np.zeros((N, T, 4), np.float32)
    position = np.zeros((N, T, 3), np.float32)
    for n, z in enumerate(depths):
        boxes[n] = [20 * n, 0, 20 * n + 10, 10]
        position[n, :, 2] = z
    pres = np.ones((N, T), bool) if present is None else present
    stim = np.zeros(T, np.int64)
    stim[2:] = STIMULI.index("stop")
    tracks = Tracks(np.arange(1, N + 1, dtype=np.int64), np.full(N, 2, np.int64), boxes, pres,
                    position)
    labels = Labels(stim, cause=cause, risk_ids=tuple(risk), key_frame=2)
    return Clip(clip_id, K, tracks, np.zeros(T, np.float32), labels)


def hit(clip, method="m"):
    """A prediction that names track 1 with its exact box."""
    return RiskPrediction(clip.clip_id, method, True, risk_id=1,
                          risk_box=tuple(clip.tracks.boxes[0, 2].tolist()))


def miss(clip, method="m"):
    """A prediction that names track 2 (20 px from track 1: IoU 0)."""
    return RiskPrediction(clip.clip_id, method, True, risk_id=2,
                          risk_box=tuple(clip.tracks.boxes[1, 2].tolist()))


def test_risk_distance_takes_the_nearest_risk_object_at_its_nearest_present_frame():
    clip = scene("a", [30.0, 12.0, 5.0], risk=(1, 2))
    assert risk_distance(clip) == pytest.approx(12.0)
    clip.tracks.position[1, 2, 2] = 99.0  # the key frame's position of track 2 ...
    clip.tracks.present[1, 2] = False  # ... is absent: frames 1 and 3 tie, the earlier wins
    clip.tracks.position[1, 1, 2] = 40.0
    assert risk_distance(clip) == pytest.approx(30.0)
    assert risk_distance(scene("go", [3.0], cause=None, risk=())) is None


def test_agents_in_view_counts_the_tracks_present_at_the_key_frame():
    present = np.ones((3, T), bool)
    present[2, 2] = False
    assert agents_in_view(scene("a", [1.0, 2.0, 3.0], present=present)) == 2


def test_quantile_edges_cover_every_value_without_repeats():
    assert quantile_edges([1.2, 3.7, 8.1, 20.4], 2) == [1.0, 6.0, 21.0]
    assert quantile_edges([2, 2, 2, 5], 3, integer=True) == [2.0, 6.0]  # ties merge bins
    assert quantile_edges([4.0], 3) == [4.0, 5.0]
    with pytest.raises(ValueError, match="no values"):
        quantile_edges([], 3)


def test_macc_by_bins_pools_the_agent_causes_per_bin():
    near = [scene("n1", [5.0, 9.0]), scene("n2", [6.0, 7.0], cause="crossing_vehicle")]
    far = [scene("f1", [25.0, 3.0]), scene("f2", [30.0, 3.0]), scene("f3", [35.0, 3.0])]
    other = [scene("sign", [4.0, 9.0], cause="sign"), scene("go", [4.0], cause=None, risk=())]
    clips = near + far + other
    preds = [hit(near[0]), miss(near[1]), hit(far[0]), hit(far[1]), miss(far[2])]
    preds += [hit(c, "range") for c in near + far]
    preds.append(RiskPrediction("f3", "never", False))  # not fired: wrong
    out = macc_by_bins(clips, preds, risk_distance, [0.0, 10.0, 40.0])
    assert out["edges"] == [0.0, 10.0, 40.0]
    assert out["n"] == [2, 3]  # the sign and Go clips are not mAcc samples
    assert out["methods"]["m"] == pytest.approx([50.0, 200.0 / 3])
    assert out["methods"]["range"] == [100.0, 100.0]
    assert out["methods"]["never"] == [0.0, 0.0]
    empty = macc_by_bins(clips, preds, risk_distance, [0.0, 10.0, 20.0, 40.0])
    assert empty["n"] == [2, 0, 3] and empty["methods"]["m"][1] is None
    with pytest.raises(ValueError, match="increasing"):
        macc_by_bins(clips, preds, risk_distance, [10.0, 10.0])


def test_breakdown_results_bins_both_properties():
    clips = [scene(f"c{k}", [float(5 + 10 * k)] + [50.0] * k) for k in range(4)]
    preds = [hit(c) if k % 2 else miss(c) if c.num_agents > 1 else
             RiskPrediction(c.clip_id, "m", False) for k, c in enumerate(clips)]
    calls = []
    out = breakdown_results(clips, preds, calls.append, bins=2)
    assert calls == [1, 1]
    assert out["risk_distance"]["edges"] == [5.0, 20.0, 35.0]
    assert out["risk_distance"]["n"] == [2, 2]
    assert out["risk_distance"]["methods"]["m"] == [50.0, 50.0]
    assert out["agents_in_view"]["edges"] == [1.0, 3.0, 5.0]  # counts: [1, 3), [3, 5)
    assert out["agents_in_view"]["n"] == [2, 2]


def test_clips_with_unmatched_annotated_boxes_are_samples_as_in_table_one():
    from raist.metrics.evaluate import evaluate_predictions

    found = scene("found", [5.0, 9.0])
    # an annotated box that no track matched: an mAcc sample of Table I, always wrong here
    missed = scene("missed", [6.0, 7.0], risk=())
    missed.meta.update(risk_boxes=[[100, 100, 150, 150]], risk_box_track_ids=[None])
    clips = [found, missed]
    preds = [hit(found), hit(missed)]
    table = evaluate_predictions(clips, preds, resamples=0)
    assert table["n_samples"]["congestion"] == 2
    assert table["methods"]["m"]["mAcc"]["congestion"] == 50.0
    out = macc_by_bins(clips, preds, agents_in_view, [0.0, 10.0])
    assert out["n"] == [2] and out["methods"]["m"] == [50.0]  # the pooled Table I samples


def test_macc_by_bins_refuses_repeated_clips_and_predictions():
    clips = [scene("a", [5.0, 9.0]), scene("b", [6.0, 9.0])]
    with pytest.raises(ValueError, match="two predictions for clip 'a'"):
        macc_by_bins(clips, [hit(clips[0]), miss(clips[0])], risk_distance, [0.0, 10.0])
    with pytest.raises(ValueError, match=r"repeated: \['a'\]"):
        macc_by_bins([*clips, clips[0]], [hit(clips[0])], risk_distance, [0.0, 10.0])
