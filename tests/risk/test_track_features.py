import math

import numpy as np
import pytest

from raist.data.clip import Clip, Labels, Tracks
from raist.risk.track_features import (
    FEATURE_NAMES,
    camera_to_key_axes,
    path_offset,
    track_features,
)
from raist.sim.camera import world_to_camera
from raist.sim.scene import EgoState

K = np.array([[178, 0, 178], [0, 178, 100], [0, 0, 1]], np.float32)
DT = 0.5


def clip_of(position: np.ndarray, *, poses=None, category=(2,), speed=0.0) -> Clip:
    """Tracks at the given camera positions [N, T, 3], all present; key frame = last."""
    N, T, _ = position.shape
    boxes = np.tile(np.array([10, 20, 40, 60], np.float32), (N, T, 1))
    tracks = Tracks(np.arange(1, N + 1), np.array(category), boxes, np.ones((N, T), bool),
                    position.astype(np.float32), np.full((N, T), 0.75, np.float32))
    meta = {"frame_interval_s": DT}
    if poses is not None:
        meta["ego_xy"] = poses
    return Clip("c", K, tracks, np.full(T, speed, np.float32),
                Labels(np.zeros(T, np.int64)), meta=meta)


def test_constant_velocity_crossing_track_has_exact_numbers():
    # 2 m/s to the right along x, 10 m ahead, ending at x = -4 at the key frame; ego static
    T = 5
    t = np.arange(T) * DT
    pos = np.zeros((1, T, 3))
    pos[0, :, 0] = -4.0 - 2.0 * (t[-1] - t)
    pos[0, :, 2] = 10.0
    f = track_features(clip_of(pos, poses=[[0.0, 0.0, 0.3]] * T))
    assert f.world_frame
    got = dict(zip(FEATURE_NAMES, f.values[0].tolist(), strict=True))
    for frame in ("cam", "world"):
        assert got[f"vx_{frame}"] == pytest.approx(2.0)
        assert got[f"vz_{frame}"] == pytest.approx(0.0, abs=1e-9)
        assert got[f"ax_{frame}"] == pytest.approx(0.0, abs=1e-9)
    assert got["speed_world"] == pytest.approx(2.0)
    assert got["heading_rel"] == pytest.approx(math.pi / 2)  # moving to the right
    # relative position (-4, 10), relative velocity (2, 0): closest at t = 8 / 4 = 2 s, 10 m
    assert got["tca"] == pytest.approx(2.0)
    assert got["dca"] == pytest.approx(10.0)
    assert got["t_cross"] == pytest.approx(2.0)
    assert got["z_cross"] == pytest.approx(10.0)
    assert got["x"] == -4.0 and got["z"] == 10.0
    assert got["distance"] == pytest.approx(math.sqrt(116.0))
    assert got["path_offset"] == -4.0  # ego not turning: the path is the z axis
    assert got["is_car"] == 1.0 and got["vulnerable"] == 0.0
    assert got["time_present"] == pytest.approx(2.5) and got["time_since_first"] == 2.0
    assert got["since_seen"] == 0.0 and got["present_at_key"] == 1.0
    assert (got["box_w"], got["box_h"], got["visibility"]) == (30.0, 40.0, 0.75)
    assert got["ego_yaw_rate"] == 0.0


def test_static_agent_seen_from_a_turning_ego_has_no_world_velocity():
    T = 6
    agent = np.array([[20.0, 5.0, 0.8]])
    # ego on a left-turning arc of radius 15 m at 5 m/s
    poses, position = [], np.zeros((1, T, 3))
    for k in range(T):
        a = 5.0 * k * DT / 15.0
        ego = EgoState(15 * math.sin(a), 15 * (1 - math.cos(a)), a, 5.0, 4.5, 1.8)
        poses.append([ego.x, ego.y, ego.heading])
        position[0, k] = world_to_camera(agent, ego)[0]
    f = track_features(clip_of(position, poses=poses, speed=5.0))
    v_cam = np.hypot(f.column("vx_cam")[0], f.column("vz_cam")[0])
    assert v_cam > 4.0  # in the camera frame the static agent sweeps past
    assert f.column("vx_world")[0] == pytest.approx(0.0, abs=1e-6)
    assert f.column("vz_world")[0] == pytest.approx(0.0, abs=1e-6)
    assert f.column("speed_world")[0] == pytest.approx(0.0, abs=1e-6)
    assert math.isnan(f.column("heading_rel")[0])
    assert f.column("ego_yaw_rate")[0] == pytest.approx(5.0 / 15.0)
    assert f.column("ego_speed")[0] == 5.0


def test_camera_frame_fallback_without_ego_poses():
    T = 4
    pos = np.zeros((1, T, 3))
    pos[0, :, 2] = 10.0 - 3.0 * np.arange(T) * DT  # closing at 3 m/s
    f = track_features(clip_of(pos))
    assert not f.world_frame
    assert f.column("vz_world")[0] == pytest.approx(-3.0)
    assert f.column("vz_cam")[0] == pytest.approx(-3.0)
    assert math.isnan(f.column("ego_yaw_rate")[0])
    z_key = 10.0 - 3.0 * (T - 1) * DT
    assert f.column("tca")[0] == pytest.approx(z_key / 3.0)
    assert f.column("dca")[0] == pytest.approx(0.0, abs=1e-9)


