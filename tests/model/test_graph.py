"""The edge function against an independent hand computation, and its masking rules."""

from __future__ import annotations

import math

import numpy as np
import torch

from raist.model import graph
from raist.model.layers import EdgeFunction
from tests.model.helpers import tiny_config


def _hand_graph(edge: EdgeFunction, feats, pos, mask, vul, *, gate=True, fourier=True):
    """G by explicit loops in numpy float64 (paper Eq. 3-7, plus the identity on f_p)."""
    W_phi = edge.phi.weight.detach().double().numpy()
    b_phi = edge.phi.bias.detach().double().numpy()
    W_om = edge.omega.weight.detach().double().numpy()
    b_om = edge.omega.bias.detach().double().numpy()
    W_th = edge.theta.weight.detach().double().numpy()
    b_th = edge.theta.bias.detach().double().numpy()
    w_p = edge.w_p.weight.detach().double().numpy()[0]
    b_p = float(edge.w_p.bias.detach().double().numpy()[0])
    Bm = edge.fourier.detach().double().numpy()
    d = edge.config.pos_embed_dim
    mu = edge.config.distance_threshold
    C, T, V = feats.shape
    D = W_phi.shape[0]
    G = np.zeros((T, V, V))
    for t in range(T):
        for i in range(V):
            w = np.zeros(V)
            for j in range(V):
                if not (mask[t, i] and mask[t, j]):
                    continue
                dist = math.sqrt(sum((pos[c, t, i] - pos[c, t, j]) ** 2 for c in range(3)))
                if gate and dist > mu:
                    continue
                q = W_phi @ feats[:, t, i] + b_phi
                k = W_om @ feats[:, t, j] + b_om
                f_a = float(q @ k) / math.sqrt(D)

                v = np.zeros(d)
                for n in (i, j):  # theta_{m_n}(p_n)
                    m = int(vul[n]) if edge.num_classes == 2 else 0
                    rows = slice(m * d, (m + 1) * d)
                    v = v + W_th[rows] @ pos[:, t, n] + b_th[rows]
                if fourier:
                    proj = 2 * math.pi * Bm @ v
                    v = np.concatenate([np.cos(proj), np.sin(proj)])
                f_p = max(0.0, float(w_p @ v) + b_p) + (1.0 if i == j else 0.0)
                w[j] = f_p * math.exp(f_a)
            if w.sum() > 0:
                G[t, i] = w / w.sum()
    return G


def _scene():
    """Ego + 3 agents over 2 frames; agent 3 is absent at frame 1 and far away at frame 0."""
    pos = np.zeros((3, 2, 4))
    pos[:, :, 1] = [[1.0, 1.2], [0.0, 0.1], [2.0, 1.5]]  # car ahead-right
    pos[:, :, 2] = [[-1.0, -0.8], [0.1, 0.0], [1.0, 1.5]]  # pedestrian ahead-left
    pos[:, :, 3] = [[0.5, 0.0], [0.0, 0.0], [9.0, 0.0]]  # far at t=0 (beyond mu), absent t=1
    mask = np.ones((2, 4), bool)
    mask[1, 3] = False
    pos[:, 1, 3] = 0.0
    vul = np.array([False, False, True, False])
    rng = np.random.default_rng(3)
    feats = rng.normal(size=(4, 2, 4)) * mask[None]
    return feats, pos, mask, vul


def _torch_graph(edge, feats, pos, mask, vul):
    return edge(
        torch.from_numpy(feats)[None], torch.from_numpy(pos)[None],
        torch.from_numpy(mask)[None], torch.from_numpy(vul)[None],
    )[0]


def _edge(seed=0, **overrides):
    torch.manual_seed(seed)
    cfg = tiny_config(hidden_dim=4, pos_embed_dim=2, fourier_features=3, distance_threshold=3.0,
                      **overrides)
    edge = EdgeFunction(4, cfg).double()
    with torch.no_grad():
        edge.w_p.bias.fill_(0.5)  # some pairs pass the ReLU, some are cut
    return edge


def test_graph_matches_hand_computation():
    feats, pos, mask, vul = _scene()
    for seed in range(4):
        edge = _edge(seed)
        G = _torch_graph(edge, feats, pos, mask, vul).detach().numpy()
        expected = _hand_graph(edge, feats, pos, mask, vul)
        np.testing.assert_allclose(G, expected, atol=1e-6, rtol=0)
        assert (expected > 0).sum() > 6  # the scene has real edges, not an all-zero graph
        assert ((expected > 0) & (expected < 1)).any()  # and rows mixing several edges


