"""Visibility by projection: what the ego camera can see before a clip is rendered."""

from __future__ import annotations

import math

from raist.sim import camera
from raist.sim.record import AgentSample, EgoSample, FrameRecord
from raist.sim.visibility import visible_agents

K = camera.default_intrinsics(356, 200, 90.0)
CAR = "car"


def _agent(sid: str, x: float, y: float, type_id: str = CAR) -> AgentSample:
    return AgentSample(sid, type_id, x, y, 0.0, 0.0, False, (200, 0, 0), False)


def _frame(ego_heading: float, agents: list[AgentSample]) -> FrameRecord:
    return FrameRecord(EgoSample(0.0, 0.0, ego_heading, 5.0, 0.0, "e", 0, 0.0), agents, [])


def test_ahead_is_seen_behind_far_and_beside_are_not() -> None:
    # the ego looks east (heading 0): +x is forward, +y is to its left
    agents = [_agent("ahead", 15.0, 0.0), _agent("behind", -15.0, 0.0),
              _agent("far", 80.0, 0.0), _agent("beside", 0.5, 12.0)]
    seen = visible_agents([_frame(0.0, agents)], [a.sid for a in agents], K, 356, 200,
                                 track_range=60.0)
    assert seen == {"ahead"}


def test_an_agent_seen_at_one_frame_is_visible_and_unasked_ids_are_ignored() -> None:
    frames = [_frame(0.0, [_agent("a", 0.0, 20.0)]),  # to the left: out of view
              _frame(math.pi / 2, [_agent("a", 0.0, 20.0)])]  # the ego turned left: ahead
    assert visible_agents(frames, ["a"], K, 356, 200, 60.0) == {"a"}
    assert visible_agents(frames[:1], ["a"], K, 356, 200, 60.0) == set()
    assert visible_agents(frames, ["b"], K, 356, 200, 60.0) == set()


def test_a_car_hidden_behind_the_queued_car_ahead_is_not_seen() -> None:
    # the car 8 m ahead covers the car 30 m ahead (both as tall as the camera is high)
    frame = _frame(0.0, [_agent("queued", 8.0, 0.0), _agent("parked", 30.0, 0.0)])
    assert visible_agents([frame], ["parked", "queued"], K, 356, 200, 60.0) == {"queued"}
    # a truck is taller than the queued car: its roof shows above it
    frame = _frame(0.0, [_agent("queued", 8.0, 0.0), _agent("parked", 30.0, 0.0, "truck")])
    assert visible_agents([frame], ["parked"], K, 356, 200, 60.0) == {"parked"}
    # and a car 7 m to the left of the queue shows past it
    frame = _frame(0.0, [_agent("queued", 8.0, 0.0), _agent("parked", 30.0, 7.0)])
    assert visible_agents([frame], ["parked"], K, 356, 200, 60.0) == {"parked"}
    # a nearer car does not hide a farther one when it is behind the camera's view
    frame = _frame(0.0, [_agent("behind", -8.0, 0.0), _agent("parked", 30.0, 0.0)])
    assert visible_agents([frame], ["parked"], K, 356, 200, 60.0) == {"parked"}
