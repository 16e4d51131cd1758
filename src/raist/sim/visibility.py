"""Which agents the ego camera can see in a recorded clip, without rendering it.

Used before a clip is rendered, to simulate again a clip whose causal agents are all out of
view: such a clip has an agent cause but nothing a method could name. An agent is seen at a
frame when it is nearer than the tracking range and some pixel of its silhouette (the convex
hull of its near-clipped 3-D box, projected) is not covered by the silhouette of a nearer
agent. This is the renderer's rule (``raist.sim.capture``: a track is present where it has a
visible pixel) with agents as the only occluders, which they are in the renderer, and with one
depth per agent (its centre's) instead of one per pixel.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from raist.sim import camera
from raist.sim.record import FrameRecord
from raist.sim.scene import EgoState
from raist.sim.traffic import TYPE_SIZE


def _hull(points: np.ndarray) -> np.ndarray:
    """Convex hull of 2-D points, counter-clockwise in (u, v) (monotone chain).

    **Shape**: [M, 2] -> [H, 2].
    """
    pts = sorted(set(map(tuple, np.round(points, 6).tolist())))
    if len(pts) < 3:
        return np.asarray(pts, dtype=np.float64).reshape(-1, 2)

    def cross(o: tuple[float, ...], a: tuple[float, ...], b: tuple[float, ...]) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[tuple[float, ...]] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list[tuple[float, ...]] = []
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.asarray(lower[:-1] + upper[:-1], dtype=np.float64)


def _inside(hull: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Which points (u, v) lie inside (or on) the counter-clockwise convex ``hull``."""
    if len(hull) < 3:
        return np.zeros(u.shape, bool)
    a, b = hull, np.roll(hull, -1, axis=0)  # edges a -> b
    cross = ((b[:, 0] - a[:, 0])[:, None] * (v[None] - a[:, 1][:, None])
             - (b[:, 1] - a[:, 1])[:, None] * (u[None] - a[:, 0][:, None]))  # (H, P)
    return (cross >= 0).all(axis=0)


def _corners(fr: FrameRecord) -> tuple[list[str], np.ndarray]:
    """SUMO ids and camera-frame box corners of every agent of one frame.

    **Shape**: -> A ids, [A, 8, 3].
    """
    e = fr.ego
    ego = EgoState(e.x, e.y, e.heading, e.speed, *TYPE_SIZE["ego"][:2])
    R, c = camera.camera_pose(ego)
    ids, world = [], []
    for a in fr.agents:
        length, width, height = TYPE_SIZE.get(a.type_id, (4.5, 1.8, 1.5))
        world.append(camera.box_corners(a.x, a.y, a.heading, length, width, height))
        ids.append(a.sid)
    if not ids:
        return ids, np.zeros((0, 8, 3))
    return ids, (np.stack(world) - c) @ R.T  # (A, 8, 3)


def visible_agents(records: list[FrameRecord], sids: Iterable[str], K: np.ndarray,
                   width: int, height: int, track_range: float) -> set[str]:
    """The SUMO ids among ``sids`` that the camera sees at some frame (see the module docstring).

    Args:
        records: the clip's frames.
        sids: the agents asked about.
        K: camera matrix.
        width: image width [px].
        height: image height [px].
        track_range: agents farther than this are not tracked [m].
    """
    wanted = set(sids)
    seen: set[str] = set()
    for fr in records:
        if not wanted - seen or not any(a.sid in wanted - seen for a in fr.agents):
            continue
        ids, corners = _corners(fr)
        centre = corners.mean(axis=1)  # (A, 3)
        boxes = [camera.project_box(c, K, width, height) for c in corners]
        for i, sid in enumerate(ids):
            box = boxes[i]
            if sid not in wanted or sid in seen or box is None:
                continue
            if float(np.hypot(centre[i, 0], centre[i, 2])) > track_range:
                continue
            if _has_free_pixel(i, corners, centre, boxes, K):
                seen.add(sid)
    return seen


def _has_free_pixel(i: int, corners: np.ndarray, centre: np.ndarray,
                    boxes: list[np.ndarray | None], K: np.ndarray) -> bool:
    """True when some pixel of agent ``i``'s silhouette is not covered by a nearer agent's."""
    box = boxes[i]
    assert box is not None
    x1, y1, x2, y2 = box.tolist()
    us = np.arange(np.floor(x1), np.ceil(x2)) + 0.5
    vs = np.arange(np.floor(y1), np.ceil(y2)) + 0.5
    us, vs = us[(us >= x1) & (us <= x2)], vs[(vs >= y1) & (vs <= y2)]
    if not us.size or not vs.size:
        return False
    u, v = (g.ravel() for g in np.meshgrid(us, vs))
    free = _inside(_silhouette(corners[i], K), u, v)
    for j, other in enumerate(boxes):
        if not free.any():
            return False
        if j == i or other is None or centre[j, 2] >= centre[i, 2]:
            continue
        if other[0] > x2 or other[2] < x1 or other[1] > y2 or other[3] < y1:
            continue
        free[free] = ~_inside(_silhouette(corners[j], K), u[free], v[free])
    return bool(free.any())


def _silhouette(corners_cam: np.ndarray, K: np.ndarray) -> np.ndarray:
    """The projected convex hull of a near-clipped box [H, 2] (empty behind the camera)."""
    pts = camera.clip_segments_near(corners_cam)
    if pts.shape[0] == 0:
        return np.zeros((0, 2))
    return _hull(camera.project(pts, K))


