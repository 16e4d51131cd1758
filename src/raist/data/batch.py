"""Collation of clips with different numbers of agents into padded tensor batches.

Layout (one for the whole model): ``(B, C, T, V)`` = batch, channels, frames, nodes.
Node 0 is the ego (at the origin, non-vulnerable, carrying the global video feature);
nodes 1..N_b are the clip's tracks in order; nodes past N_b + 1 are padding.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from raist.data.clip import Clip, ClipValidationError
from raist.data.egomotion import clip_ego_pose
from raist.data.intent import INTENT_DIM, clip_intent, intent_vector
from raist.data.vocab import CAUSE_CLASSES, GOALS


@dataclass
class Batch:
    """A padded batch of clips.

    Shapes (V = 1 + max N in the batch):
        appearance: (B, D, T, V) float; node 0 = ego global feature; zeros where masked.
        context: (B, D, T) float or None; static-scene context c^t.
        position: (B, 3, T, V) float; camera frame; node 0 = origin; zeros where masked.
        mask: (B, T, V) bool; node v exists at frame t (ego always; padding never).
        vulnerable: (B, V) bool; m = 1 (person, bicycle).
        category: (B, V) int64; index into ``vocab.CATEGORIES``, -1 for ego and padding.
        track_ids: (B, V) int64; the clip's track id per node, -1 for ego and padding.
        ego_pose: (B, T, 3) float; the ego camera's pose at each frame in the camera frame of
            the clip's key frame: x right, z forward [m], yaw [rad, positive to the left]
            (``raist.data.egomotion.clip_ego_pose``; zeros at the key frame). The network uses
            it with ``ModelConfig.motion_frame = "key"``.
        stop: (B,) int64 or None; 1 = Stop (stop or deviate at the key frame), 0 = Go.
        goal: (B,) int64 or None; index into ``vocab.GOALS``.
        cause: (B,) int64 or None; index into ``vocab.CAUSE_CLASSES`` (0 = none).
        clip_ids: the B clip ids.
        intent: (B, INTENT_DIM) float; the ego's intended manoeuvre, one-hot with an "unknown"
            flag (``raist.data.intent``: the clip's ``ego_intent``, else the turn of its
            tactical-behaviour label, else unknown). The network reads it with
            ``ModelConfig.ego_intent``.
        risk: (B, V) bool or None; the node is one of the clip's risk objects
            (``labels.risk_ids``) or a member of one of its risk groups (the boxes the
            evaluator matches, ``raist.metrics.evaluate.gt_risk_ids``); None without labels.
    """

    appearance: Tensor
    context: Tensor | None
    position: Tensor
    mask: Tensor
    vulnerable: Tensor
    category: Tensor
    track_ids: Tensor
    ego_pose: Tensor
    stop: Tensor | None
    goal: Tensor | None
    cause: Tensor | None
    clip_ids: list[str]
    risk: Tensor | None = None
    intent: Tensor | None = None

    @property
    def size(self) -> int:
        """B."""
        return int(self.appearance.shape[0])

    @property
    def node_valid(self) -> Tensor:
        """(B, V) bool: the node exists in at least one frame."""
        return self.mask.any(dim=1)

    def to(self, device: torch.device | str) -> Batch:
        """Move every tensor to ``device``."""
        moved = {
            f.name: getattr(self, f.name).to(device)
            if isinstance(getattr(self, f.name), Tensor)
            else getattr(self, f.name)
            for f in dataclasses.fields(self)
        }
        return Batch(**moved)


def collate(clips: Sequence[Clip], *, num_nodes: int | None = None) -> Batch:
    """Stack clips into a padded ``Batch``.

    Args:
        clips: clips with features, all with the same T and D.
        num_nodes: pad to this many nodes V (default: 1 + the largest N).

    Raises:
        ClipValidationError: a clip has no features, or T / D differ across clips.
    """
    if len(clips) == 0:
        raise ClipValidationError("collate needs at least one clip, got an empty list")
    first = clips[0]
    for clip in clips:
        if clip.features is None:
            raise ClipValidationError(
                f"clip {clip.clip_id!r}: field 'features' expected appearance features, got None;"
                " extract features first (raist.features) or load them from the cache"
            )
    assert first.features is not None
    T, D = first.num_frames, first.features.dim
    V = 1 + max(c.num_agents for c in clips)
    if num_nodes is not None:
        if num_nodes < V:
            raise ValueError(f"num_nodes={num_nodes} is smaller than 1 + max agents = {V}")
        V = num_nodes
    B = len(clips)
    appearance = np.zeros((B, D, T, V), np.float32)
    position = np.zeros((B, 3, T, V), np.float32)
    mask = np.zeros((B, T, V), bool)
    vulnerable = np.zeros((B, V), bool)
    category = np.full((B, V), -1, np.int64)
    track_ids = np.full((B, V), -1, np.int64)
    ego_pose = np.zeros((B, T, 3), np.float32)
    has_context = all(c.features is not None and c.features.context is not None for c in clips)
    context = np.zeros((B, D, T), np.float32) if has_context else None
    labelled = all(c.labels is not None for c in clips)
    stop = np.zeros(B, np.int64)
    goal = np.zeros(B, np.int64)
    cause = np.zeros(B, np.int64)
    risk = np.zeros((B, V), bool)
    intent = np.zeros((B, INTENT_DIM), np.float32)
    for b, clip in enumerate(clips):
        feats = clip.features
        assert feats is not None
        if clip.num_frames != T or feats.dim != D:
            raise ClipValidationError(
                f"clip {clip.clip_id!r}: expected T={T}, D={D} like clip {first.clip_id!r}, "
                f"got T={clip.num_frames}, D={feats.dim}; batch clips of one length and backbone"
            )
        n = clip.num_agents
        present = clip.tracks.present
        appearance[b, :, :, 0] = feats.ego.T  # (D, T)
        appearance[b, :, :, 1 : n + 1] = np.where(
            present[:, :, None], feats.agent, 0.0
        ).transpose(2, 1, 0)  # (N, T, D) -> (D, T, N)
        position[b, :, :, 1 : n + 1] = np.where(
            present[:, :, None], clip.tracks.position, 0.0
        ).transpose(2, 1, 0)  # (N, T, 3) -> (3, T, N)
        mask[b, :, 0] = True
        mask[b, :, 1 : n + 1] = present.T
        vulnerable[b, 1 : n + 1] = clip.tracks.vulnerable
        category[b, 1 : n + 1] = clip.tracks.category
        track_ids[b, 1 : n + 1] = clip.tracks.track_ids
        ego_pose[b] = clip_ego_pose(clip)  # (T, 3)
        intent[b] = intent_vector(clip_intent(clip))
        if context is not None:
            assert feats.context is not None
            context[b] = feats.context.T
        if labelled:
            lab = clip.labels
            assert lab is not None
            stop[b] = int(lab.is_stop)
            goal[b] = GOALS.index(lab.goal)
            cause[b] = CAUSE_CLASSES.index(lab.cause) if lab.cause else 0
            blamed = (*lab.risk_ids, *(i for g in lab.risk_groups for i in g))
            risk[b, 1 : n + 1] = np.isin(clip.tracks.track_ids, list(blamed))
    return Batch(
        appearance=torch.from_numpy(appearance),
        context=None if context is None else torch.from_numpy(context),
        position=torch.from_numpy(position),
        mask=torch.from_numpy(mask),
        vulnerable=torch.from_numpy(vulnerable),
        category=torch.from_numpy(category),
        track_ids=torch.from_numpy(track_ids),
        ego_pose=torch.from_numpy(ego_pose),
        stop=torch.from_numpy(stop) if labelled else None,
        goal=torch.from_numpy(goal) if labelled else None,
        cause=torch.from_numpy(cause) if labelled else None,
        clip_ids=[c.clip_id for c in clips],
        risk=torch.from_numpy(risk) if labelled else None,
        intent=torch.from_numpy(intent),
    )
