"""Li et al. 2020: removing a track is masking its node; removals in one forward; hand checks."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from raist.data.batch import collate
from raist.data.clip import Clip
from raist.methods.li2020 import Li2020, Li2020Config
from raist.risk.intervention import identify_by_removal
from tests.conftest import make_clip


def _model(seed: int = 0) -> Li2020:
    torch.manual_seed(seed)
    return Li2020(Li2020Config(input_dim=8, hidden_dim=6)).eval()


def _clip() -> Clip:
    """Five agents; track 11 leaves before the last frame, track 13 enters late."""
    clip = make_clip("a", num_agents=5, seed=3)
    present = clip.tracks.present
    present[:] = True
    present[1, 3:] = False
    present[3, :2] = False
    return clip


def _go(model: Li2020, clip: Clip) -> float:
    with torch.no_grad():
        return float(torch.softmax(model(collate([clip])).stop_logits, 1)[0, 0])


def test_masking_node_i_in_the_batched_removal_equals_the_clip_without_track_i():
    model, clip = _model(), _clip()
    (pred,) = identify_by_removal(model, [clip], method="li2020", delta=0.0)
    assert pred.p_stop == pytest.approx(1 - _go(model, clip), abs=1e-6)
    assert list(pred.scores) == clip.tracks.track_ids.tolist()
    for tid, s in pred.scores.items():
        assert s == pytest.approx(_go(model, clip.without_tracks([tid])), abs=1e-6)
    assert max(pred.scores.values()) - min(pred.scores.values()) > 1e-4  # removals differ
    assert pred.risk_id == max(pred.scores, key=lambda k: pred.scores[k])
    # track 11 is absent at the last frame: attended by nobody, its removal changes nothing
    assert pred.scores[11] == pytest.approx(1 - pred.p_stop, abs=1e-6)


def test_padding_and_other_clips_in_the_batch_change_nothing():
    model, clip = _model(1), _clip()
    other = make_clip("b", num_agents=7, seed=4)
    alone = identify_by_removal(model, [clip], method="li2020", delta=0.0)[0]
    mixed = identify_by_removal(model, [other, clip], method="li2020", delta=0.0,
                                batch_size=3)[1]
    assert mixed.p_stop == pytest.approx(alone.p_stop, abs=1e-6)
    assert mixed.scores == pytest.approx(alone.scores, abs=1e-6)
    with torch.no_grad():
        padded = model(collate([clip], num_nodes=9)).stop_logits
        plain = model(collate([clip])).stop_logits
    torch.testing.assert_close(padded, plain, atol=1e-6, rtol=0)


def test_all_removals_of_a_clip_run_in_one_batched_forward():
    model, clip = _model(), _clip()
    rows: list[int] = []
    handle = model.classifier.register_forward_hook(lambda m, i, o: rows.append(i[0].shape[0]))
    identify_by_removal(model, [clip], method="li2020", delta=0.0)
    handle.remove()
    assert rows == [1, clip.num_agents]  # stage 1: the clip; stage 2: one row per removal


def test_an_absent_node_keeps_its_lstm_state():
    model = _model(2)
    clip = make_clip("c", num_agents=2, seed=5)
    clip.tracks.present[:] = True
    clip.tracks.present[0, 2:] = False  # track 10: frames 0 and 1 only
    batch = collate([clip])
    with torch.no_grad():
        states = model.encode(batch.appearance, batch.mask)  # (1, H, V)
        first_two = model.encode(batch.appearance[:, :, :2], batch.mask[:, :2])
    torch.testing.assert_close(states[..., 1], first_two[..., 1], atol=0, rtol=0)


def test_attention_by_hand_on_the_ego_alone_and_on_a_removed_node():
    model = _model(3)
    clip = make_clip("d", num_agents=2, seed=6)
    clip.tracks.present[:] = True
    batch = collate([clip])
    with torch.no_grad():
        ego_only = model.forward_tensors(batch.appearance[..., :1], batch.position[..., :1],
                                         batch.mask[..., :1], batch.vulnerable[:, :1])
        h = model.encode(batch.appearance[..., :1], batch.mask[..., :1])[..., 0]  # (1, H)
        expected = model.classifier(torch.cat([h, h], dim=1))  # alpha_0 = 1: [h_0 ; h_0]
        assert ego_only.attention is not None
        torch.testing.assert_close(ego_only.attention[0, -1], torch.ones(1))
        torch.testing.assert_close(ego_only.stop_logits, expected)
        out = model(batch)
        assert out.attention is not None
        alpha = out.attention[0, -1]
        states = model.encode(batch.appearance, batch.mask)[0].T  # (V, H)
        e = model.embed(states)
        scores = model.score(torch.cat([e[:1].expand_as(e), e], dim=1))[:, 0]
        torch.testing.assert_close(alpha, torch.softmax(scores, dim=0))
        assert torch.count_nonzero(out.attention[0, :-1]) == 0  # one hop, at the last frame


def test_bad_inputs_name_the_field():
    model = _model()
    batch = collate([_clip()])
    with pytest.raises(ValueError, match="Li2020 input 'appearance'.*D_in=8"):
        model.forward_tensors(batch.appearance[:, :4], batch.position, batch.mask,
                              batch.vulnerable)
    mask = batch.mask.clone()
    mask[0, 1, 0] = False
    with pytest.raises(ValueError, match="node 0 \\(the ego\\)"):
        model.forward_tensors(batch.appearance, batch.position, mask, batch.vulnerable)
    assert np.isfinite(_go(model, _clip()))
