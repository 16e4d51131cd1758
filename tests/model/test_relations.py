"""The removal head's relational cues: exact values, and removal still equals masking."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from raist.data.batch import collate
from raist.features.cues import CUE_DIM, CUE_NAMES, with_track_cues
from raist.model import RAIST
from raist.model.relations import (
    RELATION_NAMES,
    AgentInteractions,
    node_cues,
    relational_cues,
)
from raist.risk.track_features import track_features
from tests.conftest import make_clip
from tests.model.helpers import tiny_config


def _cued(clip_id: str, num_agents: int, seed: int):
    """A random clip with track cues, its ego turning (so key positions differ from camera)."""
    clip = make_clip(clip_id, num_agents=num_agents, seed=seed, context=False)
    heading = np.linspace(0.0, 0.6, clip.num_frames)
    clip.meta["ego_xy"] = np.stack([np.cumsum(np.cos(heading)) * 2.0,
                                    np.cumsum(np.sin(heading)) * 2.0, heading], 1).tolist()
    clip.tracks.present[::2, -2:] = False  # last seen before the key frame, during the turn
    assert clip.features is not None
    clip.features = with_track_cues(clip, clip.features)
    return clip


def _relations(clip) -> dict[str, np.ndarray]:
    batch = collate([clip])
    agents = batch.node_valid.clone()
    agents[:, 0] = False
    rel = relational_cues(node_cues(batch.appearance, batch.mask), agents)[0, 1:]  # (N, R)
    return {name: rel[:, k].numpy() for k, name in enumerate(RELATION_NAMES)}


def _symlog(v: float) -> float:
    return math.copysign(math.log1p(abs(v)), v)


def test_ranks_and_path_order_are_those_of_the_key_positions_of_the_track_features():
    for seed in range(4):
        clip = _cued("a", 6, seed)
        tf = track_features(clip)
        rel = _relations(clip)
        assert tf.world_frame
        distance = tf.column("distance_key")
        assert not np.allclose(distance, tf.column("distance"))  # the ego's turn moves them
        rank = np.argsort(np.argsort(distance, kind="stable"), kind="stable")
        np.testing.assert_allclose(rel["distance_rank"], np.log1p(rank), atol=1e-6)
        np.testing.assert_allclose(rel["ahead_in_path"],
                                   np.log1p(tf.column("ahead_in_path_key")), atol=1e-6)
        np.testing.assert_allclose(rel["beyond_nearest"], np.log1p(distance - distance.min()),
                                   atol=1e-4)
        np.testing.assert_allclose(rel["agents"], np.log1p(6.0), atol=1e-6)


def _cue_rows(rows: list[dict[str, float]]) -> torch.Tensor:
    """A (1, 1 + n, CUE_DIM) cue tensor: the ego's zeros, then one row per agent."""
    cues = torch.zeros(1, 1 + len(rows), CUE_DIM)
    for v, row in enumerate(rows, start=1):
        for name, value in row.items():
            flag = name in ("present_at_key", "crosses_path", "has_velocity")
            cues[0, v, CUE_NAMES.index(name)] = value if flag else _symlog(value)
            if name in ("distance", "z", "path_offset"):  # the ego stands still: key = camera
                cues[0, v, CUE_NAMES.index(f"{name}_key")] = _symlog(value)
    return cues


