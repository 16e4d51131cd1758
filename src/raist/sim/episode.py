"""One SUMO episode: plan a template, find its key frame, record T frames, run counterfactuals.

The episode runs inside a forked process that owns one libsumo simulation:

1. the template and background traffic are added;
2. a forked *search* copy runs the world forward to find the key frame K (the first frame, late
   enough for a whole clip, where the template's Stop or Deviate happens) and records the ego's
   unchanged future up to K + horizon (the counterfactual baseline);
3. the main copy replays the identical world, records frames K - T + 1 .. K and, at the fork
   frame F (before the ego's decision), forks one branch per removal of a nearby agent.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from raist.data.vocab import STIMULI
from raist.sim import counterfactual
from raist.sim.config import SimConfig
from raist.sim.forking import fork_call
from raist.sim.netinfo import NetInfo
from raist.sim.reach import KeyReach
from raist.sim.record import (
    EgoSample,
    FrameRecord,
    SignalHeads,
    ego_sample,
    record_agents,
    record_lights,
)
from raist.sim.scenarios import EGO, Scenario, plan
from raist.sim.traffic import EGO_CLASS, VEHICLE_CLASSES, add_background


@dataclass
class Episode:
    """A recorded, counterfactually labelled episode."""

    scenario: Scenario
    key_kind: str  # "stop", "deviate" or "go"
    frames: list[FrameRecord]  # the clip's T frames
    search_trace: list[EgoSample]  # ego from frame 0 to K + horizon, unchanged world
    key: int  # K, absolute frame index
    fork: int  # F, absolute frame index
    risk: counterfactual.RiskResult | None
    next_tls: tuple[str, float, str] | None  # (tls id, distance [m], state) ahead at K
    meta: dict[str, Any] = field(default_factory=dict)


def start_sumo(net: str, types: str, cfg: SimConfig, seed: int) -> Any:
    """Start libsumo on ``net`` (with SUMO's random seed ``seed``) and return the module."""
    import libsumo as ts

    ts.start([
        "sumo", "-n", net, "--additional-files", types,
        "--step-length", f"{cfg.step_length}", "--seed", str(seed % 2**31),
        "--no-step-log", "--no-warnings", "--time-to-teleport", "-1",
        "--lanechange.duration", "1.5", "--collision.action", "none",
    ])
    return ts


def warm_up(ts: Any, info: NetInfo) -> None:
    """Build the parts SUMO makes on first use (routers, pedestrian model) in a started SUMO.

    Every attempt runs in a forked copy of the started simulation; what each copy would build
    for itself (and throw away) is built once here and shared with the copies instead. Only
    queries are made, so the simulation state is what ``start_sumo`` left.
    """
    edges = sorted(info.edges)
    for type_id in (*(c.type_id for c in VEHICLE_CLASSES), EGO_CLASS.type_id):
        with contextlib.suppress(Exception):  # libsumo raises TraCIException: no route
            ts.simulation.findRoute(edges[0], edges[-1], vType=type_id)
    ts.person.getIDList()  # creates the person control and its pedestrian model
    info.edge_table  # noqa: B018 - computed here, once, instead of in every forked attempt


def advance(ts: Any, sc: Scenario, step: int, steps: int) -> tuple[int, EgoSample | None]:
    """Run ``steps`` SUMO steps with the template's trigger hook; return the step and the ego."""
    ego = None
    for _ in range(steps):
        ts.simulationStep()
        step += 1
        ego = ego_sample(ts)
        if ego is None:
            return step, None
        sc.on_step(ts, step, ego.road, ego.pos)
    return step, ego


def _key_condition(sc: Scenario, cfg: SimConfig, prev: EgoSample | None, ego: EgoSample,
                   ts: Any) -> str | None:
    """'stop' / 'deviate' when this frame may be a key frame of the template."""
    if (sc.name == "parked_vehicle" and prev is not None and prev.road == ego.road == sc.e_in
            and prev.lane != ego.lane and sc.obstacle_pos - ego.pos > -3.0):
        return "deviate"
    if ego.speed >= cfg.stop_speed or not sc.key_ready(ego.road, ego.pos,
                                                         ego.road.startswith(":")):
        return None
    if sc.name in ("parked_vehicle", "congestion") and not _held_by(ts, sc.protagonists):
        return None  # held by a junction or something else, not by the obstacle
    return "stop"


def _held_by(ts: Any, protagonists: list[str], reach: float = 45.0) -> bool:
    """Is the ego queued (directly or behind up to three others) behind a protagonist?"""
    vid, total = EGO, 0.0
    for _ in range(4):
        leader = ts.vehicle.getLeader(vid, reach)
        if not leader:
            return False
        total += max(0.0, leader[1])
        if total > reach:
            return False
        if leader[0] in protagonists:
            return True
        vid = leader[0]
    return False


def search(ts: Any, sc: Scenario, cfg: SimConfig, go_key: int, max_frames: int,
           early_stop: bool = True) -> tuple[int, str, list[EgoSample], int] | None:
    """Run the world forward: key frame, its kind, the ego trace to K + horizon, trigger step.

    With ``early_stop`` the search gives up as soon as no key frame can come by ``max_frames``
    (``raist.sim.reach``); the answer is the same as without it.
    """
    T, spf = cfg.num_frames, cfg.steps_per_frame
    horizon = int(math.ceil(cfg.cf_horizon * cfg.frame_rate))
    vmax = min(EGO_CLASS.max_speed, max(e.speed for e in sc.info.edges.values()))
    ego_type = EGO_CLASS.type_id
    reach = KeyReach(sc, float(ts.vehicletype.getAccel(ego_type)), vmax, cfg.step_length, spf,
                     ts, float(ts.vehicletype.getDecel(ego_type)))
    trace: list[EgoSample] = []
    step, key, kind = 0, -1, "go"
    run = 0
    for k in range(max_frames + horizon):
        step, ego = advance(ts, sc, step, spf)
        if ego is None:
            if key < 0:
                return None
            trace.append(trace[-1])
            continue
        trace.append(ego)
        if key >= 0:
            if k >= key + horizon:
                break
            continue
        if sc.name == "go":
            if k == go_key:
                if ego.speed < cfg.stop_speed:
                    return None
                key = k
            continue
        cond = _key_condition(sc, cfg, trace[-2] if k else None, ego, ts)
        run = run + 1 if cond == "stop" else 0
        if cond == "deviate" and k >= T - 1:
            key, kind = k, "deviate"
        elif cond == "stop" and k >= T - 1 and (run >= 2 or sc.name == "sign"):
            key, kind = k, "stop"
        elif k >= max_frames or (
                early_stop and reach.hopeless(k, ego.road, ego.pos, ego.speed, max_frames)):
            return None
    if key < 0 or len(trace) < key + horizon + 1:
        return None
    return key, kind, trace, sc.trigger_step


def fork_frame(trace: list[EgoSample], key: int, start: int, trigger_frame: int) -> int:
    """F: one frame before the ego starts braking for the key frame (at least the clip start)."""
    k = key
    while k > start and trace[k - 1].speed > trace[k].speed + 0.05:
        k -= 1
    return int(min(max(k - 1, start, trigger_frame + 1), key - 1))


def prepare(ts: Any, info: NetInfo, name: str, cfg: SimConfig, seed: int) -> tuple[Scenario, int]:
    """Plan template ``name`` and add it and the background to the world (at time 0).

    Returns:
        The scenario and the key frame a Go clip would end at.

    Raises:
        NoFitError: when the network has no place for the template.
    """
    rng = np.random.default_rng(seed)
    sc = plan(name, info, rng, queued_lead=cfg.queued_lead)
    sc.setup(ts)
    if not sc.params.get("empty"):
        near = info.node_xy[sc.junction] if cfg.background_near else None
        add_background(ts, info, rng, cfg.background_vehicles, cfg.background_persons, near)
    T = cfg.num_frames
    return sc, int(rng.integers(T - 1, T + 25))


def run_episode(ts: Any, info: NetInfo, name: str, cfg: SimConfig, seed: int,
                signals: SignalHeads | None = None) -> Episode | None:
    """Simulate one clip of template ``name``; None when the template did not happen.

    Args:
        ts: libsumo, started on ``info``'s network (``start_sumo``) and not yet stepped. The
            episode changes its simulation: call this in a forked copy to reuse a started SUMO.
        info: the network.
        name: scenario template.
        cfg: settings.
        seed: seed of the template's and the background's random choices.
        signals: the network's signal heads (``raist.sim.record.signal_heads``, made once per
            network); None = read them from SUMO as the episode meets them.

    Raises:
        NoFitError: when the network has no place for the template.
    """
    sc, go_key = prepare(ts, info, name, cfg, seed)
    T, spf = cfg.num_frames, cfg.steps_per_frame
    table = signals if signals is not None else SignalHeads({}, {})
    if sc.name == "go":  # the key frame is known: no search, one pass records the clip
        return _go_episode(ts, sc, cfg, go_key, table)
    found = fork_call(lambda: search(ts, sc, cfg, go_key, max_frames=T + 50))
    if found is None:
        return None
    key, kind, trace, trigger_step = found
    start = key - T + 1
    trigger_frame = (trigger_step - 1) // spf if trigger_step >= 0 else -1
    fork = fork_frame(trace, key, start, trigger_frame) if kind != "go" else key
    frames: list[FrameRecord] = []
    step, risk, next_tls = 0, None, None
    odo_at_fork: dict[str, float] = {}
    for k in range(key + 1):
        step, ego = advance(ts, sc, step, spf)
        if ego is None:
            return None
        if k >= start:
            frames.append(FrameRecord(ego, record_agents(ts, ego, cfg.track_range),
                                      record_lights(ts, ego, table)))
        if k == fork and kind != "go":
            risk = counterfactual.identify(ts, sc, cfg, frames[-1], trace, fork, key, kind, step)
            odo_at_fork = counterfactual.odometers(ts, risk.candidates)
        if k == key:
            if risk is not None:
                risk.factual_moved = counterfactual.moved_since(ts, odo_at_fork)
            nxt = ts.vehicle.getNextTLS(EGO)
            if nxt:
                next_tls = (nxt[0][0], float(nxt[0][2]), str(nxt[0][3]).lower())
    return Episode(sc, kind, frames, trace, key, fork, risk, next_tls)


def _go_episode(ts: Any, sc: Scenario, cfg: SimConfig, key: int, table: SignalHeads
                ) -> Episode | None:
    """A Go clip ending at ``key`` in one pass: what ``search`` and the replay would record.

    None when the ego leaves the network by the key frame or is slower than ``stop_speed``
    there (the search's conditions). The trace runs on to ``key`` + horizon like the search's.
    """
    T, spf = cfg.num_frames, cfg.steps_per_frame
    horizon = int(math.ceil(cfg.cf_horizon * cfg.frame_rate))
    trace: list[EgoSample] = []
    frames: list[FrameRecord] = []
    step, next_tls = 0, None
    for k in range(key + horizon + 1):
        step, ego = advance(ts, sc, step, spf)
        if ego is None:
            if k <= key:
                return None
            trace.extend(trace[-1:] * (key + horizon + 1 - len(trace)))
            break
        trace.append(ego)
        if k > key:
            continue
        if k >= key - T + 1:
            frames.append(FrameRecord(ego, record_agents(ts, ego, cfg.track_range),
                                      record_lights(ts, ego, table)))
        if k == key:
            if ego.speed < cfg.stop_speed:
                return None
            nxt = ts.vehicle.getNextTLS(EGO)
            if nxt:
                next_tls = (nxt[0][0], float(nxt[0][2]), str(nxt[0][3]).lower())
    return Episode(sc, "go", frames, trace, key, key, None, next_tls)


def stimulus(ep: Episode, cfg: SimConfig) -> np.ndarray:
    """Per-frame stimulus indices: stop below the stop speed, deviate around a lane change."""
    stim = np.zeros(len(ep.frames), np.int64)
    for t, fr in enumerate(ep.frames):
        if fr.ego.speed < cfg.stop_speed:
            stim[t] = STIMULI.index("stop")
    if ep.key_kind == "deviate":
        stim[max(0, len(stim) - 3):] = STIMULI.index("deviate")
    return stim
