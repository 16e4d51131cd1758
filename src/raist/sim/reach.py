"""How soon a template's key frame can still come: lets a search that cannot succeed stop early.

A search (``raist.sim.episode.search``) runs the world until the template's key frame or
``max_frames``. Most searches that find nothing hold the ego far from the template's junction J
(queued behind a long red light upstream, for instance) or let it pass J without a reason to
stop. For the templates whose key frame needs the ego near J (``sign``, ``red_light``, and the
crossing templates before their trigger), a lower bound on the frame at which the ego can first
be there tells early that no key frame can come by ``max_frames``; the search then gives its
answer (none) at once, the same answer it would give at the end.

The bound lets the ego accelerate at its type's ``accel`` up to ``vmax`` (its type's top speed,
capped by the highest speed limit of the network: the ego's speed factor is 1) and moves it,
as SUMO's default Euler update does, by the new speed times the step length. Distances are the
template's route distances to J (``Scenario.dist_to``), which never shrink faster than the ego
drives. A halted ego whose way to J is closed by a red signal first waits for its green: the
signal's fixed-time program says when that comes (``signal_wait``).
"""

from __future__ import annotations

import math
from typing import Any

from raist.sim.scenarios import EGO, KEY_RANGE, Scenario

#: Templates whose key frame needs their trigger first (then any junction or J's approach).
CROSSING_TEMPLATES = ("crossing_pedestrian", "crossing_vehicle")


def steps_to_cover(distance: float, speed: float, accel: float, vmax: float, dt: float,
                   limit: int) -> int:
    """Fewest SUMO steps in which a vehicle can drive ``distance`` [m].

    Args:
        distance: distance to drive [m].
        speed: speed now [m/s].
        accel: highest acceleration [m/s^2].
        vmax: highest speed [m/s].
        dt: step length [s].
        limit: stop counting after this many steps (the answer is then ``limit + 1``).
    """
    x, v, n = 0.0, speed, 0
    while x < distance and n <= limit:
        v = min(v + accel * dt, vmax)
        x += v * dt
        n += 1
    return n


#: Signal states that hold a vehicle at the stop line (SUMO: red, red-yellow).
CLOSED = "ru"
#: An ego slower than this is asked whether a red signal holds it [m/s].
HALTED = 1.0


def signal_wait(ts: Any, tls: str, link: int, horizon: float) -> float:
    """Seconds until link ``link`` of traffic light ``tls`` is no longer red.

    Follows the light's fixed-time program from the current phase (its remaining time from
    ``getNextSwitch``); ``math.inf`` when it stays red for ``horizon`` seconds, 0 when the
    program is not a plain fixed-time cycle (then nothing is known).
    """
    tl = ts.trafficlight
    if tl.getRedYellowGreenState(tls)[link] not in CLOSED:
        return 0.0
    program = tl.getProgram(tls)
    logic = next((lg for lg in tl.getAllProgramLogics(tls) if lg.programID == program), None)
    if logic is None or logic.type != 0 or any(ph.next for ph in logic.phases):
        return 0.0  # actuated or with explicit successors: no prediction
    now = ts.simulation.getTime()
    t, i, phases = tl.getNextSwitch(tls), tl.getPhase(tls), logic.phases
    while t - now <= horizon:
        i = (i + 1) % len(phases)
        if phases[i].state[link] not in CLOSED:
            return t - now
        t += phases[i].duration
    return math.inf


