"""The no-grad fast paths of ``raist.model.layers`` equal the plain (autograd) computations."""

from __future__ import annotations

import pytest
import torch
from torch.nn import functional as F

from raist.model.layers import NodeTemporalConv, STGCNLayer
from tests.model.helpers import random_inputs, tiny_config

TOL = {torch.float32: dict(atol=1e-6, rtol=1e-6), torch.float64: dict(atol=1e-12, rtol=1e-12)}


def _reference_conv(conv: NodeTemporalConv, x: torch.Tensor, vulnerable: torch.Tensor):
    """Each node's (C, T) sequence through its class's ``nn.Conv1d``, one node at a time.

    Shape:
        x (B, T, V, C), vulnerable (B, V) -> (B, T, V, C).
    """
    convs = conv.conv_list
    out = torch.empty_like(x)
    for b in range(x.shape[0]):
        for v in range(x.shape[2]):
            module = convs[int(vulnerable[b, v]) if len(convs) == 2 else 0]
            out[b, :, v] = module(x[b, :, v].T[None])[0].T  # (C, T) -> (T, C)
    return out


def _features(B, T, V, C, dtype, seed=0):
    gen = torch.Generator().manual_seed(seed)
    x = torch.randn(B, T, V, C, generator=gen, dtype=dtype)
    mask = torch.rand(B, T, V, generator=gen) > 0.3  # absent entries are zero, as in a layer
    vulnerable = torch.rand(B, V, generator=gen) > 0.5
    return x * mask[..., None], vulnerable


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("kernel, separate, T", [
    (3, True, 7), (3, False, 7), (5, True, 6), (1, True, 4), (5, True, 2), (3, False, 1),
])
def test_shift_and_add_temporal_conv_equals_conv1d(dtype, kernel, separate, T):
    torch.manual_seed(0)
    conv = NodeTemporalConv(6, kernel, separate).to(dtype)
    x, vulnerable = _features(3, T, 5, 6, dtype)
    expected = _reference_conv(conv, x, vulnerable).detach()
    with torch.no_grad():  # the shift-and-add product
        fast = conv.channels_last(x, vulnerable)
    with torch.enable_grad():  # the nn.Conv1d path autograd runs
        slow = conv.channels_last(x.clone().requires_grad_(True), vulnerable)
    assert slow.requires_grad and not fast.requires_grad  # the two paths really ran
    torch.testing.assert_close(fast, expected, **TOL[dtype])
    torch.testing.assert_close(slow.detach(), expected, **TOL[dtype])


@pytest.mark.parametrize("separate", [True, False])
def test_temporal_conv_at_some_rows_equals_the_full_conv(separate):
    torch.manual_seed(1)
    conv = NodeTemporalConv(4, 5, separate).double()
    x, vulnerable = _features(2, 6, 4, 4, torch.float64, seed=3)
    rows = torch.tensor([0, 5, 17, 23, 24, 30, 47])  # flat (b T + t) V + v, edges of the clip
    with torch.no_grad():
        full = conv.channels_last(x, vulnerable).reshape(-1, 4)
        some = conv.at_rows(x, rows, vulnerable)
    torch.testing.assert_close(some, full[rows], **TOL[torch.float64])


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_fused_projection_equals_the_three_linear_maps(dtype):
    torch.manual_seed(2)
    layer = STGCNLayer(tiny_config()).to(dtype)
    x, _ = _features(2, 4, 5, 8, dtype)
    expected = torch.cat([layer.edge.phi(x), layer.edge.omega(x), layer.spatial(x)], -1).detach()
    with torch.no_grad():  # without the bias broadcast, biases added in place
        fast = layer.project(x)
    slow = layer.project(x)  # with gradients: one linear with the zero-padded bias
    assert slow.requires_grad and not fast.requires_grad
    torch.testing.assert_close(fast, expected, **TOL[dtype])
    torch.testing.assert_close(slow.detach(), expected, **TOL[dtype])


@pytest.mark.parametrize("overrides", [{}, {"vulnerability_weights": False},
                                       {"temporal_kernel": 5}, {"temporal_conv": False}])
def test_layer_without_gradients_equals_the_layer_with_gradients(overrides):
    torch.manual_seed(3)
    layer = STGCNLayer(tiny_config(**overrides)).double().eval()
    inp = random_inputs(B=2, D=8, T=6, V=6, seed=5)
    x = inp["appearance"].double()
    args = (inp["position"].double(), inp["mask"], inp["vulnerable"])
    with torch.no_grad():
        fast, fast_g = layer(x, *args)
    slow, slow_g = layer(x.clone().requires_grad_(True), *args)
    assert slow.requires_grad
    torch.testing.assert_close(fast, slow.detach(), **TOL[torch.float64])
    torch.testing.assert_close(fast_g, slow_g.detach(), **TOL[torch.float64])
    absent = ~inp["mask"]
    assert (fast.permute(0, 2, 3, 1)[absent] == 0).all()  # absent nodes stay zero
    # and the plain equations, written out: X' = ReLU(G X W^a), X+ = BN(ReLU(conv(X') + X))
    x_last = x.permute(0, 2, 3, 1)
    spatial = F.relu(slow_g.detach() @ layer.spatial(x_last).detach())
    conv = _reference_conv(layer.temporal, spatial, inp["vulnerable"]).detach()
    with torch.no_grad():
        plain = layer.norm.channels_last(F.relu(conv + x_last), inp["mask"])
    torch.testing.assert_close(fast.permute(0, 2, 3, 1), plain, **TOL[torch.float64])
