import math

import numpy as np
import pytest

from raist.sim.camera import (
    agent_corners,
    camera_pose,
    clip_polygon_near,
    default_intrinsics,
    project,
    project_box,
    world_to_camera,
)
from raist.sim.scene import CAMERA_FORWARD, CAMERA_HEIGHT, AgentState, EgoState

K = default_intrinsics()
EGO = EgoState(x=10.0, y=-4.0, heading=0.7, speed=5.0)


def ahead(ego: EgoState, forward: float, right: float = 0.0, up: float = 0.0) -> np.ndarray:
    """World point ``forward`` m ahead of the camera, ``right`` m right, ``up`` m above it."""
    ch, sh = math.cos(ego.heading), math.sin(ego.heading)
    f = CAMERA_FORWARD + forward
    return np.array([ego.x + f * ch + right * sh, ego.y + f * sh - right * ch, CAMERA_HEIGHT + up])


def pedestrian_at(ego: EgoState, forward: float, right: float = 0.0) -> AgentState:
    p = ahead(ego, forward, right)
    return AgentState(1, 0, float(p[0]), float(p[1]), ego.heading, 0.5, 0.6, 1.72)


def test_default_intrinsics_values():
    assert K.dtype == np.float32
    np.testing.assert_allclose(K, [[178, 0, 178], [0, 178, 100], [0, 0, 1]], atol=1e-4)
    K2 = default_intrinsics(640, 480, 60.0)
    assert K2[0, 0] == pytest.approx(320 / math.tan(math.radians(30)), rel=1e-6)
    with pytest.raises(ValueError, match="hfov_deg"):
        default_intrinsics(hfov_deg=180.0)
    with pytest.raises(ValueError, match="width"):
        default_intrinsics(0, 10)


def test_camera_axes():
    pts = np.stack([ahead(EGO, 7.0), ahead(EGO, 0.0, right=2.0), ahead(EGO, 0.0, up=1.0)])
    cam = world_to_camera(pts, EGO)
    np.testing.assert_allclose(cam, [[0, 0, 7], [2, 0, 0], [0, -1, 0]], atol=1e-9)
    R, c = camera_pose(EGO)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)  # right-handed x right, y down, z forward
    assert c[2] == CAMERA_HEIGHT


def test_point_straight_ahead_lands_on_principal_point():
    for dist in (1.0, 10.0, 250.0):
        uv = project(world_to_camera(ahead(EGO, dist)[None], EGO), K)
        np.testing.assert_allclose(uv, [[178.0, 100.0]], atol=1e-6)


def test_sizes_shrink_as_one_over_distance():
    lengths = []
    for dist in (5.0, 10.0, 20.0):
        pts = np.stack([ahead(EGO, dist, right=-0.5), ahead(EGO, dist, right=0.5)])
        uv = project(world_to_camera(pts, EGO), K)
        lengths.append(uv[1, 0] - uv[0, 0])
    assert lengths[0] == pytest.approx(178.0 / 5.0)
    assert lengths[0] / lengths[1] == pytest.approx(2.0)
    assert lengths[1] / lengths[2] == pytest.approx(2.0)


def test_pedestrian_at_ten_metres_is_31_px_tall():
    ped = pedestrian_at(EGO, 10.0)
    box = project_box(world_to_camera(agent_corners(ped), EGO), K, 356, 200)
    assert box is not None
    # nearest face at 10 - 0.25 m: fy * 1.72 / 9.75
    assert box[3] - box[1] == pytest.approx(178 * 1.72 / 9.75, abs=1e-3)
    assert 30.5 < box[3] - box[1] < 32.0
    assert box[2] - box[0] == pytest.approx(178 * 0.6 / 9.75, abs=1e-3)
    assert (box[0] + box[2]) / 2 == pytest.approx(178.0, abs=1e-3)


def test_agent_corners_follow_heading():
    car = AgentState(3, 2, 5.0, 6.0, math.pi / 2, 4.0, 2.0, 1.5)  # heading north
    c = agent_corners(car)
    assert c.shape == (8, 3)
    np.testing.assert_allclose(c[:4, :2].min(axis=0), [4.0, 4.0])
    np.testing.assert_allclose(c[:4, :2].max(axis=0), [6.0, 8.0])
    np.testing.assert_allclose(c[0, :2], [4.0, 8.0], atol=1e-12)  # front-left is north-west
    np.testing.assert_allclose(c[:4, 2], 0.0)
    np.testing.assert_allclose(c[4:, 2], 1.5)


def test_points_behind_the_camera_are_clipped():
    behind = pedestrian_at(EGO, -8.0)
    assert project_box(world_to_camera(agent_corners(behind), EGO), K, 356, 200) is None
    outside = pedestrian_at(EGO, 5.0, right=30.0)  # far outside the 90 deg field of view
    assert project_box(world_to_camera(agent_corners(outside), EGO), K, 356, 200) is None


def test_box_straddling_the_near_plane_is_clipped_to_the_image():
    # a truck on the right, from 6 m behind the camera to 6 m ahead of it
    p = ahead(EGO, 0.0, right=3.0)
    truck = AgentState(2, 5, float(p[0]), float(p[1]), EGO.heading, 12.0, 2.5, 3.4)
    box = project_box(world_to_camera(agent_corners(truck), EGO), K, 356, 200)
    assert box is not None and np.isfinite(box).all()
    assert box[2] == 356.0 and box[3] == 200.0 and box[1] == 0.0  # runs off the right/top/bottom
    # its left edge is the front-left corner at 6 m, 1.75 m right: u = 178 + 178 * 1.75 / 6
    assert box[0] == pytest.approx(178 + 178 * 1.75 / 6.0, abs=1e-3)


def test_clip_polygon_near():
    quad = np.array([[0, 0, -1.0], [1, 0, -1.0], [1, 0, 3.0], [0, 0, 3.0]])
    out = clip_polygon_near(quad, 0.5)
    assert out.shape == (4, 3)
    assert (out[:, 2] >= 0.5 - 1e-12).all()
    np.testing.assert_allclose(sorted(out[:, 2]), [0.5, 0.5, 3.0, 3.0])
    assert clip_polygon_near(quad - [0, 0, 10], 0.5).shape[0] == 0
    np.testing.assert_array_equal(clip_polygon_near(quad + [0, 0, 2], 0.5), quad + [0, 0, 2])


def test_input_shapes_checked():
    with pytest.raises(ValueError, match=r"\[M, 3\]"):
        world_to_camera(np.zeros((3, 2)), EGO)
    with pytest.raises(ValueError, match=r"\[M, 3\]"):
        project(np.zeros(3), K)