def test_ranks_ahead_in_path_and_a_single_sighting():
    T = 3
    pos = np.zeros((3, T, 3))
    pos[0, :, 2] = 8.0   # first in the path
    pos[1, :, 2] = 16.0  # second in the path
    pos[2, :] = [5.0, 0.0, 4.0]  # nearest, beside the path
    clip = clip_of(pos, category=(2, 2, 0))
    clip.tracks.present[2, :2] = False  # seen once: no velocity
    f = track_features(clip)
    assert f.column("distance_rank").tolist() == [1.0, 2.0, 0.0]
    assert f.column("ahead_in_path").tolist() == [0.0, 1.0, 0.0]
    assert f.column("vulnerable").tolist() == [0.0, 0.0, 1.0]
    assert math.isnan(f.column("vx_cam")[2]) and math.isnan(f.column("tca")[2])


def test_camera_to_key_axes_is_identity_at_the_key_frame_and_path_offset_on_arc():
    poses = np.array([[0.0, 0.0, 0.0], [3.0, 1.0, 0.4]])
    xz = np.array([[[1.0, 7.0], [-2.0, 9.0]]])
    assert np.allclose(camera_to_key_axes(xz, poses, 1)[0, 1], [-2.0, 9.0])
    k = 0.1  # left turn of radius 10: the point (-10 + 10 cos a, 10 sin a) is on the arc
    a = 0.7
    x, z = np.array([-10 + 10 * math.cos(a)]), np.array([10 * math.sin(a)])
    assert path_offset(x, z, k)[0] == pytest.approx(0.0, abs=1e-9)
    assert path_offset(np.array([1.5]), np.array([0.0]), k)[0] == pytest.approx(1.5)


def test_clip_features_of_a_braking_ego_with_a_car_ahead():
    from raist.risk.track_features import CLIP_FEATURE_NAMES, clip_features

    T = 4
    pos = np.zeros((2, T, 3))
    pos[0, :] = [0.0, 0.0, 12.0]  # static in the path (the ego is static too)
    pos[1, :] = [6.0, 0.0, 5.0]  # beside the path
    clip = clip_of(pos, poses=[[0.0, 0.0, 0.0]] * T, category=(2, 0))
    clip.ego_speed[:] = [6.0, 4.0, 2.0, 0.0]
    got = dict(zip(CLIP_FEATURE_NAMES, clip_features(clip, track_features(clip)).tolist(),
                   strict=True))
    assert got["ego_speed"] == 0.0 and got["ego_speed_mean"] == 3.0
    assert got["ego_speed_min"] == 0.0 and got["ego_speed_drop"] == 6.0
    assert got["ego_accel"] == pytest.approx(-2.0 / DT)
    assert got["n_present"] == 2.0 and got["n_vulnerable"] == 1.0
    assert got["min_distance"] == pytest.approx(math.sqrt(61.0))
    assert got["lead_z"] == 12.0 and got["lead_speed_world"] == pytest.approx(0.0, abs=1e-9)
    assert math.isnan(got["min_tca"])  # nobody comes within 3 m
    assert got["world_frame"] == 1.0


def test_key_positions_place_a_car_last_seen_in_a_turn_where_it_stands_now():
    # the ego turns left on an arc of radius 15 m, then drives straight on; a parked car
    # straight ahead of its key pose, 30 m away, is seen in the first two frames only (in the
    # turn); a queued car 8 m ahead is seen throughout
    T = 8
    states = []
    for k in range(T):
        a = 5.0 * min(k, 2) * DT / 15.0
        x, y = 15 * math.sin(a), 15 * (1 - math.cos(a))
        straight = 5.0 * max(k - 2, 0) * DT
        states.append(EgoState(x + straight * math.cos(a), y + straight * math.sin(a), a, 5.0,
                               4.5, 1.8))
    last = states[-1]
    ahead = np.array([math.cos(last.heading), math.sin(last.heading)])
    parked = np.array([[*(np.array([last.x, last.y]) + 30.0 * ahead), 0.8]])
    queued = np.array([[*(np.array([last.x, last.y]) + 8.0 * ahead), 0.8]])
    position = np.zeros((2, T, 3))
    for k, ego in enumerate(states):
        position[0, k] = world_to_camera(parked, ego)[0]
        position[1, k] = world_to_camera(queued, ego)[0]
    clip = clip_of(position, poses=[[s.x, s.y, s.heading] for s in states], category=(2, 2),
                   speed=5.0)
    clip.tracks.present[0, 2:] = False
    f = track_features(clip)
    now = world_to_camera(parked, last)[0]
    assert f.column("x_key")[0] == pytest.approx(now[0], abs=1e-6)
    assert f.column("z_key")[0] == pytest.approx(now[2], abs=1e-6)
    assert f.column("distance_key")[0] == pytest.approx(np.linalg.norm(now), abs=1e-6)
    assert abs(f.column("x")[0]) > 5.0  # where the camera saw it, off to the side
    assert f.column("ahead_in_path_key").tolist() == [1.0, 0.0]  # behind the queued car
    assert abs(f.column("path_offset_key")[0]) < 1e-6  # in the path now
    assert abs(f.column("path_offset")[0]) > 5.0  # not in the stale camera frame's
    assert f.column("x_key")[1] == pytest.approx(f.column("x")[1], abs=1e-6)  # seen at the key
