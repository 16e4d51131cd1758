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
drives.
"""

from __future__ import annotations

import math

from raist.sim.scenarios import KEY_RANGE, Scenario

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


class KeyReach:
    """Tells, frame by frame, whether the template's key frame can still come in time.

    Args:
        sc: the planned scenario.
        accel: the ego's highest acceleration [m/s^2].
        vmax: the ego's highest speed on this network [m/s].
        dt: SUMO step length [s].
        steps_per_frame: SUMO steps per recorded frame.
    """

    def __init__(self, sc: Scenario, accel: float, vmax: float, dt: float,
                 steps_per_frame: int) -> None:
        self.sc, self.accel, self.vmax, self.dt = sc, accel, vmax, dt
        self.spf = steps_per_frame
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
        steps = steps_to_cover(d - thr, speed, self.accel, self.vmax, self.dt,
                               (max_frames - frame) * self.spf)
        return frame + math.ceil(steps / self.spf) > max_frames


__all__ = ["KeyReach", "steps_to_cover"]
