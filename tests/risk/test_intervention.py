"""Causal risk identification: batched == looped, groups, empty clips, a learned risk object."""

from __future__ import annotations

import dataclasses
import itertools
import json

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from raist.data.batch import collate
from raist.data.clip import Clip, Features, Labels, Tracks
from raist.data.vocab import AGENT_CAUSES, CAUSE_CLASSES
from raist.model import RAIST
from raist.risk import RiskPrediction, identify_risk, removal_scores, removal_scores_looped
from tests.conftest import make_clip
from tests.model.helpers import tiny_config


def _model(seed: int = 0, **overrides: object) -> RAIST:
    torch.manual_seed(seed)
    return RAIST(tiny_config(**{"distance_threshold": 30.0, **overrides}))


def _go(model: RAIST, clip: Clip) -> float:
    with torch.no_grad():
        return float(torch.softmax(model.eval()(collate([clip])).stop_logits, 1)[0, 0])


def test_batched_removals_equal_the_looped_reference():
    model = _model()
    model.train()  # removal_scores must switch to eval itself and restore the mode
    clip = make_clip("a", num_agents=5, seed=3)
    fast = removal_scores(model, collate([clip], num_nodes=8))
    assert model.training
    slow = removal_scores_looped(model, clip)
    assert fast.shape == (5,)
    torch.testing.assert_close(fast, slow, atol=1e-5, rtol=1e-5)
    assert fast.std() > 1e-4  # the removals really differ


@pytest.mark.parametrize("overrides", [
    {},
    {"readout": "last", "motion_features": True, "position_features": True,
     "num_causes": len(CAUSE_CLASSES)},
    {"readout": "mean+last", "category_features": True, "motion_features": True},
    {"readout": "max", "distance_threshold": 4.0},
    {"readout": "last", "motion_features": True, "position_features": True,
     "motion_frame": "key"},
])
def test_identify_risk_scores_and_groups_equal_rebuilt_clips(overrides):
    model = _model(1, **overrides)
    clips = [make_clip(f"c{i}", num_agents=n, seed=i) for i, n in enumerate((5, 2, 4))]
    clips[0].meta["yaw_rate"] = [0.1, 0.3, 0.5, 0.5, 0.4]  # the ego turns left [rad/s]
    results = identify_risk(model, clips, delta=0.0, group_sizes=(2, 3), group_candidates=4,
                            batch_size=7)
    for clip, res in zip(clips, results, strict=True):
        assert res.fired
        assert res.p_stop == 1 - _go(model, clip) or abs(res.p_stop - 1 + _go(model, clip)) < 1e-5
        assert list(res.scores) == clip.tracks.track_ids.tolist()
        for tid, s in res.scores.items():
            assert abs(s - _go(model, clip.without_tracks([tid]))) < 1e-5
        assert res.risk_id == max(res.scores, key=res.scores.get)
        with torch.no_grad():  # the cause head's mass on the agent causes, by hand
            cause = torch.softmax(model.eval()(collate([clip])).cause_logits, 1)[0]
        if len(cause) == len(CAUSE_CLASSES):
            agent = sum(float(cause[CAUSE_CLASSES.index(c)]) for c in AGENT_CAUSES)
            assert res.p_agent_cause == pytest.approx(agent, abs=1e-5)
        else:  # a head of other causes than the vocabulary's: no gate
            assert res.p_agent_cause is None
        n_cand = min(4, clip.num_agents)
        expected = sum(len(list(itertools.combinations(range(n_cand), k)))
                       for k in (2, 3) if k <= n_cand)
        assert len(res.groups) == expected
        for g in res.groups:
            assert abs(g.score - _go(model, clip.without_tracks(list(g.track_ids)))) < 1e-5


