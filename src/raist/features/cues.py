"""Kinematic cues per track, appended to the node features (``FeatureConfig.track_cues``).

The network's node inputs are appearance vectors and, with the position and motion switches of
``ModelConfig``, raw positions and their steps. Whether an agent is about to cut across the
ego's path, how soon it comes closest and how far ahead it is on the ego's path are nonlinear
functions of those tracks, which a per-track classifier reads directly
(``raist.risk.track_features``) and which a small graph network trained on Stop/Go labels
has to discover. ``track_cues`` gives each agent node the numbers of
``raist.risk.track_features`` that depend on **that track alone** (and the ego's own motion),
so that removing a track still equals masking its node: ``distance_rank`` and
``ahead_in_path``, which change when another track is removed, are left out, and so are the
class one-hots (``ModelConfig.category_features`` carries the class).

Layout of the ``CUE_DIM`` channels appended to ``Features.agent`` (N, T, D) and
``Features.ego`` (T, D), the same value at every frame of a node (the network masks the frames
where a track is absent):

- agent nodes: ``AGENT_CUES`` (symlog-scaled, undefined numbers as 0), then the flags
  ``has_velocity``, ``moving`` (with ``sin``/``cos`` of ``heading_rel``), ``crosses_path``,
  then two zeros (the ego slots);
- the ego node: zeros, then ``ego_speed`` and ``ego_yaw_rate`` (symlog-scaled) in the last two.

``symlog(v) = sign(v) log(1 + |v|)`` keeps metres, seconds and metres per second on one scale
without statistics of a training set, so the same cues serve a dashcam clip. The cues are
computed at the clip's key frame from every sighting up to it; a training-time augmentation that
hides frames (``TrainConfig.late_entry``) does not recompute them.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from raist.data.clip import Clip, Features

#: ``raist.risk.track_features`` columns given to every agent node, in this order.
AGENT_CUES: tuple[str, ...] = (
    "present_at_key", "since_seen", "x", "z", "distance", "time_present", "time_since_first",
    "vx_cam", "vz_cam", "vx_world", "vz_world", "ax_world", "az_world", "speed_world",
    "tca", "dca", "t_cross", "z_cross", "path_offset", "box_w", "box_h", "visibility",
    "x_key", "z_key", "distance_key", "path_offset_key",
)  # fmt: skip

#: Flag channels of the agent nodes, after ``AGENT_CUES``.
AGENT_FLAGS: tuple[str, ...] = ("has_velocity", "moving", "heading_sin", "heading_cos",
                                "crosses_path")

#: Channels of the ego node, last.
EGO_CUES: tuple[str, ...] = ("ego_speed", "ego_yaw_rate")

#: Names of the appended channels, in order.
CUE_NAMES: tuple[str, ...] = (*AGENT_CUES, *AGENT_FLAGS, *EGO_CUES)

#: Channels appended by ``with_track_cues``.
CUE_DIM = len(CUE_NAMES)


def symlog(values: np.ndarray) -> np.ndarray:
    """``sign(v) log(1 + |v|)`` elementwise; NaN stays NaN."""
    return np.sign(values) * np.log1p(np.abs(values))


def cue_rows(clip: Clip) -> tuple[np.ndarray, np.ndarray]:
    """The cue vector of every agent node and of the ego node.

    Returns:
        float32 (N, CUE_DIM) for the tracks in order, and float32 (CUE_DIM,) for the ego.
    """
    from raist.risk.track_features import FEATURE_NAMES, track_features

    values = track_features(clip).values  # (N, F) float64, NaN = undefined
    col = {name: k for k, name in enumerate(FEATURE_NAMES)}
    n = values.shape[0]
    agent = np.zeros((n, CUE_DIM), np.float64)
    raw = values[:, [col[name] for name in AGENT_CUES]]  # (N, len(AGENT_CUES))
    agent[:, : len(AGENT_CUES)] = np.nan_to_num(symlog(raw), nan=0.0, posinf=0.0, neginf=0.0)
    heading = values[:, col["heading_rel"]]
    flags = np.stack([
        np.isfinite(values[:, col["vx_world"]]),
        np.isfinite(heading),
        np.where(np.isfinite(heading), np.sin(heading), 0.0),
        np.where(np.isfinite(heading), np.cos(heading), 0.0),
        np.isfinite(values[:, col["t_cross"]]),
    ], axis=1).astype(np.float64)  # (N, len(AGENT_FLAGS))
    start = len(AGENT_CUES)
    agent[:, start : start + len(AGENT_FLAGS)] = flags
    ego = np.zeros(CUE_DIM, np.float64)
    if n:
        ego_raw = values[0, [col[name] for name in EGO_CUES]]  # the same on every row
    else:
        ego_raw = np.array([float(clip.ego_speed[clip.key_frame]), np.nan])
    ego[-len(EGO_CUES):] = np.nan_to_num(symlog(ego_raw), nan=0.0, posinf=0.0, neginf=0.0)
    return agent.astype(np.float32), ego.astype(np.float32)


def with_track_cues(clip: Clip, features: Features) -> Features:
    """``features`` with the ``CUE_DIM`` cue channels of ``clip`` appended (module docstring).

    Raises:
        ValueError: when ``features`` does not match the clip's tracks and frames, or carries
            a static-scene context (its channels multiply the appearance ones one to one).
    """
    n, t = clip.num_agents, clip.num_frames
    if features.agent.shape[:2] != (n, t) or features.ego.shape[0] != t:
        raise ValueError(
            f"with_track_cues: clip {clip.clip_id!r} has {n} tracks x {t} frames but its "
            f"features are agent {features.agent.shape}, ego {features.ego.shape}")
    if features.context is not None:
        raise ValueError(
            "with_track_cues: the static-scene context multiplies the appearance channel by "
            "channel, so it cannot be combined with track cues; extract without context "
            "(FeatureConfig.context=False, --no-context) or without cues")
    agent_cues, ego_cues = cue_rows(clip)  # (N, C), (C,)
    agent = np.concatenate(
        [features.agent, np.broadcast_to(agent_cues[:, None, :], (n, t, CUE_DIM))], axis=-1)
    ego = np.concatenate([features.ego, np.broadcast_to(ego_cues, (t, CUE_DIM))], axis=-1)
    return dataclasses.replace(features, agent=agent.astype(np.float32),
                               ego=ego.astype(np.float32))
