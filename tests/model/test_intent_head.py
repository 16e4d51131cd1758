"""The removal head that reads the ego's intent (``ModelConfig.ego_intent``)."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from raist.data.batch import collate
from raist.data.intent import INTENT_DIM
from raist.data.vocab import GOALS
from raist.features.cues import CUE_DIM
from raist.model import RAIST
from raist.risk.intervention import identify_risk, with_intent_source
from raist.train.module import hide_intents
from tests.model.helpers import tiny_config
from tests.model.test_relations import _cued


def _model(seed: int = 0, **switches: bool) -> RAIST:
    torch.manual_seed(seed)
    return RAIST(tiny_config(input_dim=8 + CUE_DIM, distance_threshold=30.0, removal_head=True,
                             readout="last", motion_features=True, context=False,
                             num_goals=len(GOALS), ego_intent=True,
                             **(switches or {"agent_interactions": True}))).eval()


def _intent(rows: list[list[float]]) -> torch.Tensor:
    return torch.tensor(rows, dtype=torch.float32)


@pytest.mark.parametrize("switches", [{"agent_interactions": True}, {"relational_cues": True}])
def test_the_head_and_the_messages_read_the_intent(switches):
    model = _model(1, **switches)
    batch = collate([_cued("a", 4, 2)])
    with torch.no_grad():
        left = model(dataclasses.replace(batch, intent=_intent([[1, 0, 0, 0]]))).removal_logits
        right = model(dataclasses.replace(batch, intent=_intent([[0, 1, 0, 0]]))).removal_logits
        again = model(dataclasses.replace(batch, intent=_intent([[1, 0, 0, 0]]))).removal_logits
    assert left is not None and right is not None and again is not None
    torch.testing.assert_close(left, again)
    assert not torch.allclose(left[0, 1:], right[0, 1:])
    if model.interactions is not None:  # the messages alone differ too
        cues = torch.randn(1, 5, CUE_DIM)
        agents = torch.tensor([[False, True, True, True, True]])
        a = model.interactions(cues, agents, _intent([[1, 0, 0, 0]]))
        b = model.interactions(cues, agents, _intent([[0, 0, 1, 0]]))
        assert not torch.allclose(a[0, 1:], b[0, 1:])


def test_without_an_intent_the_head_reads_the_goal_heads_guess():
    model = _model(2)
    batch = collate([_cued("a", 4, 3), _cued("b", 3, 4)])
    with torch.no_grad():
        guessed = model(dataclasses.replace(batch, intent=None))
        probs = torch.softmax(guessed.goal_logits, dim=1)
        by_hand = torch.stack([probs[:, 2], probs[:, 3], probs[:, [0, 1, 4, 5, 6]].sum(1),
                               torch.zeros(2)], dim=1)
        explicit = model(dataclasses.replace(batch, intent=by_hand))
    torch.testing.assert_close(RAIST.guessed_intent(guessed.goal_logits), by_hand)
    torch.testing.assert_close(guessed.removal_logits, explicit.removal_logits)


def test_identification_takes_the_intent_from_the_source_asked():
    model = _model(3)
    clips = [_cued("a", 4, 5), _cued("b", 3, 6)]
    batch = collate(clips)
    assert batch.intent is not None  # from the labels: "cruising" is straight
    torch.testing.assert_close(batch.intent, _intent([[0, 0, 1, 0]] * 2))
    torch.testing.assert_close(with_intent_source(batch, "none").intent,
                               _intent([[0, 0, 0, 1]] * 2))
    assert with_intent_source(batch, "predicted").intent is None
    assert with_intent_source(batch, "given") is batch

    def heads(source: str) -> list[dict[int, float]]:
        return [p.extra["frees"] for p in identify_risk(model, clips, delta=0.0,
                                                        groups=False, intent=source)]

    given, none, predicted = heads("given"), heads("none"), heads("predicted")
    with torch.no_grad():
        unknown = torch.sigmoid(model(with_intent_source(batch, "none")).removal_logits)
        straight = torch.sigmoid(model(dataclasses.replace(
            batch, intent=_intent([[0, 0, 1, 0]] * 2))).removal_logits)
    for c, clip in enumerate(clips):
        ids = clip.tracks.track_ids.tolist()
        assert none[c] == pytest.approx({t: float(unknown[c, n + 1])
                                         for n, t in enumerate(ids)}, abs=1e-6)
        assert given[c] == pytest.approx({t: float(straight[c, n + 1])
                                          for n, t in enumerate(ids)}, abs=1e-6)
    assert given != none and predicted != none
    with pytest.raises(ValueError, match="intent must be one of"):
        identify_risk(model, clips, intent="oracle")


def test_training_hides_intents_at_the_rate_asked():
    batch = collate([_cued(f"c{k}", 3, k) for k in range(64)])
    assert hide_intents(batch, 0.0) is batch
    torch.manual_seed(0)
    every = hide_intents(batch, 1.0).intent
    assert every is not None
    torch.testing.assert_close(every, _intent([[0, 0, 0, 1]] * 64))
    torch.manual_seed(0)
    half = hide_intents(batch, 0.5).intent
    assert half is not None
    hidden = int(half[:, -1].sum())
    assert 16 <= hidden <= 48  # 64 draws at p = 0.5
    kept = half[:, -1] == 0
    assert batch.intent is not None
    torch.testing.assert_close(half[kept], batch.intent[kept])


def test_settings_that_cannot_work_are_refused():
    with pytest.raises(ValueError, match="removal_head is off"):
        RAIST(tiny_config(num_goals=len(GOALS), ego_intent=True))
    with pytest.raises(ValueError, match="leave num_goals at 7"):
        RAIST(tiny_config(removal_head=True, ego_intent=True))
    model = _model(4)
    batch = collate([_cued("a", 3, 1)])
    with pytest.raises(ValueError, match=rf"intent must have shape \(1, {INTENT_DIM}\)"):
        model(dataclasses.replace(batch, intent=torch.zeros(1, 3)))


def test_with_intent_features_the_stop_go_head_reads_the_intent_and_none_is_unknown():
    nodes = _model(5, agent_interactions=True, intent_features=True)
    head_only = _model(5)
    batch = collate([_cued("a", 4, 2), _cued("b", 3, 7)])

    def stop(model: RAIST, rows: torch.Tensor | None) -> torch.Tensor:
        with torch.no_grad():
            return model(dataclasses.replace(batch, intent=rows)).stop_logits

    left, right = _intent([[1, 0, 0, 0]] * 2), _intent([[0, 1, 0, 0]] * 2)
    assert not torch.allclose(stop(nodes, left), stop(nodes, right))
    torch.testing.assert_close(stop(nodes, None), stop(nodes, _intent([[0, 0, 0, 1]] * 2)))
    torch.testing.assert_close(stop(head_only, left), stop(head_only, right))
    with pytest.raises(ValueError, match="ego_intent is off"):
        RAIST(tiny_config(num_goals=len(GOALS), removal_head=True, intent_features=True))
    with pytest.raises(ValueError, match=rf"finite with shape \(2, {INTENT_DIM}\)"):
        nodes.encode(batch.appearance, batch.position, batch.mask, batch.vulnerable,
                     category=batch.category, intent=torch.zeros(2, 2))


@pytest.mark.parametrize("source", ["given", "none"])
def test_with_intent_features_masking_a_node_equals_removing_its_track(source):
    model = _model(6, agent_interactions=True, intent_features=True)
    clips = [_cued("a", 4, 3), _cued("b", 3, 8)]
    batched = identify_risk(model, clips, delta=0.0, groups=False, intent=source)
    with torch.no_grad():
        for clip, pred in zip(clips, batched, strict=True):
            for tid in clip.tracks.track_ids.tolist():
                batch = with_intent_source(collate([clip.without_tracks([tid])]), source)
                p_go = torch.softmax(model(batch).stop_logits, dim=1)[0, 0]
                assert pred.extra["masked"][tid] == pytest.approx(float(p_go), abs=1e-5)
    other = identify_risk(model, clips, delta=0.0, groups=False,
                          intent="none" if source == "given" else "given")
    assert [p.extra["masked"] for p in other] != [p.extra["masked"] for p in batched]


def test_the_removal_ranking_loss_gives_the_masked_clips_their_intent():
    from raist.train.module import removal_ranking_loss

    model = _model(7, agent_interactions=True, intent_features=True)
    clip = _cued("a", 4, 4)
    clip.labels = dataclasses.replace(clip.labels, risk_ids=(int(clip.tracks.track_ids[1]),))
    batch = collate([clip])
    with torch.no_grad():
        losses = [removal_ranking_loss(model, dataclasses.replace(batch, intent=_intent([row])),
                                       candidates=8) for row in ([1, 0, 0, 0], [0, 1, 0, 0])]
    assert losses[0] is not None and losses[1] is not None
    assert float(losses[0]) != pytest.approx(float(losses[1]), abs=1e-6)
