"""``benchmarks/track_cue_probe.py``: its candidate cues on hand-built tracks, exact values."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from raist.risk.track_features import track_features
from tests.risk.test_track_features import DT, clip_of

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from track_cue_probe import chain_cues, stood_cues  # noqa: E402


def _queue_scene() -> np.ndarray:
    """Camera positions [3, 5, 3]: a car stopped 8 m ahead in the path, a car crossing 10 m
    beyond it at 4 m/s, and a car stopped 20 m ahead after driving 6 m/s for two frames."""
    T = 5
    pos = np.zeros((3, T, 3))
    pos[0, :, 2] = 8.0
    pos[1, :, 0] = -6.0 + 4.0 * DT * np.arange(T)  # ends at x = 2
    pos[1, :, 2] = 18.0
    pos[2, :, 2] = [14.0, 17.0, 20.0, 20.0, 20.0]
    pos[2, :, 0] = 6.0
    return pos


def test_stood_cues_time_the_stop_since_the_last_move():
    clip = clip_of(_queue_scene(), poses=[[0.0, 0.0, 0.0]] * 5, category=(2, 2, 2))
    got = stood_cues(clip, track_features(clip).values)
    np.testing.assert_allclose(got[0], [4 * DT, 1.0, 0.0])  # stood since first seen
    np.testing.assert_allclose(got[1], [0.0, 0.0, 4.0])  # still moving at the key frame
    np.testing.assert_allclose(got[2], [2 * DT, 0.0, 6.0])  # stopped two frames ago


def test_chain_cues_see_the_queue_and_what_crosses_ahead_of_it():
    clip = clip_of(_queue_scene(), poses=[[0.0, 0.0, 0.0]] * 5, category=(2, 2, 2))
    got = chain_cues(clip, track_features(clip).values)
    # the queued car: nothing stopped before it, the crossing car 10.2 m away, itself queued
    assert got[0, 0] == 0 and np.isnan(got[0, 1])
    assert got[0, 4] == 1 and got[0, 5] == pytest.approx(np.hypot(2.0, 10.0))
    assert got[0, 6] == 0 and got[0, 7] == 1.0
    # the crossing car: the queued car stands 10 m nearer, 2 m to the side of it
    assert got[1, 0] == 1 and got[1, 1] == pytest.approx(10.0)
    assert got[1, 2] == pytest.approx(2.0)
    assert got[1, 3] == pytest.approx(np.hypot(2.0, 10.0)) and got[1, 7] == 0.0
    # the car stopped off the path, 20 m ahead: one queued car before it; the crossing car,
    # 2 m nearer to the ego than it, is not ahead of it
    assert got[2, 0] == 1 and got[2, 4] == 0 and np.isnan(got[2, 5]) and got[2, 7] == 0.0