def test_graph_matches_hand_computation_for_each_off_switch():
    feats, pos, mask, vul = _scene()
    for overrides, kw in (
        (dict(fourier_mapping=False), dict(fourier=False)),
        (dict(distance_gate=False), dict(gate=False)),
        (dict(vulnerability_weights=False), {}),
    ):
        edge = _edge(1, **overrides)
        G = _torch_graph(edge, feats, pos, mask, vul).detach().numpy()
        np.testing.assert_allclose(G, _hand_graph(edge, feats, pos, mask, vul, **kw), atol=1e-6)


def test_gate_cuts_edges_beyond_mu_and_absent_nodes_have_no_edges():
    feats, pos, mask, vul = _scene()
    edge = _edge(0)
    with torch.no_grad():
        edge.w_p.bias.fill_(100.0)  # f_p > 0 everywhere: only the gate and the mask cut edges
    G = _torch_graph(edge, feats, pos, mask, vul)
    assert G[0, 3, :3].abs().sum() == 0 and G[0, :3, 3].abs().sum() == 0  # 9 m away
    assert G[0, 3, 3] == 1.0  # only its self-loop is left
    assert G[1, 3].abs().sum() == 0 and G[1, :, 3].abs().sum() == 0  # absent at t=1
    valid_rows = torch.from_numpy(mask)
    torch.testing.assert_close(G.sum(-1)[valid_rows], torch.ones(7, dtype=G.dtype))


def test_distance_gate_is_inclusive_at_mu():
    pos = torch.tensor([[0.0, 0, 0], [3.0, 0, 0], [3.0001, 0, 0]])[None, None]  # (1,1,3,3)
    gate = graph.distance_gate(pos, 3.0)[0, 0]
    assert gate[0, 1] and not gate[0, 2] and gate[1, 2]


def test_rows_sum_to_one_over_valid_nodes_on_random_graphs():
    torch.manual_seed(0)
    cfg = tiny_config(distance_threshold=1e6)
    edge = EdgeFunction(8, cfg)
    with torch.no_grad():
        edge.w_p.bias.fill_(50.0)
    B, T, V = 3, 4, 6
    mask = torch.rand(B, T, V) > 0.3
    G = edge(torch.randn(B, 8, T, V), torch.randn(B, 3, T, V), mask, torch.rand(B, V) > 0.5)
    sums = G.sum(-1)
    torch.testing.assert_close(sums[mask], torch.ones(int(mask.sum())))
    assert (sums[~mask] == 0).all()
    pair = mask[..., :, None] & mask[..., None, :]
    assert (G[~pair] == 0).all()


def test_nodes_cut_by_the_relu_keep_only_their_self_connection_with_finite_gradients():
    feats, pos, mask, vul = _scene()
    edge = _edge(0)
    with torch.no_grad():
        edge.w_p.bias.fill_(-1e3)  # ReLU cuts every f_p: only the identity is left
    x = torch.from_numpy(feats)[None].requires_grad_(True)
    G = edge(x, torch.from_numpy(pos)[None], torch.from_numpy(mask)[None],
             torch.from_numpy(vul)[None])[0]
    expected = torch.from_numpy(mask[:, :, None] * np.eye(4)[None])  # (T, V, V) one-hot rows
    assert torch.equal(G.detach(), expected)
    (G * torch.randn_like(G)).sum().backward()
    assert torch.isfinite(x.grad).all()
    for p in edge.parameters():
        assert p.grad is None or torch.isfinite(p.grad).all()


def test_without_self_connections_cut_rows_are_all_zero_with_finite_gradients():
    logits = torch.zeros(1, 1, 3, 3, requires_grad=True)
    z = torch.full((1, 1, 3, 3), -2.0, requires_grad=True)  # every f_p cut by the ReLU
    edges = torch.ones(1, 1, 3, 3, dtype=torch.bool)
    G = graph.interaction_graph(logits, z, edges, self_connections=False)
    assert (G == 0).all()
    G.sum().backward()
    assert torch.isfinite(logits.grad).all() and torch.isfinite(z.grad).all()
    torch.testing.assert_close(graph.interaction_graph(logits, z, edges),
                               torch.eye(3).expand(1, 1, 3, 3))


