"""The network under autocast (``TrainConfig.precision`` "16-mixed" / "bf16-mixed")."""

from __future__ import annotations

import torch

from raist.model.layers import MaskedBatchNorm
from tests.model.helpers import random_inputs, tiny_model


def test_batch_norm_of_low_precision_features_keeps_float32_statistics():
    gen = torch.Generator().manual_seed(0)
    x = (torch.randn(2, 5, 4, 3, generator=gen) * 3 + 1).to(torch.bfloat16)  # (B, T, V, C)
    mask = torch.rand(2, 5, 4, generator=gen) > 0.3
    half, full = MaskedBatchNorm(3, momentum=None), MaskedBatchNorm(3, momentum=None)
    out = half.channels_last(x, mask)
    expected = full.channels_last(x.float(), mask)
    assert half.running_mean.dtype == half.running_var.dtype == torch.float32
    torch.testing.assert_close(half.running_mean, full.running_mean)
    torch.testing.assert_close(half.running_var, full.running_var)
    torch.testing.assert_close(out.float(), expected)


def test_training_and_validation_steps_run_under_autocast():
    model = tiny_model(0)
    inp = random_inputs(B=2, V=5, T=5)
    for training in (True, False):
        model.train(training)
        with torch.set_grad_enabled(training), torch.autocast("cpu", dtype=torch.bfloat16):
            out = model.forward_tensors(**inp)
        assert torch.isfinite(out.stop_logits.float()).all()
        if training:
            out.stop_logits.float().sum().backward()
            assert all(torch.isfinite(p.grad).all()
                       for p in model.parameters() if p.grad is not None)
    for layer in model.layers:
        assert layer.norm.running_mean.dtype == torch.float32
