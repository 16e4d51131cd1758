"""The early end of hopeless searches: its kinematic bound, and searches that end the same."""

from __future__ import annotations

import math
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from raist.sim.config import SimConfig
from raist.sim.episode import prepare, search, start_sumo
from raist.sim.forking import ForkError, fork_call
from raist.sim.netinfo import EdgeInfo, NetInfo
from raist.sim.network import NetworkSpec, build_network
from raist.sim.reach import KeyReach, signal_wait, steps_to_cover
from raist.sim.scenarios import Scenario


def test_steps_to_cover_follows_the_euler_update() -> None:
    assert steps_to_cover(0.0, 3.0, 2.0, 10.0, 1.0, 100) == 0
    # at top speed: 5 m per half-second step
    assert steps_to_cover(10.0, 10.0, 2.0, 10.0, 0.5, 100) == 2
    assert steps_to_cover(10.1, 10.0, 2.0, 10.0, 0.5, 100) == 3
    # from rest, accel 2, dt 1: speeds 2, 4, 6 -> positions 2, 6, 12
    assert steps_to_cover(6.0, 0.0, 2.0, 100.0, 1.0, 100) == 2
    assert steps_to_cover(6.5, 0.0, 2.0, 100.0, 1.0, 100) == 3
    # capped at 3 m/s: 2, 5, 8, 11
    assert steps_to_cover(10.0, 0.0, 2.0, 3.0, 1.0, 100) == 4
    assert steps_to_cover(1e9, 0.0, 2.0, 3.0, 1.0, 5) == 6  # stops counting past the limit


def _line_net() -> NetInfo:
    """Four 100 m edges in a row: a -> b -> c -> d (nodes n0 .. n4)."""
    edges = {e: EdgeInfo(e, f"n{i}", f"n{i + 1}", 100.0, 1, 0, 1, 10.0, 0.0, 0.0)
             for i, e in enumerate("abcd")}
    return NetInfo("", edges, dict.fromkeys(("n0", "n1", "n2", "n3", "n4"), "priority"),
                   {f"n{i}": (100.0 * i, 0.0) for i in range(5)}, {})


def _reach(name: str, **params: Any) -> tuple[Scenario, KeyReach]:
    sc = Scenario(name, _line_net(), np.random.default_rng(0), junction="n2", e_prev="a",
                  e_in="b", e_out="c", e_next="d", params=dict(params))
    return sc, KeyReach(sc, accel=2.0, vmax=10.0, dt=1.0, steps_per_frame=1)


def test_sign_is_hopeless_only_when_the_stop_line_is_out_of_reach() -> None:
    # on a at 0 m, stopped: 200 m to J, the sign's key range is the last 12 m -> 188 m to go;
    # from rest at accel 2 and top speed 10 (dt 1): 2, 6, 12, 20, 30, then 10 m a step -> 21
    assert steps_to_cover(188.0, 0.0, 2.0, 10.0, 1.0, 100) == 21
    sc, reach = _reach("sign")
    assert not reach.hopeless(49, "a", 0.0, 0.0, max_frames=70)  # 49 + 21 = 70: still in time
    assert reach.hopeless(50, "a", 0.0, 0.0, max_frames=70)
    # between a and b (inside junction n1): all of b is still ahead (88 m -> 11 steps)
    assert not reach.hopeless(59, ":n1_0", 1.0, 0.0, max_frames=70)
    assert reach.hopeless(60, ":n1_0", 1.0, 0.0, max_frames=70)
    # on b, 12 m before J: a key frame may come now
    assert not reach.hopeless(69, "b", 88.0, 0.0, max_frames=70)
    # past b: the sign is behind the ego
    assert reach.hopeless(20, ":n2_0", 1.0, 5.0, max_frames=70)
    assert reach.hopeless(20, "c", 1.0, 5.0, max_frames=70)


def test_crossing_waits_for_its_trigger_then_for_the_last_edge() -> None:
    sc, reach = _reach("crossing_vehicle", trigger=40.0)
    # 160 m to the trigger point from rest: 18 steps (30 m after 5, then 10 a step)
    assert steps_to_cover(160.0, 0.0, 2.0, 10.0, 1.0, 100) == 18
    assert not reach.hopeless(52, "a", 0.0, 0.0, max_frames=70)
    assert reach.hopeless(53, "a", 0.0, 0.0, max_frames=70)
    assert not reach.hopeless(10, "b", 70.0, 8.0, max_frames=70)
    sc.trigger_step = 40  # fired: a stop in any junction ahead may be the key frame
    assert not reach.hopeless(60, "b", 95.0, 0.0, max_frames=70)
    assert not reach.hopeless(60, "c", 50.0, 0.0, max_frames=70)
    assert reach.hopeless(60, "d", 1.0, 8.0, max_frames=70)


