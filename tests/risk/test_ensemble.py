"""Ensemble identification: the members' mean, decided by the two-stage rule."""

from __future__ import annotations

import pytest
import torch

from raist.model import RAIST
from raist.risk import identify_risk
from raist.risk.ensemble import average_predictions, identify_risk_ensemble
from raist.risk.predictions import RiskGroup, RiskPrediction
from tests.conftest import make_clip
from tests.model.helpers import tiny_config


def _model(seed: int) -> RAIST:
    torch.manual_seed(seed)
    return RAIST(tiny_config(distance_threshold=30.0))


def _pred(clip_id: str, p_stop: float, scores: dict[int, float],
          groups: tuple[RiskGroup, ...] = ()) -> RiskPrediction:
    return RiskPrediction(clip_id=clip_id, method="raist", fired=True, p_stop=p_stop,
                          scores=scores, risk_id=max(scores, key=lambda k: scores[k]),
                          groups=groups)


def test_average_of_two_members_by_hand():
    clip = make_clip("a", num_agents=3, seed=0)
    t1, t2, t3 = clip.tracks.track_ids.tolist()
    # member 1 names t1, member 2 names t3; the mean names t2 (0.5, 0.6, 0.45)
    one = _pred("a", 0.8, {t1: 0.9, t2: 0.6, t3: 0.1}, (RiskGroup((t1, t2), 0.7),))
    two = _pred("a", 0.2, {t1: 0.1, t2: 0.6, t3: 0.8},
                (RiskGroup((t1, t2), 0.3), RiskGroup((t2, t3), 0.5)))
    (fired,) = average_predictions([clip], [[one], [two]], delta=0.5)
    assert fired.p_stop == pytest.approx(0.5)
    assert fired.scores == pytest.approx({t1: 0.5, t2: 0.6, t3: 0.45})
    assert fired.fired and fired.risk_id == t2 and fired.risk_box is not None
    assert {g.track_ids: g.score for g in fired.groups} == pytest.approx(
        {(t1, t2): 0.5, (t2, t3): 0.5})
    (quiet,) = average_predictions([clip], [[one], [two]], delta=0.55)
    assert not quiet.fired and quiet.risk_id is None and quiet.risk_box is None
    assert fired.p_agent_cause is None  # members without a cause head's probability


def test_the_ensemble_cause_probability_is_the_members_mean():
    import dataclasses

    clip = make_clip("a", num_agents=2, seed=0)
    t1, t2 = clip.tracks.track_ids.tolist()
    one = dataclasses.replace(_pred("a", 0.8, {t1: 0.9, t2: 0.1}), p_agent_cause=0.9)
    two = dataclasses.replace(_pred("a", 0.6, {t1: 0.7, t2: 0.2}), p_agent_cause=0.3)
    (both,) = average_predictions([clip], [[one], [two]], delta=0.5)
    assert both.p_agent_cause == pytest.approx(0.6)
    (partly,) = average_predictions([clip], [[one], [_pred("a", 0.6, {t1: 0.7, t2: 0.2})]],
                                    delta=0.5)
    assert partly.p_agent_cause is None  # a member without it: no gate for the mean


def test_the_mean_of_one_member_is_identify_risk():
    model = _model(1)
    clips = [make_clip(f"c{i}", num_agents=n, seed=i) for i, n in enumerate((5, 2, 4))]
    single = identify_risk(model, clips, delta=0.0)
    ens = average_predictions(clips, [single], delta=0.0)
    for a, b in zip(single, ens, strict=True):
        assert (a.p_stop, a.fired, a.scores, a.risk_id, a.risk_box, a.groups) == (
            b.p_stop, b.fired, b.scores, b.risk_id, b.risk_box, b.groups)


def test_ensemble_scores_are_the_members_mean():
    models = [_model(1), _model(2), _model(3)]
    clips = [make_clip(f"c{i}", num_agents=n, seed=i) for i, n in enumerate((5, 3))]
    members = [identify_risk(m, clips, delta=0.0, groups=False) for m in models]
    ens = identify_risk_ensemble(models, clips, delta=0.0, groups=False)
    for c, pred in enumerate(ens):
        row = [m[c] for m in members]
        assert pred.p_stop == pytest.approx(sum(p.p_stop for p in row) / 3)
        for tid, s in pred.scores.items():
            assert s == pytest.approx(sum(p.scores[tid] for p in row) / 3)
        assert pred.risk_id == max(pred.scores, key=lambda k: pred.scores[k])
    assert any(m[0].scores != ens[0].scores for m in members)  # the members really differ


def test_members_that_disagree_on_the_clips_are_rejected():
    clips = [make_clip("a", num_agents=2, seed=0), make_clip("b", num_agents=2, seed=1)]
    preds = identify_risk(_model(1), clips, delta=0.0)
    with pytest.raises(ValueError, match="member 1 has 1 predictions for 2 clips"):
        average_predictions(clips, [preds, preds[:1]])
    with pytest.raises(ValueError, match="predicts clip 'b' where 'a' was expected"):
        average_predictions(clips, [preds, preds[::-1]])
    with pytest.raises(ValueError, match="no member predictions"):
        average_predictions(clips, [])


def test_members_read_back_from_files_average_like_members_in_memory(tmp_path):
    import dataclasses

    from raist.risk.predictions import read_predictions, write_predictions

    clip = make_clip("a", num_agents=3, seed=0)
    t1, t2, t3 = clip.tracks.track_ids.tolist()
    parts = (({t1: 0.2, t2: 0.7, t3: 0.1}, {t1: 0.3, t2: 0.1, t3: 0.9}),
             ({t1: 0.4, t2: 0.5, t3: 0.3}, {t1: 0.1, t2: 0.2, t3: 0.7}))
    members = []
    for k, (masked, frees) in enumerate(parts):
        p = dataclasses.replace(_pred("a", 0.9 - 0.2 * k, {t1: 0.5, t2: 0.5, t3: 0.5}),
                                extra={"masked": masked, "frees": frees})
        members.append([p])
    in_memory = average_predictions([clip], members, delta=0.0, head_weight=0.5)
    paths = [tmp_path / f"m{k}.jsonl" for k in range(2)]
    for path, preds in zip(paths, members, strict=True):
        write_predictions(path, preds)
    read_back = average_predictions([clip], [read_predictions(p) for p in paths], delta=0.0,
                                    head_weight=0.5)
    (a,), (b,) = in_memory, read_back
    assert b.scores == pytest.approx(a.scores) and b.risk_id == a.risk_id
    assert b.extra["masked"] == pytest.approx({t1: 0.3, t2: 0.6, t3: 0.2})
    assert b.extra["frees"] == pytest.approx({t1: 0.2, t2: 0.15, t3: 0.8})
    assert a.risk_id == t3  # the head's f names t3 where masking alone would name t2


def test_a_member_without_a_track_score_is_named():
    clip = make_clip("a", num_agents=3, seed=0)
    t1, t2, t3 = clip.tracks.track_ids.tolist()
    full = _pred("a", 0.8, {t1: 0.9, t2: 0.6, t3: 0.1})
    short = _pred("a", 0.8, {t1: 0.9, t2: 0.6})
    with pytest.raises(ValueError, match=rf"member 1 has no removal score for tracks \[{t3}\]"):
        average_predictions([clip], [[full], [short]])