class KeyReach:
    """Tells, frame by frame, whether the template's key frame can still come in time.

    Args:
        sc: the planned scenario.
        accel: the ego's highest acceleration [m/s^2].
        vmax: the ego's highest speed on this network [m/s].
        dt: SUMO step length [s].
        steps_per_frame: SUMO steps per recorded frame.
        ts: libsumo, to ask a halted ego's signals (None: kinematics alone).
        decel: the ego's normal deceleration [m/s^2] (it stops for a red signal it can
            stop for at this rate).
    """

    def __init__(self, sc: Scenario, accel: float, vmax: float, dt: float,
                 steps_per_frame: int, ts: Any = None, decel: float = 4.5) -> None:
        self.sc, self.accel, self.vmax, self.dt = sc, accel, vmax, dt
        self.spf, self.ts, self.decel = steps_per_frame, ts, decel
        self._links: dict[str, Any] = {}  # controlled links per traffic light
        self.reached_in = False  # the ego has been on J's approach edge e_in
        route = sc.route
        after = route[route.index(sc.e_in) + 1:]
        # a route that comes back to e_in or e_prev could make J's approach a key place again
        self.revisits = sc.e_in in after or (sc.e_prev is not None and sc.e_prev in after)

    def hopeless(self, frame: int, road: str, pos: float, speed: float, max_frames: int) -> bool:
        """True when no frame after ``frame`` up to ``max_frames`` can be a key frame.

        Call once per frame, in order (it follows whether the ego has passed e_in).
        """
        sc = self.sc
        if road == sc.e_in:
            self.reached_in = True
        crossing = sc.name in CROSSING_TEMPLATES
        if self.revisits or not (crossing or sc.name in KEY_RANGE):
            return False
        if crossing and sc.trigger_step >= 0:
            # key frames in any junction or near J, but none on the route's last edge
            return road == sc.route[-1]
        thr = float(sc.params["trigger"]) if crossing else KEY_RANGE[sc.name]
        target = sc.info.edges[sc.e_in].length
        d = sc.dist_to(road, pos, target)
        if d is None:
            if self.reached_in:  # past e_in: J's approach (and the trigger) never comes again
                return True
            d = target  # between e_prev and e_in: at least all of e_in is ahead
        limit = (max_frames - frame) * self.spf
        steps = steps_to_cover(d - thr, speed, self.accel, self.vmax, self.dt, limit)
        if frame + math.ceil(steps / self.spf) > max_frames:
            return True
        if self.ts is None or speed >= HALTED:
            return False
        steps = max(steps, self._signal_steps(road, d - thr, speed, limit))
        return frame + math.ceil(steps / self.spf) > max_frames

    def _signal_steps(self, road: str, distance: float, speed: float, limit: int) -> int:
        """Fewest steps to drive ``distance`` [m] past the red signal ending the edge ``road``.

        0 when no such signal holds the ego. The ego may take any lane of ``road`` that leads
        to its next route edge: the wait is the shortest over those lanes' signal links.
        """
        route = self.sc.route
        if road not in route or route.index(road) + 1 >= len(route):
            return 0
        nxt = route[route.index(road) + 1]
        signals = self.ts.vehicle.getNextTLS(EGO)
        if not signals:
            return 0
        tls, _, gap, _ = signals[0]
        if gap >= distance or speed * speed / (2.0 * self.decel) >= gap:
            return 0  # beyond the key place (SUMO's gap also counts junction lanes), or it
            # may be unable to stop for it
        if tls not in self._links:
            self._links[tls] = self.ts.trafficlight.getControlledLinks(tls)
        ways = {i for i, group in enumerate(self._links[tls]) for a, b, _ in group
                if a.rsplit("_", 1)[0] == road and b.rsplit("_", 1)[0] == nxt}
        if not ways:
            return 0  # not this edge's junction
        wait = min(signal_wait(self.ts, tls, i, (limit + 1) * self.dt) for i in ways)
        if wait == 0.0:
            return 0
        if math.isinf(wait):
            return limit + 1
        # the light turns during step ceil(wait / dt) from now; count one step less, and let
        # the ego leave the line at the speed it could have reached there
        held = max(0, math.floor(wait / self.dt) - 1)
        v_line = min(self.vmax, math.sqrt(speed * speed + 2.0 * self.accel * gap))
        return held + steps_to_cover(distance - gap, v_line, self.accel, self.vmax, self.dt,
                                     limit)


__all__ = ["KeyReach", "steps_to_cover"]
