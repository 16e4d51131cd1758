"""The edge function of the interaction graph (paper Sec. III-C, Eq. 3-7), as pure functions.

For every frame t and every pair of valid nodes i, j (self-loops included)::

    w_ij     = I_d(p_i, p_j) * f_p'(i, j) * exp(f_a(a_i, a_j))       (Eq. 3, numerator)
    G_t(i,j) = w_ij / sum_j w_ij                                     (Eq. 3)
    I_d      = I(||p_i - p_j|| <= mu)                                (Eq. 4)
    f_a      = phi(a_i) . omega(a_j) / sqrt(D)                       (Eq. 5)
    f_p      = ReLU(W_p gamma(theta_{m_i}(p_i) + theta_{m_j}(p_j)))  (Eq. 6)
    gamma(v) = [cos(2 pi B v), sin(2 pi B v)],  B in R^{k x d}, B ~ N(0, sigma^2)  (Eq. 7)
    f_p'(i, j) = f_p(i, j) + [i == j]                                 (self-connections)

Self-connections. The paper says after Eq. 3 that "the adjacency matrix G_t also includes
self-connections for self-attentional learning". Computed like the other pairs, the diagonal
``f_p(i, i)`` is cut by the ReLU of Eq. 6 for about half of the nodes at initialisation, and a
node whose every ``f_p`` is cut gets an all-zero row and so no message at all. We read the
sentence as GCN's renormalisation (Kipf & Welling, which ST-GCN and Eq. 8 follow): the identity
is added to the adjacency before it is normalised, so every existing node always keeps its own
edge. The identity is added to the positional factor, ``f_p' = f_p + I``, not to ``w``: the
self-weight is then ``(1 + f_p(i, i)) exp(f_a(a_i, a_i)) >= exp(f_a(a_i, a_i)) > 0``, the
diagonal's distance gate is always 1 (distance 0), the learned ``f_p`` still shapes it, and a
row of G stays invariant to adding a constant to its ``f_a``, as a softmax is (adding I to
``w`` itself would mix a fixed 1 into ``exp(f_a)`` of arbitrary scale). Every valid node's row
sums to 1 with a positive diagonal; rows of absent nodes are all zero.

The weights are combined in log space, ``log w_ij = log f_p' + f_a``, and normalised with a
masked row softmax, so large ``f_a`` cannot overflow. A pair is an edge when both nodes are
valid, the distance gate passes and ``f_p' > 0`` (always on the diagonal); a row without any
edge (an absent node) is all zeros, never NaN, and so is its gradient.

Nothing here holds parameters: the weights come in as tensors, so each function can be tested
against a hand computation. ``raist.model.layers.EdgeFunction`` owns the parameters.

Layout: node tensors are ``(B, T, V, C)`` here (channels last, ready for matmuls); pair
tensors are ``(B, T, V, V)`` with ``[..., i, j]`` = the edge from row node i to column node j.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor


def fourier_matrix(num_features: int, in_dim: int, sigma: float, seed: int) -> Tensor:
    """The fixed random matrix B of the Gaussian Fourier mapping.

    Args:
        num_features: k, rows of B (gamma has 2k outputs).
        in_dim: d, the size of the embedded position theta_m(p).
        sigma: standard deviation of the entries.
        seed: seed of the torch generator that draws B.

    Returns:
        B, float32.

    Shape:
        (k, d).
    """
    gen = torch.Generator().manual_seed(seed)
    return torch.randn(num_features, in_dim, generator=gen) * sigma


def fourier_features(v: Tensor, fourier: Tensor) -> Tensor:
    """gamma(v) = [cos(2 pi B v), sin(2 pi B v)] (paper Eq. 7), written out explicitly.

    Args:
        v: embedded inputs.
        fourier: B.

    Shape:
        v (..., d), fourier (k, d) -> (..., 2k).
    """
    proj = 2.0 * math.pi * v @ fourier.T  # (..., k)
    return torch.cat([torch.cos(proj), torch.sin(proj)], dim=-1)  # (..., 2k)


def distance_gate(position: Tensor, mu: float) -> Tensor:
    """I(||p_i - p_j|| <= mu) for every pair of nodes (paper Eq. 4).

    Squared distances are compared, so there is no square root (and no NaN gradient at 0).

    Args:
        position: node positions.
        mu: distance threshold, in the units of ``position``.

    Shape:
        position (B, T, V, 3) -> (B, T, V, V) bool.
    """
    diff = position[:, :, :, None, :] - position[:, :, None, :, :]  # (B, T, V, V, 3)
    return (diff * diff).sum(dim=-1) <= mu * mu  # (B, T, V, V)


def appearance_relation(query: Tensor, key: Tensor) -> Tensor:
    """f_a(a_i, a_j) = phi(a_i) . omega(a_j) / sqrt(D) (paper Eq. 5).

    Args:
        query: phi(a), the row nodes' embedding.
        key: omega(a), the column nodes' embedding.

    Shape:
        query, key (B, T, V, D) -> (B, T, V, V).
    """
    dim = query.shape[-1]
    return query @ key.transpose(-1, -2) / math.sqrt(dim)  # (B, T, V, V)


def positional_logit(
    theta: Tensor, w_p: Tensor, b_p: Tensor, fourier: Tensor | None
) -> Tensor:
    """W_p gamma(theta_i + theta_j) + b_p for every pair: f_p before its ReLU (paper Eq. 6).

    With ``u = 2 pi B theta`` per node, ``cos(u_i + u_j)`` and ``sin(u_i + u_j)`` expand into
    products of per-node cosines and sines, so the pair term is one (V, 2k) x (2k, V) matmul
    instead of a (V, V, 2k) tensor. The result equals ``w_p . fourier_features(theta_i +
    theta_j) + b_p``. Without ``fourier`` (the off switch) it is ``w_p . (theta_i + theta_j)
    + b_p``.

    Args:
        theta: theta_{m_i}(p_i) per node (already selected by vulnerability class).
        w_p: the weights of W_p (2k of them with ``fourier``, d without).
        b_p: the bias of W_p, a scalar tensor.
        fourier: B, or None for no Fourier mapping.

    Shape:
        theta (B, T, V, d), w_p (2k,) or (d,), b_p () -> (B, T, V, V).
    """
    if fourier is None:
        per_node = theta @ w_p[:, None]  # (B, T, V, 1)
        return per_node + per_node.transpose(-1, -2) + b_p  # (B, T, V, V)
    k = fourier.shape[0]
    u = 2.0 * math.pi * theta @ fourier.T  # (B, T, V, k)
    cos, sin = torch.cos(u), torch.sin(u)  # (B, T, V, k) each
    w_cos, w_sin = w_p[:k], w_p[k:]  # (k,) each
    # w_c cos(u_i + u_j) + w_s sin(u_i + u_j)
    #   = (w_c cos u_i + w_s sin u_i) cos u_j + (w_s cos u_i - w_c sin u_i) sin u_j
    left = torch.cat([w_cos * cos + w_sin * sin, w_sin * cos - w_cos * sin], dim=-1)  # (B,T,V,2k)
    right = torch.cat([cos, sin], dim=-1)  # (B, T, V, 2k)
    return left @ right.transpose(-1, -2) + b_p  # (B, T, V, V)


def pair_mask(mask: Tensor) -> Tensor:
    """Pairs of nodes that both exist at the frame.

    Shape:
        mask (B, T, V) bool -> (B, T, V, V) bool.
    """
    return mask[:, :, :, None] & mask[:, :, None, :]  # (B, T, V, V)


def masked_row_softmax(logits: Tensor, valid: Tensor) -> Tensor:
    """Softmax over j of ``logits[..., i, j]`` restricted to ``valid`` entries.

    Invalid entries are exactly 0; a row without a valid entry is all zeros. Both the value and
    the gradient are finite for any finite or infinite value at invalid entries.

    Shape:
        logits, valid (..., V, V) -> (..., V, V).
    """
    safe = torch.where(valid, logits, torch.zeros_like(logits))  # (..., V, V)
    lowest = torch.finfo(logits.dtype).min
    row_max = torch.where(valid, safe, torch.full_like(safe, lowest)).amax(-1, keepdim=True)
    row_max = torch.where(valid.any(-1, keepdim=True), row_max, torch.zeros_like(row_max))
    expo = torch.exp(torch.where(valid, safe - row_max.detach(), torch.zeros_like(safe)))
    expo = expo * valid.to(expo.dtype)  # (..., V, V)
    total = expo.sum(-1, keepdim=True)  # (..., V, 1)
    return expo / torch.where(total > 0, total, torch.ones_like(total))  # (..., V, V)


def edge_support(position_logit: Tensor, edges: Tensor, self_connections: bool = True) -> Tensor:
    """The pairs with a non-zero weight: ``edges`` where ``f_p' > 0``.

    With ``self_connections`` the diagonal of ``edges`` (the valid nodes) is always in;
    without, the diagonal is computed like the other pairs and may be cut by the ReLU.

    Shape:
        position_logit, edges (B, T, V, V) -> (B, T, V, V) bool.
    """
    support = edges & (position_logit > 0)  # ReLU(.) > 0
    if self_connections:
        eye = torch.eye(edges.shape[-1], dtype=torch.bool, device=edges.device)  # (V, V)
        support = support | (edges & eye)
    return support


def interaction_graph(
    appearance_logit: Tensor, position_logit: Tensor, edges: Tensor, self_connections: bool = True
) -> Tensor:
    """G_t(i, j) = w_ij / sum_j w_ij with w_ij = gate * f_p'(i, j) * exp(f_a) (paper Eq. 3).

    ``f_p' = ReLU(position_logit) + I`` (see the module docstring: every valid node keeps its
    self-connection).

    Args:
        appearance_logit: f_a per pair.
        position_logit: W_p gamma(...) + b_p per pair (f_p before its ReLU).
        edges: pairs allowed to interact (both valid and, with the gate on, within mu).
        self_connections: add the identity to f_p; False computes the diagonal like the
            other pairs (the ReLU may cut it, and a row may be all zeros).

    Returns:
        G, row-normalised over the edges of each row.

    Shape:
        all (B, T, V, V) -> (B, T, V, V).
    """
    support = edge_support(position_logit, edges, self_connections)  # (B, T, V, V)
    positive = position_logit > 0
    safe_fp = torch.where(support & positive, position_logit, torch.ones_like(position_logit))
    log_fp = torch.log(safe_fp)  # log f_p where f_p > 0 (finite), 0 elsewhere
    if self_connections:
        eye = torch.eye(edges.shape[-1], dtype=torch.bool, device=edges.device)  # (V, V)
        log_fp = torch.where(eye, torch.log1p(position_logit.clamp(min=0.0)), log_fp)
    return masked_row_softmax(log_fp + appearance_logit, support)
