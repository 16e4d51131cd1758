"""Which agents the ego camera can see in a recorded clip, by projection alone (no rendering).

Used before a clip is rendered, to simulate again a clip whose causal agents are all out of
view: such a clip has an agent cause but nothing a method could name.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from raist.sim import camera
from raist.sim.episode import FrameRecord
from raist.sim.scene import AgentState, EgoState
from raist.sim.traffic import TYPE_CATEGORY, TYPE_SIZE


def visible_by_projection(records: list[FrameRecord], sids: Iterable[str], K: np.ndarray,
                          width: int, height: int, track_range: float) -> set[str]:
    """The SUMO ids among ``sids`` whose 3-D box projects into the image at some frame.

    An agent counts as visible at a frame when its projected box is in the image and it is
    nearer than ``track_range`` [m] (the rule of ``raist.sim.capture.capture`` without
    occlusion, which only the renderer knows).
    """
    wanted = set(sids)
    seen: set[str] = set()
    for fr in records:
        e = fr.ego
        ego = EgoState(e.x, e.y, e.heading, e.speed, *TYPE_SIZE["ego"][:2])
        for a in fr.agents:
            if a.sid not in wanted or a.sid in seen:
                continue
            length, width_m, height_m = TYPE_SIZE.get(a.type_id, (4.5, 1.8, 1.5))
            state = AgentState(0, TYPE_CATEGORY.get(a.type_id, 2), a.x, a.y, a.heading,
                               length, width_m, height_m, a.color)
            corners = camera.world_to_camera(camera.agent_corners(state), ego)
            centre = corners.mean(axis=0)
            if float(np.hypot(centre[0], centre[2])) > track_range:
                continue
            if camera.project_box(corners, K, width, height) is not None:
                seen.add(a.sid)
    return seen
