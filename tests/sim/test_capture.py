"""Ego capture: tracks from recorded frames, out-of-view flagging, boxes vs the instance map."""

from __future__ import annotations

import math

import numpy as np
import pytest

from raist.sim.camera import default_intrinsics
from raist.sim.capture import capture
from raist.sim.record import AgentSample, EgoSample, FrameRecord
from raist.sim.render import Renderer
from raist.sim.scene import RoadGeometry

K = default_intrinsics()


def _ego(x: float) -> EgoSample:
    return EgoSample(x, 0.0, 0.0, 5.0, x, "e", 1, x)


def _car(sid: str, x: float, y: float) -> AgentSample:
    return AgentSample(sid, "car", x, y, math.pi, 0.0, False, (200, 0, 0), False)


def _frames() -> list[FrameRecord]:
    # "ahead" stays 15 m in front; "passing" starts ahead-left and ends behind the ego;
    # "behind" is always behind (never visible)
    out = []
    for t in range(4):
        ego = _ego(float(t))
        out.append(FrameRecord(ego, [_car("ahead", t + 15.0, 0.0),
                                     _car("passing", 12.0 - 6.0 * t, 3.5),
                                     _car("behind", t - 20.0, 0.0)], []))
    return out


def test_tracks_flag_out_of_view_frames_and_drop_never_seen_agents() -> None:
    cap = capture(_frames(), K, 356, 200, None, 60.0)
    assert cap.sumo_ids == ["ahead", "passing"]  # "behind" was never in view: dropped
    tr = cap.tracks
    ahead, passing = cap.sumo_ids.index("ahead"), cap.sumo_ids.index("passing")
    assert tr.track_ids.tolist() == [1, 3]  # ids by first appearance, sorted: behind was 2
    assert tr.present[ahead].all()
    # straight ahead at the camera height: the box is centred on the principal point column
    cx = (tr.boxes[ahead, :, 0] + tr.boxes[ahead, :, 2]) / 2
    np.testing.assert_allclose(cx, K[0, 2], atol=0.5)
    assert tr.present[passing, 0] and not tr.present[passing, -1]
    assert tr.visibility is not None and tr.visibility[passing, -1] == 0.0
    np.testing.assert_allclose(tr.position[ahead, :, 2], 15.0 - 0.5, atol=1e-4)  # camera z


def test_rendered_boxes_agree_with_the_instance_map() -> None:
    road = RoadGeometry(roads=[np.array([[-50, -5], [80, -5], [80, 5], [-50, 5]], np.float32)],
                        bounds=(-50.0, -10.0, 80.0, 10.0))
    cap = capture(_frames(), K, 356, 200, Renderer(road, K), 60.0)
    assert cap.instance is not None and cap.frames is not None
    for t in range(4):
        for row in range(cap.tracks.num_agents):
            ys, xs = np.nonzero(cap.instance[t] == row + 1)
            if not cap.tracks.present[row, t]:
                continue
            assert xs.size > 0
            x1, y1, x2, y2 = cap.tracks.boxes[row, t]
            assert x1 - 1 <= xs.min() and xs.max() <= x2 + 1
            assert y1 - 1 <= ys.min() and ys.max() <= y2 + 1
    assert cap.instance.max() <= cap.tracks.num_agents


def test_boxes_shrink_with_distance() -> None:
    frames = [FrameRecord(_ego(0.0), [_car("near", 10.0, 0.0), _car("far", 30.0, 3.5)], [])]
    cap = capture(frames, K, 356, 200, None, 60.0)
    h = {sid: float(cap.tracks.boxes[n, 0, 3] - cap.tracks.boxes[n, 0, 1])
         for n, sid in enumerate(cap.sumo_ids)}
    # pinhole: box height ~ fy * 1.5 m / depth (front face at 10 - 2.25 - 0.5 and 30 - 2.75 m)
    assert h["near"] > 2.5 * h["far"]
    assert h["near"] == pytest.approx(K[1, 1] * 1.5 / (10.0 - 0.5 - 2.25), rel=0.1)
