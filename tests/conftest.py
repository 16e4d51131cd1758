"""Shared fixtures: tiny hand-built clips; the hypothesis profiles of the property-based tests."""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

from raist.data.clip import Clip, Features, Labels, Tracks


def make_clip(
    clip_id: str = "c0",
    num_agents: int = 3,
    num_frames: int = 5,
    dim: int = 8,
    seed: int = 0,
    *,
    context: bool = True,
    labels: bool = True,
) -> Clip:
    """A random but valid clip: agents ahead of the camera, some absent frames."""
    rng = np.random.default_rng(seed)
    N, T = num_agents, num_frames
    present = rng.random((N, T)) > 0.2
    present[:, 0] = True
    position = np.stack(
        [rng.uniform(-4, 4, (N, T)), rng.uniform(-0.5, 0.5, (N, T)), rng.uniform(2, 20, (N, T))],
        axis=-1,
    ).astype(np.float32)
    x1 = rng.uniform(0, 300, (N, T))
    y1 = rng.uniform(0, 150, (N, T))
    boxes = np.stack([x1, y1, x1 + 20, y1 + 30], axis=-1).astype(np.float32)
    tracks = Tracks(
        track_ids=np.arange(10, 10 + N, dtype=np.int64),
        category=rng.integers(0, 6, N).astype(np.int64),
        boxes=boxes,
        present=present,
        position=position,
        visibility=present.astype(np.float32),
    )
    feats = Features(
        agent=rng.normal(size=(N, T, dim)).astype(np.float32),
        ego=rng.normal(size=(T, dim)).astype(np.float32),
        context=rng.normal(size=(T, dim)).astype(np.float32) if context else None,
    )
    lab = None
    if labels:
        stim = np.zeros(T, np.int64)
        stim[-2:] = 1
        lab = Labels(stimulus=stim, goal="cruising", cause="congestion",
                     risk_ids=(10,) if N else ())
    K = np.array([[178, 0, 178], [0, 178, 100], [0, 0, 1]], np.float32)
    return Clip(clip_id, K, tracks, np.full(T, 5.0, np.float32), lab, feats)


@pytest.fixture
def clip() -> Clip:
    return make_clip()


# --------------------------------------------------------------------------- hypothesis profiles
# "ci" (default): a few hundred cases per reader, the same cases every run (derandomized), no
# deadline (the 2-core CI machine is shared). "slow": thousands of fresh random cases per reader.
# Select with RAIST_FUZZ=slow; the slow-marked fault tests run with `-m slow`.
settings.register_profile(
    "ci", max_examples=200, deadline=None, derandomize=True, database=None, print_blob=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
settings.register_profile(
    "slow", max_examples=2000, deadline=None, print_blob=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
settings.load_profile(os.environ.get("RAIST_FUZZ", "ci"))
