"""The ego's pose at every frame of a clip, in the camera frame of its key frame.

A pose is ``(x, z, yaw)``: the camera centre at frame t in the key frame's camera frame (x right,
z forward [m]; the camera is level, so its height does not change) and the heading at frame t
minus the heading at the key frame [rad], positive to the left (counter-clockwise seen from
above, the sign of a vehicle's yaw rate). The key frame's pose is ``(0, 0, 0)``. A point
``(x_t, y_t, z_t)`` of frame t's camera frame is, in the key frame's camera frame,
``(x + x_t cos yaw - z_t sin yaw, y_t, z + x_t sin yaw + z_t cos yaw)``
(``raist.model.raist.key_frame_positions``).

Sources, the first a clip has (``clip_ego_pose``):

1. ``clip.meta["ego_xy"]`` (the simulator): per frame the world x, y [m] and heading [rad] of the
   ego footprint centre; the camera sits ``CAMERA_FORWARD`` ahead of it along the heading
   (``raist.sim.camera``). Exact.
2. ``clip.meta["yaw_rate"]`` (odometry, e.g. HDD's CAN yaw rate): per frame the yaw rate [rad/s],
   positive to the left, integrated with ``clip.ego_speed`` [m/s] at the frame interval
   ``clip.meta["frame_interval_s"]`` (default ``DEFAULT_FRAME_INTERVAL_S``). Over each interval
   the speed and the yaw rate are the means of its two end frames and the ego drives a circle
   arc (exact for a constant speed and yaw rate; on simulated clips, whose SUMO steps advance
   at each step's end speed, it is off by (v_0 - v_T) dt / 2 over a clip: 1.3 m for a stop from
   8 m/s at 3 fps, which is why they use their poses). The speed is that of a point
   ``clip.meta["camera_forward_m"]`` [m] behind the camera along the heading (default 0: the
   camera's own speed; the simulator's footprint centre is ``CAMERA_FORWARD`` behind it).
3. Neither: dead reckoning from ``clip.ego_speed`` alone, as a straight drive along the key
   frame's heading (yaw 0 everywhere), which is wrong wherever the ego turns.

Unknown (NaN or null) speeds and yaw rates are filled by linear interpolation between the known
frames (held constant before the first and after the last); with none known, they are 0.
Pure numpy: the simulation workers and the data path use it without torch.
"""

from __future__ import annotations

import math
import numbers
from typing import Any

import numpy as np

from raist.data.clip import Clip, ClipValidationError
from raist.sim.scene import CAMERA_FORWARD

#: Frame interval of a clip whose meta has no ``frame_interval_s`` [s] (3 fps, as HDD and the
#: simulator).
DEFAULT_FRAME_INTERVAL_S = 1.0 / 3.0

#: Which source ``clip_ego_pose`` used: the simulator's poses, speed and yaw rate, speed only.
SOURCES = ("ego_xy", "odometry", "speed")


