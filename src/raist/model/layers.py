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
    With ``momentum=None`` the running statistics are the plain mean over the batches seen
    since ``reset_running_stats`` (a cumulative average, as ``nn.BatchNorm2d`` with
    ``momentum=None``), which is how ``raist.train.averaging`` recomputes them.

    Shape:
        x (B, C, T, V), mask (B, T, V) -> (B, C, T, V).
    """

    def __init__(self, channels: int, *, eps: float = 1e-5, momentum: float | None = 0.1) -> None:
        super().__init__()
        self.eps = eps
        self.momentum = momentum
        self.batches_seen = 0  # training batches since reset_running_stats (not saved)
        self.weight = nn.Parameter(torch.ones(channels))
        self.bias = nn.Parameter(torch.zeros(channels))
        self.running_mean: Tensor
        self.running_var: Tensor
        self.register_buffer("running_mean", torch.zeros(channels))
        self.register_buffer("running_var", torch.ones(channels))

    def reset_running_stats(self) -> None:
        """Running mean 0 and variance 1, no batch seen."""
        self.running_mean.zero_()
        self.running_var.fill_(1.0)
        self.batches_seen = 0

    def forward(self, x: Tensor, mask: Tensor) -> Tensor:
        """Normalise ``x`` (see the class docstring)."""
        return self.channels_last(x.permute(0, 2, 3, 1), mask).permute(0, 3, 1, 2)

    def channels_last(self, x: Tensor, mask: Tensor) -> Tensor:
        """``forward`` on channels-last features.

        Shape:
            x (B, T, V, C), mask (B, T, V) -> (B, T, V, C).
        """
        # statistics in the running buffers' precision: under autocast x is float16 or
        # bfloat16, whose sums over a batch lose digits (or overflow) and whose mean and
        # variance the float32 running statistics cannot take in place
        weight = mask[..., None].to(self.running_mean.dtype)  # (B, T, V, 1)
        xs = x.to(self.running_mean.dtype)  # (B, T, V, C); x itself in float32
        if self.training:
            count = weight.sum().clamp(min=1.0)
            mean = (xs * weight).sum(dim=(0, 1, 2)) / count  # (C,)
            centred = (xs - mean) * weight  # (B, T, V, C)
            var = (centred * centred).sum(dim=(0, 1, 2)) / count  # (C,)
            with torch.no_grad():
                unbiased = var * count / (count - 1.0).clamp(min=1.0)
                self.batches_seen += 1
                step = 1.0 / self.batches_seen if self.momentum is None else self.momentum
                self.running_mean.lerp_(mean.detach(), step)
                self.running_var.lerp_(unbiased.detach(), step)
        else:
            mean, var = self.running_mean, self.running_var
        scale = self.weight / torch.sqrt(var + self.eps)  # (C,)
        shift = self.bias - mean * scale  # (C,)
        return torch.addcmul(shift, xs, scale).mul_(weight)  # (B, T, V, C)


class EdgeFunction(nn.Module):
    """The parameters of one layer's edge function (paper Eq. 3-7); the math is in ``graph``.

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
    return graph.interaction_graph(appearance_logit, position_logit, allowed_pairs(mask, gate))


def allowed_pairs(mask: Tensor, gate: Tensor | None) -> Tensor:
    """Pairs of valid nodes that pass the distance gate (all pairs of valid nodes without it).

    Shape:
        mask (B, T, V), gate (B, T, V, V) bool or None -> (B, T, V, V) bool.
    """
    edges = graph.pair_mask(mask)  # (B, T, V, V)
    return edges if gate is None else edges & gate


