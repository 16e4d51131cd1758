"""Hand-made numbers per track: what plain track geometry says about each agent of a clip.

``track_features(clip)`` returns one row of ``FEATURE_NAMES`` per track (float64 [N, F]; NaN
where a number is undefined, e.g. a velocity from a single sighting); ``clip_features`` sums a
clip up in the ``CLIP_FEATURE_NAMES`` (commented where they are defined). Every track feature
refers to the track's *reference frame* t_ref: the last frame at or before the key frame where
the track is present, else (a track first seen after the key frame) its first frame.

Frames of reference:

- **camera**: the clip's camera frame at t_ref (x right, y down, z forward; ``Tracks.position``).
  Its motion mixes the agent's own motion with the ego's translation and rotation.
- **world**: ego motion compensated. Each frame's camera position is carried into the network
  frame with the ego pose of that frame (``clip.meta["ego_xy"]``: footprint centre x, y [m] and
  heading [rad, CCW from +x]; the camera sits ``camera_forward`` metres ahead of the centre), then
  expressed in the axes of the camera at the key frame: x' right and z' forward of the ego at the
  key frame, origin at its camera. A static agent has zero world velocity whatever the ego does.
  Without ``ego_xy`` (a dashcam video, HDD) the world numbers fall back to camera-frame motion,
  and ``TrackFeatures.world_frame`` is False.

Velocities and accelerations are the first and second derivatives at t_ref of a least-squares
polynomial (degree 2, or 1 with two sightings) through the track's sightings in the last
``WINDOW`` frames up to t_ref. The frame interval is ``meta["frame_interval_s"]``, else 1 / ``meta
["fps"]``, else 1/3 s.

=====================  ======  =======  =====================================================
feature                unit    frame    meaning
=====================  ======  =======  =====================================================
``is_<class>``         0/1     –        one-hot over ``vocab.CATEGORIES`` (6 numbers)
``vulnerable``         0/1     –        person or bicycle
``present_at_key``     0/1     –        present at the key frame
``since_seen``         s       –        key frame - t_ref
``x``, ``z``           m       camera   position at t_ref (right, forward)
``distance``           m       camera   3-D norm of the position at t_ref (range's number)
``distance_rank``      –       –        rank of ``distance`` among the clip's tracks (0 nearest)
``time_present``       s       –        frames present x frame interval
``time_since_first``   s       –        key frame - first sighting
``vx_cam``, ``vz_cam`` m/s     camera   velocity of the position in the camera frame
``ax_cam``, ``az_cam`` m/s^2   camera   acceleration in the camera frame
``vx_world``,          m/s     world    ego-compensated velocity (key-frame axes)
``vz_world``
``ax_world``,          m/s^2   world    ego-compensated acceleration (key-frame axes)
``az_world``
``speed_world``        m/s     world    norm of the world velocity
``heading_rel``        rad     world    direction of the world velocity from the ego heading
                                        at the key frame, (-pi, pi], + to the right; NaN
                                        below ``MIN_MOVING_SPEED``
``tca``                s       world    time of closest approach to the ego, both at constant
                                        velocity, clipped to [0, ``HORIZON``]
``dca``                m       world    distance at that time
``t_cross``            s       world    time until the agent reaches the ego's straight path
                                        (x' = 0); NaN if it does not within ``HORIZON``
``z_cross``            m       world    how far ahead of the ego it reaches it
``path_offset``        m       camera   signed lateral offset from the ego's path, an arc of
                                        the ego's current curvature (+ right of the path)
``ahead_in_path``      –       camera   tracks within ``LANE_HALF_WIDTH`` of the path and
                                        between the ego and this track (0 = first in the path)
``x_key``, ``z_key``   m       world    position at t_ref in the key frame's axes: where a
                                        static agent is now, though the ego has turned since
                                        it was last seen (camera values without ``ego_xy``)
``distance_key``       m       world    3-D norm of (``x_key``, y, ``z_key``)
``path_offset_key``    m       world    ``path_offset`` of (``x_key``, ``z_key``)
``ahead_in_path_key``  –       world    ``ahead_in_path`` with the ``_key`` positions
``ego_speed``          m/s     –        ego speed at the key frame (NaN if unknown)
``ego_yaw_rate``       rad/s   world    ego heading change per second at the key frame (CCW
                                        +; NaN without ``ego_xy``)
``box_w``, ``box_h``   px      image    box size at t_ref
``visibility``         [0, 1]  image    visible fraction at t_ref (NaN if unknown)
=====================  ======  =======  =====================================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from raist.data.clip import Clip
from raist.data.vocab import CATEGORIES
from raist.sim.scene import CAMERA_FORWARD

#: Frames of history used for velocity and acceleration (2 s at 3 frames/s).
WINDOW = 6
#: Look-ahead of the constant-velocity approach and path-crossing numbers [s].
HORIZON = 10.0
#: World speed below which an agent has no heading of motion [m/s].
MIN_MOVING_SPEED = 0.3
#: Half width of the ego's path for ``ahead_in_path`` [m].
LANE_HALF_WIDTH = 1.75
#: Frame interval when the clip's meta names none [s].
DEFAULT_FRAME_INTERVAL = 1.0 / 3.0
#: Path length below which the ego's curvature is taken as zero [m].
MIN_PATH_FOR_CURVATURE = 1.0

FEATURE_NAMES: tuple[str, ...] = (
    *(f"is_{c}" for c in CATEGORIES),
    "vulnerable", "present_at_key", "since_seen", "x", "z", "distance", "distance_rank",
    "time_present", "time_since_first",
    "vx_cam", "vz_cam", "ax_cam", "az_cam",
    "vx_world", "vz_world", "ax_world", "az_world", "speed_world", "heading_rel",
    "tca", "dca", "t_cross", "z_cross", "path_offset", "ahead_in_path",
    "x_key", "z_key", "distance_key", "path_offset_key", "ahead_in_path_key",
    "ego_speed", "ego_yaw_rate", "box_w", "box_h", "visibility",
)  # fmt: skip


@dataclass(frozen=True)
class TrackFeatures:
    """The feature rows of one clip's tracks."""

    values: np.ndarray  # float64 [N, len(FEATURE_NAMES)], rows in track order; NaN = undefined
    world_frame: bool  # True when motion was compensated with meta["ego_xy"]

    def column(self, name: str) -> np.ndarray:
        """The column of feature ``name`` (float64 [N])."""
        return self.values[:, FEATURE_NAMES.index(name)]


