"""Counterfactual risk objects: remove agents in forked branches of the world and re-run it.

From the state at the fork frame F, each agent near the ego is removed in its own forked copy of
the simulation and the world is run to the key frame K plus a horizon. An agent is a risk object
when, without it, the ego *goes*: at or after K it reaches ``go_speed``, it still moves at the
end of the horizon and it has driven at least ``go_gain`` farther than in the unchanged world
(for a Deviate key frame: it keeps its lane and its speed). Where no single removal frees the
ego, sets are tried (the pedestrians, the crossing vehicles, growing prefixes of the queue
ahead, then everyone) and shrunk greedily to minimal sets.

Each branch also records how far every other candidate vehicle drove from F to K
(``Branch.moved``), and the episode records the same in the unchanged world
(``RiskResult.factual_moved``): a vehicle that drives farther without an agent than with it
was held by that agent (a car queued for the crossing car drives on without it), the pairwise
"who waits for whom" that node masking cannot see.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from raist.sim.config import SimConfig
from raist.sim.forking import fork_call
from raist.sim.scenarios import EGO, Scenario

if TYPE_CHECKING:
    from raist.sim.record import EgoSample, FrameRecord


@dataclass
class Branch:
    """One re-run of the world with some agents removed."""

    removed: tuple[str, ...]  # SUMO ids removed at F
    freed: bool  # the ego goes without them
    max_speed: float  # ego's highest speed in the branch [m/s]
    gain: float  # extra distance driven versus the unchanged world, at the last frame run [m]
    frames: int  # frames run after F
    moved: dict[str, float] = field(default_factory=dict)  # SUMO id -> metres driven from F to
    # K (or to the last frame run, if earlier) by each other candidate vehicle still present


@dataclass
class RiskResult:
    """Outcome of the counterfactual search at one key frame."""

    singles: list[str] = field(default_factory=list)  # SUMO ids that alone free the ego
    groups: list[tuple[str, ...]] = field(default_factory=list)  # minimal freeing sets
    branches: list[Branch] = field(default_factory=list)  # every branch run (evidence)
    candidates: list[str] = field(default_factory=list)  # agents considered
    baseline_speed: float = 0.0  # ego's highest speed in the unchanged world after F [m/s]
    factual_moved: dict[str, float] = field(default_factory=dict)  # the same as
    # ``Branch.moved`` in the unchanged world (filled by the episode as it replays F to K)


def odometers(ts: Any, ids: list[str] | tuple[str, ...]) -> dict[str, float]:
    """Distance driven so far by each vehicle of ``ids`` [m]; persons and gone vehicles skipped."""
    present = set(ts.vehicle.getIDList())
    return {sid: float(ts.vehicle.getDistance(sid)) for sid in ids if sid in present}


def moved_since(ts: Any, start: dict[str, float]) -> dict[str, float]:
    """Metres driven since ``start`` (``odometers``) by each of its vehicles still present."""
    now = odometers(ts, list(start))
    return {sid: round(now[sid] - start[sid], 3) for sid in start if sid in now}


def _branch(ts: Any, sc: Scenario, cfg: SimConfig, removed: tuple[str, ...],
            trace: list[EgoSample], fork: int, key: int, kind: str, step: int,
            watch: tuple[str, ...] = ()) -> Branch:
    """Body of one forked branch (runs in the child).

    ``watch``: the candidates whose distance driven from F to K goes into ``Branch.moved``.
    """
    from raist.sim.episode import advance

    persons = set(ts.person.getIDList())
    for sid in removed:
        if sid in persons:
            ts.person.remove(sid)
        else:
            ts.vehicle.remove(sid)
    start = odometers(ts, [s for s in watch if s not in removed])
    moved: dict[str, float] = {}
    horizon = int(math.ceil(cfg.cf_horizon * cfg.frame_rate))
    lane0 = trace[fork].lane
    best, gain = 0.0, 0.0
    last = key if kind == "deviate" else min(len(trace) - 1, key + horizon)
    went, ego = False, None
    for k in range(fork + 1, last + 1):
        step, ego = advance(ts, sc, step, cfg.steps_per_frame)
        if k == key or (ego is None and k < key):
            moved = moved_since(ts, start)
        if ego is None:  # left the network: it certainly went
            return Branch(removed, True, best, gain, k - fork, moved)
        best = max(best, ego.speed)
        gain = ego.odometer - trace[k].odometer
        if kind == "deviate":
            if k == key:
                freed = ego.lane == lane0 and ego.speed >= cfg.go_speed
                return Branch(removed, freed, best, gain, k - fork, moved)
        elif k >= key and ego.speed >= cfg.go_speed:
            went = True
    # free: it went at or after K, is still moving at the end (not just rolling up to the
    # next halt, e.g. a stop line behind a removed leader) and got clearly farther
    freed = went and ego is not None and ego.speed >= cfg.stop_speed and gain >= cfg.go_gain
    return Branch(removed, freed, best, gain, last - fork, moved)


#: Pedestrians farther than this from the ego at F are not removal candidates [m].
PERSON_RANGE = 30.0
#: Agents farther than this that move away from the ego are not removal candidates [m].
RECEDING_RANGE = 15.0


def candidates(frame: FrameRecord, sc: Scenario, cfg: SimConfig) -> list[str]:
    """Agents near the ego at F, nearest first, plus the template's protagonists.

    Near: within ``cf_range`` (pedestrians: ``PERSON_RANGE``), not behind the ego and, beyond
    ``RECEDING_RANGE``, not moving away from it (their distance to the ego not growing).
    """
    ego = frame.ego
    c, s = math.cos(ego.heading), math.sin(ego.heading)
    scored = []
    for a in frame.agents:
        dx, dy = a.x - ego.x, a.y - ego.y
        d = math.hypot(dx, dy)
        ahead = dx * c + dy * s
        rvx = a.speed * math.cos(a.heading) - ego.speed * c
        rvy = a.speed * math.sin(a.heading) - ego.speed * s
        receding = d > RECEDING_RANGE and (dx * rvx + dy * rvy) / max(d, 1e-6) > 0.5
        near = d <= (PERSON_RANGE if a.person else cfg.cf_range)
        if a.sid in sc.protagonists or (near and ahead > -3.0 and not receding):
            scored.append((0 if a.sid in sc.protagonists else 1, d, a.sid))
    scored.sort()
    return [sid for _, _, sid in scored[: cfg.cf_max_candidates]]


def _queue_ahead(frame: FrameRecord, ids: list[str]) -> list[str]:
    """Vehicles among ``ids`` heading like the ego and ahead of it, nearest first."""
    ego = frame.ego
    c, s = math.cos(ego.heading), math.sin(ego.heading)
    out = []
    for a in frame.agents:
        if a.sid not in ids or a.person:
            continue
        dx, dy = a.x - ego.x, a.y - ego.y
        dh = abs((a.heading - ego.heading + math.pi) % (2 * math.pi) - math.pi)
        if dx * c + dy * s > 0 and abs(-dx * s + dy * c) < 4.0 and dh < math.radians(35):
            out.append((dx * c + dy * s, a.sid))
    return [sid for _, sid in sorted(out)]


def identify(ts: Any, sc: Scenario, cfg: SimConfig, frame: FrameRecord, trace: list[EgoSample],
             fork: int, key: int, kind: str, step: int) -> RiskResult:
    """Run the removal branches from the current state (the fork frame F)."""
    res = RiskResult(candidates=candidates(frame, sc, cfg))
    res.baseline_speed = max(t.speed for t in trace[fork + 1:]) if len(trace) > fork + 1 else 0.0

    def run(removed: tuple[str, ...]) -> Branch:
        br = fork_call(lambda: _branch(ts, sc, cfg, removed, trace, fork, key, kind, step,
                                       tuple(res.candidates)))
        res.branches.append(br)
        return br

    for sid in res.candidates:
        if run((sid,)).freed:
            res.singles.append(sid)
    if res.singles or not res.candidates:
        return res
    persons = {a.sid for a in frame.agents if a.person}
    peds = [s for s in res.candidates if s in persons]
    queue = _queue_ahead(frame, res.candidates)
    others = [s for s in res.candidates if s not in persons and s not in queue]
    trials: list[tuple[str, ...]] = []
    if len(peds) >= 2:
        trials.append(tuple(peds))
    if len(others) >= 2:
        trials.append(tuple(others))
    trials += [tuple(queue[:n]) for n in range(2, len(queue) + 1)]
    if len(res.candidates) >= 2:
        trials.append(tuple(res.candidates))
    for group in trials:
        if not run(group).freed:
            continue
        members = list(group)
        for sid in list(members):  # greedy shrink to a minimal set
            rest = tuple(m for m in members if m != sid)
            if len(rest) >= 2 and run(rest).freed:
                members = list(rest)
        res.groups.append(tuple(members))
        break
    return res


__all__ = ["EGO", "Branch", "RiskResult", "candidates", "identify", "moved_since", "odometers"]