def test_hand_built_scene():
    # a queued car straight ahead, a parked car beyond it, a crossing car and a pedestrian
    # that reaches the path first, and an agent left of the path that has left the view
    rows = [
        {"distance": 7.0, "z": 7.0, "path_offset": 0.2, "present_at_key": 1, "has_velocity": 1,
         "dca": 7.0},
        {"distance": 20.0, "z": 20.0, "path_offset": -1.0, "present_at_key": 0},
        {"distance": 15.0, "z": 14.0, "path_offset": 8.0, "present_at_key": 1,
         "crosses_path": 1, "t_cross": 3.0, "has_velocity": 1, "dca": 2.0},
        {"distance": 10.0, "z": 9.0, "path_offset": -4.0, "present_at_key": 1,
         "crosses_path": 1, "t_cross": 1.5, "has_velocity": 1, "dca": 0.5},
        {"distance": 9.0, "z": 8.0, "path_offset": -5.0, "present_at_key": 0},
    ]
    agents = torch.tensor([[False, True, True, True, True, True]])
    rel = relational_cues(_cue_rows(rows), agents)[0]  # (6, R)
    flags = ("present", "in_path", "crosses_path", "beyond_nearest")  # not log(1 + n)
    got = {name: (rel[1:, k] if name in flags else torch.expm1(rel[1:, k]).round()).tolist()
           for k, name in enumerate(RELATION_NAMES)}
    assert got["distance_rank"] == [0, 4, 3, 2, 1]
    assert got["present_rank"] == [0, 0, 2, 1, 0]
    assert got["present"] == [1, 0, 1, 1, 0]
    assert got["in_path"] == [1, 1, 0, 0, 0]
    assert got["crosses_path"] == [0, 0, 1, 1, 0]
    assert got["ahead_in_path"] == [0, 1, 1, 1, 1]  # the queued car is nearer than the others
    assert got["beyond_in_path"] == [1, 0, 1, 1, 1]  # the parked car is beyond all but it
    assert got["crossing_rank"] == [0, 0, 1, 0, 0]  # the pedestrian reaches the path first
    assert got["approach_rank"] == [2, 0, 1, 0, 0]
    assert got["agents"] == [5] * 5 and got["agents_in_path"] == [2] * 5
    assert got["beyond_nearest"] == pytest.approx(
        [0.0, math.log1p(13.0), math.log1p(8.0), math.log1p(3.0), math.log1p(2.0)], abs=1e-4)
    assert torch.equal(rel[0], torch.zeros(len(RELATION_NAMES)))  # the ego has none


def _model(seed: int, **cues: bool | int) -> RAIST:
    torch.manual_seed(seed)
    return RAIST(tiny_config(input_dim=8 + CUE_DIM, distance_threshold=30.0, removal_head=True,
                             readout="last", motion_features=True, context=False,
                             **(cues or {"relational_cues": True}))).eval()


def _frees(model: RAIST, clip) -> np.ndarray:
    with torch.no_grad():
        logits = model(collate([clip])).removal_logits
    assert logits is not None
    return torch.sigmoid(logits[0, 1 : clip.num_agents + 1]).numpy()


@pytest.mark.parametrize("cues", [{"relational_cues": True}, {"head_track_cues": True},
                                  {"relational_cues": True, "head_track_cues": True},
                                  {"agent_interactions": True},
                                  {"relational_cues": True, "agent_interactions": True},
                                  {"agent_interactions": True, "interaction_rounds": 2},
                                  {"agent_interactions": True, "ego_intent": True,
                                   "num_goals": 7}])
def test_masking_a_node_equals_removing_its_track_with_cues_in_the_head(cues):
    model = _model(1, **cues)
    clip = _cued("a", 5, 2)
    for node in range(1, 6):
        batch = collate([clip])
        batch.mask[:, :, node] = False
        others = [v for v in range(1, 6) if v != node]
        with torch.no_grad():
            masked = model(batch).removal_logits
        assert masked is not None
        removed = _frees(model, clip.without_tracks([int(clip.tracks.track_ids[node - 1])]))
        np.testing.assert_allclose(torch.sigmoid(masked[0, others]).numpy(), removed,
                                   atol=1e-5)