def test_groups_come_from_the_strongest_ego_interactions():
    model = _model(2).eval()
    clip = make_clip("g", num_agents=6, seed=5)
    (res,) = identify_risk(model, [clip], delta=0.0, group_sizes=(2,), group_candidates=3)
    out = model(collate([clip]), return_adjacency=True)
    last = out.adjacency[0, -1]  # (T, V, V)
    strength = (last[:, 0, 1:] + last[:, 1:, 0]).sum(0)
    top = set(clip.tracks.track_ids[torch.argsort(strength, descending=True)[:3].numpy()])
    members = {i for g in res.groups for i in g.track_ids}
    assert members == top and len(res.groups) == 3


def test_batch_size_does_not_change_results():
    model = _model(3)
    clips = [make_clip(f"c{i}", num_agents=i % 4, seed=i) for i in range(5)]
    a = identify_risk(model, clips, delta=0.3, batch_size=64)
    b = identify_risk(model, clips, delta=0.3, batch_size=2)
    for x, y in zip(a, b, strict=True):
        assert x.risk_id == y.risk_id and x.fired == y.fired
        np.testing.assert_allclose(list(x.scores.values()), list(y.scores.values()), atol=1e-5)


def test_clip_without_agents_fires_by_p_stop_but_names_no_object():
    model = _model()
    empty = make_clip("empty", num_agents=0, seed=0)
    (fired,) = identify_risk(model, [empty], delta=0.0)
    (quiet,) = identify_risk(model, [empty], delta=1.01)
    assert fired.fired and not quiet.fired
    assert fired.risk_id is None and fired.risk_box is None
    assert fired.scores == {} and fired.groups == ()
    assert np.isfinite(fired.p_stop)
    assert removal_scores(model, collate([empty])).shape == (0,)


def test_a_non_finite_removal_score_is_an_error_naming_the_clip_and_track():
    from raist.risk.intervention import decide

    clip = make_clip("nan", num_agents=2, seed=0)
    first, second = (int(t) for t in clip.tracks.track_ids)
    assert decide(clip, 0.9, {first: 0.2, second: 0.8}, (), 0.5).risk_id == second
    for scores in ({second: float("nan"), first: 0.95}, {first: 0.95, second: float("nan")}):
        with pytest.raises(ValueError, match=rf"clip 'nan': removal scores of tracks \[{second}\]"):
            decide(clip, 0.9, scores, (), 0.5)
    assert decide(clip, 0.2, {first: float("nan")}, (), 0.5).risk_id is None  # not fired


def test_prediction_round_trips_through_json():
    model = _model()
    clip = make_clip("j", num_agents=4, seed=2)
    (res,) = identify_risk(model, [clip], delta=0.0)
    data = res.to_dict()
    assert json.loads(json.dumps(data)) == data
    assert set(data) == {"clip_id", "method", "p_stop", "fired", "scores", "risk_id",
                         "risk_box", "groups", "key_frame"}
    assert data["method"] == "raist"
    assert data["scores"] == {str(k): v for k, v in res.scores.items()}
    assert data["risk_box"] == list(res.risk_box) and len(data["risk_box"]) == 4
    assert data["key_frame"] == clip.key_frame
    back = RiskPrediction.from_dict(json.loads(json.dumps(data)))
    assert back.scores == res.scores and back.groups == res.groups


def test_risk_box_falls_back_to_nearest_present_frame():
    model = _model()
    clip = make_clip("b", num_agents=1, seed=4)
    clip.tracks.present[0] = [True, True, False, False, False]
    (res,) = identify_risk(model, [clip], delta=0.0)
    assert res.risk_id == 10 and res.key_frame == 4
    assert list(res.risk_box) == clip.tracks.boxes[0, 1].tolist()


# ------------------------------------------------------------------ a learned risk object


