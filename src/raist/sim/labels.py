"""Clip labels from an episode: stimulus, goal (tactical behaviour), cause and risk objects."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from raist.data.clip import Clip, Labels
from raist.sim.capture import Capture
from raist.sim.config import SimConfig
from raist.sim.episode import Episode, stimulus
from raist.sim.netinfo import NetInfo, turn_angle
from raist.sim.record import AgentSample

#: A route that turns by more than this at its junction is a left or a right turn [rad].
TURN_ANGLE = math.radians(35)


class UnresolvedError(Exception):
    """A Stop with no identifiable cause (the attempt is discarded)."""


def goal(ep: Episode) -> str:
    """Tactical behaviour of the clip from the ego's route and lane changes."""
    sc, info = ep.scenario, ep.scenario.info
    lanes = [(f.ego.road, f.ego.lane) for f in ep.frames]
    for (r0, l0), (r1, l1) in zip(lanes, lanes[1:], strict=False):
        if r0 == r1 and not r0.startswith(":") and l0 != l1 and ep.key_kind != "deviate":
            return "left_lane_change" if l1 > l0 else "right_lane_change"
    roads = [f.ego.road for f in ep.frames]
    near_junction = any(r.startswith(":" + sc.junction + "_") for r in roads) or (
        roads[-1] == sc.e_in and info.edges[sc.e_in].length - ep.frames[-1].ego.pos < 35.0)
    if not near_junction:
        return "cruising"
    turn = route_intent(info, sc.e_in, sc.e_out)
    if turn != "straight":
        return f"{turn}_turn"
    zebras = info.crossed.get(sc.junction, set())
    if sc.e_in in zebras or sc.e_out in zebras:
        return "crosswalk_passing"
    return "intersection_passing"


def route_intent(info: NetInfo, e_in: str, e_out: str) -> str:
    """The ego's manoeuvre at the junction between its route's edges ``e_in`` and ``e_out``.

    "left" or "right" where the heading turns by more than ``TURN_ANGLE``, else "straight"
    (``raist.data.intent.INTENTS``): what a navigation route tells the driver, however far the
    junction still is.
    """
    angle = turn_angle(info.edges[e_in], info.edges[e_out])
    return "left" if angle > TURN_ANGLE else "right" if angle < -TURN_ANGLE else "straight"


def junction_edges(route: list[str], junction: str, info: NetInfo) -> tuple[str, str]:
    """The edges of ``route`` into and out of ``junction`` (a clip's ``meta`` route and junction).

    Raises:
        ValueError: the route does not pass through the junction.
    """
    for a, b in zip(route, route[1:], strict=False):
        if info.edges[a].dst == junction and info.edges[b].src == junction:
            return a, b
    raise ValueError(f"route {route} does not pass through junction {junction!r}")


def agent_cause(a: AgentSample, ego: Any, route_ahead: list[str]) -> str:
    """Cause named by one risk agent at the fork frame.

    ``route_ahead`` holds the ego's route edges from its edge at the fork on; edges are
    directional, so a vehicle on one of them drives the ego's way.
    """
    if a.person:
        return "crossing_pedestrian"
    if a.parked:
        return "parked_vehicle"
    if a.road in route_ahead:
        return "congestion"
    if a.road and not a.road.startswith(":"):
        return "crossing_vehicle"
    dh = abs((a.heading - ego.heading + math.pi) % (2 * math.pi) - math.pi)
    c, s = math.cos(ego.heading), math.sin(ego.heading)
    lateral = abs(-(a.x - ego.x) * s + (a.y - ego.y) * c)
    if dh < math.radians(35) and lateral < 4.0:
        return "congestion"
    return "crossing_vehicle"


def causal_agents(ep: Episode) -> list[str]:
    """SUMO ids of the single risk objects and of every member of a risk group (no repeats)."""
    if ep.risk is None:
        return []
    named = list(ep.risk.singles) + [s for g in ep.risk.groups for s in g]
    return list(dict.fromkeys(named))


