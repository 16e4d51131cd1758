"""Layers of the RAIST network: masked batch norm, the edge function module, the ST-GCN layer.

Layout: ``(B, C, T, V)`` = batch, channels, frames, nodes; ``mask`` is ``(B, T, V)`` bool and
every layer returns zeros at the (node, frame) entries where ``mask`` is False, so padding and
absent nodes never reach a valid entry. Inside, the layers work channels-last, ``(B, T, V, C)``,
where every per-node map is one matrix product over rows; an ``STGCNLayer`` returns its
``(B, T, V, C)`` result seen as ``(B, C, T, V)`` (a permuted view), so the next layer reads it
back channels-last without a copy.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import torch
import torch.nn.functional as F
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
        return self.channels_last(x.permute(0, 2, 3, 1), mask).permute(0, 3, 1, 2)

    def channels_last(self, x: Tensor, mask: Tensor) -> Tensor:
        """``forward`` on channels-last features.

        Shape:
            x (B, T, V, C), mask (B, T, V) -> (B, T, V, C).
        """
        weight = mask[..., None].to(x.dtype)  # (B, T, V, 1)
        if self.training:
            count = weight.sum().clamp(min=1.0)
            mean = (x * weight).sum(dim=(0, 1, 2)) / count  # (C,)
            centred = (x - mean) * weight  # (B, T, V, C)
            var = (centred * centred).sum(dim=(0, 1, 2)) / count  # (C,)
            with torch.no_grad():
                unbiased = var * count / (count - 1.0).clamp(min=1.0)
                self.running_mean.lerp_(mean.detach(), self.momentum)
                self.running_var.lerp_(unbiased.detach(), self.momentum)
        else:
            mean, var = self.running_mean, self.running_var
        scale = self.weight / torch.sqrt(var + self.eps)  # (C,)
        shift = self.bias - mean * scale  # (C,)
        return torch.addcmul(shift, x, scale).mul_(weight)  # (B, T, V, C)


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

    def position_terms(self, position: Tensor, vulnerable: Tensor) -> tuple[Tensor, Tensor | None]:
        """The positional logit (f_p before its ReLU) and the distance gate of every pair.

        Shape:
            position (B, 3, T, V), vulnerable (B, V) -> (B, T, V, V) and (B, T, V, V) bool, or
            None without ``distance_gate``.
        """
        theta = self.embed_position(position, vulnerable)  # (B, T, V, d)
        fourier = self.fourier if self.config.fourier_mapping else None
        z = graph.positional_logit(theta, self.w_p.weight[0], self.w_p.bias[0], fourier)
        gate = None
        if self.config.distance_gate:
            pos = position.permute(0, 2, 3, 1)  # (B, T, V, 3)
            gate = graph.distance_gate(pos, self.config.distance_threshold)  # (B, T, V, V)
        return z, gate

    def forward(
        self, features: Tensor, position: Tensor, mask: Tensor, vulnerable: Tensor
    ) -> Tensor:
        """The row-normalised interaction graph G (see the class docstring)."""
        x = features.permute(0, 2, 3, 1)  # (B, T, V, C)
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
        z, gate = self.position_terms(position, vulnerable)  # (B, T, V, V) each
        return edge_graph(f_a, z, gate, mask)


def edge_graph(
    appearance_logit: Tensor, position_logit: Tensor, gate: Tensor | None, mask: Tensor
) -> Tensor:
    """G from the pair logits: edges between valid nodes that pass the gate.

    Shape:
        appearance_logit, position_logit (B, T, V, V), gate (B, T, V, V) bool or None,
        mask (B, T, V) -> (B, T, V, V).
    """
    edges = graph.pair_mask(mask)  # (B, T, V, V)
    if gate is not None:
        edges = edges & gate
    return graph.interaction_graph(appearance_logit, position_logit, edges)


class NodeTemporalConv(nn.Module):
    """Temporal convolution over tau frames, with separate weights per vulnerability class.

    Each node is convolved along T on its own ("same" zero padding). The ``nn.Conv1d`` modules
    hold the weights; the convolution is computed as one matrix product per class that maps
    every (node, frame) entry to its tau taps, ``(C) -> (tau, C)``, followed by a sum of the taps
    shifted along T. With two classes the (node, frame) rows of each class are gathered
    node by node, so each class's product sees only its own nodes. With ``kernel == 1`` there
    is no temporal message passing (the off switch).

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
        return self.channels_last(x.permute(0, 2, 3, 1), vulnerable).permute(0, 3, 1, 2)

    def channels_last(self, x: Tensor, vulnerable: Tensor) -> Tensor:
        """``forward`` on channels-last features.

        Shape:
            x (B, T, V, C), vulnerable (B, V) -> (B, T, V, C).
        """
        if len(self.convs) == 1:
            return _convolve_frames(x, self.convs[0])  # frames are dim 1 of (B, T, V, C)
        B, T, V, C = x.shape
        rows = x.reshape(B * T * V, C)  # (B*T*V, C), row (b, t, v) = (b T + t) V + v
        out = x.new_empty(B * T * V, C)
        frames = torch.arange(T, device=x.device)  # (T,)
        for conv, nodes in zip(self.convs, (~vulnerable, vulnerable), strict=True):
            b, v = torch.nonzero(nodes, as_tuple=True)  # (n,) each
            if b.numel() == 0:
                continue
            index = ((b[:, None] * T + frames) * V + v[:, None]).reshape(-1)  # (n*T,)
            grouped = rows.index_select(0, index).view(-1, T, C)  # (n, T, C): node by node
            out.index_copy_(0, index, _convolve_frames(grouped, conv).view(-1, C))
        return out.view(B, T, V, C)