def test_untriggered_crossing_past_its_junction_is_hopeless() -> None:
    sc, reach = _reach("crossing_pedestrian", trigger=30.0)
    assert not reach.hopeless(5, "b", 90.0, 10.0, max_frames=70)
    assert reach.hopeless(6, "c", 2.0, 10.0, max_frames=70)


@pytest.mark.parametrize("name", ["parked_vehicle", "congestion", "go"])
def test_templates_with_key_frames_anywhere_never_stop_early(name: str) -> None:
    _, reach = _reach(name)
    assert not reach.hopeless(69, "a", 0.0, 0.0, max_frames=70)


def test_a_route_back_to_the_approach_never_stops_early() -> None:
    sc = Scenario("sign", _line_net(), np.random.default_rng(0), junction="n2", e_prev="a",
                  e_in="b", e_out="c", e_next="a")
    reach = KeyReach(sc, accel=2.0, vmax=10.0, dt=1.0, steps_per_frame=1)
    assert not reach.hopeless(69, "a", 0.0, 0.0, max_frames=70)
    assert not reach.hopeless(20, "c", 1.0, 5.0, max_frames=70)


def test_searches_that_stop_early_give_the_full_answer(net_dir: Path, types: str) -> None:
    """Same answer with and without the early end, on templates that often find nothing.

    On this network the ego often waits at a long red light before the template's junction.
    """
    info = NetInfo.load(build_network(NetworkSpec("arterial", 0), net_dir))
    cfg = SimConfig()
    T = cfg.num_frames
    ts = start_sumo(info.path, types, cfg, 5)

    def run(name: str, seed: int, early: bool) -> tuple[Any, float]:
        sc, go_key = prepare(ts, info, name, cfg, seed)
        found = search(ts, sc, cfg, go_key, T + 50, early_stop=early)
        return found, ts.simulation.getTime()

    shorter = 0
    try:
        for name in ("sign", "red_light", "crossing_vehicle", "crossing_pedestrian"):
            for seed in range(5):
                try:
                    full, t_full = fork_call(partial(run, name, seed, False))
                except ForkError as err:  # a template with no place on this network
                    assert "NoFitError" in str(err), err
                    continue
                early, t_early = fork_call(partial(run, name, seed, True))
                assert early == full, (name, seed)
                assert t_early <= t_full
                shorter += t_early < t_full
    finally:
        ts.close()
    assert shorter >= 3  # the early end happened


def test_signal_wait_is_when_the_light_turns(net_dir: Path, types: str) -> None:
    """The predicted wait of every red link equals the time SUMO's light takes to open it."""
    info = NetInfo.load(build_network(NetworkSpec("arterial", 0), net_dir))
    cfg = SimConfig()
    ts = start_sumo(info.path, types, cfg, 5)
    try:
        for _ in range(40):  # somewhere inside the cycle
            ts.simulationStep()
        tls = ts.trafficlight.getIDList()[0]
        state = ts.trafficlight.getRedYellowGreenState(tls)
        now = ts.simulation.getTime()
        predicted = {i: signal_wait(ts, tls, i, 200.0) for i in range(len(state))}
        assert all(predicted[i] == 0.0 for i, c in enumerate(state) if c not in "ru")
        red = {i for i, c in enumerate(state) if c in "ru"}
        assert red and all(0.0 < predicted[i] < 200.0 for i in red)
        # a horizon shorter than the wait: red throughout
        assert all(math.isinf(signal_wait(ts, tls, i, predicted[i] - 1.0)) for i in red)
        opened: dict[int, float] = {}
        while len(opened) < len(red):
            ts.simulationStep()
            state = ts.trafficlight.getRedYellowGreenState(tls)
            for i in red - set(opened):
                if state[i] not in "ru":
                    opened[i] = ts.simulation.getTime() - now
        for i in red:  # the light turns at the switch time, seen after the step that passes it
            assert predicted[i] <= opened[i] < predicted[i] + cfg.step_length + 1e-6, i
    finally:
        ts.close()
