"""Track cues: exact values on a hand-built crossing track, per-track independence, removal."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from raist.config import ModelConfig
from raist.data.batch import collate
from raist.data.clip import Clip, Features, Labels, Tracks
from raist.features.cues import AGENT_CUES, CUE_DIM, CUE_NAMES, cue_rows, symlog, with_track_cues
from raist.model import RAIST
from raist.risk.intervention import removal_scores, removal_scores_looped
from tests.conftest import make_clip

K = np.array([[178, 0, 178], [0, 178, 100], [0, 0, 1]], np.float32)
DT = 0.5


def crossing_clip(extra_agents: int = 0) -> Clip:
    """A car 10 m ahead crossing to the right at 2 m/s (x = -4 at the key frame), ego static,
    plus ``extra_agents`` parked cars."""
    T = 5
    t = np.arange(T) * DT
    n = 1 + extra_agents
    pos = np.zeros((n, T, 3), np.float32)
    pos[0, :, 0] = -4.0 - 2.0 * (t[-1] - t)
    pos[0, :, 2] = 10.0
    for k in range(1, n):
        pos[k, :, 0], pos[k, :, 2] = 3.0, 6.0 + 4.0 * k
    boxes = np.tile(np.array([10, 20, 40, 60], np.float32), (n, T, 1))
    tracks = Tracks(np.arange(1, n + 1), np.full(n, 2), boxes, np.ones((n, T), bool), pos,
                    np.full((n, T), 0.75, np.float32))
    feats = Features(np.ones((n, T, 4), np.float32), np.ones((T, 4), np.float32))
    return Clip("c", K, tracks, np.zeros(T, np.float32), Labels(np.zeros(T, np.int64)), feats,
                meta={"frame_interval_s": DT, "ego_xy": [[0.0, 0.0, 0.3]] * T})


def test_crossing_track_cues_have_exact_values() -> None:
    agent, ego = cue_rows(crossing_clip())
    got = dict(zip(CUE_NAMES, agent[0].tolist(), strict=True))
    assert got["x"] == pytest.approx(-math.log1p(4.0))
    assert got["z"] == pytest.approx(math.log1p(10.0))
    assert got["vx_world"] == pytest.approx(math.log1p(2.0), abs=1e-6)
    assert got["tca"] == pytest.approx(math.log1p(2.0))  # closest at 2 s, 10 m
    assert got["dca"] == pytest.approx(math.log1p(10.0))
    assert got["t_cross"] == pytest.approx(math.log1p(2.0))
    assert got["has_velocity"] == 1.0 and got["moving"] == 1.0 and got["crosses_path"] == 1.0
    assert got["heading_sin"] == pytest.approx(1.0) and got["heading_cos"] == pytest.approx(0.0,
                                                                                            abs=1e-6)
    assert got["ego_speed"] == 0.0 and got["ego_yaw_rate"] == 0.0  # the ego slots of an agent
    assert ego[: len(CUE_NAMES) - 2].tolist() == [0.0] * (CUE_DIM - 2)  # only the ego slots


def test_ego_node_carries_the_ego_speed() -> None:
    clip = crossing_clip()
    clip.ego_speed[:] = 5.0
    _, ego = cue_rows(clip)
    assert ego[CUE_NAMES.index("ego_speed")] == pytest.approx(math.log1p(5.0))


def test_a_tracks_cues_do_not_depend_on_the_other_tracks() -> None:
    # removing a track must equal masking its node: the other rows stay exactly as they were
    clip = crossing_clip(extra_agents=2)
    full, ego = cue_rows(clip)
    without, ego_without = cue_rows(clip.without_tracks([2]))
    assert np.array_equal(without, full[[0, 2]])
    assert np.array_equal(ego, ego_without)


def test_with_track_cues_appends_constant_channels() -> None:
    clip = crossing_clip(extra_agents=1)
    feats = with_track_cues(clip, clip.features)  # type: ignore[arg-type]
    assert feats.agent.shape == (2, 5, 4 + CUE_DIM) and feats.ego.shape == (5, 4 + CUE_DIM)
    assert np.array_equal(feats.agent[..., :4], clip.features.agent)  # type: ignore[union-attr]
    agent, _ = cue_rows(clip)
    assert np.array_equal(feats.agent[:, 3, 4:], agent)  # the same cues at every frame
    assert np.isfinite(feats.agent).all()


def test_with_track_cues_refuses_a_context() -> None:
    clip = make_clip(context=True)
    with pytest.raises(ValueError, match="context"):
        with_track_cues(clip, clip.features)  # type: ignore[arg-type]


def test_symlog_is_odd_and_keeps_nan() -> None:
    v = np.array([-3.0, 0.0, 3.0, np.nan])
    out = symlog(v)
    assert out[0] == -out[2] and out[1] == 0.0 and math.isnan(out[3])


def test_removal_equals_masking_with_cues() -> None:
    torch.manual_seed(0)
    clip = make_clip(num_agents=4, num_frames=6, dim=8, context=False)
    clip = Clip(clip.clip_id, clip.intrinsics, clip.tracks, clip.ego_speed, clip.labels,
                with_track_cues(clip, clip.features), meta=clip.meta)  # type: ignore[arg-type]
    model = RAIST(ModelConfig(input_dim=8 + CUE_DIM, hidden_dim=16, context=False,
                              position_features=True, category_features=True)).eval()
    batched = removal_scores(model, collate([clip]))
    looped = removal_scores_looped(model, clip)
    assert torch.allclose(batched, looped, atol=1e-6)
    assert len(AGENT_CUES) + 7 == CUE_DIM