def _convolve_frames(x: Tensor, conv: nn.Conv1d) -> Tensor:
    """``conv`` along dim 1 (the frames) of channels-last features, as a product over the taps.

    ``conv(x)[t] = b + sum_j W_j x[t + j - tau // 2]`` (zero outside the clip): one product
    ``x (C) -> [W_0 x, ..., W_{tau-1} x]`` per entry, then each tap's slice shifted along T and
    added.

    Shape:
        x (n, T, ..., C) -> (n, T, ..., C).
    """
    kernel, channels = conv.kernel_size[0], conv.out_channels
    mid = kernel // 2
    weight = conv.weight.permute(2, 0, 1).reshape(kernel * channels, -1)  # (tau C_out, C_in)
    taps = F.linear(x, weight)  # (n, T, ..., tau C_out)
    out = taps[..., mid * channels : (mid + 1) * channels] + conv.bias  # (n, T, ..., C)
    T = x.shape[1]
    for j in range(kernel):
        shift = j - mid  # tap j reads frame t + shift
        if j == mid or abs(shift) >= T:
            continue
        lo, hi = max(0, -shift), T - max(0, shift)  # output frames that have frame t + shift
        tap = taps[..., j * channels : (j + 1) * channels]
        out[:, lo:hi] += tap[:, lo + shift : hi + shift]
    return out


@dataclass
class LayerTerms:
    """The terms of one layer's graph that do not depend on which nodes are masked out.

    z (the positional logit) and the distance gate of a pair depend only on the two nodes'
    positions and classes. f_a and X W^a depend on the layer's input features, which, for the
    first layer, are computed per node from that node's own inputs. So after masking nodes out
    of a clip (removing tracks), the terms of the full clip are still exact at every pair that
    stays valid, and the masked pairs are cut by the edge mask.

    Shapes:
        position_logit: (B, T, V, V) z = W_p gamma(theta_i + theta_j) + b_p.
        gate: (B, T, V, V) bool, the distance gate; None without ``distance_gate``.
        appearance_logit: (B, T, V, V) f_a, or None (computed from the layer's input).
        messages: (B, T, V, C) X W^a, or None (computed from the layer's input).
    """

    position_logit: Tensor
    gate: Tensor | None
    appearance_logit: Tensor | None = None
    messages: Tensor | None = None

    def select(self, rows: Tensor) -> LayerTerms:
        """The terms of batch rows ``rows`` (repeats allowed).

        Shape:
            rows (R,) -> every term with batch size R.
        """
        def pick(t: Tensor | None) -> Tensor | None:
            return None if t is None else t.index_select(0, rows)

        position_logit = pick(self.position_logit)
        assert position_logit is not None
        return LayerTerms(position_logit, pick(self.gate), pick(self.appearance_logit),
                          pick(self.messages))

    def positional(self) -> LayerTerms:
        """Only the terms that depend on positions and classes (for layers after the first)."""
        return replace(self, appearance_logit=None, messages=None)