def frame_interval(clip: Clip) -> float:
    """Seconds between frames: ``meta["frame_interval_s"]``, else 1 / ``meta["fps"]``, else 1/3."""
    dt = clip.meta.get("frame_interval_s")
    if dt:
        return float(dt)
    fps = clip.meta.get("fps")
    return 1.0 / float(fps) if fps else DEFAULT_FRAME_INTERVAL


def ego_poses(clip: Clip) -> np.ndarray | None:
    """``meta["ego_xy"]`` as float64 [T, 3] (x, y [m], heading [rad]), or None if absent/bad."""
    raw = clip.meta.get("ego_xy")
    if raw is None:
        return None
    poses = np.asarray(raw, dtype=np.float64)
    if poses.shape != (clip.num_frames, 3) or not np.isfinite(poses).all():
        return None
    return poses


def camera_to_key_axes(
    xz: np.ndarray, poses: np.ndarray, key_frame: int, camera_forward: float = CAMERA_FORWARD,
) -> np.ndarray:
    """Carry camera-frame ground positions of every frame into the key frame's camera axes.

    Args:
        xz: camera-frame (x right, z forward) [m] per frame.
        poses: ego footprint x, y [m] and heading [rad] per frame (network frame).
        key_frame: frame whose camera axes receive the points.
        camera_forward: camera offset ahead of the footprint centre [m].

    Returns:
        (x', z') [m]: right of and ahead of the key-frame camera, for a static point the same
        in every frame.

    Shape:
        xz [..., T, 2], poses [T, 3] -> [..., T, 2].
    """
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])  # [T]
    cam = poses[:, :2] + camera_forward * np.stack([c, s], axis=-1)  # [T, 2] camera centres
    right = np.stack([s, -c], axis=-1)  # [T, 2] camera x axis in the network frame
    fwd = np.stack([c, s], axis=-1)  # [T, 2] camera z axis
    world = cam + xz[..., 0:1] * right + xz[..., 1:2] * fwd  # [..., T, 2]
    rel = world - cam[key_frame]
    return np.stack([rel @ right[key_frame], rel @ fwd[key_frame]], axis=-1)


