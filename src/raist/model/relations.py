"""Relational cues of the removal head: where each agent stands among the clip's other agents.

A per-track classifier (``raist.risk.supervised``) reads numbers such as ``distance_rank`` and
``ahead_in_path`` that compare a track with the others. The graph's node inputs leave them out,
because a node's input must depend on its own track alone for masking a node to equal removing
its track (``raist.features.cues``). The removal head can read them without breaking that: it
scores a node from the clip it is given, and the cues below are recomputed from the nodes that
clip holds, so a masked node drops out of the others' ranks exactly as a removed track would.

The cues are computed from the track-cue channels (``raist.features.cues.CUE_NAMES``), the last
``CUE_DIM`` channels of every agent node's appearance, one value per node (constant over the
frames where the track is present). Positions are the ``_key`` ones of
``raist.risk.track_features``: each track's last sighting carried into the key frame's axes, so
that a parked car last seen while the ego was turning is placed where it stands now, in the
ego's path. ``RELATION_NAMES`` (B, V, R), 0 on the ego and on absent nodes; ranks and counts
enter as ``log(1 + n)``:

- ``distance_rank``: rank of the distance at the track's reference frame (0 = nearest);
- ``beyond_nearest``: ``symlog`` of how much farther than the nearest agent it is [m];
- ``present_rank``: rank of the distance among the agents present at the key frame (0 when
  the agent is not present there) and ``present``, the flag;
- ``in_path``: within ``LANE_HALF_WIDTH`` of the ego's path and ahead of the ego;
- ``ahead_in_path``: agents in the path nearer along it than this one (whether this one is in
  the path or not, as ``raist.risk.track_features``); ``beyond_in_path``: agents in the path
  farther than this one;
- ``crossing_rank``: rank of the time to reach the ego's path among the agents that reach it
  (0 for the others), and ``crosses_path``, the flag;
- ``approach_rank``: rank of the distance of closest approach among the agents with a velocity;
- ``agents``, ``agents_in_path``: the numbers of agents and of agents in the path.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from raist.features.cues import CUE_DIM, CUE_NAMES

RELATION_NAMES: tuple[str, ...] = (
    "distance_rank", "beyond_nearest", "present_rank", "present", "in_path", "ahead_in_path",
    "beyond_in_path", "crossing_rank", "crosses_path", "approach_rank", "agents",
    "agents_in_path",
)  # fmt: skip

#: Channels of ``relational_cues``.
RELATION_DIM = len(RELATION_NAMES)


def node_cues(appearance: Tensor, mask: Tensor) -> Tensor:
    """Each node's track-cue vector: the last ``CUE_DIM`` appearance channels, per node.

    Shape:
        appearance (B, D_in, T, V), mask (B, T, V) -> (B, V, CUE_DIM); zeros where absent.
    """
    weight = mask[:, None].to(appearance.dtype)  # (B, 1, T, V)
    # where, not a product with the mask: what absent entries hold (NaN too) must not count
    cues = torch.where(mask[:, None], appearance[:, -CUE_DIM:], 0.0)  # (B, C, T, V)
    total = cues.sum(dim=2)  # (B, C, V)
    return (total / weight.sum(dim=2).clamp(min=1.0)).transpose(1, 2)  # (B, V, C)


def _rank(value: Tensor, eligible: Tensor) -> Tensor:
    """Rank of ``value`` among the ``eligible`` entries of its row (ties by index); 0 elsewhere.

    Shape:
        value (B, V), eligible (B, V) bool -> (B, V) float.
    """
    index = torch.arange(value.shape[1], device=value.device)
    before = (value[:, None, :] < value[:, :, None]) | (
        (value[:, None, :] == value[:, :, None]) & (index[None, :] < index[:, None]))
    rank = (before & eligible[:, None, :]).sum(dim=2)  # (B, V): eligible j before i
    return torch.where(eligible, rank, 0).to(value.dtype)


def _count(flags: Tensor) -> Tensor:
    """log(1 + n) of a count."""
    return torch.log1p(flags.to(torch.float32))


def relational_cues(cues: Tensor, agents: Tensor) -> Tensor:
    """The ``RELATION_NAMES`` of every agent node among the ``agents`` of its clip.

    Args:
        cues: each node's track-cue vector (``node_cues``).
        agents: the node is an agent present in the clip (not the ego, not padding, not masked).

    Shape:
        cues (B, V, CUE_DIM), agents (B, V) bool -> (B, V, RELATION_DIM).
    """
    from raist.risk.track_features import LANE_HALF_WIDTH  # raist.risk imports the model

    col = {name: cues[..., k] for k, name in enumerate(CUE_NAMES)}  # (B, V) each, symlog'ed
    half_width = math.log1p(LANE_HALF_WIDTH)  # the path's half width on the symlog scale
    distance = torch.expm1(col["distance_key"].clamp(min=0.0))  # [m], back from symlog
    nearest = torch.where(agents, distance, math.inf).amin(dim=1, keepdim=True)  # (B, 1)
    beyond = torch.where(agents, torch.log1p((distance - nearest).clamp(min=0.0)), 0.0)
    present = agents & (col["present_at_key"] > 0.5)
    in_path = agents & (col["path_offset_key"].abs() <= half_width) & (col["z_key"] > 0)
    z = col["z_key"]
    closer = (z[:, None, :] < z[:, :, None]) & in_path[:, None, :]  # (B, V, V): j closer than i
    ahead = closer.sum(dim=2)  # (B, V)
    farther = (z[:, None, :] > z[:, :, None]) & in_path[:, None, :]
    beyond_path = farther.sum(dim=2)
    crosses = agents & (col["crosses_path"] > 0.5)
    moving = agents & (col["has_velocity"] > 0.5)
    n_agents = agents.sum(dim=1, keepdim=True).expand_as(agents)  # (B, V)
    n_path = in_path.sum(dim=1, keepdim=True).expand_as(agents)
    out = torch.stack([
        torch.log1p(_rank(col["distance_key"], agents)),
        beyond,
        torch.log1p(_rank(col["distance_key"], present)),
        present.to(cues.dtype),
        in_path.to(cues.dtype),
        _count(ahead),
        _count(beyond_path),
        torch.log1p(_rank(col["t_cross"], crosses)),
        crosses.to(cues.dtype),
        torch.log1p(_rank(col["dca"], moving)),
        _count(n_agents),
        _count(n_path),
    ], dim=-1).to(cues.dtype)  # (B, V, R)
    return torch.where(agents[..., None], out, 0.0)


def _symlog(value: Tensor) -> Tensor:
    return torch.sign(value) * torch.log1p(value.abs())


def _symexp(value: Tensor) -> Tensor:
    return torch.sign(value) * torch.expm1(value.abs())


#: Channels of a pair's geometry in ``AgentInteractions``: where the sender stands from the
#: receiver (``symlog`` of dx, dz and the distance [m], key frame's axes), whether the sender is
#: in the ego's path, and whether it is in the path and nearer to the ego than the receiver.
PAIR_GEOMETRY_DIM = 5


class AgentInteractions(nn.Module):
    """Messages between the agents of a clip, for the removal head: who else is there, and where.

    Agent i receives from every other agent j of the clip the message
    ``phi([c_i, c_j, g_ij])``, with ``c`` the track-cue vectors (``node_cues``) and ``g_ij`` the
    pair's geometry (``PAIR_GEOMETRY_DIM``); ``phi`` is a two-layer perceptron. The output is the
    mean and the maximum of the messages over the senders, so that a queued car can learn that
    its stop is explained by a crossing car ahead of it, and two crossing cars can be compared
    with each other. Only the ``agents`` of the clip send, so a masked node drops out of every
    other agent's messages exactly as a removed track would.

    With ``rounds`` > 1 the messages pass again: round r + 1 sends
    ``phi_r+1([c_i, h_i, c_j, h_j, g_ij])``, with ``h`` the pooled messages of round r, so that
    what a queued car heard (a crossing car explains its stop) reaches the agents around it;
    the output is the last round's.

    With ``context_dim`` > 0 every message also reads a vector of the whole clip (the ego's
    intended manoeuvre, ``raist.data.intent``): which crossing car blocks the ego depends on
    where the ego goes.

    Shape:
        cues (B, V, CUE_DIM), agents (B, V) bool, context (B, context_dim) -> (B, V, 2 * hidden);
        0 where not an agent.
    """

    def __init__(self, hidden: int, rounds: int = 1, context_dim: int = 0) -> None:
        super().__init__()
        if rounds < 1:
            raise ValueError(f"AgentInteractions: rounds must be >= 1, got {rounds}")
        self.hidden = hidden
        self.rounds = rounds
        self.context_dim = context_dim
        pair = PAIR_GEOMETRY_DIM + context_dim
        self.message = nn.Sequential(
            nn.Linear(2 * CUE_DIM + pair, hidden), nn.ReLU(),
            nn.Linear(hidden, hidden), nn.ReLU())
        node = CUE_DIM + 2 * hidden  # an agent's cues and what it heard
        self.later = nn.ModuleList(
            nn.Sequential(nn.Linear(2 * node + pair, hidden), nn.ReLU(),
                          nn.Linear(hidden, hidden), nn.ReLU())
            for _ in range(rounds - 1))

    @property
    def out_dim(self) -> int:
        """Width of the output per agent: the mean and the maximum message."""
        return 2 * self.hidden

    def forward(self, cues: Tensor, agents: Tensor, context: Tensor | None = None) -> Tensor:
        """Pooled messages from the other agents of the clip to every agent."""
        from raist.risk.track_features import LANE_HALF_WIDTH  # raist.risk imports the model

        B, V, _ = cues.shape
        col = {name: cues[..., k] for k, name in enumerate(CUE_NAMES)}  # (B, V) each
        x, z = _symexp(col["x_key"]), _symexp(col["z_key"])  # [m]
        dx = x[:, None, :] - x[:, :, None]  # (B, V, V): sender j (last) from receiver i
        dz = z[:, None, :] - z[:, :, None]
        in_path = agents & (col["path_offset_key"].abs() <= math.log1p(LANE_HALF_WIDTH)) & (z > 0)
        nearer = in_path[:, None, :] & (z[:, None, :] < z[:, :, None])  # (B, V, V)
        eye = torch.eye(V, dtype=torch.bool, device=cues.device)
        sends = agents[:, None, :] & agents[:, :, None] & ~eye  # (B, V, V): j -> i
        # hypot's gradient at (0, 0) is NaN (the diagonal, padded pairs): the pairs that send
        # nothing take the distance without a gradient, the same value
        distance = torch.where(sends, torch.hypot(torch.where(sends, dx, 1.0),
                                                  torch.where(sends, dz, 1.0)),
                               torch.hypot(dx, dz).detach())
        geometry = torch.stack([
            _symlog(dx), _symlog(dz), torch.log1p(distance),
            in_path[:, None, :].expand(B, V, V).to(cues.dtype), nearer.to(cues.dtype),
        ], dim=-1)  # (B, V, V, G)
        if self.context_dim:
            if context is None or context.shape != (B, self.context_dim):
                raise ValueError(f"AgentInteractions: context expected shape ({B}, "
                                 f"{self.context_dim}), got "
                                 f"{None if context is None else tuple(context.shape)}")
            geometry = torch.cat([geometry, context.to(cues.dtype)[:, None, None].expand(
                B, V, V, self.context_dim)], dim=-1)  # (B, V, V, G + C)
        weight = sends[..., None].to(cues.dtype)
        count = weight.sum(dim=2).clamp(min=1.0)  # (B, V, 1)

        def pooled(phi: nn.Module, node: Tensor) -> Tensor:
            pair = torch.cat([node[:, :, None].expand(B, V, V, -1),
                              node[:, None, :].expand(B, V, V, -1), geometry], dim=-1)
            message = phi(pair) * weight  # (B, V, V, H); 0 into and out of a non-agent
            # messages are >= 0 after the ReLU, so 0 is the maximum of no message
            return torch.cat([message.sum(dim=2) / count, message.amax(dim=2)], dim=-1)

        heard = pooled(self.message, cues)
        for phi in self.later:
            heard = pooled(phi, torch.cat([cues, heard], dim=-1))
        return heard
