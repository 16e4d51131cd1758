"""What an episode reads from SUMO at a frame: the ego, the agents and the signal heads near it."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from raist.sim.scenarios import EGO
from raist.sim.scene import TrafficLight, heading_from_sumo_angle
from raist.sim.traffic import TYPE_SIZE

#: Signal heads of one traffic light: (link index, x [m], y [m]) per incoming lane.
Heads = list[tuple[int, float, float]]

#: Traffic lights whose nearest head is farther than this from the ego are not recorded [m].
LIGHT_RANGE = 90.0


@dataclass
class EgoSample:
    """The ego at one frame."""

    x: float  # footprint centre [m]
    y: float  # [m]
    heading: float  # [rad]
    speed: float  # [m/s]
    odometer: float  # distance driven since insertion [m]
    road: str  # SUMO edge id (":"-prefixed inside junctions)
    lane: int  # SUMO lane index
    pos: float  # position along the lane [m]


@dataclass
class AgentSample:
    """One agent at one frame."""

    sid: str  # SUMO id
    type_id: str  # SUMO vType id
    x: float  # footprint centre [m]
    y: float  # [m]
    heading: float  # [rad]
    speed: float  # [m/s]
    parked: bool  # a vehicle halted at a stop
    color: tuple[int, int, int]
    person: bool
    road: str = ""  # SUMO edge id


@dataclass
class FrameRecord:
    """Everything recorded at one frame."""

    ego: EgoSample
    agents: list[AgentSample]
    lights: list[TrafficLight]


def ego_sample(ts: Any) -> EgoSample | None:
    """The ego's state now, or None when it has left the network."""
    try:
        x, y = ts.vehicle.getPosition(EGO)
    except Exception:  # noqa: BLE001 - libsumo raises TraCIException for unknown ids
        return None
    h = heading_from_sumo_angle(ts.vehicle.getAngle(EGO))
    half = TYPE_SIZE["ego"][0] / 2
    return EgoSample(x - half * math.cos(h), y - half * math.sin(h), h, ts.vehicle.getSpeed(EGO),
                     ts.vehicle.getDistance(EGO), ts.vehicle.getRoadID(EGO),
                     ts.vehicle.getLaneIndex(EGO), ts.vehicle.getLanePosition(EGO))


def record_agents(ts: Any, ego: EgoSample, radius: float) -> list[AgentSample]:
    """Vehicles and persons within ``radius`` [m] of the ego."""
    out: list[AgentSample] = []
    for vid in ts.vehicle.getIDList():
        if vid == EGO:
            continue
        x, y = ts.vehicle.getPosition(vid)
        if (x - ego.x) ** 2 + (y - ego.y) ** 2 > (radius + 12.0) ** 2:
            continue
        typ = ts.vehicle.getTypeID(vid)
        h = heading_from_sumo_angle(ts.vehicle.getAngle(vid))
        half = TYPE_SIZE.get(typ, (4.5, 1.8, 1.5))[0] / 2
        r, g, b, _ = ts.vehicle.getColor(vid)
        speed = ts.vehicle.getSpeed(vid)
        # parked: halted at a stop, or creeping into a long stop just ahead
        parked = bool(ts.vehicle.isStopped(vid)) or (
            speed < 3.0 and any(st.duration > 60.0 for st in ts.vehicle.getStops(vid, 1)))
        out.append(AgentSample(vid, typ, x - half * math.cos(h), y - half * math.sin(h), h,
                               speed, parked, (r, g, b), False, ts.vehicle.getRoadID(vid)))
    for pid in ts.person.getIDList():
        x, y = ts.person.getPosition(pid)
        if (x - ego.x) ** 2 + (y - ego.y) ** 2 > (radius + 5.0) ** 2:
            continue
        r, g, b, _ = ts.person.getColor(pid)
        out.append(AgentSample(pid, "ped", x, y, heading_from_sumo_angle(ts.person.getAngle(pid)),
                               ts.person.getSpeed(pid), False, (r, g, b), True,
                               ts.person.getRoadID(pid)))
    return out


def light_heads(ts: Any, tls: str) -> Heads:
    """One signal head per incoming lane of traffic light ``tls``, 2.6 m right of the lane end."""
    heads, seen = [], set()
    for i, group in enumerate(ts.trafficlight.getControlledLinks(tls)):
        for lane, _, _ in group:
            if lane in seen or lane.startswith(":"):
                continue
            seen.add(lane)
            shape = np.asarray(ts.lane.getShape(lane))
            d = shape[-1] - shape[-2]
            d = d / max(float(np.linalg.norm(d)), 1e-9)
            p = shape[-1] + 2.6 * np.array([d[1], -d[0]])  # right of the lane end
            heads.append((i, float(p[0]), float(p[1])))
    return heads


@dataclass
class SignalHeads:
    """The signal heads of every traffic light of a network, with a circle around each light's.

    Built once per network (``signal_heads``); the circle skips the lights far from the ego
    without measuring every head.
    """

    heads: dict[str, Heads]  # per traffic light id
    circles: dict[str, tuple[float, float, float]]  # centre x, y and radius of its heads [m]


def signal_heads(ts: Any) -> SignalHeads:
    """The signal heads of every traffic light in the started simulation."""
    heads = {tls: light_heads(ts, tls) for tls in ts.trafficlight.getIDList()}
    circles = {}
    for tls, hs in heads.items():
        if hs:
            cx = sum(x for _, x, _ in hs) / len(hs)
            cy = sum(y for _, _, y in hs) / len(hs)
            circles[tls] = (cx, cy, max(math.hypot(x - cx, y - cy) for _, x, y in hs))
    return SignalHeads(heads, circles)


def record_lights(ts: Any, ego: EgoSample, table: SignalHeads) -> list[TrafficLight]:
    """One signal head per incoming lane of traffic lights within ``LIGHT_RANGE`` of the ego."""
    lights: list[TrafficLight] = []
    for tls in ts.trafficlight.getIDList():
        if tls not in table.heads:  # (a light the table does not know; none in practice)
            table.heads[tls] = light_heads(ts, tls)
        heads = table.heads[tls]
        if not heads:
            continue
        circle = table.circles.get(tls)
        if circle is not None and (math.hypot(circle[0] - ego.x, circle[1] - ego.y) - circle[2]
                                   > LIGHT_RANGE + 1e-6):
            continue  # every head is farther than the range (triangle inequality)
        if min((x - ego.x) ** 2 + (y - ego.y) ** 2 for _, x, y in heads) > LIGHT_RANGE**2:
            continue
        state = ts.trafficlight.getRedYellowGreenState(tls)
        for i, x, y in heads:
            s = state[i].lower()
            lights.append(TrafficLight(x, y, "g" if s in "go" else ("y" if s in "yu" else "r")))
    return lights
