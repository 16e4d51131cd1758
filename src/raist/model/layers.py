"""Layers of the RAIST network: masked batch norm, the edge function module, the ST-GCN layer.

Layout: ``(B, C, T, V)`` = batch, channels, frames, nodes; ``mask`` is ``(B, T, V)`` bool and
every layer returns zeros at the (node, frame) entries where ``mask`` is False, so padding and
absent nodes never reach a valid entry.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from raist.config import ModelConfig
from raist.model import graph


def zero_invalid(x: Tensor, mask: Tensor) -> Tensor:
    """Zero the features of absent (node, frame) entries.

    Shape:
        x (B, C, T, V), mask (B, T, V) -> (B, C, T, V).
    """
    return x * mask[:, None].to(x.dtype)  # (B, C, T, V)


class MaskedBatchNorm(nn.Module):
    """Batch norm over channels whose statistics use only the valid (node, frame) entries.

    In training mode the mean and (biased) variance are taken over the valid entries of the
    batch and the running statistics are updated with the unbiased variance, as
    ``nn.BatchNorm2d`` does; in eval mode the running statistics are used. Invalid entries are
    zero on output, so removing a node and masking it give the same result in both modes.

    Shape:
        x (B, C, T, V), mask (B, T, V) -> (B, C, T, V).
    """

    def __init__(self, channels: int, *, eps: float = 1e-5, momentum: float = 0.1) -> None:
        super().__init__()
        self.eps = eps
        self.momentum = momentum
        self.weight = nn.Parameter(torch.ones(channels))
        self.bias = nn.Parameter(torch.zeros(channels))
        self.running_mean: Tensor
        self.running_var: Tensor
        self.register_buffer("running_mean", torch.zeros(channels))
        self.register_buffer("running_var", torch.ones(channels))

    def forward(self, x: Tensor, mask: Tensor) -> Tensor:
        """Normalise ``x`` (see the class docstring)."""
        weight = mask[:, None].to(x.dtype)  # (B, 1, T, V)
        if self.training:
            count = weight.sum().clamp(min=1.0)
            mean = (x * weight).sum(dim=(0, 2, 3)) / count  # (C,)
            centred = (x - mean[None, :, None, None]) * weight  # (B, C, T, V)
            var = (centred * centred).sum(dim=(0, 2, 3)) / count  # (C,)
            with torch.no_grad():
                unbiased = var * count / (count - 1.0).clamp(min=1.0)
                self.running_mean.lerp_(mean.detach(), self.momentum)
                self.running_var.lerp_(unbiased.detach(), self.momentum)
        else:
            mean, var = self.running_mean, self.running_var
        scale = self.weight / torch.sqrt(var + self.eps)  # (C,)
        shift = self.bias - mean * scale  # (C,)
        out = torch.addcmul(shift[None, :, None, None], x, scale[None, :, None, None])
        return out * weight  # (B, C, T, V)


class EdgeFunction(nn.Module):
    """The parameters of one layer's edge function; the math lives in ``raist.model.graph``.

    Holds phi and omega (C -> D linear maps), theta_m (R^3 -> R^d linear, one per vulnerability
    class, or one shared without ``vulnerability_weights``), W_p (2k -> 1, or d -> 1 without
    ``fourier_mapping``) and the fixed Fourier matrix B as a buffer.

    Shape:
        features (B, C, T, V), position (B, 3, T, V), mask (B, T, V), vulnerable (B, V)
        -> G (B, T, V, V).
    """

    def __init__(self, channels: int, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        dim, d, k = config.hidden_dim, config.pos_embed_dim, config.fourier_features
        self.phi = nn.Linear(channels, dim)
        self.omega = nn.Linear(channels, dim)
        self.num_classes = 2 if config.vulnerability_weights else 1
        self.theta = nn.Linear(3, self.num_classes * d)  # theta_0 | theta_1 stacked
        self.w_p = nn.Linear(2 * k if config.fourier_mapping else d, 1)
        self.fourier: Tensor
        self.register_buffer(
            "fourier", graph.fourier_matrix(k, d, config.fourier_sigma, config.fourier_seed)
        )

    def embed_position(self, position: Tensor, vulnerable: Tensor) -> Tensor:
        """theta_{m_i}(p_i) per node.

        Shape:
            position (B, 3, T, V), vulnerable (B, V) -> (B, T, V, d).
        """
        pos = position.permute(0, 2, 3, 1) * self.config.position_scale  # (B, T, V, 3)
        theta = self.theta(pos)  # (B, T, V, classes * d)
        if self.num_classes == 1:
            return theta
        th0, th1 = theta.chunk(2, dim=-1)  # (B, T, V, d) each
        return torch.where(vulnerable[:, None, :, None], th1, th0)  # (B, T, V, d)

    def forward(
        self, features: Tensor, position: Tensor, mask: Tensor, vulnerable: Tensor
    ) -> Tensor:
        """The row-normalised interaction graph G (see the class docstring)."""
        x = features.permute(0, 2, 3, 1).contiguous()  # (B, T, V, C)
        return self.from_channels_last(x, position, mask, vulnerable)

    def from_channels_last(
        self, x: Tensor, position: Tensor, mask: Tensor, vulnerable: Tensor
    ) -> Tensor:
        """``forward`` with the features already channels-last.

        Shape:
            x (B, T, V, C), position (B, 3, T, V), mask (B, T, V), vulnerable (B, V)
            -> (B, T, V, V).
        """
        f_a = graph.appearance_relation(self.phi(x), self.omega(x))  # (B, T, V, V)
        theta = self.embed_position(position, vulnerable)  # (B, T, V, d)
        fourier = self.fourier if self.config.fourier_mapping else None
        z = graph.positional_logit(theta, self.w_p.weight[0], self.w_p.bias[0], fourier)
        edges = graph.pair_mask(mask)  # (B, T, V, V)
        if self.config.distance_gate:
            pos = position.permute(0, 2, 3, 1)  # (B, T, V, 3)
            edges = edges & graph.distance_gate(pos, self.config.distance_threshold)
        return graph.interaction_graph(f_a, z, edges)  # (B, T, V, V)


class NodeTemporalConv(nn.Module):
    """Temporal convolution over tau frames, with separate weights per vulnerability class.

    Each node is convolved along T on its own ("same" zero padding), so the vulnerable and the
    non-vulnerable nodes are gathered into two stacks and each stack sees only its own weights.
    With ``kernel == 1`` there is no temporal message passing (the off switch).

    Shape:
        x (B, C, T, V), vulnerable (B, V) -> (B, C, T, V).
    """

    def __init__(self, channels: int, kernel: int, separate: bool) -> None:
        super().__init__()
        if kernel < 1 or kernel % 2 == 0:
            raise ValueError(f"temporal_kernel must be a positive odd number, got {kernel}")
        self.convs = nn.ModuleList(
            nn.Conv1d(channels, channels, kernel, padding=kernel // 2)
            for _ in range(2 if separate else 1)
        )

    def forward(self, x: Tensor, vulnerable: Tensor) -> Tensor:
        """Convolve every node along its frames (see the class docstring)."""
        B, C, T, V = x.shape
        nodes = x.permute(0, 3, 1, 2)  # (B, V, C, T) view
        if len(self.convs) == 1:
            out = self.convs[0](nodes.reshape(B * V, C, T))  # (B*V, C, T)
        else:
            sel = vulnerable.reshape(B * V)  # (B*V,)
            order = torch.cat([torch.nonzero(~sel).flatten(), torch.nonzero(sel).flatten()])
            n_plain = int((~sel).sum())
            b_idx, v_idx = order // V, order % V
            grouped = nodes[b_idx, v_idx]  # (B*V, C, T): non-vulnerable nodes first
            parts = [conv(chunk) for conv, chunk in
                     zip(self.convs, (grouped[:n_plain], grouped[n_plain:]), strict=True)
                     if chunk.shape[0]]
            inverse = torch.empty_like(order)
            inverse[order] = torch.arange(B * V, device=order.device)
            out = torch.cat(parts).index_select(0, inverse)  # (B*V, C, T) in node order
        return out.view(B, V, C, T).permute(0, 2, 3, 1)  # (B, C, T, V)


class STGCNLayer(nn.Module):
    """One ST-GCN layer (paper Eq. 6-7) with its own edge function and masked batch norm.

    ``G = edge(X)``; ``X' = ReLU(G X W^a)``; ``X_next = BN(ReLU(temporal_conv(X') + X))``;
    absent entries are zero after every step.

    Shape:
        x (B, C, T, V), position (B, 3, T, V), mask (B, T, V), vulnerable (B, V)
        -> (B, C, T, V) and G (B, T, V, V).
    """

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        channels = config.hidden_dim
        self.edge = EdgeFunction(channels, config)
        self.spatial = nn.Linear(channels, channels, bias=False)  # W^a
        kernel = config.temporal_kernel if config.temporal_conv else 1
        self.temporal = NodeTemporalConv(channels, kernel, config.vulnerability_weights)
        self.norm = MaskedBatchNorm(channels)

    def forward(
        self, x: Tensor, position: Tensor, mask: Tensor, vulnerable: Tensor
    ) -> tuple[Tensor, Tensor]:
        """Apply the layer; returns the new features and the G it used."""
        x_last = x.permute(0, 2, 3, 1).contiguous()  # (B, T, V, C)
        adjacency = self.edge.from_channels_last(x_last, position, mask, vulnerable)
        xw = self.spatial(x_last)  # (B, T, V, C)
        # rows of G are zero for absent entries, so X' is already zero there
        spatial = torch.relu(adjacency @ xw).permute(0, 3, 1, 2)  # (B, C, T, V)
        out = torch.relu(self.temporal(spatial, vulnerable) + x)  # (B, C, T, V)
        return self.norm(out, mask), adjacency  # norm zeroes absent entries