def cause_and_risk(ep: Episode, visible: set[str] | None = None,
                   ) -> tuple[str | None, list[str], list[tuple[str, ...]]]:
    """Cause, single risk objects and minimal risk groups (SUMO ids).

    Args:
        ep: the labelled episode.
        visible: SUMO ids the camera sees; when given, the cause is decided from the visible
            risk objects (all of them when none is visible), so that it names what a method can
            find in the clip.

    Raises:
        UnresolvedError: a Stop with neither a risk object nor a light or sign to explain it.
    """
    if ep.key_kind == "go":
        return None, [], []
    risk = ep.risk
    assert risk is not None
    fork_frame = ep.frames[ep.fork - (ep.key - len(ep.frames) + 1)]
    at_fork = {a.sid: a for a in fork_frame.agents}
    named = risk.singles or [s for g in risk.groups for s in g]
    if named:
        route = ep.scenario.route
        road = fork_frame.ego.road
        ahead = route[route.index(road):] if road in route else route
        seen = [s for s in named if visible is None or s in visible] or named
        causes = [agent_cause(at_fork[s], fork_frame.ego, ahead) for s in seen if s in at_fork]
        order = ("crossing_pedestrian", "parked_vehicle", "crossing_vehicle", "congestion")
        cause = min(causes, key=order.index) if causes else "congestion"
        return cause, list(risk.singles), list(risk.groups)
    if ep.next_tls is not None and ep.next_tls[1] < 45.0 and ep.next_tls[2] in ("r", "y"):
        return "red_light", [], []
    info, sc = ep.scenario.info, ep.scenario
    if info.node_type.get(sc.junction) in ("allway_stop", "priority_stop") and sc.name == "sign":
        return "sign", [], []
    raise UnresolvedError(f"stop in template {sc.name} with no risk object, light or sign")


def build_clip(clip_id: str, ep: Episode, cap: Capture, K: np.ndarray, cfg: SimConfig,
               meta: dict[str, Any]) -> Clip:
    """Assemble the labelled ``Clip`` of an episode."""
    row = {sid: int(tid) for sid, tid in zip(cap.sumo_ids, cap.tracks.track_ids.tolist(),
                                               strict=True)}
    cause, singles, groups = cause_and_risk(ep, visible=set(row))
    cause_all = cause_and_risk(ep)[0]
    out_of_view = sorted({s for s in singles if s not in row}
                         | {s for g in groups for s in g if s not in row})
    risk_ids = tuple(row[s] for s in singles if s in row)
    risk_groups = tuple(tuple(row[s] for s in g if s in row) for g in groups)
    risk_groups = tuple(g for g in risk_groups if g)
    labels = Labels(stimulus=stimulus(ep, cfg), goal=goal(ep), cause=cause, risk_ids=risk_ids,
                    risk_groups=risk_groups, key_frame=len(ep.frames) - 1)
    cf: dict[str, Any] = {}
    if ep.risk is not None:
        cf = {
            "fork_frame": ep.fork - (ep.key - len(ep.frames) + 1),
            "baseline_max_speed": round(ep.risk.baseline_speed, 3),
            "candidates": ep.risk.candidates,
            "branches": [
                {"removed": list(b.removed), "track_ids": [row.get(s) for s in b.removed],
                 "freed": b.freed, "max_speed": round(b.max_speed, 3), "gain": round(b.gain, 3),
                 "frames": b.frames, "moved": b.moved}
                for b in ep.risk.branches
            ],
            "factual_moved": ep.risk.factual_moved,
        }
    meta = {
        **meta,
        "scenario": ep.scenario.name,
        "junction": ep.scenario.junction,
        "route": ep.scenario.route,
        "key_kind": ep.key_kind,
        "sumo_ids": cap.sumo_ids,
        "risk_sumo_ids": singles,
        "risk_group_sumo_ids": [list(g) for g in groups],
        "risk_out_of_view": out_of_view,
        "cause_all_agents": cause_all,
        "protagonists": ep.scenario.protagonists,
        "ego_intent": route_intent(ep.scenario.info, ep.scenario.e_in, ep.scenario.e_out),
        "counterfactual": cf,
        "ego_xy": [[round(f.ego.x, 3), round(f.ego.y, 3), round(f.ego.heading, 4)]
                   for f in ep.frames],
        "frame_interval_s": round(cfg.steps_per_frame * cfg.step_length, 4),
    }
    speed = np.asarray([f.ego.speed for f in ep.frames], np.float32)
    return Clip(clip_id=clip_id, intrinsics=K.astype(np.float32), tracks=cap.tracks,
                ego_speed=speed, labels=labels, frames=cap.frames, depth=cap.depth,
                instance=cap.instance, meta=meta)