def test_the_head_reads_them():
    model = _model(2)
    clip = _cued("a", 4, 3)
    batch = collate([clip])
    with torch.no_grad():
        with_cues = model(batch).removal_logits
        features, _ = model.encode(batch.appearance, batch.position, batch.mask,
                                   batch.vulnerable, category=batch.category)
        pooled = model.readout(features, batch.mask)
        agents = batch.node_valid.clone()
        agents[:, 0] = False
        relation = relational_cues(node_cues(batch.appearance, batch.mask), agents)
        node = (features * batch.mask[:, None]).sum(2) / batch.mask.sum(1).clamp(min=1)[:, None]
        both = torch.cat([node.transpose(1, 2), pooled[:, None].expand(-1, 5, -1), relation], -1)
        by_hand = model.removal_head(both).squeeze(-1)
        zeroed = torch.cat([both[..., :-len(RELATION_NAMES)], torch.zeros_like(relation)], -1)
        blind = model.removal_head(zeroed).squeeze(-1)
    assert with_cues is not None
    torch.testing.assert_close(with_cues, by_hand)
    assert not torch.allclose(with_cues[0, 1:], blind[0, 1:])


def test_settings_that_cannot_work_are_refused():
    with pytest.raises(ValueError, match="removal_head is off"):
        RAIST(tiny_config(input_dim=8 + CUE_DIM, relational_cues=True))
    with pytest.raises(ValueError, match="--track-cues"):
        RAIST(tiny_config(input_dim=8, removal_head=True, relational_cues=True))


def test_the_head_reads_each_agents_own_cues_beside_its_features():
    model = _model(4, head_track_cues=True, relational_cues=True)
    batch = collate([_cued("a", 3, 5)])
    with torch.no_grad():
        out = model(batch).removal_logits
        features, _ = model.encode(batch.appearance, batch.position, batch.mask,
                                   batch.vulnerable, category=batch.category)
        pooled = model.readout(features, batch.mask)
        node = (features * batch.mask[:, None]).sum(2) / batch.mask.sum(1).clamp(min=1)[:, None]
        cues = node_cues(batch.appearance, batch.mask)  # (1, V, CUE_DIM)
        agents = batch.node_valid.clone()
        agents[:, 0] = False
        both = torch.cat([node.transpose(1, 2), pooled[:, None].expand(-1, 4, -1), cues,
                          relational_cues(cues, agents)], -1)
        by_hand = model.removal_head(both).squeeze(-1)
    assert out is not None
    torch.testing.assert_close(out, by_hand)
    np.testing.assert_allclose(cues[0, 1:].numpy(), batch.appearance[0, -CUE_DIM:, 0, 1:].T,
                               atol=1e-6)  # every track is present at frame 0 here
    with pytest.raises(ValueError, match="head_track_cues: only the removal head"):
        RAIST(tiny_config(input_dim=8 + CUE_DIM, head_track_cues=True))


def _queue_and_crossing(third: dict[str, float]) -> torch.Tensor:
    """Cues of a car queued in the path, a crossing car beyond it, and ``third``."""
    return _cue_rows([{"distance": 7.0, "z": 7.0, "path_offset": 0.2, "present_at_key": 1},
                      {"distance": 13.0, "z": 12.0, "path_offset": 5.0, "present_at_key": 1,
                       "crosses_path": 1, "t_cross": 1.0},
                      third])


def test_interactions_send_from_every_other_agent_with_the_pairs_geometry():
    # a queued car in the path, a crossing car beyond it, and a car that has left the clip
    cues = _queue_and_crossing({"distance": 9.0, "z": 9.0, "path_offset": -0.5,
                                "present_at_key": 1})
    for v, x in ((1, 0.2), (2, 5.0), (3, -0.5)):
        cues[0, v, CUE_NAMES.index("x_key")] = _symlog(x)
    agents = torch.tensor([[False, True, True, False]])  # the third is masked
    torch.manual_seed(0)
    module = AgentInteractions(4)
    with torch.no_grad():
        out = module(cues, agents)[0]  # (4, 8)
        # what the queued car (1) hears from the crossing car (2): 4.8 m right, 5 m farther
        geometry = torch.tensor([_symlog(4.8), _symlog(5.0), math.log1p(math.hypot(4.8, 5.0)),
                                 0.0, 0.0])
        heard = module.message(torch.cat([cues[0, 1], cues[0, 2], geometry]))
        # and the crossing car from the queued car, which is in the path and nearer than it
        back = torch.tensor([_symlog(-4.8), _symlog(-5.0), math.log1p(math.hypot(4.8, 5.0)),
                             1.0, 1.0])
        told = module.message(torch.cat([cues[0, 2], cues[0, 1], back]))
    torch.testing.assert_close(out[1], torch.cat([heard, heard]))  # one sender: mean = max
    torch.testing.assert_close(out[2], torch.cat([told, told]))
    assert torch.equal(out[0], torch.zeros(8)) and torch.equal(out[3], torch.zeros(8))
    assert module.out_dim == 8


