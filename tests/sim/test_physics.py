"""Simulator physics per cause: the protagonist stops the ego and removing it lets the ego go."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest

from raist.sim.config import SimConfig
from raist.sim.episode import Episode, run_episode, start_sumo
from raist.sim.forking import fork_call
from raist.sim.labels import UnresolvedError, cause_and_risk
from raist.sim.netinfo import NetInfo
from raist.sim.scenarios import LEAD, plan


def _episode(info: NetInfo, types: str, name: str, cfg: SimConfig) -> Episode:
    """First seed for which the template happens and its Stop has a cause (as the worker does;
    deterministic: same seed, same episode)."""
    ts = start_sumo(info.path, types, cfg, 7)
    try:
        for seed in range(20):
            ep = fork_call(lambda seed=seed: run_episode(ts, info, name, cfg, seed))
            if ep is None:
                continue
            ep.scenario.info = info
            try:
                cause_and_risk(ep)
            except UnresolvedError:
                continue
            return ep
    finally:
        ts.close()
    raise AssertionError(f"template {name} never happened")


def _branch(ep: Episode, removed: tuple[str, ...]) -> Any:
    assert ep.risk is not None
    hits = [b for b in ep.risk.branches if b.removed == removed]
    assert hits, f"no branch removed {removed}; ran {[b.removed for b in ep.risk.branches]}"
    return hits[0]


@pytest.mark.parametrize(
    ("template", "cause"),
    [("crossing_pedestrian", "crossing_pedestrian"), ("crossing_vehicle", "crossing_vehicle"),
     ("parked_vehicle", "parked_vehicle"), ("congestion", "congestion")],
)
def test_protagonist_stops_ego_and_its_removal_frees_it(
    small_net: NetInfo, types: str, empty_cfg: SimConfig, template: str, cause: str
) -> None:
    ep = _episode(small_net, types, template, empty_cfg)
    assert ep.key_kind in ("stop", "deviate")
    if ep.key_kind == "stop":  # the ego is (nearly) halted at the key frame
        assert ep.frames[-1].ego.speed < empty_cfg.stop_speed
    got_cause, singles, groups = cause_and_risk(ep)
    assert got_cause == cause
    protagonists = set(ep.scenario.protagonists)
    named = set(singles) | {s for g in groups for s in g}
    assert named and named <= protagonists, (named, protagonists)
    for sid in singles:  # evidence: that branch went, the unchanged world did not
        br = _branch(ep, (sid,))
        assert br.freed and br.max_speed >= empty_cfg.go_speed
        assert br.gain >= empty_cfg.go_gain  # drove that much farther than the unchanged world
    for g in groups:  # minimal: dropping any member from the removal leaves the ego stopped
        assert len(g) >= 2
        for sid in g:
            assert not _branch(ep, (sid,)).freed


def test_red_light_has_no_risk_object(small_net: NetInfo, types: str,
                                      empty_cfg: SimConfig) -> None:
    ep = _episode(small_net, types, "red_light", empty_cfg)
    assert ep.frames[-1].ego.speed < empty_cfg.stop_speed
    assert ep.next_tls is not None and ep.next_tls[2] == "r"
    cause, singles, groups = cause_and_risk(ep)
    assert (cause, singles, groups) == ("red_light", [], [])


def test_stop_sign_has_no_risk_object(small_net: NetInfo, types: str,
                                      empty_cfg: SimConfig) -> None:
    ep = _episode(small_net, types, "sign", empty_cfg)
    assert small_net.node_type[ep.scenario.junction] in ("allway_stop", "priority_stop")
    assert ep.frames[-1].ego.speed < empty_cfg.stop_speed
    assert ep.risk is not None and not any(b.freed for b in ep.risk.branches)
    assert cause_and_risk(ep) == ("sign", [], [])


def test_go_clip_moves_and_needs_no_counterfactual(small_net: NetInfo, types: str,
                                                   empty_cfg: SimConfig) -> None:
    ep = _episode(small_net, types, "go", empty_cfg)
    assert ep.key_kind == "go" and ep.risk is None
    assert ep.frames[-1].ego.speed >= empty_cfg.stop_speed
    assert cause_and_risk(ep) == (None, [], [])
    assert len(ep.frames) == empty_cfg.num_frames


def test_same_seed_same_episode(small_net: NetInfo, types: str) -> None:
    cfg = SimConfig(background_vehicles=10, background_persons=5)
    a = _episode(small_net, types, "crossing_pedestrian", cfg)
    b = _episode(small_net, types, "crossing_pedestrian", cfg)
    assert [f.ego for f in a.frames] == [f.ego for f in b.frames]
    assert [f.agents for f in a.frames] == [f.agents for f in b.frames]
    assert a.risk == b.risk


def test_frames_are_a_third_of_a_second_apart(small_net: NetInfo, types: str,
                                              empty_cfg: SimConfig) -> None:
    assert empty_cfg.step_length * empty_cfg.steps_per_frame == pytest.approx(1 / 3, abs=1e-3)
    ep = _episode(small_net, types, "go", empty_cfg)
    odo = [f.ego.odometer for f in ep.frames]
    speeds = [f.ego.speed for f in ep.frames]
    for t in range(1, len(odo)):  # distance per frame = speed x 0.333 s (constant-ish speed)
        lo, hi = sorted((speeds[t - 1], speeds[t]))
        assert lo * 0.333 - 0.2 <= odo[t] - odo[t - 1] <= hi * 0.333 + 0.2


def test_queued_lead_meets_the_crossing_traffic_and_the_ego_queues_behind_it(
        small_net: NetInfo, types: str, empty_cfg: SimConfig) -> None:
    cfg = dataclasses.replace(empty_cfg, queued_lead=1.0)
    ep = _episode(small_net, types, "crossing_vehicle", cfg)
    assert "lead_gap" in ep.scenario.params and LEAD not in ep.scenario.protagonists
    ego = ep.frames[-1].ego
    (lead,) = [a for a in ep.frames[-1].agents if a.sid == LEAD]
    dx, dy = lead.x - ego.x, lead.y - ego.y
    ahead = dx * math.cos(ego.heading) + dy * math.sin(ego.heading)
    assert 3.0 < ahead < 15.0 and abs(dx * math.sin(ego.heading) - dy * math.cos(ego.heading)) < 2.0
    assert lead.speed < cfg.go_speed  # it yields to the crossing traffic, the ego waits behind
    cause, singles, groups = cause_and_risk(ep)
    named = set(singles) | {s for g in groups for s in g}
    assert cause == "crossing_vehicle" and named & set(ep.scenario.protagonists)


def test_no_queued_lead_draws_nothing(small_net: NetInfo) -> None:
    """Without queued leads a plan makes the same draws as before the setting existed."""
    a_rng, b_rng = np.random.default_rng(3), np.random.default_rng(3)
    a = plan("crossing_vehicle", small_net, a_rng)
    b = plan("crossing_vehicle", small_net, b_rng, queued_lead=0.0)
    assert a.params == b.params and "lead_gap" not in a.params
    assert a_rng.random() == b_rng.random()
    c = plan("crossing_vehicle", small_net, np.random.default_rng(3), queued_lead=1.0)
    assert 10.0 <= c.params["lead_gap"] <= 20.0
    assert {k: v for k, v in c.params.items() if k != "lead_gap"} == a.params


def test_the_queued_lead_drives_on_in_the_branch_without_the_crossing_car(
        small_net: NetInfo, types: str, empty_cfg: SimConfig) -> None:
    cfg = dataclasses.replace(empty_cfg, queued_lead=1.0)
    ep = _episode(small_net, types, "crossing_vehicle", cfg)
    assert ep.risk is not None and LEAD in ep.risk.candidates
    factual = ep.risk.factual_moved[LEAD]
    foes = set(ep.scenario.protagonists)
    freeing = [b for b in ep.risk.branches
               if b.freed and LEAD not in b.removed and set(b.removed) & foes]
    assert freeing, [(b.removed, b.freed) for b in ep.risk.branches]
    # without the crossing car the car queued for it drives on: farther than in the real world
    assert freeing[0].moved[LEAD] > factual + 2.0
    # the lead's own removal leaves the crossing car where it was: it drives as in the real world
    own = _branch(ep, (LEAD,))
    for sid, metres in own.moved.items():
        assert sid != LEAD
        assert metres == pytest.approx(ep.risk.factual_moved[sid], abs=0.5)