def test_self_weight_is_one_plus_f_p_times_exp_f_a():
    # one row, two valid nodes: w_00 = (1 + relu(z_00)) e^{f_00}, w_01 = relu(z_01) e^{f_01}
    f_a = torch.tensor([[0.3, -0.2], [0.0, 0.0]]).view(1, 1, 2, 2)
    z = torch.tensor([[0.5, 2.0], [-1.0, -1.0]]).view(1, 1, 2, 2)
    edges = torch.ones(1, 1, 2, 2, dtype=torch.bool)
    G = graph.interaction_graph(f_a, z, edges)[0, 0]
    w00, w01 = 1.5 * math.exp(0.3), 2.0 * math.exp(-0.2)
    torch.testing.assert_close(G[0], torch.tensor([w00, w01]) / (w00 + w01))
    torch.testing.assert_close(G[1], torch.tensor([0.0, 1.0]))  # its f_p cut, its self-loop left
    # a constant added to a row's f_a leaves the row unchanged, as in a softmax
    torch.testing.assert_close(graph.interaction_graph(f_a + 40.0, z, edges)[0, 0], G)


def test_every_valid_node_keeps_its_self_connection_at_default_initialisation():
    from raist.config import ModelConfig
    from raist.model import RAIST
    from tests.model.helpers import random_inputs

    for seed in range(3):
        torch.manual_seed(seed)
        model = RAIST(ModelConfig(input_dim=16, hidden_dim=16, distance_threshold=1e6)).eval()
        inputs = random_inputs(B=4, D=16, T=5, V=8, seed=seed)
        with torch.no_grad():
            G = model.forward_tensors(**inputs, return_adjacency=True).adjacency  # (B,L,T,V,V)
        assert G is not None
        valid = inputs["mask"][:, None].expand(-1, G.shape[1], -1, -1)  # (B, L, T, V)
        sums, diag = G.sum(-1), G.diagonal(dim1=-2, dim2=-1)
        torch.testing.assert_close(sums[valid], torch.ones(int(valid.sum())))
        assert (diag[valid] > 0).all()
        assert (sums[~valid] == 0).all() and (G.sum(-2)[~valid] == 0).all()  # no edge in or out
        # with the diagonal computed like the others the ReLU cuts many self-loops
        z, gate = model.layers[0].edge.position_terms(inputs["position"], inputs["vulnerable"])
        pair = graph.pair_mask(inputs["mask"])
        cut = pair & ~(z > 0) & torch.eye(8, dtype=torch.bool)
        assert cut.any()


def test_masked_row_softmax_handles_huge_logits_and_infinite_invalid_entries():
    logits = torch.tensor([[1e4, 1e4 + math.log(3.0), float("inf")], [float("-inf"), 0.0, 0.0]],
                          requires_grad=True)
    valid = torch.tensor([[True, True, False], [False, False, False]])
    out = graph.masked_row_softmax(logits, valid)
    torch.testing.assert_close(out[0], torch.tensor([0.25, 0.75, 0.0]))
    assert (out[1] == 0).all()
    out.sum().backward()
    assert torch.isfinite(logits.grad).all()


def test_fourier_identity_matches_explicit_gamma():
    torch.manual_seed(0)
    theta = torch.randn(2, 3, 4, 5, dtype=torch.float64)
    B = graph.fourier_matrix(7, 5, 2.0, 0).double()
    w, b = torch.randn(14, dtype=torch.float64), torch.tensor(0.3, dtype=torch.float64)
    fast = graph.positional_logit(theta, w, b, B)
    pair = theta[:, :, :, None, :] + theta[:, :, None, :, :]
    slow = graph.fourier_features(pair, B) @ w + b
    torch.testing.assert_close(fast, slow)


def test_fourier_matrix_is_fixed_by_seed_and_has_sigma():
    a = graph.fourier_matrix(300, 5, 10.0, 0)
    assert torch.equal(a, graph.fourier_matrix(300, 5, 10.0, 0))
    assert not torch.equal(a, graph.fourier_matrix(300, 5, 10.0, 1))
    assert abs(float(a.std()) - 10.0) < 0.6
    edge = EdgeFunction(8, tiny_config())
    assert "fourier" in dict(edge.named_buffers())
    assert all(p is not edge.fourier for p in edge.parameters())
