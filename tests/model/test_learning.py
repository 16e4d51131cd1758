"""A real learning test and the analytic FLOP count against torch's counter."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from torch.utils.flop_counter import FlopCounterMode

from raist.data.batch import collate
from raist.data.vocab import GOALS
from raist.features.cues import CUE_DIM
from raist.model import RAIST, flops_per_clip
from tests.conftest import make_clip
from tests.model.helpers import random_inputs, tiny_config


def test_small_model_overfits_16_clips():
    torch.manual_seed(0)
    clips = [make_clip(f"c{i}", num_agents=1 + i % 4, num_frames=4, dim=12, seed=i)
             for i in range(16)]
    batch = collate(clips)
    gen = torch.Generator().manual_seed(1)
    stop = torch.arange(16) % 2
    stop = stop[torch.randperm(16, generator=gen)]
    goal = torch.randint(0, 3, (16,), generator=gen)
    cfg = tiny_config(input_dim=12, hidden_dim=16, distance_threshold=30.0)
    model = RAIST(cfg).train()
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)

    def loss_fn() -> torch.Tensor:
        out = model(batch)
        return F.cross_entropy(out.stop_logits, stop) + F.cross_entropy(out.goal_logits, goal)

    initial = float(loss_fn().detach())
    for _ in range(150):
        opt.zero_grad()
        loss = loss_fn()
        loss.backward()
        opt.step()
    model.eval()
    with torch.no_grad():
        out = model(batch)
        final = float(F.cross_entropy(out.stop_logits, stop) +
                      F.cross_entropy(out.goal_logits, goal))
    assert initial > 1.2  # ~ log 2 + log 3 at the start
    assert final < 0.1, f"loss {initial:.3f} -> {final:.3f}"
    assert (out.stop_logits.argmax(1) == stop).all() and (out.goal_logits.argmax(1) == goal).all()


@pytest.mark.parametrize(
    "overrides",
    [
        {},
        {"input_dim": 12},
        {"fourier_mapping": False},
        {"vulnerability_weights": False},
        {"temporal_conv": False, "num_layers": 3},
        {"motion_features": True},
        {"motion_features": True, "position_features": True, "readout": "max"},
        {"category_features": True, "readout": "mean+last"},
        {"input_dim": 8 + CUE_DIM, "removal_head": True, "agent_interactions": True},
        {"input_dim": 8 + CUE_DIM, "removal_head": True, "agent_interactions": True,
         "relational_cues": True, "ego_intent": True, "num_goals": len(GOALS)},
        {"input_dim": 8 + CUE_DIM, "removal_head": True, "agent_interactions": True,
         "ego_intent": True, "intent_features": True, "num_goals": len(GOALS)},
    ],
)
def test_flops_per_clip_matches_torch_counter(overrides):
    cfg = tiny_config(**overrides)
    model = RAIST(cfg).eval()
    inp = random_inputs(B=1, D=cfg.input_dim, T=6, V=5)
    with FlopCounterMode(display=False) as counter, torch.no_grad():
        model.forward_tensors(**inp)
    assert counter.get_total_flops() == flops_per_clip(cfg, 6, 5)


def test_flops_per_clip_paper_size_is_dominated_by_d_squared_terms():
    from raist.config import ModelConfig

    cfg = ModelConfig()
    flops = flops_per_clip(cfg, 20, 21)
    d2 = 2 * 3 * 20 * 21 * 256 * 256 * (2 + 1 + 3)
    assert d2 < flops < 1.1 * d2
