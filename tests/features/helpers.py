"""Tiny synthetic video clips for the feature tests."""

from __future__ import annotations

import numpy as np

from raist.data.clip import Clip, Tracks

BACKGROUND = (100, 120, 140)


def video_clip(
    frames: np.ndarray,
    boxes: np.ndarray,
    present: np.ndarray | None = None,
    clip_id: str = "v0",
    instance: np.ndarray | None = None,
) -> Clip:
    """A clip around given frames [T, H, W, 3] and boxes [N, T, 4]."""
    N, T = boxes.shape[:2]
    if present is None:
        present = np.ones((N, T), bool)
    tracks = Tracks(
        track_ids=np.arange(N, dtype=np.int64),
        category=np.zeros(N, np.int64),
        boxes=boxes.astype(np.float32),
        present=present,
        position=np.zeros((N, T, 3), np.float32),
    )
    K = np.array([[100.0, 0, frames.shape[2] / 2], [0, 100.0, frames.shape[1] / 2], [0, 0, 1]],
                 np.float32)
    return Clip(clip_id, K, tracks, np.zeros(T, np.float32), frames=frames, instance=instance)


def plain_frames(T: int = 4, H: int = 64, W: int = 112) -> np.ndarray:
    """Uniform background frames."""
    return np.broadcast_to(np.array(BACKGROUND, np.uint8), (T, H, W, 3)).copy()


def random_clip(clip_id: str = "r0", T: int = 4, H: int = 64, W: int = 112, N: int = 2,
                seed: int = 0) -> Clip:
    """Noise frames and N random boxes, track 1 absent at frame 1."""
    rng = np.random.default_rng(seed)
    frames = rng.integers(0, 256, (T, H, W, 3), dtype=np.uint8)
    x1 = rng.uniform(0, W - 30, (N, T))
    y1 = rng.uniform(0, H - 30, (N, T))
    boxes = np.stack([x1, y1, x1 + rng.uniform(8, 30, (N, T)), y1 + rng.uniform(8, 30, (N, T))],
                     axis=-1)
    present = np.ones((N, T), bool)
    if N > 1:
        present[1, 1] = False
    return video_clip(frames, boxes, present, clip_id)
