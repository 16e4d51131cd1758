"""Mirrored training clips: the same scene as a left-hand-traffic world (``TrainConfig.mirror``).

Reflecting the world across a vertical plane through the camera's optical axis turns a
right-hand-traffic scene into a left-hand-traffic one. Every camera-frame point goes from x to
-x, every box from ``[x1, x2]`` to ``[2 cx - x2, 2 cx - x1]`` (cx the principal point), the
ego's world pose from ``(x, y, heading)`` to ``(-x, y, pi - heading)`` and a yaw rate to its
negative. The physics of the simulator is the same in the mirrored world, so the labels hold
there: what stops the ego, and which removals free it, are the mirror images of the original
ones, so the stimulus, the cause, the risk objects and the risk groups stay; a left turn
becomes a right turn and a left lane change a right one (``MIRRORED_GOALS``), and so does
an intent given with the clip (``meta["ego_intent"]``, ``raist.data.intent``).

What does not follow: the appearance features come from the unmirrored frames (the cached
backbone output is not recomputed, and a 3-D CNN's features are not mirror-equivariant), so a
mirrored clip keeps the appearance of its original. The track cues (``raist.features.cues``),
functions of the tracks, are recomputed from the mirrored tracks. The mirrored clip carries no
images.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
from torch.utils.data import Dataset

from raist.data.clip import Clip

#: The tactical behaviour of the mirrored clip, for every goal that changes.
MIRRORED_GOALS: dict[str, str] = {
    "left_turn": "right_turn", "right_turn": "left_turn",
    "left_lane_change": "right_lane_change", "right_lane_change": "left_lane_change",
}


def mirrored(clip: Clip, *, track_cues: bool = False) -> Clip:
    """``clip`` reflected into a left-hand-traffic world (module docstring).

    Args:
        clip: a clip, with or without labels and features.
        track_cues: the clip's features end with the ``CUE_DIM`` track-cue channels
            (``FeatureConfig.track_cues``); they are recomputed for the mirrored tracks.
    """
    cx = float(clip.intrinsics[0, 2])
    tracks = clip.tracks
    position = tracks.position.copy()
    position[..., 0] *= -1.0
    boxes = tracks.boxes.copy()
    boxes[..., 0], boxes[..., 2] = 2.0 * cx - tracks.boxes[..., 2], 2.0 * cx - tracks.boxes[..., 0]
    meta = dict(clip.meta)
    if meta.get("ego_xy") is not None:
        world = np.asarray(meta["ego_xy"], dtype=np.float64).copy()  # (T, 3) x, y, heading
        world[:, 0] *= -1.0
        world[:, 2] = (math.pi - world[:, 2] + math.pi) % (2.0 * math.pi) - math.pi
        meta["ego_xy"] = world.tolist()
    if meta.get("ego_intent") in ("left", "right"):
        meta["ego_intent"] = "right" if meta["ego_intent"] == "left" else "left"
    if meta.get("yaw_rate") is not None:
        meta["yaw_rate"] = [None if v is None else -float(v) for v in meta["yaw_rate"]]
    labels = clip.labels
    if labels is not None:
        labels = dataclasses.replace(labels, goal=MIRRORED_GOALS.get(labels.goal, labels.goal))
    out = dataclasses.replace(
        clip, clip_id=f"{clip.clip_id}~mirrored", labels=labels, meta=meta,
        tracks=dataclasses.replace(tracks, position=position, boxes=boxes),
        frames=None, depth=None, instance=None)
    if track_cues and clip.features is not None:
        from raist.features.cues import CUE_DIM, with_track_cues

        plain = dataclasses.replace(clip.features, agent=clip.features.agent[..., :-CUE_DIM],
                                    ego=clip.features.ego[..., :-CUE_DIM])
        out.features = with_track_cues(out, plain)
    return out


class MirrorDataset(Dataset[Clip]):
    """A training set whose items are mirrored with probability ``prob``, redrawn every epoch.

    The draws come from ``(seed, epoch, item)``; ``set_epoch`` is passed on to the wrapped set
    when it has one.
    """

    def __init__(self, base: Sequence[Clip] | Dataset[Clip], prob: float, seed: int = 0, *,
                 track_cues: bool = False) -> None:
        self.base = base
        self.prob = prob
        self.seed = seed
        self.track_cues = track_cues
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        """Redraw the mirrored items (and the wrapped set's draws) for ``epoch``."""
        self.epoch = epoch
        inner = getattr(self.base, "set_epoch", None)
        if callable(inner):
            inner(epoch)

    def __len__(self) -> int:
        return len(self.base)  # type: ignore[arg-type]

    def item_agents(self, item: int) -> int:
        """Agents of item ``item`` (mirroring keeps every track)."""
        from raist.train.module import item_agents

        return item_agents(self.base, item)

    def __getitem__(self, item: int) -> Clip:
        clip = self.base[item]
        # a stream of its own: (seed, epoch, item, 2) is the early exits' (HiddenFramesDataset)
        rng = np.random.default_rng((self.seed, self.epoch, item, 3))
        return mirrored(clip, track_cues=self.track_cues) if rng.random() < self.prob else clip