class NodeTemporalConv(nn.Module):
    """Temporal convolution over tau frames (the sum in paper Eq. 9), weights per node class.

    Each node is convolved along T on its own ("same" zero padding). The ``nn.Conv1d`` modules
    hold the weights; the convolution is computed as one matrix product per class that maps
    every (node, frame) entry to its tau taps, ``(C) -> (tau, C)``, followed by a sum of the taps
    shifted along T (with gradients the ``nn.Conv1d`` itself runs instead). With two classes the
    (node, frame) rows of each class are gathered node by node, so each class's product sees
    only its own nodes. With ``kernel == 1`` there is no temporal message passing (the off
    switch).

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

    @property
    def conv_list(self) -> list[nn.Conv1d]:
        """The convolutions: one, or one for non-vulnerable and one for vulnerable nodes."""
        return [conv for conv in self.convs if isinstance(conv, nn.Conv1d)]

    @property
    def kernel(self) -> int:
        """tau, frames per convolution window."""
        return int(self.conv_list[0].kernel_size[0])

    def forward(self, x: Tensor, vulnerable: Tensor) -> Tensor:
        """Convolve every node along its frames (see the class docstring)."""
        return self.channels_last(x.permute(0, 2, 3, 1), vulnerable).permute(0, 3, 1, 2)

    def channels_last(self, x: Tensor, vulnerable: Tensor) -> Tensor:
        """``forward`` on channels-last features.

        Shape:
            x (B, T, V, C), vulnerable (B, V) -> (B, T, V, C).
        """
        convs = self.conv_list
        if len(convs) == 1:
            return _convolve_frames(x, convs[0])  # frames are dim 1 of (B, T, V, C)
        B, T, V, C = x.shape
        rows = x.reshape(B * T * V, C)  # (B*T*V, C), row (b, t, v) = (b T + t) V + v
        out = x.new_empty(B * T * V, C)
        frames = torch.arange(T, device=x.device)  # (T,)
        for conv, nodes in zip(convs, (~vulnerable, vulnerable), strict=True):
            b, v = torch.nonzero(nodes, as_tuple=True)  # (n,) each
            if b.numel() == 0:
                continue
            index = ((b[:, None] * T + frames) * V + v[:, None]).reshape(-1)  # (n*T,)
            grouped = rows.index_select(0, index).view(-1, T, C)  # (n, T, C): node by node
            out.index_copy_(0, index, _convolve_frames(grouped, conv).reshape(-1, C))
        return out.view(B, T, V, C)


    def at_rows(self, x: Tensor, rows: Tensor, vulnerable: Tensor) -> Tensor:
        """The convolution at some (node, frame) entries only.

        Args:
            x: the features.
            rows: flat indices ``(b T + t) V + v`` of the entries to compute.
            vulnerable: the nodes' classes.

        Shape:
            x (B, T, V, C), rows (M,), vulnerable (B, V) -> (M, C).
        """
        B, T, V, C = x.shape
        flat = x.reshape(B * T * V, C)
        convs, kernel = self.conv_list, self.kernel
        shifts = torch.arange(kernel, device=x.device) - kernel // 2  # (tau,)
        source = ((rows // V) % T)[:, None] + shifts  # (M, tau) the frame each tap reads
        outside = (source < 0) | (source >= T)  # (M, tau): taps in the zero padding
        taps = rows[:, None] + torch.where(outside, 0, shifts * V)  # (M, tau) rows read
        stacked = flat.index_select(0, taps.reshape(-1)).view(-1, kernel, C)  # (M, tau, C)
        stacked[outside] = 0.0
        stacked = stacked.view(-1, kernel * C)  # (M, tau C)
        if len(convs) == 1:
            return _taps_linear(stacked, convs[0])
        out = x.new_empty(rows.shape[0], C)
        node_class = vulnerable.reshape(-1)[(rows // (T * V)) * V + rows % V]  # (M,)
        for conv, picked in zip(convs, (~node_class, node_class), strict=True):
            at = torch.nonzero(picked).flatten()  # (m,)
            if at.numel():
                out.index_copy_(0, at, _taps_linear(stacked.index_select(0, at), conv))
        return out


def _taps_linear(stacked: Tensor, conv: nn.Conv1d) -> Tensor:
    """``conv`` applied to rows that hold the tau frames it reads side by side.

    Shape:
        stacked (M, tau C_in) -> (M, C_out).
    """
    weight = conv.weight.permute(0, 2, 1).reshape(conv.out_channels, -1)  # (C_out, tau C_in)
    return F.linear(stacked, weight, conv.bias)


def _convolve_frames(x: Tensor, conv: nn.Conv1d) -> Tensor:
    """``conv`` along dim 1 (the frames) of channels-last features, as a product over the taps.

    ``conv(x)[t] = b + sum_j W_j x[t + j - tau // 2]`` (zero outside the clip): one product
    ``x (C) -> [W_0 x, ..., W_{tau-1} x]`` per entry, then each tap's slice shifted along T and
    added. With gradients the ``nn.Conv1d`` runs on the nodes' (C, T) sequences instead.

    Shape:
        x (n, T, ..., C) -> (n, T, ..., C).
    """
    kernel, channels = conv.kernel_size[0], conv.out_channels
    if torch.is_grad_enabled() and (x.requires_grad or conv.weight.requires_grad):
        # for autograd the Conv1d itself, whose backward needs no slicing of the taps
        seq = x.movedim(1, -1)  # (n, ..., C, T)
        out = conv(seq.reshape(-1, *seq.shape[-2:]).contiguous())  # (n ..., C, T)
        return out.view(*seq.shape[:-2], channels, -1).movedim(-1, 1)  # (n, T, ..., C)
    mid = kernel // 2
    weight = conv.weight.permute(2, 0, 1).reshape(kernel * channels, -1)  # (tau C_out, C_in)
    taps = F.linear(x, weight)  # (n, T, ..., tau C_out)
    out = taps[..., mid * channels : (mid + 1) * channels]  # (n, T, ..., C)
    if conv.bias is not None:
        out = out + conv.bias.to(out.dtype)  # float16 under autocast, as the Conv1d gives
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
class LayerReference:
    """One layer's tensors on full clips, reused by forwards of the clips with nodes masked out.

    Masking nodes out of a clip (removing tracks) leaves the positional logit z and the distance
    gate of every remaining pair unchanged, and a (node, frame) entry's projections, G row, and
    output change only where the masking reaches it through the graph and the temporal
    convolution. ``STGCNLayer.forward`` with a reference recomputes those entries and copies
    the rest from the reference (see there).

    Shapes:
        mask: (B, T, V) the full clips' mask.
        position_logit: (B, T, V, V) z = W_p gamma(theta_i + theta_j) + b_p.
        gate: (B, T, V, V) bool, the distance gate; None without ``distance_gate``.
        inputs: (B, T, V, C) the layer's input X.
        projected: (B, T, V, 3D) [phi(X), omega(X), X W^a].
        outputs: (B, T, V, C) the layer's output.
        rows: (R,) the reference row of each row of the batch it is used for (``select``);
            None: row b is row b.
    """

    mask: Tensor
    position_logit: Tensor
    gate: Tensor | None
    inputs: Tensor
    projected: Tensor
    outputs: Tensor
    rows: Tensor | None = None

    def select(self, rows: Tensor) -> LayerReference:
        """The reference for a batch whose row r is reference row ``rows[r]`` (repeats allowed).

        Shape:
            rows (R,).
        """
        return replace(self, rows=rows if self.rows is None else self.rows.index_select(0, rows))

    def take(self, name: str) -> Tensor:
        """A new tensor holding the field ``name`` for the rows of the batch.

        Shape:
            the field's shape with batch size R (or B without ``rows``).
        """
        value: Tensor = getattr(self, name)
        if self.rows is None:
            return value.clone(memory_format=torch.contiguous_format)
        return value.index_select(0, self.rows)


class STGCNLayer(nn.Module):
    """One ST-GCN layer (paper Eq. 8-9) with its own edge function and masked batch norm.

    ``G = edge(X)`` (Eq. 3-7); ``X' = ReLU(G X W^a)`` (Eq. 8);
    ``X_next = BN(ReLU(temporal_conv(X') + X))`` (Eq. 9; the batch norm after every layer is
    from the paper's Sec. V-C, "Implementation Details"); absent entries are zero after
    every step. phi, omega and W^a all read X, so they run as one product
    ``X -> [phi(X), omega(X), X W^a]``.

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

    def project(self, x: Tensor) -> Tensor:
        """[phi(X), omega(X), X W^a] as one matrix product.

        Shape:
            x (..., C) -> (..., 3D).
        """
        phi, omega = self.edge.phi, self.edge.omega
        weight = torch.cat([phi.weight, omega.weight, self.spatial.weight])  # (3D, C)
        biases = torch.cat([phi.bias, omega.bias])  # (2D,)
        if torch.is_grad_enabled() and weight.requires_grad:
            return F.linear(x, weight, torch.cat([biases, biases.new_zeros(weight.shape[0]
                                                                          - biases.shape[0])]))
        out = F.linear(x, weight)  # (..., 3D); without a bias term, whose broadcast costs a pass
        out[..., : biases.shape[0]] += biases
        return out

    def _split(self, projected: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """phi(X), omega(X), X W^a: views of ``project``'s (..., 3D) result."""
        q_dim, k_dim = self.edge.phi.out_features, self.edge.omega.out_features
        query, key, messages = projected.split([q_dim, k_dim, projected.shape[-1] - q_dim - k_dim],
                                               dim=-1)
        return query, key, messages

    def forward(
        self,
        x: Tensor,
        position: Tensor,
        mask: Tensor,
        vulnerable: Tensor,
        reference: LayerReference | None = None,
        record: list[LayerReference] | None = None,
    ) -> tuple[Tensor, Tensor]:
        """Apply the layer; returns the new features and the G it used.

        Args:
            x: node features.
            position: node positions.
            mask: (node, frame) entries present.
            vulnerable: node classes.
            reference: the layer's tensors on the same clips before nodes were masked out
                (eval mode only; ``LayerReference.select`` maps batch rows to its rows): the
                entries the masking cannot reach are copied from it instead of recomputed
                (``raist.model.reuse``). Each row of the batch must equal its reference row
                except for ``mask``, which may only drop entries.
            record: if given, this forward's ``LayerReference`` is appended to it.
        """
        if reference is not None:
            return self._forward_from(reference, x, mask, vulnerable)
        x_last = x.permute(0, 2, 3, 1).contiguous()  # (B, T, V, C); a view after a layer
        z, gate = self.edge.position_terms(position, vulnerable)  # (B, T, V, V) each
        projected = self.project(x_last)  # (B, T, V, 3D)
        query, key, messages = self._split(projected)  # (B, T, V, D) each
        adjacency = edge_graph(graph.appearance_relation(query, key), z, gate, mask)
        # rows of G are zero for absent entries, so X' is already zero there
        spatial = torch.matmul(adjacency, messages).relu_()  # (B, T, V, C)
        out = self.temporal.channels_last(spatial, vulnerable).add_(x_last).relu_()
        out = self.norm.channels_last(out, mask)  # norm zeroes absent entries
        if record is not None:
            record.append(LayerReference(mask, z, gate, x_last, projected, out))
        return out.permute(0, 3, 1, 2), adjacency  # (B, C, T, V) view of (B, T, V, C)

    def _forward_from(
        self, ref: LayerReference, x: Tensor, mask: Tensor, vulnerable: Tensor
    ) -> tuple[Tensor, Tensor]:
        """``forward`` that recomputes only what differs from ``ref`` (see ``forward``).

        An entry's projections differ only where its input or mask differ ("changed"); its
        G row, and so X', only where it changed or has an edge (in the reference) to a changed
        node at that frame; its output only where X' differs within the temporal kernel, or
        its input changed. Everything else is the reference's. G and X' are computed in full
        (they are cheap); the projections and the convolution only at the entries that differ,
        or at all entries when most of them differ.
        """
        if self.training:
            raise ValueError("STGCNLayer: a reference is for eval mode (per-entry batch norm)")
        x_last = x.permute(0, 2, 3, 1).contiguous()  # (B, T, V, C)
        B, T, V, C = x_last.shape
        ref_mask, z = ref.take("mask"), ref.take("position_logit")  # (B, T, V), (B, T, V, V)
        gate = None if ref.gate is None else ref.take("gate")  # (B, T, V, V)
        changed = (mask != ref_mask) | (x_last != ref.take("inputs")).any(dim=-1)  # (B, T, V)
        rows = torch.nonzero(changed.view(-1)).flatten()  # (n,) flat (b T + t) V + v
        if 2 * rows.numel() > changed.numel():  # most entries changed: project them all
            projected = self.project(x_last)  # (B, T, V, 3D)
        else:
            projected = ref.take("projected")  # (B, T, V, 3D)
            flat = projected.view(B * T * V, -1)
            flat.index_copy_(0, rows, self.project(x_last.view(B * T * V, C).index_select(0, rows)))
        query, key, messages = self._split(projected)  # (B, T, V, D) each
        f_a = graph.appearance_relation(query, key)  # (B, T, V, V)
        adjacency = edge_graph(f_a, z, gate, mask)
        spatial = torch.matmul(adjacency, messages).relu_()  # (B, T, V, C)
        ref_edges = graph.edge_support(z, allowed_pairs(ref_mask, gate))  # (B, T, V, V)
        moved = changed | (ref_edges & changed[:, :, None, :]).any(dim=-1)  # (B, T, V): X' differs
        reach = self.temporal.kernel // 2
        touched = moved.clone()  # (B, T, V) output differs: X' differs within the kernel
        for s in range(1, min(reach, T - 1) + 1):
            touched[:, s:] |= moved[:, :-s]
            touched[:, :-s] |= moved[:, s:]
        rows = torch.nonzero(touched.view(-1)).flatten()  # (m,)
        if 2 * rows.numel() > touched.numel():  # most outputs differ: compute them all
            out = self.temporal.channels_last(spatial, vulnerable).add_(x_last).relu_()
            return self.norm.channels_last(out, mask).permute(0, 3, 1, 2), adjacency
        out = ref.take("outputs")  # (B, T, V, C)
        if rows.numel():
            conv = self.temporal.at_rows(spatial, rows, vulnerable)  # (m, C)
            res = conv.add_(x_last.view(B * T * V, C).index_select(0, rows)).relu_()
            res = self.norm.channels_last(res.view(-1, 1, 1, C), mask.view(-1)[rows].view(-1, 1, 1))
            out.view(B * T * V, C).index_copy_(0, rows, res.view(-1, C))
        return out.permute(0, 3, 1, 2), adjacency
