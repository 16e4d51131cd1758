"""The attention selector names the agent its attention favours at the key frame."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from raist.config import RiskConfig
from raist.data.batch import collate
from raist.data.clip import Clip, Labels
from raist.methods.attention_selector import (
    AttentionSelector,
    AttentionSelectorConfig,
    identify,
)
from tests.conftest import make_clip

D = 4


def _hand_set() -> AttentionSelector:
    """Embedding = identity, W_g = 0, W_o = identity, v = (10, 0, 0, 0): l_tj = 10 tanh(a_tj[0])."""
    torch.manual_seed(0)
    model = AttentionSelector(AttentionSelectorConfig(input_dim=D, hidden_dim=D)).eval()
    with torch.no_grad():
        model.node_embed.weight.copy_(torch.eye(D))
        model.node_embed.bias.zero_()
        model.w_global.weight.zero_()
        model.w_object.weight.copy_(torch.eye(D))
        model.w_object.bias.zero_()
        model.v.weight.copy_(torch.tensor([[10.0, 0.0, 0.0, 0.0]]))
    return model


def _clip(key_frame: int = 2) -> Clip:
    """Tracks 10, 11, 12, all present except 12 at the key frame; channel 0 set by hand."""
    clip = make_clip("a", num_agents=3, seed=1, dim=D)
    clip.tracks.present[:] = True
    clip.tracks.present[2, key_frame] = False
    assert clip.features is not None
    agent = np.full((3, clip.num_frames, D), 0.1, np.float32)
    agent[1, key_frame, 0] = 3.0  # track 11 dominates at the key frame
    agent[0, 0, 0] = 5.0  # track 10 at frame 0
    agent[2, :, 0] = 9.0  # track 12 everywhere, but absent at the key frame
    clip.features.agent = agent
    stim = np.ones(clip.num_frames, np.int64)
    clip.labels = Labels(stim, goal="cruising", key_frame=key_frame)
    return clip


def test_it_names_the_agent_with_the_most_attention_at_the_key_frame():
    model, clip = _hand_set(), _clip()
    (pred,) = identify(model, [clip], config=RiskConfig(delta=0.0))
    assert pred.method == "attention-selector" and pred.fired and pred.risk_id == 11
    logits = [10 * math.tanh(0.1), 10 * math.tanh(3.0)]  # tracks 10 and 11; 12 is absent
    total = sum(math.exp(v) for v in logits)
    assert pred.scores == pytest.approx({10: math.exp(logits[0]) / total,
                                         11: math.exp(logits[1]) / total}, abs=1e-6)
    assert pred.risk_box == tuple(float(v) for v in clip.tracks.boxes[1, 2])
    with torch.no_grad():
        out = model(collate([clip]))
    assert out.attention is not None
    assert int(out.attention[0, 0].argmax()) == 3  # frame 0: track 12 (node 3) dominates
    assert float(out.attention[0, 2, 3]) == 0.0 and float(out.attention[:, :, 0].abs().max()) == 0
    # P(Stop) below delta: no risk object
    (quiet,) = identify(model, [clip], config=RiskConfig(delta=1.0))
    assert not quiet.fired and quiet.risk_id is None


def test_frames_without_agents_train_with_finite_gradients():
    torch.manual_seed(1)
    model = AttentionSelector(AttentionSelectorConfig(input_dim=8, hidden_dim=8))
    clips = [make_clip("e", num_agents=0, seed=2), make_clip("f", num_agents=2, seed=3)]
    clips[1].tracks.present[:, 1] = False  # a frame where no agent is present
    out = model(collate(clips))
    assert out.attention is not None and torch.isfinite(out.attention).all()
    out.stop_logits.sum().backward()
    for name, p in model.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name


def test_a_clip_without_agents_gets_an_attention_of_one_node_per_frame():
    torch.manual_seed(2)
    model = AttentionSelector(AttentionSelectorConfig(input_dim=8, hidden_dim=8)).eval()
    clip = make_clip("e", num_agents=0, seed=2)
    with torch.no_grad():
        out = model(collate([clip]))
    assert out.attention is not None
    assert tuple(out.attention.shape) == (1, clip.num_frames, 1)  # (B, T, V): the ego only
    assert float(out.attention.abs().max()) == 0.0
    (pred,) = identify(model, [clip], config=RiskConfig(delta=0.0))
    assert pred.risk_id is None and pred.scores == {}


def test_identification_names_a_batch_size_below_one():
    model, clip = _hand_set(), _clip()
    with pytest.raises(ValueError, match=r"RiskConfig\.batch_size .* >= 1, got 0"):
        identify(model, [clip], config=RiskConfig(batch_size=0))