class STGCNLayer(nn.Module):
    """One ST-GCN layer (paper Eq. 6-7) with its own edge function and masked batch norm.

    ``G = edge(X)``; ``X' = ReLU(G X W^a)``; ``X_next = BN(ReLU(temporal_conv(X') + X))``;
    absent entries are zero after every step. phi, omega and W^a all read X, so they run as one
    product ``X -> [phi(X), omega(X), X W^a]``.

    Shape:
        x (B, C, T, V), position (B, 3, T, V), mask (B, T, V), vulnerable (B, V)
        -> (B, C, T, V) (channels-last in memory) and G (B, T, V, V).
    """

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        channels = config.hidden_dim
        self.edge = EdgeFunction(channels, config)
        self.spatial = nn.Linear(channels, channels, bias=False)  # W^a
        kernel = config.temporal_kernel if config.temporal_conv else 1
        self.temporal = NodeTemporalConv(channels, kernel, config.vulnerability_weights)
        self.norm = MaskedBatchNorm(channels)

    def project(self, x: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """phi(X), omega(X) and X W^a as one matrix product.

        Shape:
            x (B, T, V, C) -> (B, T, V, D) each (views of one (B, T, V, 3D) tensor).
        """
        phi, omega = self.edge.phi, self.edge.omega
        weight = torch.cat([phi.weight, omega.weight, self.spatial.weight])  # (3D, C)
        out = F.linear(x, weight)  # (B, T, V, 3D); the biases are added in place below
        q_dim, k_dim = phi.out_features, omega.out_features
        out[..., : q_dim + k_dim] += torch.cat([phi.bias, omega.bias])
        query = out[..., :q_dim]
        key = out[..., q_dim : q_dim + k_dim]
        messages = out[..., q_dim + k_dim :]
        return query, key, messages

    def terms(
        self, x: Tensor, position: Tensor, vulnerable: Tensor, known: LayerTerms | None = None
    ) -> LayerTerms:
        """The layer's ``LayerTerms`` for input ``x``; the terms in ``known`` are not recomputed.

        Shape:
            x (B, C, T, V), position (B, 3, T, V), vulnerable (B, V) -> ``LayerTerms`` of B.
        """
        return self._terms(x.permute(0, 2, 3, 1).contiguous(), position, vulnerable, known)

    def _terms(
        self, x: Tensor, position: Tensor, vulnerable: Tensor, known: LayerTerms | None
    ) -> LayerTerms:
        """``terms`` with ``x`` channels-last (B, T, V, C)."""
        if known is None:
            known = LayerTerms(*self.edge.position_terms(position, vulnerable))
        if known.appearance_logit is None or known.messages is None:
            query, key, messages = self.project(x)  # (B, T, V, D) each
            f_a = graph.appearance_relation(query, key)  # (B, T, V, V)
            known = replace(known, appearance_logit=f_a, messages=messages)
        return known

    def forward(
        self,
        x: Tensor,
        position: Tensor,
        mask: Tensor,
        vulnerable: Tensor,
        terms: LayerTerms | None = None,
    ) -> tuple[Tensor, Tensor]:
        """Apply the layer; returns the new features and the G it used.

        ``terms`` (optional) are this layer's ``LayerTerms`` computed before: what they hold
        is reused instead of recomputed from ``x``, e.g. the full clip's terms for clips with
        nodes masked out (see ``raist.model.reuse``).
        """
        x_last = x.permute(0, 2, 3, 1).contiguous()  # (B, T, V, C); a view after a layer
        terms = self._terms(x_last, position, vulnerable, terms)
        assert terms.appearance_logit is not None and terms.messages is not None
        adjacency = edge_graph(terms.appearance_logit, terms.position_logit, terms.gate, mask)
        # rows of G are zero for absent entries, so X' is already zero there
        spatial = torch.matmul(adjacency, terms.messages).relu_()  # (B, T, V, C)
        out = self.temporal.channels_last(spatial, vulnerable).add_(x_last).relu_()
        out = self.norm.channels_last(out, mask)  # norm zeroes absent entries
        return out.permute(0, 3, 1, 2), adjacency  # (B, C, T, V) view of (B, T, V, C)