def _wrap(angle: np.ndarray) -> np.ndarray:
    """Angles [rad] wrapped into [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def poses_from_world(
    world: np.ndarray, key_frame: int, *, camera_forward: float = CAMERA_FORWARD
) -> np.ndarray:
    """Camera poses in the key frame's camera frame from world poses of the ego.

    Args:
        world: per frame the x, y [m] (x east, y north) and heading [rad, counter-clockwise
            from x] of the ego's reference point.
        key_frame: the frame whose camera frame is the origin.
        camera_forward: how far the camera sits ahead of the reference point along the heading
            [m] (the simulator's ``CAMERA_FORWARD`` for its footprint centre).

    Returns:
        float64 (x right, z forward [m], yaw [rad]) per frame; (0, 0, 0) at ``key_frame``.

    Shape:
        world (T, 3) -> (T, 3).
    """
    world = np.asarray(world, dtype=np.float64)
    heading = world[:, 2]
    centre = world[:, :2] + camera_forward * np.stack([np.cos(heading), np.sin(heading)], 1)
    offset = centre - centre[key_frame]  # (T, 2) world
    hk = heading[key_frame]
    right = np.array([math.sin(hk), -math.cos(hk)])  # the key camera's x axis in the world
    forward = np.array([math.cos(hk), math.sin(hk)])  # its z axis
    return np.stack([offset @ right, offset @ forward, _wrap(heading - hk)], axis=1)


def integrate_odometry(
    speed: np.ndarray,
    yaw_rate: np.ndarray,
    interval: float,
    key_frame: int,
    *,
    camera_forward: float = 0.0,
) -> np.ndarray:
    """Camera poses in the key frame's camera frame by integrating speed and yaw rate.

    Each interval between frames i - 1 and i is a circle arc driven at the mean of the two
    frames' speeds and yaw rates (a straight segment where the mean yaw rate is 0).

    Args:
        speed: the speed of the ego's reference point per frame [m/s] (finite).
        yaw_rate: per frame [rad/s], positive to the left (finite).
        interval: time between frames [s].
        key_frame: the frame whose camera frame is the origin.
        camera_forward: how far the camera sits ahead of the point whose speed is measured [m].

    Returns:
        float64 (x right, z forward [m], yaw [rad]) per frame; (0, 0, 0) at ``key_frame``.

    Shape:
        speed (T,), yaw_rate (T,) -> (T, 3).
    """
    v = np.asarray(speed, dtype=np.float64)
    w = np.asarray(yaw_rate, dtype=np.float64)
    v_mean = 0.5 * (v[1:] + v[:-1])  # (T-1,)
    turn = 0.5 * (w[1:] + w[:-1]) * interval  # (T-1,) heading change per interval [rad]
    heading = np.concatenate([[0.0], np.cumsum(turn)])  # (T,)
    chord = v_mean * interval * np.sinc(turn / (2.0 * math.pi))  # (T-1,) = 2 r sin(turn / 2)
    along = heading[:-1] + 0.5 * turn  # (T-1,) the chord's direction
    steps = chord[:, None] * np.stack([np.cos(along), np.sin(along)], axis=1)  # (T-1, 2)
    xy = np.concatenate([np.zeros((1, 2)), np.cumsum(steps, axis=0)])  # (T, 2)
    world = np.concatenate([xy, heading[:, None]], axis=1)  # (T, 3)
    return poses_from_world(world, key_frame, camera_forward=camera_forward)


def _filled(values: np.ndarray) -> np.ndarray:
    """``values`` with NaN entries interpolated from the finite ones (0 when none is)."""
    known = np.isfinite(values)
    if known.all():
        return values
    if not known.any():
        return np.zeros_like(values)
    frames = np.arange(values.shape[0])
    return np.interp(frames, frames[known], values[known])


def _per_frame(clip: Clip, key: str, columns: int | None) -> np.ndarray:
    """``clip.meta[key]`` as float64 [T] or [T, columns] (null -> NaN), or a helpful error."""
    raw: Any = clip.meta[key]
    T = clip.num_frames
    shape = (T,) if columns is None else (T, columns)
    where = f"clip {clip.clip_id!r}: field 'meta.{key}'"
    cells: np.ndarray | None
    array: np.ndarray | None
    try:
        cells = np.array(raw, dtype=object)
        array = np.array(raw, dtype=np.float64)  # None -> NaN
    except (TypeError, ValueError):
        cells = array = None
    if array is None or cells is None or array.shape != shape:
        got = f"shape {array.shape}" if array is not None else type(raw).__name__
        raise ClipValidationError(
            f"{where} expected {list(shape)} numbers (one entry per frame), got {got}; fix or "
            "drop it (raist.data.egomotion)")
    odd = [c for c in cells.reshape(-1) if c is not None and (
        not isinstance(c, numbers.Real) or isinstance(c, bool | np.bool_))]
    if odd:  # "1.5" and True convert to floats, but are no measurement
        raise ClipValidationError(
            f"{where} expected numbers or null (unknown), got {odd[0]!r:.40} "
            f"({type(odd[0]).__name__}); fix or drop it (raist.data.egomotion)")
    if np.isinf(array).any():
        frame = int(np.argwhere(np.isinf(array))[0][0])
        raise ClipValidationError(
            f"{where} expected finite numbers or null (unknown), got inf at frame {frame}; write "
            "null where the value is unknown (raist.data.egomotion)")
    return array


def _number(clip: Clip, key: str, default: float, what: str) -> float:
    """``clip.meta[key]`` (``default`` when absent) as a finite float, or a helpful error."""
    raw: Any = clip.meta.get(key, default)
    value = (float(raw) if isinstance(raw, numbers.Real) and not isinstance(raw, bool | np.bool_)
             else math.nan)
    if not math.isfinite(value):
        raise ClipValidationError(
            f"clip {clip.clip_id!r}: field 'meta.{key}' expected {what} as a finite number, "
            f"got {raw!r:.40}; fix or drop it (raist.data.egomotion)")
    return value


def pose_source(clip: Clip) -> str:
    """Which of ``SOURCES`` ``clip_ego_pose`` uses for ``clip``."""
    if "ego_xy" in clip.meta:
        return "ego_xy"
    return "odometry" if "yaw_rate" in clip.meta else "speed"


def clip_ego_pose(clip: Clip) -> np.ndarray:
    """The ego's camera pose at every frame of ``clip`` in its key frame's camera frame.

    Uses the first source the clip has: ``meta["ego_xy"]``, then ``meta["yaw_rate"]`` with
    ``ego_speed``, then ``ego_speed`` alone as a straight drive (see the module docstring);
    ``meta["frame_interval_s"]`` and ``meta["camera_forward_m"]`` are read by the last two.

    Raises:
        ClipValidationError: ``meta.ego_xy`` or ``meta.yaw_rate`` does not hold one entry per
            frame, or ``meta.ego_xy`` is not finite.

    Shape:
        -> float32 (T, 3): x right, z forward [m], yaw [rad, positive to the left].
    """
    source = pose_source(clip)
    key = clip.key_frame
    if source == "ego_xy":
        world = _per_frame(clip, "ego_xy", 3)
        if not np.isfinite(world).all():
            raise ClipValidationError(
                f"clip {clip.clip_id!r}: field 'meta.ego_xy' expected finite x, y, heading at "
                "every frame, got NaN/null; drop it to fall back on the ego speed")
        return poses_from_world(world, key).astype(np.float32)
    interval = _number(clip, "frame_interval_s", DEFAULT_FRAME_INTERVAL_S,
                       "a positive interval [s]")
    if not interval > 0:
        raise ClipValidationError(f"clip {clip.clip_id!r}: field 'meta.frame_interval_s' "
                                  f"expected a positive interval [s], got {interval}")
    speed = _filled(np.asarray(clip.ego_speed, dtype=np.float64))
    yaw_rate = (_filled(_per_frame(clip, "yaw_rate", None)) if source == "odometry"
                else np.zeros_like(speed))
    forward = _number(clip, "camera_forward_m", 0.0, "a distance [m]")
    return integrate_odometry(speed, yaw_rate, interval, key,
                              camera_forward=forward).astype(np.float32)
