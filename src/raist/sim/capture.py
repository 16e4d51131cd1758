"""Ego camera capture: recorded frames -> ``FrameScene``s -> rendered images and ``Tracks``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from raist.data.clip import Tracks
from raist.sim import camera
from raist.sim.record import FrameRecord
from raist.sim.scene import AgentState, EgoState, FrameScene
from raist.sim.traffic import TYPE_CATEGORY, TYPE_SIZE


@dataclass
class Capture:
    """Camera output of a clip."""

    tracks: Tracks
    sumo_ids: list[str]  # SUMO id of each track row
    frames: np.ndarray | None  # uint8 [T, H, W, 3]
    depth: np.ndarray | None  # float32 [T, H, W]
    instance: np.ndarray | None  # int32 [T, H, W], track row + 1 (0 = background)


def assign_ids(records: list[FrameRecord]) -> dict[str, int]:
    """Stable track ids: SUMO ids numbered 1.. in order of first appearance (then by id)."""
    ids: dict[str, int] = {}
    for fr in records:
        for sid in sorted(a.sid for a in fr.agents):
            if sid not in ids:
                ids[sid] = len(ids) + 1
    return ids


def frame_scene(fr: FrameRecord, ids: dict[str, int]) -> FrameScene:
    """The renderer's view of one recorded frame."""
    e = fr.ego
    ego = EgoState(e.x, e.y, e.heading, e.speed, *TYPE_SIZE["ego"][:2])
    agents = []
    for a in fr.agents:
        length, width, height = TYPE_SIZE.get(a.type_id, (4.5, 1.8, 1.5))
        agents.append(AgentState(ids[a.sid], TYPE_CATEGORY.get(a.type_id, 2), a.x, a.y, a.heading,
                                 length, width, height, a.color))
    return FrameScene(ego, agents, fr.lights)


def capture(records: list[FrameRecord], K: np.ndarray, width: int, height: int,
            renderer: object | None, track_range: float) -> Capture:
    """Render (or only project) every frame and fill the tracks.

    A track is present at a frame when its box is in view, it is nearer than ``track_range``
    and (when rendered) some of its pixels are visible. Tracks never present are dropped.
    """
    ids = assign_ids(records)
    T, N = len(records), len(ids)
    boxes = np.zeros((N, T, 4), np.float32)
    present = np.zeros((N, T), bool)
    position = np.zeros((N, T, 3), np.float32)
    visibility = np.zeros((N, T), np.float32)
    category = np.zeros(N, np.int64)
    imgs = deps = insts = None
    if renderer is not None:  # every frame is written whole
        imgs = np.empty((T, height, width, 3), np.uint8)
        deps = np.empty((T, height, width), np.float32)
        insts = np.empty((T, height, width), np.int32)
    remap: list[np.ndarray] = []
    for t, fr in enumerate(records):
        scene = frame_scene(fr, ids)
        rows = np.asarray([ids[a.sid] - 1 for a in fr.agents], np.int64)
        for a, r in zip(scene.agents, rows, strict=True):
            category[r] = a.category
        if renderer is not None:
            out = renderer.render(scene)  # type: ignore[attr-defined]
            imgs[t], deps[t] = out.rgb, out.depth  # type: ignore[index]
            insts[t] = out.instance  # type: ignore[index]
            remap.append(rows)
            bx, inview, vis, pos = out.boxes, out.in_view, out.visible_fraction, out.position_cam
        else:
            A = len(scene.agents)
            bx, inview = np.zeros((A, 4), np.float32), np.zeros(A, bool)
            vis, pos = np.zeros(A, np.float32), np.zeros((A, 3), np.float32)
            for i, a in enumerate(scene.agents):
                corners = camera.world_to_camera(camera.agent_corners(a), scene.ego)
                pos[i] = corners.mean(axis=0)
                box = camera.project_box(corners, K, width, height)
                if box is not None:
                    bx[i], inview[i], vis[i] = box, True, 1.0
        if len(rows):
            near = np.linalg.norm(pos[:, [0, 2]], axis=1) <= track_range
            seen = inview & near & (vis > 0)
            boxes[rows, t] = bx
            position[rows, t] = pos
            present[rows, t] = seen
            visibility[rows, t] = np.where(seen, np.clip(vis, 0.0, 1.0), 0.0)
    keep = np.flatnonzero(present.any(axis=1))
    sumo_ids = sorted(ids, key=ids.__getitem__)
    tracks = Tracks(np.arange(1, N + 1, dtype=np.int64), category, boxes, present, position,
                    visibility).select(keep)
    if insts is not None:  # agent index in the scene + 1 -> kept track row + 1, in one pass
        kept = np.zeros(N + 1, np.int32)
        kept[keep + 1] = np.arange(1, keep.size + 1, dtype=np.int32)
        for t, rows in enumerate(remap):
            insts[t] = kept[np.concatenate([[0], rows + 1])].take(insts[t])
    return Capture(tracks, [sumo_ids[i] for i in keep], imgs, deps, insts)
