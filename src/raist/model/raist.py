"""The RAIST network (paper Sec. III-C): edge function -> ST-GCN layers -> pooled heads.

Layout: ``(B, C, T, V)`` = batch, channels, frames, nodes. Node 0 is the ego: always present,
non-vulnerable, at the origin, carrying the global video feature. Nodes 1.. are road agents;
padding and absent (node, frame) entries are masked out everywhere (graph, batch-norm
statistics, pooling), so masking node i is exactly removing track i from the clip.

Positions enter in two places. The graph (the distance gate and f_p of every layer) always
uses each frame's camera frame. The node inputs (``position_features``, ``motion_features``)
use the frame ``ModelConfig.motion_frame`` names: each frame's camera frame (the paper's), or
the key frame's camera frame (``key_frame_positions`` with the batch's ``ego_pose``), where the
ego node sits at its own pose instead of the origin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from raist.config import ModelConfig, check_setting
from raist.data.batch import Batch
from raist.data.intent import GOAL_COLUMNS, INTENT_DIM, intent_vector
from raist.data.vocab import CATEGORIES, GOALS
from raist.features.cues import CUE_DIM
from raist.model import graph
from raist.model.layers import STGCNLayer, zero_invalid
from raist.model.relations import (
    PAIR_GEOMETRY_DIM,
    RELATION_DIM,
    AgentInteractions,
    node_cues,
    relational_cues,
)


@dataclass
class ModelOutput:
    """What the network returns: logits (softmax is applied by consumers).

    Shapes:
        stop_logits: (B, 2); index 0 = Go, 1 = Stop.
        goal_logits: (B, num_goals).
        cause_logits: (B, num_causes).
        adjacency: (B, L, T, V, V) the G used by each of the L layers, when requested.
        removal_logits: (B, V) with ``ModelConfig.removal_head``: per node, the logit of
            "removing this agent lets the ego go" given that the clip is a Stop; only the
            agent nodes present in the clip (nodes 1.., ``mask.any(1)``) mean anything.
    """

    stop_logits: Tensor
    goal_logits: Tensor
    cause_logits: Tensor
    adjacency: Tensor | None = None
    removal_logits: Tensor | None = None


def _shape_error(name: str, expected: str, got: Tensor, fix: str = "") -> ValueError:
    msg = f"RAIST input {name!r}: expected {expected}, got shape {tuple(got.shape)} {got.dtype}"
    return ValueError(msg + (f"; {fix}" if fix else ""))


READOUTS = ("mean", "max", "ego", "last", "mean+last")
MOTION_FRAMES = ("camera", "key")
MOTION_DIM = 6  # scaled position (3) and displacement since the previous frame (3)


def motion_features(position: Tensor, mask: Tensor, scale: float) -> Tensor:
    """Each node's scaled position and its displacement since the previous frame.

    The displacement is zero where the node is absent at either frame (and at frame 0), so a
    node's features depend only on its own track.

    Shape:
        position (B, 3, T, V), mask (B, T, V) -> (B, T, V, 6).
    """
    pos = position.permute(0, 2, 3, 1) * scale  # (B, T, V, 3)
    both = (mask[:, 1:] & mask[:, :-1])[..., None]  # (B, T-1, V, 1)
    step = torch.where(both, pos[:, 1:] - pos[:, :-1], 0.0)  # (B, T-1, V, 3)
    step = torch.cat([torch.zeros_like(pos[:, :1]), step], dim=1)  # (B, T, V, 3)
    return torch.cat([pos, step], dim=-1)  # (B, T, V, 6)


def key_frame_positions(position: Tensor, ego_pose: Tensor) -> Tensor:
    """Positions in each frame's camera frame moved into the key frame's camera frame.

    A point (x, y, z) at frame t, with the ego pose (X, Z, yaw) at t, goes to
    ``(X + x cos yaw - z sin yaw, y, Z + x sin yaw + z cos yaw)``
    (``raist.data.egomotion``); the camera is level, so y stays. The origin (the ego node)
    goes to the ego's own position (X, 0, Z).

    Shape:
        position (B, 3, T, V), ego_pose (B, T, 3) -> (B, 3, T, V).
    """
    shift_x, shift_z, yaw = (ego_pose[..., k, None] for k in range(3))  # (B, T, 1) each
    cos, sin = torch.cos(yaw), torch.sin(yaw)
    x, y, z = position.unbind(dim=1)  # (B, T, V) each
    return torch.stack([shift_x + x * cos - z * sin, y, shift_z + x * sin + z * cos], dim=1)


def _head_cue_dim(config: ModelConfig) -> int:
    """Inputs of the removal head beside the node and pooled features."""
    return ((CUE_DIM if config.head_track_cues else 0)
            + (RELATION_DIM if config.relational_cues else 0)
            + (2 * config.hidden_dim if config.agent_interactions else 0)
            + (INTENT_DIM if config.ego_intent else 0))


def _masked_mean(features: Tensor, mask: Tensor) -> Tensor:
    """Mean of ``features`` over the valid (frame, node) entries.

    Shape:
        features (B, D, T, V), mask (B, T, V) -> (B, D).
    """
    weight = mask[:, None].to(features.dtype)  # (B, 1, T, V)
    return (features * weight).sum(dim=(2, 3)) / weight.sum(dim=(2, 3))


def check_model_config(config: ModelConfig) -> None:
    """Reject sizes and numbers out of their range, NaN and infinities included.

    Raises:
        ValueError: naming the field, its ``raist train`` flag, the range and the value.
    """
    flags = {"hidden_dim": "--hidden-dim", "num_layers": "--layers",
             "interaction_rounds": "--interaction-rounds", "temporal_kernel": "--temporal-kernel",
             "distance_threshold": "--distance-threshold", "position_scale": "--position-scale",
             "dropout": "--dropout"}

    def check(name: str, ok: bool, expected: str) -> None:
        check_setting(config, name, ok, expected, flags.get(name))

    for name in ("input_dim", "hidden_dim", "pos_embed_dim", "fourier_features"):
        check(name, getattr(config, name) >= 1, "a size >= 1")
    check("num_layers", config.num_layers >= 1, "a number of layers >= 1")
    for name in ("num_goals", "num_causes"):
        check(name, getattr(config, name) >= 1, "a number of classes >= 1")
    check("interaction_rounds", config.interaction_rounds >= 1, "a number of rounds >= 1")
    if config.temporal_conv:
        check("temporal_kernel", config.temporal_kernel >= 1 and config.temporal_kernel % 2 == 1,
              "a positive odd number of frames")
    check("distance_threshold",
          math.isfinite(config.distance_threshold) and config.distance_threshold > 0,
          "a distance > 0 in position units, finite (for no gate: --no-distance-gate)")
    check("position_scale", math.isfinite(config.position_scale) and config.position_scale > 0,
          "a finite scale > 0")
    check("fourier_sigma", math.isfinite(config.fourier_sigma) and config.fourier_sigma > 0,
          "a finite standard deviation > 0")
    check("dropout", 0.0 <= config.dropout < 1.0, "a probability in [0, 1)")


class RAIST(nn.Module):
    """The risk-aware spatio-temporal graph network.

    Args:
        config: sizes and off switches (defaults = the paper's).
    """

    def __init__(self, config: ModelConfig = ModelConfig()) -> None:  # noqa: B008
        super().__init__()
        check_model_config(config)
        self.config = config
        dim = config.hidden_dim
        if config.readout not in READOUTS:
            raise ValueError(f"ModelConfig.readout: expected one of {READOUTS}, got "
                             f"{config.readout!r}")
        if config.motion_frame not in MOTION_FRAMES:
            raise ValueError(f"ModelConfig.motion_frame: expected one of {MOTION_FRAMES}, got "
                             f"{config.motion_frame!r}")
        if config.motion_frame == "key" and not (config.position_features
                                                 or config.motion_features):
            raise ValueError(
                "ModelConfig.motion_frame: 'key' moves only the positions of position_features "
                "and motion_features, and both are off; turn one on or use 'camera'")
        pos_dim = 2 * config.fourier_features if config.position_features else 0
        pos_dim += MOTION_DIM if config.motion_features else 0
        pos_dim += len(CATEGORIES) if config.category_features else 0
        pos_dim += INTENT_DIM if config.intent_features else 0
        self.input_proj = (
            nn.Linear(config.input_dim + pos_dim, dim)
            if config.input_dim != dim or pos_dim else None
        )
        self.node_theta = nn.Linear(3, config.pos_embed_dim) if config.position_features else None
        self.node_fourier: Tensor
        self.register_buffer("node_fourier", graph.fourier_matrix(
            config.fourier_features, config.pos_embed_dim, config.fourier_sigma,
            config.fourier_seed + 1) if config.position_features else torch.zeros(0))
        self.layers = nn.ModuleList(STGCNLayer(config) for _ in range(config.num_layers))
        self.dropout = nn.Dropout(config.dropout)
        self.stop_head = nn.Linear(dim, 2)
        self.goal_head = nn.Linear(dim, config.num_goals)
        self.cause_head = nn.Linear(dim, config.num_causes)
        for name in ("relational_cues", "head_track_cues", "agent_interactions"):
            if not getattr(config, name):
                continue
            if not config.removal_head:
                raise ValueError(f"ModelConfig.{name}: only the removal head reads them, and "
                                 "removal_head is off; turn it on (--removal-head)")
            if config.input_dim <= CUE_DIM:
                raise ValueError(
                    f"ModelConfig.{name}: they come from the {CUE_DIM} track-cue channels at "
                    f"the end of the features, but input_dim is {config.input_dim}; extract "
                    "with track cues (--track-cues)")
        if config.interaction_rounds != 1 and not config.agent_interactions:
            raise ValueError(f"ModelConfig.interaction_rounds: {config.interaction_rounds} "
                             "rounds of messages, but agent_interactions is off; turn it on "
                             "(--agent-interactions) or leave the rounds at 1")
        if config.ego_intent and not config.removal_head:
            raise ValueError("ModelConfig.ego_intent: only the removal head reads the ego's "
                             "intent, and removal_head is off; turn it on (--removal-head)")
        if config.ego_intent and config.num_goals != len(GOALS):
            raise ValueError(f"ModelConfig.ego_intent: the goal head guesses the intent from "
                             f"the {len(GOALS)} behaviours of vocab.GOALS, but num_goals is "
                             f"{config.num_goals}; leave num_goals at {len(GOALS)}")
        if config.intent_features and not config.ego_intent:
            raise ValueError("ModelConfig.intent_features: the node inputs read the ego's "
                             "intent as the removal head does, and ego_intent is off; turn it "
                             "on (--ego-intent)")
        self.interactions = AgentInteractions(
            dim, config.interaction_rounds, INTENT_DIM if config.ego_intent else 0,
        ) if config.agent_interactions else None
        self.removal_head = nn.Sequential(
            nn.Linear(2 * dim + _head_cue_dim(config), dim), nn.ReLU(), nn.Linear(dim, 1),
        ) if config.removal_head else None

    def forward(self, batch: Batch, *, return_adjacency: bool = False) -> ModelOutput:
        """Run the network on a collated ``Batch`` (see ``forward_tensors``)."""
        return self.forward_tensors(
            batch.appearance,
            batch.position,
            batch.mask,
            batch.vulnerable,
            batch.context,
            category=batch.category,
            ego_pose=batch.ego_pose,
            intent=batch.intent,
            return_adjacency=return_adjacency,
        )

    def forward_tensors(
        self,
        appearance: Tensor,
        position: Tensor,
        mask: Tensor,
        vulnerable: Tensor,
        context: Tensor | None = None,
        *,
        category: Tensor | None = None,
        ego_pose: Tensor | None = None,
        intent: Tensor | None = None,
        return_adjacency: bool = False,
        removal: bool = True,
    ) -> ModelOutput:
        """Run the network on plain tensors.

        Args:
            appearance: a_i^t; node 0 = the ego's global feature.
            position: 3-D positions (node 0 is placed at the origin by the model).
            mask: node v exists at frame t; the ego (node 0) must be present at every frame.
            vulnerable: m = 1 (person, bicycle); node 0 is treated as non-vulnerable.
            context: static-scene context c^t, multiplied into the agent nodes' appearance
                when ``config.context`` is on.
            category: each node's index into ``vocab.CATEGORIES`` (-1: ego, padding); needed
                when ``config.category_features`` is on.
            ego_pose: the ego's pose per frame in the key frame's camera frame (x, z, yaw;
                ``Batch.ego_pose``); needed when ``config.motion_frame`` is "key".
            intent: the ego's intended manoeuvre (``Batch.intent``, (B, INTENT_DIM)), read by
                the removal head with ``config.ego_intent``; None: the goal head's own guess
                (its probabilities summed per manoeuvre, ``raist.data.intent.GOAL_COLUMNS``).
                With ``config.intent_features`` every node's input reads it too (None:
                "unknown" there, since the guess comes after the layers).
            return_adjacency: also return the G of every layer.
            removal: run the removal head (when the network has one); False skips it where
                only the Stop/Go logits are read (the masked rows of identification).

        Raises:
            ValueError: naming the input whose shape, dtype or values are wrong.

        Shape:
            appearance (B, D_in, T, V), position (B, 3, T, V), mask (B, T, V) bool,
            vulnerable (B, V) bool, context (B, D_in, T), category (B, V) int, ego_pose
            (B, T, 3) -> logits
            (B, 2), (B, goals), (B, causes); adjacency (B, L, T, V, V).
        """
        features, adjacency = self.encode(appearance, position, mask, vulnerable, context,
                                          category=category, ego_pose=ego_pose, intent=intent)
        pooled = self.dropout(self.readout(features, mask))
        goal_logits = self.goal_head(pooled)
        if removal and self.config.ego_intent and intent is None:
            intent = self.guessed_intent(goal_logits)
        return ModelOutput(
            stop_logits=self.stop_head(pooled),
            goal_logits=goal_logits,
            cause_logits=self.cause_head(pooled),
            adjacency=torch.stack(adjacency, dim=1) if return_adjacency else None,
            removal_logits=self.removal_logits(
                features, mask, pooled, appearance=appearance, intent=intent)
            if removal else None,
        )

    @staticmethod
    def guessed_intent(goal_logits: Tensor) -> Tensor:
        """The goal head's guess of the ego's intent: its probabilities summed per manoeuvre.

        Shape:
            goal_logits (B, len(GOALS)) -> (B, INTENT_DIM), the "unknown" flag at 0.
        """
        prob = torch.softmax(goal_logits.detach(), dim=1)
        parts = [prob[:, list(cols)].sum(dim=1) for cols in GOAL_COLUMNS]
        return torch.stack([*parts, torch.zeros_like(parts[0])], dim=1)

    def removal_logits(self, features: Tensor, mask: Tensor, pooled: Tensor,
                       appearance: Tensor | None = None,
                       intent: Tensor | None = None) -> Tensor | None:
        """The removal head on every node: its mean over its frames beside the pooled clip.

        With ``config.head_track_cues`` the head also reads each node's track cues (the last
        ``CUE_DIM`` channels of ``appearance``), with ``config.relational_cues`` its
        ``relational_cues`` among the nodes of ``mask``, and with ``config.agent_interactions``
        the messages of the other agents of ``mask`` (``AgentInteractions``); with
        ``config.ego_intent`` the head and the messages also read ``intent`` (B, INTENT_DIM).

        A node's entry depends on the others only through the graph layers, those cues and
        those messages, all recomputed from the nodes present, so masking a node leaves the
        other entries what removing its track gives. None without the head.

        Shape:
            features (B, D, T, V), mask (B, T, V), pooled (B, D), appearance (B, D_in, T, V)
            -> (B, V).
        """
        if self.removal_head is None:
            return None
        weight = mask[:, None].to(features.dtype)  # (B, 1, T, V)
        node = (features * weight).sum(dim=2) / weight.sum(dim=2).clamp(min=1.0)  # (B, D, V)
        node = node.transpose(1, 2)  # (B, V, D)
        parts = [node, pooled[:, None].expand_as(node)]  # (B, V, D) each
        cfg = self.config
        if cfg.ego_intent and (intent is None or intent.shape != (node.shape[0], INTENT_DIM)):
            raise ValueError(
                f"RAIST.removal_logits: ModelConfig.ego_intent is on, so intent must have "
                f"shape ({node.shape[0]}, {INTENT_DIM}) (Batch.intent), got "
                f"{None if intent is None else tuple(intent.shape)}")
        if cfg.relational_cues or cfg.head_track_cues or cfg.agent_interactions:
            if appearance is None:
                raise ValueError("RAIST.removal_logits: ModelConfig.relational_cues, "
                                 "head_track_cues or agent_interactions is on, so pass the "
                                 "appearance its track-cue channels come from")
            cues = node_cues(appearance, mask)  # (B, V, CUE_DIM)
            agents = mask.any(dim=1)  # (B, V)
            agents[:, 0] = False  # the ego is not an agent
            if cfg.head_track_cues:
                parts.append(cues)
            if cfg.relational_cues:
                parts.append(relational_cues(cues, agents))  # (B, V, R)
            if self.interactions is not None:
                parts.append(self.interactions(
                    cues, agents, intent if cfg.ego_intent else None))  # (B, V, 2D)
        if cfg.ego_intent:
            assert intent is not None  # checked above
            parts.append(intent.to(node.dtype)[:, None].expand(-1, node.shape[1], -1))
        both = torch.cat(parts, dim=-1)  # (B, V, 2D [+ CUE_DIM] [+ R] [+ 2D])
        return self.removal_head(self.dropout(both)).squeeze(-1)  # (B, V)

    def readout(self, features: Tensor, mask: Tensor) -> Tensor:
        """Pool the last layer's node features into one vector per clip (``config.readout``).

        Shape:
            features (B, D, T, V), mask (B, T, V) -> (B, D).
        """
        if self.config.readout == "ego":
            return features[..., 0].mean(dim=2)  # (B, D); node 0 exists at every frame
        if self.config.readout == "max":
            lowest = torch.finfo(features.dtype).min
            top = torch.where(mask[:, None], features, lowest).amax(dim=3)  # (B, D, T)
            return top.mean(dim=2)  # the ego is valid at every frame, so top is finite
        mean = _masked_mean(features, mask)  # (B, D), over every valid (node, frame)
        if self.config.readout == "mean":
            return mean
        # the nodes at the last frame (the key frame); the ego is always valid there
        last = _masked_mean(features[:, :, -1:], mask[:, -1:])  # (B, D)
        return last if self.config.readout == "last" else 0.5 * (mean + last)

    def encode(
        self,
        appearance: Tensor,
        position: Tensor,
        mask: Tensor,
        vulnerable: Tensor,
        context: Tensor | None = None,
        *,
        category: Tensor | None = None,
        ego_pose: Tensor | None = None,
        intent: Tensor | None = None,
    ) -> tuple[Tensor, list[Tensor]]:
        """Node features after the last layer, and the G of every layer (before pooling).

        With ``config.intent_features`` every node's input ends with ``intent`` (B, INTENT_DIM;
        None: "unknown"), the same on every node and frame, so masking a node still equals
        removing its track.

        Shape:
            inputs as ``forward_tensors`` -> (B, D, T, V) and L x (B, T, V, V).
        """
        self._check_inputs(appearance, position, mask, vulnerable, context, category, ego_pose)
        ego = torch.zeros_like(mask[:1, :1, :])  # (1, 1, V) bool
        ego[..., 0] = True
        position = torch.where(mask[:, None] & ~ego[:, None], position, 0.0)  # (B, 3, T, V)
        vulnerable = vulnerable & ~ego[:, 0]  # (B, V)
        x = torch.where(mask[:, None], appearance, 0.0)  # (B, D_in, T, V)
        if self.config.context and context is not None:
            ego_col = ego[:, None]  # (1, 1, 1, V)
            factor = torch.where(ego_col, 1.0, context[..., None])  # (B, D_in, T, V)
            x = x * factor  # a * c on the agents, the ego's global feature unchanged
        if self.input_proj is not None:
            node_position = position  # (B, 3, T, V) what the node inputs see
            if self.config.motion_frame == "key":
                assert ego_pose is not None  # checked in _check_inputs
                node_position = torch.where(mask[:, None], key_frame_positions(
                    position, ego_pose), 0.0)  # (B, 3, T, V)
            x = x.permute(0, 2, 3, 1)  # (B, T, V, D_in)
            if self.node_theta is not None:
                pos = node_position.permute(0, 2, 3, 1) * self.config.position_scale  # (B,T,V,3)
                enc = graph.fourier_features(self.node_theta(pos), self.node_fourier)  # (.., 2k)
                x = torch.cat([x, enc], dim=-1)  # (B, T, V, D_in + 2k)
            if self.config.motion_features:
                motion = motion_features(node_position, mask, self.config.position_scale)
                x = torch.cat([x, motion], dim=-1)  # (B, T, V, .. + 6)
            if self.config.category_features:
                assert category is not None  # checked in _check_inputs
                known = (category >= 0) & ~ego[:, 0]  # (B, V)
                onehot = torch.nn.functional.one_hot(category.clamp(min=0), len(CATEGORIES))
                onehot = (onehot * known[..., None]).to(x.dtype)  # (B, V, classes)
                onehot = onehot[:, None].expand(-1, x.shape[1], -1, -1)  # (B, T, V, classes)
                x = torch.cat([x, onehot], dim=-1)  # (B, T, V, .. + classes)
            if self.config.intent_features:
                x = torch.cat([x, self._node_intent(intent, x)], dim=-1)  # (.., + INTENT_DIM)
            x = self.input_proj(x).permute(0, 3, 1, 2)  # (B, D, T, V)
            x = zero_invalid(x, mask)
        if not self.config.ego_feature:
            x = torch.where(ego[:, None], 0.0, x)  # (B, D, T, V): the ego node's input is zeros
        adjacency: list[Tensor] = []
        for layer in self.layers:
            x, g = layer(x, position, mask, vulnerable)  # (B, D, T, V), (B, T, V, V)
            adjacency.append(g)
        return x, adjacency

    @staticmethod
    def _node_intent(intent: Tensor | None, x: Tensor) -> Tensor:
        """``intent`` (B, INTENT_DIM; None: "unknown") on every node and frame of ``x``.

        Shape:
            x (B, T, V, C) -> (B, T, V, INTENT_DIM).
        """
        B, T, V, _ = x.shape
        if intent is None:
            intent = torch.from_numpy(intent_vector(None)).to(x).expand(B, -1)
        elif tuple(intent.shape) != (B, INTENT_DIM) or not bool(torch.isfinite(intent).all()):
            raise ValueError(f"RAIST input 'intent': ModelConfig.intent_features is on, so "
                             f"intent must be finite with shape ({B}, {INTENT_DIM}) "
                             f"(Batch.intent) or None, got {tuple(intent.shape)}")
        return intent.to(x.dtype)[:, None, None].expand(B, T, V, INTENT_DIM)

    def _check_inputs(
        self,
        appearance: Tensor,
        position: Tensor,
        mask: Tensor,
        vulnerable: Tensor,
        context: Tensor | None,
        category: Tensor | None = None,
        ego_pose: Tensor | None = None,
    ) -> None:
        din = self.config.input_dim
        if appearance.dim() != 4:
            raise _shape_error("appearance", "4 dims (B, D_in, T, V)", appearance)
        B, D, T, V = appearance.shape
        if din != D:
            raise _shape_error(
                "appearance", f"(B, D_in={din}, T, V)", appearance,
                "use features of config.input_dim channels or set ModelConfig.input_dim",
            )
        if B < 1 or T < 1 or V < 1:
            raise _shape_error("appearance", "B, T, V >= 1 (V includes the ego node)", appearance)
        for name, value in (("appearance", appearance), ("position", position)):
            if not value.is_floating_point():
                raise _shape_error(name, "a floating-point tensor", value, "convert with .float()")
        if tuple(position.shape) != (B, 3, T, V):
            raise _shape_error("position", f"(B, 3, T, V) = {(B, 3, T, V)}", position)
        if tuple(mask.shape) != (B, T, V) or mask.dtype != torch.bool:
            raise _shape_error("mask", f"bool (B, T, V) = {(B, T, V)}", mask)
        if tuple(vulnerable.shape) != (B, V) or vulnerable.dtype != torch.bool:
            raise _shape_error("vulnerable", f"bool (B, V) = {(B, V)}", vulnerable)
        if self.config.category_features:
            if category is None:
                raise ValueError(
                    "RAIST input 'category': ModelConfig.category_features is on but no "
                    "category was given; pass batch.category (raist.data.collate builds it)")
            if tuple(category.shape) != (B, V) or category.dtype != torch.int64:
                raise _shape_error("category", f"int64 (B, V) = {(B, V)}", category)
            if bool((category >= len(CATEGORIES)).any()) or bool((category < -1).any()):
                raise ValueError(f"RAIST input 'category': expected -1 or an index below "
                                 f"{len(CATEGORIES)} (vocab.CATEGORIES)")
        if self.config.motion_frame == "key":
            if ego_pose is None:
                raise ValueError(
                    "RAIST input 'ego_pose': ModelConfig.motion_frame is 'key' but no ego_pose "
                    "was given; pass batch.ego_pose (raist.data.collate builds it)")
            if tuple(ego_pose.shape) != (B, T, 3) or not ego_pose.is_floating_point():
                raise _shape_error("ego_pose", f"float (B, T, 3) = {(B, T, 3)}", ego_pose)
            if not bool(torch.isfinite(ego_pose).all()):
                raise ValueError("RAIST input 'ego_pose': expected finite values, got NaN/inf")
        if context is not None and tuple(context.shape) != (B, din, T):
            raise _shape_error("context", f"(B, D_in, T) = {(B, din, T)} or None", context)
        if not bool(mask[:, :, 0].all()):
            raise ValueError(
                "RAIST input 'mask': node 0 (the ego) must be present at every frame, "
                "got mask[:, :, 0] with False entries; build batches with raist.data.collate"
            )
        for name, value in (("position", position), ("appearance", appearance)):
            if bool(torch.isfinite(value.sum())):  # one cheap pass when all is finite
                continue
            bad = ~torch.isfinite(value) & mask[:, None]
            if bool(bad.any()):
                b, _, t, v = (int(i) for i in torch.nonzero(bad)[0])
                raise ValueError(
                    f"RAIST input {name!r}: expected finite values where mask is True, got "
                    f"NaN/inf at batch {b}, frame {t}, node {v} ({int(bad.sum())} entries); "
                    "mark those frames absent in the mask or fix the values"
                )
        if context is not None and not bool(torch.isfinite(context).all()):
            raise ValueError("RAIST input 'context': expected finite values, got NaN/inf")


def flops_per_clip(config: ModelConfig, num_frames: int, num_nodes: int) -> int:
    """Analytic FLOPs (2 x multiply-adds) of one clip's forward pass.

    Counts the matrix products and convolutions (what ``torch.utils.flop_counter`` counts):
    input projection, per layer phi, omega, f_a, theta, the Fourier product and W_p, G X, W^a
    and the temporal convolution, the three heads and the removal head. Element-wise work (exp,
    cos, batch norm, masking) is left out; it is O(T V^2) against the O(T V D^2) of the
    products.

    Args:
        config: the network's configuration.
        num_frames: T.
        num_nodes: V, nodes including the ego (N agents + 1).
    """
    T, V = num_frames, num_nodes
    D, d, k = config.hidden_dim, config.pos_embed_dim, config.fourier_features
    nodes = T * V
    extra = (2 * k if config.position_features else 0) + (
        MOTION_DIM if config.motion_features else 0) + (
        len(CATEGORIES) if config.category_features else 0) + (
        INTENT_DIM if config.intent_features else 0)  # inputs appended to a_i^t
    macs = nodes * 3 * d + nodes * d * k if config.position_features else 0  # theta, 2 pi B theta
    if config.input_dim != D or extra:  # the projection of [a, gamma, motion]
        macs += nodes * (config.input_dim + extra) * D
    classes = 2 if config.vulnerability_weights else 1
    per_layer = 2 * nodes * D * D  # phi, omega
    per_layer += T * V * V * D  # f_a
    per_layer += nodes * 3 * d * classes  # theta_m
    if config.fourier_mapping:
        per_layer += nodes * d * k + T * V * V * 2 * k  # 2 pi B theta; pairwise W_p gamma
    else:
        per_layer += nodes * d  # W_p theta per node
    per_layer += T * V * V * D + nodes * D * D  # G X, W^a
    kernel = config.temporal_kernel if config.temporal_conv else 1
    per_layer += nodes * D * D * kernel  # temporal convolution
    macs += config.num_layers * per_layer
    macs += D * (2 + config.num_goals + config.num_causes)  # heads
    if config.removal_head:
        # the removal head's two layers on every node
        macs += V * ((2 * D + _head_cue_dim(config)) * D + D)
    if config.agent_interactions:
        pair = PAIR_GEOMETRY_DIM + (INTENT_DIM if config.ego_intent else 0)
        macs += V * V * ((2 * CUE_DIM + pair) * D + D * D)
    return 2 * macs
