"""The ego's pose per frame in the key frame's camera frame, from each source."""

from __future__ import annotations

import math

import numpy as np
import pytest

from raist.data.batch import collate
from raist.data.clip import ClipValidationError
from raist.data.egomotion import (
    clip_ego_pose,
    integrate_odometry,
    pose_source,
    poses_from_world,
)
from raist.sim.camera import world_to_camera
from raist.sim.scene import CAMERA_FORWARD, CAMERA_HEIGHT, EgoState
from tests.conftest import make_clip


def _left_turn(T: int = 12, radius: float = 12.0, rate: float = 0.25, dt: float = 1 / 3,
               ) -> tuple[np.ndarray, float]:
    """World footprint poses (x, y, heading) of an ego on a left-hand circle, and its speed."""
    heading = 0.7 + rate * dt * np.arange(T)
    centre = np.array([10.0, -5.0])  # the circle's centre lies left of the heading
    xy = centre + radius * np.stack([np.sin(heading), -np.cos(heading)], axis=1)
    return np.concatenate([xy, heading[:, None]], axis=1), radius * rate


def test_a_straight_drive_at_constant_speed():
    pose = integrate_odometry(np.full(4, 6.0), np.zeros(4), 0.5, key_frame=3)
    np.testing.assert_allclose(pose, [[0, -9, 0], [0, -6, 0], [0, -3, 0], [0, 0, 0]], atol=1e-12)
    clip = make_clip(num_frames=4)  # 5 m/s, no yaw rate, no poses: dead reckoning, 1/3 s
    assert pose_source(clip) == "speed"
    np.testing.assert_allclose(clip_ego_pose(clip)[:, 1], [-5.0, -10 / 3, -5 / 3, 0.0],
                               atol=1e-6)
    assert not clip_ego_pose(clip)[:, [0, 2]].any()


def test_a_turn_at_constant_yaw_rate_gives_circle_arc_poses():
    v, w, dt = 5.0, 0.3, 1 / 3
    R = v / w
    from_first = integrate_odometry(np.full(4, v), np.full(4, w), dt, key_frame=0)
    theta = w * dt * np.arange(4)  # heading since frame 0, to the left
    np.testing.assert_allclose(
        from_first, np.stack([-R * (1 - np.cos(theta)), R * np.sin(theta), theta], 1), atol=1e-9)
    # by hand: frame 3 after 1 s at 0.3 rad/s on a 16.67 m circle, 0.744 m left, 4.925 m ahead
    np.testing.assert_allclose(from_first[3], [-0.7443918, 4.9253368, 0.3], atol=1e-6)
    to_last = integrate_odometry(np.full(4, v), np.full(4, w), dt, key_frame=3)
    phi = w * dt * (3 - np.arange(4))  # heading still to turn until the key frame
    np.testing.assert_allclose(
        to_last, np.stack([-R * (1 - np.cos(phi)), -R * np.sin(phi), -phi], 1), atol=1e-9)


def test_world_poses_agree_with_the_simulators_camera():
    world, _ = _left_turn(T=6)
    pose = poses_from_world(world, key_frame=5)
    key = EgoState(*world[5], speed=0.0)
    for t in range(6):
        ego = EgoState(*world[t], speed=0.0)
        h = ego.heading
        centre = [ego.x + CAMERA_FORWARD * math.cos(h), ego.y + CAMERA_FORWARD * math.sin(h),
                  CAMERA_HEIGHT]
        ahead = [centre[0] + math.cos(h), centre[1] + math.sin(h), CAMERA_HEIGHT]
        c, a = world_to_camera(np.array([centre, ahead]), key)
        np.testing.assert_allclose([pose[t, 0], pose[t, 1]], [c[0], c[2]], atol=1e-9)
        yaw = pose[t, 2]  # the camera's forward axis at t points at (-sin yaw, cos yaw)
        np.testing.assert_allclose(a - c, [-math.sin(yaw), 0.0, math.cos(yaw)], atol=1e-9)