def _derivatives(t: np.ndarray, xz: np.ndarray, t0: float) -> tuple[np.ndarray, np.ndarray]:
    """Velocity and acceleration at ``t0`` of a least-squares polynomial through (t, xz).

    Degree 2 with three or more samples, 1 with two (acceleration NaN), none with one (both NaN).

    Shape:
        t [M], xz [M, 2] -> ([2], [2]).
    """
    nan = np.full(2, np.nan)
    if t.size < 2:
        return nan, nan
    deg = 2 if t.size >= 3 else 1
    coef = np.polynomial.polynomial.polyfit(t - t0, xz, deg)  # [deg + 1, 2]
    vel = coef[1]
    acc = 2.0 * coef[2] if deg == 2 else nan
    return vel, acc


def closest_approach(p: np.ndarray, v: np.ndarray) -> tuple[float, float]:
    """Time in [0, HORIZON] and distance of closest approach of ``p + v t`` to the origin."""
    if not np.isfinite(v).all():
        return math.nan, math.nan
    vv = float(v @ v)
    t = 0.0 if vv < 1e-9 else min(max(-float(p @ v) / vv, 0.0), HORIZON)
    return t, float(np.linalg.norm(p + v * t))


def _path_crossing(p: np.ndarray, v: np.ndarray) -> tuple[float, float]:
    """Time until x' = 0 and z' there, or NaN when the agent does not reach it within HORIZON."""
    if not np.isfinite(v).all() or abs(v[0]) < 1e-6:
        return (0.0, float(p[1])) if p[0] == 0.0 else (math.nan, math.nan)
    t = -float(p[0]) / float(v[0])
    if not 0.0 <= t <= HORIZON:
        return math.nan, math.nan
    return t, float(p[1] + v[1] * t)


def path_offset(x: np.ndarray, z: np.ndarray, curvature: float) -> np.ndarray:
    """Signed lateral offset [m] from an arc of ``curvature`` [1/m, + left] tangent to the z axis.

    ``(sqrt((1 + k x)^2 + (k z)^2) - 1) / k``: zero on the arc, ``x`` for a straight path, and
    positive to the right of the arc near the ego.
    """
    if abs(curvature) < 1e-6:
        return x.astype(np.float64)
    k = curvature
    return (np.sqrt((1.0 + k * x) ** 2 + (k * z) ** 2) - 1.0) / k


def ego_motion(clip: Clip, poses: np.ndarray | None, dt: float) -> tuple[float, float]:
    """Ego yaw rate [rad/s] and path curvature [1/m] over the last WINDOW frames to the key."""
    if poses is None:
        return math.nan, 0.0
    kf = clip.key_frame
    t0 = max(0, kf - WINDOW + 1)
    if kf == t0:
        return 0.0, 0.0
    dh = (poses[kf, 2] - poses[t0, 2] + math.pi) % (2 * math.pi) - math.pi
    path = float(np.linalg.norm(np.diff(poses[t0: kf + 1, :2], axis=0), axis=1).sum())
    curvature = dh / path if path >= MIN_PATH_FOR_CURVATURE else 0.0
    return dh / ((kf - t0) * dt), curvature


