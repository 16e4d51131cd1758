"""The removal head: its output, its loss and its place in identification."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from raist.data.batch import collate
from raist.data.clip import Clip, Labels
from raist.model import RAIST
from raist.risk import identify_risk
from raist.risk.intervention import blend_scores
from raist.train.module import removal_head_listwise_loss, removal_head_loss
from tests.conftest import make_clip
from tests.model.helpers import tiny_config


def _model(seed: int = 0, **overrides: object) -> RAIST:
    torch.manual_seed(seed)
    config = {"distance_threshold": 30.0, "removal_head": True, "readout": "last",
              "motion_features": True, **overrides}
    return RAIST(tiny_config(**config)).eval()


def _frees(model: RAIST, clip) -> np.ndarray:
    with torch.no_grad():
        logits = model(collate([clip])).removal_logits
    return torch.sigmoid(logits[0, 1 : clip.num_agents + 1]).numpy()


def test_no_head_by_default_and_one_logit_per_node_with_it():
    plain = RAIST(tiny_config())
    assert plain.removal_head is None
    assert plain(collate([make_clip("a", num_agents=3)])).removal_logits is None
    out = _model()(collate([make_clip("a", num_agents=3), make_clip("b", num_agents=1)]))
    assert out.removal_logits is not None and out.removal_logits.shape == (2, 4)


def test_masking_a_node_equals_removing_its_track_for_the_other_nodes():
    model = _model(1)
    clip = make_clip("a", num_agents=4, seed=2)
    batch = collate([clip])
    batch.mask[:, :, 2] = False  # node 2 = track 11
    with torch.no_grad():
        masked = torch.sigmoid(model(batch).removal_logits[0, [1, 3, 4]]).numpy()
    np.testing.assert_allclose(masked, _frees(model, clip.without_tracks([11])), atol=1e-5)
    assert not np.allclose(masked, _frees(model, clip)[[0, 2, 3]], atol=1e-4)  # it is seen


def _stop_go_grouped() -> tuple[Clip, Clip, Clip]:
    """A Stop clip with risk object 10, a Go clip, and a Stop clip with risk group (11, 12)."""
    stop = make_clip("stop", num_agents=3, seed=1)  # Stop at the key frame, risk object 10
    go = make_clip("go", num_agents=2, seed=2)
    assert go.labels is not None
    go.labels = dataclasses.replace(go.labels, stimulus=np.zeros(5, np.int64), risk_ids=())
    grouped = make_clip("grp", num_agents=3, seed=3)
    assert grouped.labels is not None
    grouped.labels = dataclasses.replace(grouped.labels, risk_ids=(), risk_groups=((11, 12),))
    return stop, go, grouped


def test_loss_is_the_cross_entropy_of_the_agents_of_the_stop_clips():
    stop, go, grouped = _stop_go_grouped()
    batch = collate([stop, go, grouped])
    logits = torch.tensor([[9.0, 0.5, -1.0, 2.0], [9.0, 3.0, 3.0, 0.0],
                           [9.0, 0.0, 1.0, -2.0]])
    loss = removal_head_loss(logits, batch)
    picked = torch.tensor([0.5, -1.0, 2.0, 0.0, 1.0, -2.0])  # agents of the two Stop clips
    target = torch.tensor([1.0, 0.0, 0.0, 0.0, 1.0, 1.0])  # the risk object; group members
    assert loss is not None
    torch.testing.assert_close(loss, F.binary_cross_entropy_with_logits(picked, target))
    assert removal_head_loss(None, batch) is None
    assert removal_head_loss(logits[1:2], collate([go])) is None  # no Stop clip


def test_listwise_loss_is_the_softmax_over_each_stop_clips_agents():
    stop, go, grouped = _stop_go_grouped()
    light = make_clip("light", num_agents=2, seed=4)  # a Stop that no agent causes: no target
    assert light.labels is not None
    light.labels = Labels(stimulus=light.labels.stimulus, cause="red_light")
    batch = collate([stop, go, grouped, light])
    logits = torch.tensor([[9.0, 0.5, -1.0, 2.0], [9.0, 3.0, 3.0, 0.0],
                           [9.0, 0.0, 1.0, -2.0], [9.0, 4.0, 1.0, 0.0]])
    loss = removal_head_listwise_loss(logits, batch)
    first = math.log(math.exp(0.5) + math.exp(-1.0) + math.exp(2.0)) - 0.5
    second = math.log(math.exp(0.0) + math.exp(1.0) + math.exp(-2.0)) - math.log(
        math.exp(1.0) + math.exp(-2.0))  # either member of the group
    assert loss is not None
    assert loss.item() == pytest.approx((first + second) / 2, abs=1e-6)
    assert removal_head_listwise_loss(None, batch) is None
    assert removal_head_listwise_loss(logits[3:], collate([light])) is None


def test_a_stop_no_agent_causes_has_every_agent_as_a_negative():
    light = make_clip("light", num_agents=2, seed=4)
    assert light.labels is not None
    light.labels = Labels(stimulus=light.labels.stimulus, cause="red_light")
    batch = collate([light])
    logits = torch.tensor([[0.0, 1.5, -0.5]])
    loss = removal_head_loss(logits, batch)
    expected = F.binary_cross_entropy_with_logits(torch.tensor([1.5, -0.5]), torch.zeros(2))
    assert loss is not None
    torch.testing.assert_close(loss, expected)


def test_blend_by_hand():
    masked, frees = {10: 0.2, 11: 0.6}, {10: 0.9, 11: 0.1}
    out = blend_scores(masked, frees, p_stop=0.8, head_weight=0.25)
    assert out[10] == pytest.approx(0.75 * 0.2 + 0.25 * (0.2 + 0.8 * 0.9))
    assert out[11] == pytest.approx(0.75 * 0.6 + 0.25 * (0.2 + 0.8 * 0.1))
    assert blend_scores(masked, frees, 0.8, 0.0) == pytest.approx(masked)


def test_identification_blends_the_head_and_keeps_both_parts():
    model = _model(2)
    clips = [make_clip(f"c{i}", num_agents=n, seed=i) for i, n in enumerate((4, 2, 0))]
    masking = identify_risk(model, clips, delta=0.0, groups=False, head_weight=0.0)
    head = identify_risk(model, clips, delta=0.0, groups=False, head_weight=1.0)
    half = identify_risk(model, clips, delta=0.0, groups=False, head_weight=0.5)
    for clip, m, h, b in zip(clips, masking, head, half, strict=True):
        if not clip.num_agents:
            assert b.scores == {} and b.risk_id is None
            continue
        frees = _frees(model, clip)
        ids = clip.tracks.track_ids.tolist()
        assert b.extra["masked"] == pytest.approx(m.scores)
        assert list(b.extra["frees"].values()) == pytest.approx(frees.tolist(), abs=1e-6)
        expected = {t: (1 - b.p_stop) + b.p_stop * f for t, f in zip(ids, frees, strict=True)}
        assert h.scores == pytest.approx(expected, abs=1e-6)
        assert h.risk_id == ids[int(np.argmax(frees))]
        assert b.scores == pytest.approx(
            {t: 0.5 * m.scores[t] + 0.5 * expected[t] for t in ids}, abs=1e-6)
    with pytest.raises(ValueError, match="head_weight"):
        identify_risk(model, clips, head_weight=1.5)


def _named(clip, masked: dict[int, float], frees: dict[int, float], p_stop: float):
    from raist.risk.intervention import decide

    scores = blend_scores(masked, frees, p_stop, 0.5)
    prediction = decide(clip, p_stop, scores, (), 0.0)
    prediction.extra.update({"masked": masked, "frees": frees})
    return prediction


def test_reblend_moves_the_named_object_and_its_box():
    from raist.risk.intervention import reblend

    clip = make_clip("a", num_agents=3, seed=5)  # risk object 10
    p = _named(clip, {10: 0.1, 11: 0.9, 12: 0.2}, {10: 0.95, 11: 0.0, 12: 0.1}, 0.9)
    masking, head = (reblend([clip], [p], w)[0] for w in (0.0, 1.0))
    assert masking.risk_id == 11 and head.risk_id == 10
    present = np.flatnonzero(clip.tracks.present[0])  # its box at the key frame, or nearest
    frame = present[np.argmin(np.abs(present - (clip.num_frames - 1)))]
    assert head.risk_box == tuple(float(v) for v in clip.tracks.boxes[0, frame])
    assert head.risk_box != masking.risk_box
    assert masking.scores == pytest.approx(p.extra["masked"])
    plain = dataclasses.replace(p, extra={})
    assert reblend([clip], [plain], 1.0)[0] is plain  # nothing to re-blend


def test_head_weight_is_chosen_for_the_best_validation_macc():
    from raist.risk.threshold import choose_head_weight

    clips = [make_clip(f"v{i}", num_agents=3, seed=i) for i in range(4)]  # risk object 10
    right_by_head = [_named(c, {10: 0.1, 11: 0.9, 12: 0.2}, {10: 0.9, 11: 0.0, 12: 0.0}, 0.9)
                     for c in clips]
    weight, value = choose_head_weight(clips, right_by_head)
    assert weight == 0.5 and value == pytest.approx(100.0)  # the smallest w that names 10
    right_by_masking = [_named(c, {10: 0.9, 11: 0.1, 12: 0.2}, {10: 0.0, 11: 0.9, 12: 0.0}, 0.9)
                        for c in clips]
    weight, value = choose_head_weight(clips, right_by_masking)
    assert weight == 0.0 and value == pytest.approx(100.0)
    plain = [dataclasses.replace(p, extra={}) for p in right_by_masking]
    assert choose_head_weight(clips, plain) == (0.0, 0.0)  # as they are: the 0.5 blend names 11


def test_the_head_can_be_skipped_without_changing_the_other_outputs():
    model = _model(3)
    batch = collate([make_clip("a", num_agents=3, seed=1)])
    with torch.no_grad():
        full = model(batch)
        bare = model.forward_tensors(batch.appearance, batch.position, batch.mask,
                                     batch.vulnerable, batch.context, category=batch.category,
                                     ego_pose=batch.ego_pose, removal=False)
    assert full.removal_logits is not None and bare.removal_logits is None
    torch.testing.assert_close(bare.stop_logits, full.stop_logits)
    torch.testing.assert_close(bare.cause_logits, full.cause_logits)
