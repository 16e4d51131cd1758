"""Tiny clips shared by the method tests."""

from __future__ import annotations

import numpy as np

from raist.data.clip import Clip, Labels
from tests.conftest import make_clip


def labelled_clips(dim: int = 8) -> list[Clip]:
    """Four small clips: Stop and Go, 0 to 4 agents, absent frames."""
    clips = []
    for i, n in enumerate((3, 0, 4, 2)):
        clip = make_clip(f"c{i}", num_agents=n, seed=i, dim=dim)
        stop = i % 2 == 0
        stim = np.zeros(clip.num_frames, np.int64)
        if stop:
            stim[-2:] = 1
        clip.labels = Labels(stim, goal="cruising", cause="congestion" if stop and n else None,
                             risk_ids=(10,) if stop and n else ())
        clips.append(clip)
    return clips
