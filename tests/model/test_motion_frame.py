"""ModelConfig.motion_frame: node positions and steps in the key frame's camera frame."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from raist.data.egomotion import poses_from_world
from raist.model import RAIST
from raist.model.raist import key_frame_positions, motion_features
from raist.sim.camera import world_to_camera
from raist.sim.scene import EgoState
from tests.model.helpers import random_inputs, tiny_model


def _turn_and_static_agent(T: int = 6) -> dict[str, torch.Tensor]:
    """An ego turning left at 0.3 rad/s and 5 m/s; node 1 stands still at a world point."""
    heading = 0.3 * np.arange(T) / 3.0
    xy = 5.0 / 0.3 * np.stack([np.sin(heading), 1.0 - np.cos(heading)], axis=1)
    world = np.concatenate([xy, heading[:, None]], axis=1)  # (T, 3) footprint x, y, heading
    agent = np.array([[9.0, 6.0, 0.75]])  # world x, y, z of the agent's box centre
    position = torch.zeros(1, 3, T, 2)
    for t in range(T):
        cam = world_to_camera(agent, EgoState(*world[t], speed=5.0))[0]
        position[0, :, t, 1] = torch.from_numpy(cam)
    ego_pose = torch.from_numpy(poses_from_world(world, key_frame=T - 1)).float()[None]
    return dict(position=position, mask=torch.ones(1, T, 2, dtype=torch.bool),
                ego_pose=ego_pose)


def test_a_static_agent_seen_from_a_turning_ego_does_not_move_in_the_key_frame():
    case = _turn_and_static_agent()
    mask = case["mask"]
    seen = motion_features(case["position"], mask, scale=1.0)[0, :, 1]  # (T, 6)
    assert seen[1:, 3:].norm(dim=1).min() > 0.5  # in the camera frame it sweeps past
    still = motion_features(key_frame_positions(case["position"], case["ego_pose"]), mask,
                            scale=1.0)[0, :, 1]
    torch.testing.assert_close(still[:, 3:], torch.zeros(6, 3), atol=1e-5, rtol=0)
    torch.testing.assert_close(still[:, :3], case["position"][0, :, -1:, 1].T.expand(6, 3),
                               atol=1e-5, rtol=0)  # where the key frame sees it, at every frame
    # the ego node (at the origin of its own frame) moves along its own path
    ego = key_frame_positions(case["position"], case["ego_pose"])[0, :, :, 0]  # (3, T)
    torch.testing.assert_close(ego, torch.stack([case["ego_pose"][0, :, 0], torch.zeros(6),
                                                 case["ego_pose"][0, :, 1]]))


def _node_inputs(model: RAIST, inputs: dict[str, torch.Tensor]) -> torch.Tensor:
    """What ``model`` feeds its input projection: (B, T, V, D_in + extras)."""
    captured: list[torch.Tensor] = []
    handle = model.input_proj.register_forward_hook(  # type: ignore[union-attr]
        lambda m, i, o: captured.append(i[0].detach()))
    with torch.no_grad():
        model.forward_tensors(**inputs)
    handle.remove()
    return captured[0]


def test_the_network_sees_the_static_agent_still_only_in_the_key_frame():
    case = _turn_and_static_agent()
    T = case["mask"].shape[1]
    inputs = dict(case, appearance=torch.randn(1, 8, T, 2),
                  vulnerable=torch.zeros(1, 2, dtype=torch.bool))
    for frame, moving in (("camera", True), ("key", False)):
        model = tiny_model(motion_features=True, motion_frame=frame, position_scale=0.1).eval()
        step = _node_inputs(model, inputs)[0, 1:, 1, -3:]  # node 1's step at frames 1..T-1
        assert bool((step.norm(dim=1) > 0.05).all()) == moving, frame
        if not moving:
            torch.testing.assert_close(step, torch.zeros_like(step), atol=1e-6, rtol=0)


def test_the_camera_frame_is_todays_network_bit_for_bit():
    inputs = random_inputs(T=6, V=6, seed=3)
    camera = tiny_model(seed=5, motion_features=True, position_features=True).eval()
    key = RAIST(dataclasses.replace(camera.config, motion_frame="key"))
    key.load_state_dict(camera.state_dict())
    key.eval()
    assert list(key.state_dict()) == list(camera.state_dict())  # the same parameters
    with torch.no_grad():
        base = camera.forward_tensors(**inputs).stop_logits
        no_pose = camera.forward_tensors(**dict(inputs, ego_pose=None)).stop_logits
        other = dict(inputs, ego_pose=torch.randn_like(inputs["ego_pose"]))
        assert torch.equal(camera.forward_tensors(**other).stop_logits, base)  # pose unused
        assert torch.equal(no_pose, base)
        still = dict(inputs, ego_pose=torch.zeros_like(inputs["ego_pose"]))
        assert torch.equal(key.forward_tensors(**still).stop_logits, base)  # identity pose
        assert not torch.allclose(key.forward_tensors(**inputs).stop_logits, base, atol=1e-4)


def test_the_key_frame_needs_a_pose_and_a_feature_to_move():
    model = tiny_model(motion_features=True, motion_frame="key")
    inputs = random_inputs()
    with pytest.raises(ValueError, match="'ego_pose'.*batch.ego_pose"):
        model.forward_tensors(**dict(inputs, ego_pose=None))
    with pytest.raises(ValueError, match="'ego_pose'"):
        model.forward_tensors(**dict(inputs, ego_pose=inputs["ego_pose"][:, :, :2]))
    bad = inputs["ego_pose"].clone()
    bad[0, 1, 2] = float("nan")
    with pytest.raises(ValueError, match="'ego_pose'.*finite"):
        model.forward_tensors(**dict(inputs, ego_pose=bad))
    with pytest.raises(ValueError, match="motion_frame.*both are off"):
        tiny_model(motion_frame="key")
    with pytest.raises(ValueError, match="motion_frame"):
        tiny_model(motion_features=True, motion_frame="world")