def test_simulated_poses_of_a_left_turn_equal_its_integrated_odometry():
    world, speed = _left_turn()
    T = world.shape[0]
    rounded = [[round(x, 3), round(y, 3), round(h, 4)] for x, y, h in world.tolist()]
    simulated = make_clip(num_frames=T)
    simulated.ego_speed = np.full(T, speed, np.float32)
    simulated.meta = {"ego_xy": rounded, "frame_interval_s": 1 / 3}
    odometry = make_clip(num_frames=T)
    odometry.ego_speed = simulated.ego_speed
    odometry.meta = {"yaw_rate": [0.25] * T, "frame_interval_s": 1 / 3,
                     "camera_forward_m": CAMERA_FORWARD}
    assert (pose_source(simulated), pose_source(odometry)) == ("ego_xy", "odometry")
    exact, integrated = clip_ego_pose(simulated), clip_ego_pose(odometry)
    assert exact[:, 2].min() < -0.9  # a real turn: over 50 degrees before the key frame
    np.testing.assert_allclose(integrated, exact, atol=1e-3)
    odometry.meta = {"yaw_rate": [0.25] * T}  # the speed taken as the camera's: it is not
    assert np.abs(clip_ego_pose(odometry) - exact).max() > 0.1


def test_unknown_odometry_is_interpolated_and_bad_meta_is_named():
    clip = make_clip(num_frames=4)
    clip.ego_speed = np.array([np.nan, 3.0, np.nan, 6.0], np.float32)
    clip.meta = {"yaw_rate": [None, 0.0, 0.0, None], "frame_interval_s": 1.0}
    np.testing.assert_allclose(clip_ego_pose(clip)[:, 1], [-12.0, -9.0, -5.25, 0.0], atol=1e-5)
    clip.meta = {"yaw_rate": [0.1, 0.2]}
    with pytest.raises(ClipValidationError, match=r"meta\.yaw_rate.*\[4\]"):
        clip_ego_pose(clip)
    clip.meta = {"ego_xy": [[0, 0, 0]] * 3}
    with pytest.raises(ClipValidationError, match=r"meta\.ego_xy.*\[4, 3\]"):
        clip_ego_pose(clip)
    for bad in (0, None, "1/3", float("inf"), float("nan")):
        clip.meta = {"frame_interval_s": bad}
        with pytest.raises(ClipValidationError, match="frame_interval_s"):
            clip_ego_pose(clip)
    for bad in (None, "2.0", float("nan")):  # NaN would make every pose NaN
        clip.meta = {"camera_forward_m": bad}
        with pytest.raises(ClipValidationError, match="camera_forward_m"):
            clip_ego_pose(clip)


def test_odometry_that_is_no_number_or_infinite_is_named_not_filled():
    clip = make_clip(num_frames=4)
    for bad, needle in (([0.0, "0.1", 0.0, 0.0], "'0.1' \\(str\\)"),
                        ([0.0, True, 0.0, 0.0], "True \\(bool\\)"),
                        ([0.0, 0.0, float("inf"), 0.0], "inf at frame 2"),
                        (np.array([0.0, 0.0, 0.0, -np.inf]), "inf at frame 3")):
        clip.meta = {"yaw_rate": bad}
        with pytest.raises(ClipValidationError, match=r"meta\.yaw_rate.*" + needle):
            clip_ego_pose(clip)
    clip.meta = {"ego_xy": [[0, 0, 0], [1, 0, 0], [2, "0", 0], [3, 0, 0]]}
    with pytest.raises(ClipValidationError, match=r"meta\.ego_xy.*'0' \(str\)"):
        clip_ego_pose(clip)
    clip.meta = {"yaw_rate": np.zeros(4, np.float32)}  # numpy numbers are numbers
    assert pose_source(clip) == "odometry" and np.isfinite(clip_ego_pose(clip)).all()


def test_the_batch_carries_each_clips_pose():
    turning, straight = make_clip("a", num_frames=4), make_clip("b", num_agents=1, num_frames=4)
    turning.meta = {"yaw_rate": [0.3] * 4}
    batch = collate([turning, straight], num_nodes=6)
    assert batch.ego_pose.shape == (2, 4, 3) and batch.ego_pose.dtype.is_floating_point
    np.testing.assert_array_equal(batch.ego_pose[0].numpy(), clip_ego_pose(turning))
    np.testing.assert_array_equal(batch.ego_pose[1].numpy(), clip_ego_pose(straight))
    assert not batch.ego_pose[:, -1].any()  # the key frame is the origin
    assert batch.to("cpu").ego_pose is not None
