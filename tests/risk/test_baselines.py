import dataclasses

import numpy as np
import pytest

from raist.data.clip import Clip, Labels, Tracks
from raist.risk.baselines import random_baseline, range_baseline, run_baseline

K = np.array([[178, 0, 178], [0, 178, 100], [0, 0, 1]], np.float32)


def three_agents() -> Clip:
    """Track 10 at 10 m, track 11 at 5 m, track 12 at 1 m but absent at the key frame (2)."""
    T = 3
    position = np.zeros((3, T, 3), np.float32)
    position[0, :] = [0, 0, 10]
    position[1, :] = [3, 0, 4]
    position[2, :] = [0, 0, 1]
    boxes = np.zeros((3, T, 4), np.float32)
    for n in range(3):
        for t in range(T):
            boxes[n, t] = [10 * n + t, 0, 10 * n + t + 5, 8]
    present = np.ones((3, T), bool)
    present[2, 2] = False
    tracks = Tracks(np.array([10, 11, 12]), np.array([2, 0, 2]), boxes, present, position)
    labels = Labels(np.array([0, 1, 1]), cause="crossing_pedestrian", risk_ids=(11,), key_frame=2)
    return Clip("abc", K, tracks, np.zeros(T, np.float32), labels)


def test_range_picks_the_nearest_present_agent():
    p = range_baseline(three_agents())
    assert p.method == "range" and p.fired and p.p_stop is None
    assert p.risk_id == 11
    assert p.risk_box == (12.0, 0.0, 17.0, 8.0)  # box of track 11 at the key frame
    assert p.key_frame == 2
    assert p.scores == pytest.approx({10: 0.1, 11: 0.2})  # 1 / distance, present agents only


def test_random_is_seeded_and_picks_only_present_agents():
    clip = three_agents()
    picks = [random_baseline(clip, s).risk_id for s in range(200)]
    assert set(picks) == {10, 11}
    assert 60 < picks.count(10) < 140  # uniform between the two present agents
    a = random_baseline(clip, 7)
    b = random_baseline(clip, 7)
    assert a == b
    assert a.fired and set(a.scores) == {10, 11}
    row = clip.tracks.index_of(a.risk_id)
    assert a.risk_box == tuple(clip.tracks.boxes[row, 2].tolist())


def test_no_present_agent_does_not_fire():
    clip = three_agents()
    clip.tracks.present[:, 2] = False
    assert not range_baseline(clip).fired
    assert random_baseline(clip, 0).risk_id is None


def test_run_baseline():
    clips = [three_agents(), three_agents()]
    assert [p.risk_id for p in run_baseline(clips, "range")] == [11, 11]
    assert run_baseline(clips, "random", seed=3) == run_baseline(clips, "random", seed=3)
    with pytest.raises(ValueError, match="expected one of"):
        run_baseline(clips, "nearest")


def renamed(clip: Clip, clip_id: str) -> Clip:
    return dataclasses.replace(clip, clip_id=clip_id)


def test_random_picks_do_not_depend_on_the_other_clips():
    clips = [renamed(three_agents(), f"c{k}") for k in range(40)]
    full = {p.clip_id: p for p in run_baseline(clips, "random", seed=5)}
    subset = run_baseline(clips[25:5:-3], "random", seed=5)  # fewer clips, in another order
    assert all(p == full[p.clip_id] for p in subset)
    # the clip id and the seed both matter: 40 clips are not all named alike
    assert len({p.risk_id for p in full.values()}) == 2
    other = {p.clip_id: p.risk_id for p in run_baseline(clips, "random", seed=6)}
    assert any(other[c] != p.risk_id for c, p in full.items())
    # a stream fixed by SHA-256 and numpy's PCG64, not by Python's per-process salted hash
    assert full["c0"].scores == pytest.approx({10: 0.10721198869780835, 11: 0.6009630367248073})


def test_random_refuses_a_negative_seed():
    with pytest.raises(ValueError, match="seed -1 is negative"):
        random_baseline(three_agents(), -1)