def _scene(rng: np.random.Generator, clip_id: str, danger: bool, T: int = 4, D: int = 8) -> Clip:
    """Distractor agents; with ``danger`` one more agent whose feature channel 0 is large."""
    n_dist = int(rng.integers(1, 4))
    N = n_dist + int(danger)
    agent = rng.normal(0, 0.3, (N, T, D)).astype(np.float32)
    agent[:, :, 0] = -1.0
    position = np.stack([rng.uniform(-3, 3, (N, T)), np.zeros((N, T)),
                         rng.uniform(3, 15, (N, T))], -1).astype(np.float32)
    order = rng.permutation(N)  # the dangerous agent anywhere in the track order
    if danger:
        agent[order[0], :, 0] = 3.0
    boxes = np.tile(np.array([10, 10, 40, 60], np.float32), (N, T, 1))
    tracks = Tracks(np.arange(100, 100 + N), rng.integers(0, 6, N), boxes,
                    np.ones((N, T), bool), position)
    stim = np.full(T, int(danger), np.int64)
    labels = Labels(stim, risk_ids=(100 + int(order[0]),) if danger else ())
    feats = Features(agent, np.zeros((T, D), np.float32))
    K = np.eye(3, dtype=np.float32)
    return Clip(clip_id, K, tracks, np.zeros(T, np.float32), labels, feats)


def test_identification_finds_the_agent_that_makes_the_model_stop():
    rng = np.random.default_rng(0)
    train = [_scene(rng, f"t{i}", danger=i % 2 == 0) for i in range(32)]
    batch = collate(train)
    torch.manual_seed(0)
    model = RAIST(tiny_config(distance_threshold=30.0, num_layers=2))
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    model.train()
    for _ in range(60):
        opt.zero_grad()
        F.cross_entropy(model(batch).stop_logits, batch.stop).backward()
        opt.step()
    test = [_scene(rng, f"x{i}", danger=True) for i in range(6)]
    test += [_scene(rng, f"go{i}", danger=False) for i in range(2)]
    results = identify_risk(model, test, delta=0.5)
    for clip, res in zip(test[:6], results[:6], strict=True):
        assert res.fired, res.p_stop
        assert res.risk_id == clip.labels.risk_ids[0]
        assert res.scores[res.risk_id] > 0.5
    assert not any(r.fired for r in results[6:])


def test_identify_by_removal_is_identify_risk_without_groups():
    from raist.risk.intervention import identify_by_removal

    model = _model(3, readout="last", motion_features=True)
    clips = [make_clip(f"c{i}", num_agents=n, seed=i) for i, n in enumerate((5, 0, 2, 4))]
    p_stop = sorted(p.p_stop for p in identify_risk(model, clips, delta=0.0, groups=False))
    delta = (p_stop[1] + p_stop[2]) / 2  # two clips fire
    plain = identify_by_removal(model, clips, method="plain", delta=delta, batch_size=3)
    reused = identify_risk(model, clips, delta=delta, groups=False, batch_size=3)
    for a, b in zip(plain, reused, strict=True):
        assert a.method == "plain" and b.method == "raist"
        assert (a.clip_id, a.fired, a.risk_id, a.risk_box) == (b.clip_id, b.fired, b.risk_id,
                                                               b.risk_box)
        assert a.p_stop == pytest.approx(b.p_stop, abs=1e-6)
        assert a.scores == pytest.approx(b.scores, abs=1e-5)
    assert sum(p.fired for p in plain) == 2


def _queue_scene() -> Clip:
    """A stopped ego's view: rows 0 and 1 stand in its path 6 and 12 m ahead (a car, a
    bicycle), row 2 is a car crossing 14 m ahead at 3 m/s, row 3 a person standing 4 m ahead,
    row 4 a car parked 5 m to the side 9 m ahead. No ego poses: camera-frame motion."""
    base = make_clip("queue", num_agents=5, seed=4)
    T = base.num_frames
    t = np.arange(T, dtype=np.float32) / 3.0  # 3 frames/s
    position = np.zeros((5, T, 3), np.float32)
    position[0, :, 2], position[1, :, 2] = 6.0, 12.0
    position[1, :, 0] = 0.5
    position[2, :, 0], position[2, :, 2] = -6.0 + 3.0 * t, 14.0
    position[3, :, 0], position[3, :, 2] = 0.5, 4.0
    position[4, :, 0], position[4, :, 2] = 5.0, 9.0
    tracks = Tracks(base.tracks.track_ids, np.array([2, 1, 2, 0, 2]), base.tracks.boxes,
                    np.ones((5, T), bool), position, np.ones((5, T), np.float32))
    return dataclasses.replace(base, tracks=tracks, ego_speed=np.zeros(T, np.float32))