def test_a_second_round_sends_what_each_agent_heard_in_the_first():
    cues = _queue_and_crossing({"distance": 20.0, "z": 19.0, "path_offset": -6.0,
                                "present_at_key": 1})
    agents = torch.tensor([[False, True, True, True]])
    torch.manual_seed(0)
    module = AgentInteractions(4, rounds=2)
    first = AgentInteractions(4)
    first.message = module.message
    with torch.no_grad():
        heard = first(cues, agents)  # (1, 4, 8): round one alone
        out = module(cues, agents)[0]
        node = torch.cat([cues, heard], dim=-1)[0]  # (4, CUE_DIM + 8)
        x, z = (torch.sign(cues[0, :, CUE_NAMES.index(k)]) * torch.expm1(
            cues[0, :, CUE_NAMES.index(k)].abs()) for k in ("x_key", "z_key"))
        in_path = [False, True, False, False]  # only the first car is in the path

        def told(i: int, j: int) -> torch.Tensor:
            dx, dz = float(x[j] - x[i]), float(z[j] - z[i])
            g = torch.tensor([_symlog(dx), _symlog(dz), math.log1p(math.hypot(dx, dz)),
                              float(in_path[j]), float(in_path[j] and z[j] < z[i])])
            return module.later[0](torch.cat([node[i], node[j], g]))

        for i in (1, 2, 3):
            msgs = torch.stack([told(i, j) for j in (1, 2, 3) if j != i])
            torch.testing.assert_close(out[i], torch.cat([msgs.mean(0), msgs.amax(0)]),
                                       atol=1e-5, rtol=1e-5)
    assert torch.equal(out[0], torch.zeros(8))
    with pytest.raises(ValueError, match="rounds must be >= 1"):
        AgentInteractions(4, rounds=0)
    with pytest.raises(ValueError, match="agent_interactions is off"):
        RAIST(tiny_config(input_dim=8 + CUE_DIM, removal_head=True, interaction_rounds=2))


def test_interactions_give_finite_input_gradients_on_the_diagonal_and_padding():
    torch.manual_seed(0)
    cues = torch.zeros(1, 4, CUE_DIM)  # agents 1 and 2 at the same key position as the ego
    cues[0, 2, CUE_NAMES.index("x_key")] = _symlog(3.0)
    cues.requires_grad_(True)
    agents = torch.tensor([[False, True, True, False]])  # the last is padding
    AgentInteractions(4)(cues, agents).sum().backward()
    assert cues.grad is not None and torch.isfinite(cues.grad).all()


@pytest.mark.parametrize("cues", [{"relational_cues": True}, {"head_track_cues": True},
                                  {"agent_interactions": True}])
def test_what_absent_entries_hold_does_not_reach_the_head(cues):
    model = _model(1, **cues)
    batch = collate([_cued("a", 5, 2), _cued("b", 3, 4)])
    dirty = batch.appearance.clone()
    dirty[~batch.mask[:, None].expand_as(dirty)] = float("nan")
    with torch.no_grad():
        clean = model(batch).removal_logits
        garbage = model.forward_tensors(dirty, batch.position, batch.mask, batch.vulnerable,
                                        ego_pose=batch.ego_pose).removal_logits
    assert clean is not None and garbage is not None
    torch.testing.assert_close(garbage, clean, rtol=0.0, atol=0.0)