def track_features(clip: Clip, *, world_frame: bool = True,
                   camera_forward: float = CAMERA_FORWARD) -> TrackFeatures:
    """The ``FEATURE_NAMES`` row of every track of ``clip`` (see the module docstring).

    Args:
        clip: the clip (labels are not read; ``meta["ego_xy"]`` is used when present).
        world_frame: compensate ego motion where ``meta["ego_xy"]`` allows; False keeps every
            number in the camera frame, as for a clip without ego poses.
        camera_forward: camera offset ahead of the ego footprint centre [m] (the simulator's).

    Returns:
        ``TrackFeatures`` with values float64 [N, F].
    """
    tr, kf, T = clip.tracks, clip.key_frame, clip.num_frames
    N = tr.num_agents
    dt = frame_interval(clip)
    poses = ego_poses(clip) if world_frame else None
    out = np.full((N, len(FEATURE_NAMES)), np.nan)
    if N == 0:
        return TrackFeatures(out, poses is not None)
    col = {name: i for i, name in enumerate(FEATURE_NAMES)}
    xz_cam = tr.position[:, :, [0, 2]].astype(np.float64)  # [N, T, 2]
    xz_world = xz_cam if poses is None else camera_to_key_axes(xz_cam, poses, kf, camera_forward)
    yaw_rate, curvature = ego_motion(clip, poses, dt)
    ego_speed = float(clip.ego_speed[kf])
    # the ego camera's own motion in key-frame axes (zero without poses: camera-frame motion
    # is already relative to the ego)
    if poses is not None:
        ego_xz = camera_to_key_axes(np.zeros((T, 2)), poses, kf, camera_forward)  # [T, 2]
        lo = max(0, kf - WINDOW + 1)
        frames = np.arange(lo, kf + 1)
        ego_v, _ = _derivatives(frames * dt, ego_xz[frames], kf * dt)
        ego_v = np.nan_to_num(ego_v)
    else:
        ego_v = np.zeros(2)

    t_ref = np.empty(N, np.int64)
    for n in range(N):
        seen = np.flatnonzero(tr.present[n])
        before = seen[seen <= kf]
        t_ref[n] = before[-1] if before.size else seen[0]
        out[n, col["time_present"]] = seen.size * dt
        out[n, col["time_since_first"]] = (kf - seen[0]) * dt
        window = before[before > t_ref[n] - WINDOW] if before.size else seen[:1]
        t = window * dt
        v_c, a_c = _derivatives(t, xz_cam[n, window], t_ref[n] * dt)
        v_w, a_w = _derivatives(t, xz_world[n, window], t_ref[n] * dt)
        out[n, [col["vx_cam"], col["vz_cam"]]] = v_c
        out[n, [col["ax_cam"], col["az_cam"]]] = a_c
        out[n, [col["vx_world"], col["vz_world"]]] = v_w
        out[n, [col["ax_world"], col["az_world"]]] = a_w
        speed = float(np.linalg.norm(v_w))
        out[n, col["speed_world"]] = speed
        if speed >= MIN_MOVING_SPEED:
            out[n, col["heading_rel"]] = math.atan2(v_w[0], v_w[1])
        p_w = xz_world[n, t_ref[n]]
        out[n, [col["tca"], col["dca"]]] = closest_approach(p_w, v_w - ego_v)
        out[n, [col["t_cross"], col["z_cross"]]] = _path_crossing(p_w, v_w)

    rows = np.arange(N)
    pos = tr.position[rows, t_ref].astype(np.float64)  # [N, 3]
    dist = np.linalg.norm(pos, axis=1)
    out[:, col["x"]], out[:, col["z"]] = pos[:, 0], pos[:, 2]
    out[:, col["distance"]] = dist
    out[:, col["distance_rank"]] = np.argsort(np.argsort(dist, kind="stable"), kind="stable")
    offset = path_offset(pos[:, 0], pos[:, 2], curvature)
    out[:, col["path_offset"]] = offset
    in_path = (np.abs(offset) <= LANE_HALF_WIDTH) & (pos[:, 2] > 0)
    out[:, col["ahead_in_path"]] = [
        int(np.sum(in_path & (pos[:, 2] < pos[n, 2]))) for n in range(N)]
    key = xz_world[rows, t_ref]  # [N, 2] (x', z') at t_ref
    out[:, col["x_key"]], out[:, col["z_key"]] = key[:, 0], key[:, 1]
    out[:, col["distance_key"]] = np.sqrt(key[:, 0] ** 2 + pos[:, 1] ** 2 + key[:, 1] ** 2)
    offset_key = path_offset(key[:, 0], key[:, 1], curvature)
    out[:, col["path_offset_key"]] = offset_key
    in_path_key = (np.abs(offset_key) <= LANE_HALF_WIDTH) & (key[:, 1] > 0)
    out[:, col["ahead_in_path_key"]] = [
        int(np.sum(in_path_key & (key[:, 1] < key[n, 1]))) for n in range(N)]
    for i, _ in enumerate(CATEGORIES):
        out[:, i] = tr.category == i
    out[:, col["vulnerable"]] = tr.vulnerable
    out[:, col["present_at_key"]] = tr.present[:, kf]
    out[:, col["since_seen"]] = (kf - t_ref) * dt
    out[:, col["ego_speed"]] = ego_speed
    out[:, col["ego_yaw_rate"]] = yaw_rate
    box = tr.boxes[rows, t_ref].astype(np.float64)  # [N, 4]
    out[:, col["box_w"]] = box[:, 2] - box[:, 0]
    out[:, col["box_h"]] = box[:, 3] - box[:, 1]
    if tr.visibility is not None:
        out[:, col["visibility"]] = tr.visibility[rows, t_ref]
    return TrackFeatures(out, poses is not None)