def test_queue_release_removes_the_queue_each_track_holds():
    from raist.risk.intervention import queue_held
    from raist.risk.track_features import stopped_in_path

    clip = _queue_scene()
    assert stopped_in_path(clip) == [0, 1]  # not the person, the crossing or the parked car
    # each track holds the queued road users nearer to the ego than itself
    assert queue_held(clip) == [(), (0,), (0, 1), (), (0,)]
    model = _model(2, readout="last", motion_features=True, position_features=True)
    ids = clip.tracks.track_ids.tolist()
    (released,) = identify_risk(model, [clip], delta=0.0, queue_release=True, batch_size=3)
    (plain,) = identify_risk(model, [clip], delta=0.0, batch_size=3)
    for row, held in enumerate(queue_held(clip)):
        gone = [ids[row], *(ids[k] for k in held)]
        assert released.scores[ids[row]] == pytest.approx(_go(model, clip.without_tracks(gone)),
                                                          abs=1e-5)
        assert plain.scores[ids[row]] == pytest.approx(_go(model, clip.without_tracks(gone[:1])),
                                                       abs=1e-5)
    assert released.groups == pytest.approx(plain.groups)  # groups are removed as they are
    assert released.scores[ids[2]] != pytest.approx(plain.scores[ids[2]], abs=1e-4)


def test_queue_release_reaches_the_method_registry_and_the_ensemble():
    from raist.config import RiskConfig
    from raist.methods import identify
    from raist.risk.ensemble import identify_risk_ensemble

    clip = _queue_scene()
    models = [_model(seed, readout="last", motion_features=True) for seed in (2, 3)]
    members = [identify_risk(m, [clip], delta=0.0, queue_release=True)[0] for m in models]
    (via,) = identify("raist", models[0], [clip], RiskConfig(delta=0.0, queue_release=True))
    assert via.scores == pytest.approx(members[0].scores)
    (mean,) = identify_risk_ensemble(models, [clip], delta=0.0, queue_release=True)
    assert mean.scores == pytest.approx(
        {k: (members[0].scores[k] + members[1].scores[k]) / 2 for k in mean.scores})
    (plain,) = identify_risk_ensemble(models, [clip], delta=0.0)
    assert plain.scores != pytest.approx(mean.scores, abs=1e-4)


def test_the_queue_gate_keeps_the_queue_members_that_the_head_holds_responsible():
    clip = _queue_scene()
    model = _model(2, readout="last", motion_features=True, removal_head=True)
    ids = clip.tracks.track_ids.tolist()
    (plain,) = identify_risk(model, [clip], delta=0.0, head_weight=0.0)
    frees = {int(k): v for k, v in plain.extra["frees"].items()}
    gate = (frees[ids[0]] + frees[ids[1]]) / 2  # one of the two queued road users passes
    assert frees[ids[0]] != frees[ids[1]]
    (gated,) = identify_risk(model, [clip], delta=0.0, head_weight=0.0, queue_release=True,
                             queue_gate=gate)
    released = [k for k in (0, 1) if frees[ids[k]] < gate]
    # the crossing car (row 2) holds the queue rows 0 and 1; only the ones below the gate go
    gone = [ids[2], *(ids[k] for k in released)]
    assert gated.scores[ids[2]] == pytest.approx(_go(model, clip.without_tracks(gone)), abs=1e-5)
    (ungated,) = identify_risk(model, [clip], delta=0.0, head_weight=0.0, queue_release=True)
    (off,) = identify_risk(model, [clip], delta=0.0, head_weight=0.0, queue_gate=gate)
    assert ungated.scores[ids[2]] == pytest.approx(
        _go(model, clip.without_tracks([ids[2], ids[0], ids[1]])), abs=1e-5)
    assert off.scores == pytest.approx(plain.scores)  # the gate alone releases nothing
