"""Scenario templates: make one cause of a Stop happen on purpose inside background traffic.

Every template picks a junction J of the kind it needs, an ego route through it and the agents
that should stop the ego (the *protagonists*), adds them at the start or at a trigger (a distance
of the ego to J), and says which recorded frame may serve as the key frame. Whether a protagonist
really is the cause is left to the counterfactual re-simulation, never assumed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from raist.sim.netinfo import EdgeInfo, NetInfo, turn_angle
from raist.sim.traffic import random_color

EGO = "ego"
#: SUMO id of a ``crossing_vehicle`` scenario's queued lead (``SimConfig.queued_lead``).
LEAD = "lead"
#: Route distance to J within which a slow ego may be a key frame, per template [m]
#: (``Scenario.key_ready``; the others use ``DEFAULT_KEY_RANGE``).
KEY_RANGE: dict[str, float] = {"sign": 12.0, "red_light": 45.0}
#: Key range of the crossing templates [m].
DEFAULT_KEY_RANGE = 30.0


class NoFitError(Exception):
    """The network has no place for this template (the caller tries another attempt)."""


@dataclass
class Scenario:
    """A planned scenario: the ego's route and the protagonists' set-up."""

    name: str
    info: NetInfo
    rng: np.random.Generator
    junction: str = ""
    e_prev: str | None = None
    e_in: str = ""
    e_out: str = ""
    e_next: str | None = None
    approach: float = 100.0  # ego start distance before J (or the obstacle) [m]
    ego_lane: int | None = None  # SUMO lane index the ego starts on (None = best)
    protagonists: list[str] = field(default_factory=list)  # SUMO ids of intended causes
    trigger_step: int = -1  # step at which the trigger fired (-1 = not yet / none)
    obstacle_pos: float = 0.0  # position of the obstacle on e_in [m]
    params: dict[str, Any] = field(default_factory=dict)

    def __getstate__(self) -> dict[str, Any]:
        """Pickle without the network and generator (re-attach ``info`` after unpickling)."""
        state = dict(self.__dict__)
        state["info"] = None
        state["rng"] = None
        return state

    # ------------------------------------------------------------------ planning

    @property
    def route(self) -> list[str]:
        """Ego route edges."""
        return [e for e in (self.e_prev, self.e_in, self.e_out, self.e_next) if e]

    def pick_route(self, kinds: tuple[str, ...], need_in: Any = None) -> None:
        """Choose J of one of ``kinds``, an approach edge (``need_in(e)`` true) and the exits."""
        info, rng = self.info, self.rng
        nodes = [n for k in kinds for n in info.junctions(k)]
        rng.shuffle(nodes)
        for node in nodes:
            ins = [e for e in info.incoming(node) if need_in is None or need_in(e, node)]
            if not ins:
                continue
            e_in = ins[int(rng.integers(len(ins)))]
            outs = [e for e in info.outgoing(node) if e.dst != e_in.src]
            if not outs:
                continue
            e_out = outs[int(rng.integers(len(outs)))]
            self.junction, self.e_in, self.e_out = node, e_in.id, e_out.id
            prev = [e for e in info.incoming(e_in.src) if e.src != e_in.dst]
            nxt = [e for e in info.outgoing(e_out.dst) if e.dst != e_out.src]
            self.e_prev = prev[int(rng.integers(len(prev)))].id if prev else None
            self.e_next = nxt[int(rng.integers(len(nxt)))].id if nxt else None
            return
        raise NoFitError(f"no junction of kind {kinds} fits template {self.name}")

    def depart(self, distance_to: float, before: float | None = None) -> tuple[str, float]:
        """Start edge and position ``before`` metres before a point ``distance_to`` on e_in.

        ``before`` defaults to ``self.approach`` (the ego's start); the point is on the ego's
        route.
        """
        e_in = self.info.edges[self.e_in]
        before = self.approach if before is None else before
        if before <= distance_to - 1.0 or self.e_prev is None:
            return e_in.id, max(0.0, distance_to - before)
        prev = self.info.edges[self.e_prev]
        return prev.id, max(0.0, prev.length - (before - distance_to))

    def dist_to(self, road: str, pos: float, target: float) -> float | None:
        """Route distance from the ego at (road, pos) to point ``target`` on e_in [m]."""
        if road == self.e_in:
            return target - pos
        if road == self.e_prev:
            return self.info.edges[road].length - pos + target
        return None

    # ------------------------------------------------------------------ simulation hooks

    def setup(self, ts: Any) -> None:
        """Add the ego (and protagonists present from the start)."""
        e_in = self.info.edges[self.e_in]
        if "lead_gap" in self.params:  # the lead starts where the ego would, the ego behind it
            self._add_lead(ts)
        edge, pos = self.depart(self.obstacle_pos or e_in.length,
                                before=self.approach + self.params.get("lead_gap", 0.0))
        ts.route.add("ego_route", self.route)
        lane = "best" if self.ego_lane is None else str(self.info.edges[edge].first_lane)
        ts.vehicle.add(EGO, "ego_route", typeID="ego", departPos=f"{pos:.2f}", departSpeed="max",
                       departLane=lane)
        ts.vehicle.setColor(EGO, (200, 30, 30, 255))
        if self.name == "red_light":
            self._hold_red(ts)
        elif self.name == "parked_vehicle" and not self.params.get("deviate"):
            self._park(ts)
        elif self.name == "congestion":
            self._queue(ts)

    def on_step(self, ts: Any, step: int, road: str, pos: float) -> None:
        """Fire the trigger when the ego comes within the trigger distance of J.

        The Deviate variant of ``parked_vehicle`` parks its car on the ego's lane, ahead of it,
        when the ego enters the multi-lane approach edge.
        """
        if self.trigger_step >= 0:
            return
        if self.params.get("deviate"):
            e_in = self.info.edges[self.e_in]
            if road == self.e_in:
                self.trigger_step = step
                ahead = pos + float(self.rng.uniform(40.0, 55.0))
                if ahead < e_in.length - 12.0:
                    self.obstacle_pos = ahead
                    self._park(ts, lane=int(ts.vehicle.getLaneIndex(EGO)))
            return
        if self.name not in ("crossing_pedestrian", "crossing_vehicle"):
            return
        if "lead_gap" in self.params and LEAD in ts.vehicle.getIDList():
            road, pos = ts.vehicle.getRoadID(LEAD), ts.vehicle.getLanePosition(LEAD)
        d = self.dist_to(road, pos, self.info.edges[self.e_in].length)
        if d is None or d > self.params["trigger"]:
            return
        self.trigger_step = step
        if self.name == "crossing_pedestrian":
            self._spawn_pedestrians(ts)
        else:
            self._spawn_foes(ts)

    def key_ready(self, road: str, pos: float, junction_road: bool) -> bool:
        """May a slow ego at (road, pos) be the key frame of this template?"""
        if self.name == "go":
            return False
        if self.name in ("crossing_pedestrian", "crossing_vehicle") and self.trigger_step < 0:
            return False
        if self.name in ("parked_vehicle", "congestion"):  # the caller checks the leader
            return road in self.route
        target = self.info.edges[self.e_in].length
        d = self.dist_to(road, pos, target)
        if junction_road:
            return self.name in ("crossing_vehicle", "crossing_pedestrian")
        limit = KEY_RANGE.get(self.name, DEFAULT_KEY_RANGE)
        return d is not None and -2.0 <= d <= limit

    # ------------------------------------------------------------------ protagonists

    def _add_lead(self, ts: Any) -> None:
        """A car ``lead_gap`` metres ahead of the ego on its route.

        It is not a protagonist: whether it or the crossing traffic holds the ego is for the
        counterfactual search to say.
        """
        edge, pos = self.depart(self.info.edges[self.e_in].length)
        route = self.route
        ts.route.add("lead_route", route[route.index(edge):])
        ts.vehicle.add(LEAD, "lead_route", typeID="car", departPos=f"{pos:.2f}",
                       departSpeed="max", departLane="best")
        ts.vehicle.setColor(LEAD, (*random_color(self.rng), 255))

    def _hold_red(self, ts: Any) -> None:
        tls = self.junction
        lanes = {f"{self.e_in}_{k}" for k in range(8)}
        links = ts.trafficlight.getControlledLinks(tls)
        mine = [i for i, group in enumerate(links) for (a, b, _) in group
                if a in lanes and b.startswith(self.e_out + "_")]
        logic = ts.trafficlight.getAllProgramLogics(tls)[0]
        for idx, phase in enumerate(logic.phases):
            if mine and all(phase.state[i] in "rs" for i in mine) and "G" in phase.state:
                ts.trafficlight.setPhase(tls, idx)
                ts.trafficlight.setPhaseDuration(tls, 1000.0)
                return
        raise NoFitError(f"traffic light {tls} has no phase red for the ego")

    def _park(self, ts: Any, lane: int | None = None) -> None:
        e_in = self.info.edges[self.e_in]
        cls = "truck" if self.rng.random() < 0.3 else "car"
        ts.route.add("parked_route", [self.e_in])
        if lane is None:  # the rightmost lane that leads to the ego's exit: the ego needs it
            lanes = [k for k in range(e_in.first_lane, e_in.first_lane + e_in.lanes)
                     if any(link[0].startswith(self.e_out + "_")
                            for link in ts.lane.getLinks(f"{self.e_in}_{k}"))]
            lane = lanes[0] if lanes else e_in.first_lane
        ts.vehicle.add("parked", "parked_route", typeID=cls, departPos=f"{self.obstacle_pos:.2f}",
                       departSpeed="0", departLane=str(lane))
        ts.vehicle.setStop("parked", self.e_in, pos=min(e_in.length - 0.5, self.obstacle_pos + 0.5),
                           laneIndex=lane, duration=3600.0)
        ts.vehicle.setColor("parked", (*random_color(self.rng), 255))
        self.protagonists.append("parked")

    def _queue(self, ts: Any) -> None:
        e_in = self.info.edges[self.e_in]
        n, slow = int(self.params["queue"]), float(self.params["slow"])
        ts.route.add("queue_route", [self.e_in])  # any lane may hold a queue; it ends on e_in
        for lane in range(e_in.lanes):
            for k in range(n if lane == 0 else max(1, n - 1)):
                vid = f"queue{lane}_{k}"
                pos = self.obstacle_pos + k * float(self.rng.uniform(7.0, 9.5))
                if pos > e_in.length - 3.0:
                    break
                typ = "car" if self.rng.random() < 0.8 else "truck"
                ts.vehicle.add(vid, "queue_route", typeID=typ,
                               departPos=f"{pos:.2f}", departSpeed=f"{slow:.2f}",
                               departLane=str(e_in.first_lane + lane))
                ts.vehicle.setMaxSpeed(vid, slow)
                ts.vehicle.setColor(vid, (*random_color(self.rng), 255))
                self.protagonists.append(vid)

    def _spawn_pedestrians(self, ts: Any) -> None:
        rev = self.info.reverse(self.e_in)
        e_in = self.info.edges[self.e_in]
        for k in range(int(self.params["persons"])):
            pid = f"crosser{k}"
            if rev is not None and self.rng.random() < 0.4:
                ts.person.add(pid, rev, pos=1.0 + 0.6 * k, typeID="ped")
                ts.person.appendWalkingStage(pid, [rev, self.e_in],
                                             arrivalPos=max(1.0, e_in.length - 12.0))
            else:
                ts.person.add(pid, self.e_in, pos=e_in.length - 1.0 - 0.6 * k, typeID="ped")
                ts.person.appendWalkingStage(pid, [self.e_in, rev or self.e_out], arrivalPos=8.0)
            ts.person.setColor(pid, (*random_color(self.rng), 255))
            self.protagonists.append(pid)

    def _spawn_foes(self, ts: Any) -> None:
        f_in, f_out = self.params["foe_in"], self.params["foe_out"]
        e = self.info.edges[f_in]
        ts.route.add("foe_route", [f_in, f_out])
        lead = float(self.params["foe_lead"])
        for k in range(int(self.params["foes"])):
            vid = f"foe{k}"
            pos = e.length - e.speed * lead - k * float(self.rng.uniform(14.0, 22.0))
            if pos < 0:
                break
            typ = str(self.rng.choice(["car", "car", "car", "truck", "bus", "motorcycle"]))
            ts.vehicle.add(vid, "foe_route", typeID=typ, departPos=f"{pos:.2f}", departSpeed="max",
                           departLane="best")
            ts.vehicle.setColor(vid, (*random_color(self.rng), 255))
            self.protagonists.append(vid)


def _is_minor_with_major_through(info: NetInfo, e: EdgeInfo, node: str) -> bool:
    return any(o.priority > e.priority for o in info.incoming(node))


def plan(name: str, info: NetInfo, rng: np.random.Generator, queued_lead: float = 0.0
         ) -> Scenario:
    """Plan template ``name`` on network ``info``.

    With probability ``queued_lead`` a ``crossing_vehicle`` scenario gets a car 10-20 m ahead
    of the ego on its route, which reaches the junction first (no draw is made at 0, so the
    clips of a run without it stay as they were).

    Raises:
        NoFitError: when the network has no junction for it.
    """
    sc = Scenario(name, info, rng)
    sc.approach = float(rng.uniform(85.0, 110.0))
    if name == "crossing_vehicle":
        sc.pick_route(("priority",), lambda e, n: _is_minor_with_major_through(info, e, n))
        ins = [o for o in info.incoming(sc.junction) if o.priority > info.edges[sc.e_in].priority]
        pairs = [(f, o) for f in ins for o in info.outgoing(sc.junction)
                 if o.dst != f.src and abs(turn_angle(f, o)) < math.radians(30)]
        if not pairs:
            raise NoFitError("no straight way through the junction for the foe")
        f_in, out = pairs[int(rng.integers(len(pairs)))]
        outs = [out]
        lead = float(rng.uniform(3.0, 4.0))  # ego's nominal time from the trigger to J [s]
        sc.params.update(foe_in=f_in.id, foe_out=outs[0].id, foes=int(rng.choice([1, 1, 2, 3])),
                         foe_lead=lead + float(rng.uniform(0.0, 1.0)),
                         trigger=info.edges[sc.e_in].speed * lead)
        if queued_lead > 0 and rng.random() < queued_lead:
            sc.params["lead_gap"] = float(rng.uniform(10.0, 20.0))
    elif name == "crossing_pedestrian":
        sc.pick_route(("priority", "traffic_light"),
                      lambda e, n: info.node_type[n] == "priority"
                      and e.id in info.crossed.get(n, ()))
        sc.params["persons"] = int(rng.choice([1, 1, 1, 2, 3]))
        sc.params["trigger"] = info.edges[sc.e_in].speed * float(rng.uniform(3.0, 4.5))
    elif name == "parked_vehicle":  # not before a light: its red would hide the parked car
        kinds: tuple[str, ...] = ("allway_stop", "priority", "priority_stop")
        wide = [n for k in kinds for n in info.junctions(k)
                if any(e.lanes >= 2 and e.length > 70.0 for e in info.incoming(n))]
        if wide and rng.random() < 0.5:  # Deviate: a car parked on the lane ahead of the ego
            sc.params["deviate"] = True
            sc.pick_route(kinds, lambda e, n: e.lanes >= 2 and e.length > 70.0)
            sc.approach = info.edges[sc.e_in].length + float(rng.uniform(50.0, 70.0))
        else:  # Stop: parked on the lane the ego needs, before the junction
            sc.pick_route(kinds, lambda e, n: e.length > 45.0)
            e_in = info.edges[sc.e_in]
            sc.obstacle_pos = max(10.0, e_in.length - float(rng.uniform(15.0, 30.0)))
    elif name == "congestion":
        sc.pick_route(("allway_stop", "priority", "priority_stop"), lambda e, n: e.length > 45.0)
        e_in = info.edges[sc.e_in]
        sc.obstacle_pos = float(rng.uniform(0.2, 0.45)) * e_in.length
        sc.params.update(queue=int(rng.choice([1, 1, 2, 3, 4])), slow=float(rng.uniform(0.3, 1.5)))
    elif name == "sign":
        sc.pick_route(("allway_stop", "priority_stop"),
                      lambda e, n: info.node_type[n] == "allway_stop"
                      or _is_minor_with_major_through(info, e, n))
    elif name == "red_light":
        sc.pick_route(("traffic_light",))
    elif name == "go":
        kinds = tuple(sorted(set(info.node_type.values())))
        sc.pick_route(kinds)
        sc.params["empty"] = bool(rng.random() < 0.3)
        sc.approach = float(rng.uniform(20.0, 130.0))
    else:
        raise ValueError(f"unknown scenario template {name!r}")
    return sc