CLIP_FEATURE_NAMES: tuple[str, ...] = (
    "ego_speed",  # at the key frame [m/s]
    "ego_speed_mean",  # mean over the frames up to the key frame [m/s]
    "ego_speed_min",  # [m/s]
    "ego_speed_drop",  # highest speed up to the key frame minus the key-frame speed [m/s]
    "ego_accel",  # slope of the speed over the last WINDOW frames [m/s^2]
    "ego_yaw_rate",  # [rad/s], NaN without meta["ego_xy"]
    "n_present",  # tracks present at the key frame
    "n_vulnerable",  # of which persons or bicycles
    "min_distance",  # nearest track [m]
    "min_dca",  # smallest distance of closest approach [m]
    "min_tca",  # earliest time of closest approach among tracks passing within 3 m [s]
    "lead_z",  # distance ahead of the first track in the ego's path [m]
    "lead_speed_world",  # its world speed [m/s]
    "world_frame",  # 1 when the motion is ego-compensated
)


def clip_features(clip: Clip, tf: TrackFeatures) -> np.ndarray:
    """The ``CLIP_FEATURE_NAMES`` row of a clip (float64 [C]; NaN where undefined)."""
    kf = clip.key_frame
    dt = frame_interval(clip)
    speed = clip.ego_speed[: kf + 1].astype(np.float64)
    known = np.isfinite(speed)
    out = dict.fromkeys(CLIP_FEATURE_NAMES, np.nan)
    if known.any():
        out["ego_speed"] = float(speed[kf])
        out["ego_speed_mean"] = float(speed[known].mean())
        out["ego_speed_min"] = float(speed[known].min())
        out["ego_speed_drop"] = float(speed[known].max() - speed[kf])
        recent = np.flatnonzero(known[max(0, kf - WINDOW + 1):]) + max(0, kf - WINDOW + 1)
        if recent.size >= 2:
            out["ego_accel"] = float(np.polyfit(recent * dt, speed[recent], 1)[0])
    out["ego_yaw_rate"] = ego_motion(clip, ego_poses(clip) if tf.world_frame else None, dt)[0]
    present = clip.tracks.present[:, kf]
    out["n_present"] = float(present.sum())
    out["n_vulnerable"] = float((present & clip.tracks.vulnerable).sum())
    out["world_frame"] = float(tf.world_frame)
    if clip.num_agents:
        col = tf.column
        out["min_distance"] = float(col("distance").min())
        dca, tca = col("dca"), col("tca")
        if np.isfinite(dca).any():
            out["min_dca"] = float(np.nanmin(dca))
        close = np.isfinite(dca) & (dca < 3.0)
        if close.any():
            out["min_tca"] = float(tca[close].min())
        in_path = (np.abs(col("path_offset")) <= LANE_HALF_WIDTH) & (col("z") > 0)
        if in_path.any():
            lead = int(np.flatnonzero(in_path)[np.argmin(col("z")[in_path])])
            out["lead_z"] = float(col("z")[lead])
            out["lead_speed_world"] = float(col("speed_world")[lead])
    return np.array([out[k] for k in CLIP_FEATURE_NAMES], np.float64)


#: Classes that queue on the road: every class but the pedestrian (a person standing in the
#: ego's path is crossing it, not waiting in a queue).
QUEUEING_CATEGORIES: frozenset[int] = frozenset(
    CATEGORIES.index(c) for c in ("bicycle", "car", "motorcycle", "bus", "truck"))


def stopped_in_path(clip: Clip, tf: TrackFeatures | None = None, *, lane: float = 2.0,
                    ahead: float = 15.0, still: float = 1.0,
                    categories: frozenset[int] = QUEUEING_CATEGORIES) -> list[int]:
    """Rows of the tracks that stand in the ego's straight path just ahead at the key frame.

    Without ego poses the speed is the camera-frame one, which a moving ego makes large, so the
    set is then mostly empty.

    Args:
        clip: the clip.
        tf: its ``track_features`` (computed when None).
        lane: at most this far to the side of the ego's straight path (``|x|``) [m].
        ahead: between 0 and this far ahead (``z``) [m].
        still: slower than this in the world frame (``speed_world``; a track whose speed is
            undefined is left out) [m/s].
        categories: class indices (``vocab.CATEGORIES``) that count; every track must also be
            present at the key frame.
    """
    tf = track_features(clip) if tf is None else tf
    speed = tf.column("speed_world")
    keep = ((tf.column("present_at_key") >= 1) & (np.abs(tf.column("x")) < lane)
            & (tf.column("z") > 0) & (tf.column("z") < ahead)
            & np.isfinite(speed) & (speed < still)
            & np.isin(clip.tracks.category, sorted(categories)))
    return np.flatnonzero(keep).tolist()
