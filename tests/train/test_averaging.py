"""Batch-norm statistics recomputed on averaged weights: cumulative means of batch statistics."""

from __future__ import annotations

import pytest
import torch

from raist.data.batch import collate
from raist.model.layers import MaskedBatchNorm
from raist.train.averaging import recompute_batch_norm
from tests.conftest import make_clip
from tests.model.helpers import tiny_model


def _masked_stats(x: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean and unbiased variance per channel over the valid entries, by selection."""
    rows = x[mask]  # (n, C)
    return rows.mean(0), rows.var(0, unbiased=True)


def test_momentum_none_keeps_the_mean_of_the_batch_statistics():
    gen = torch.Generator().manual_seed(0)
    norm = MaskedBatchNorm(3, momentum=None).double().train()
    norm.running_mean.fill_(7.0)  # earlier statistics do not matter after a reset
    norm.reset_running_stats()
    means, variances = [], []
    for n in range(3):
        x = torch.randn(2, 4, 5, 3, generator=gen, dtype=torch.float64) * (n + 1) + n
        mask = torch.rand(2, 4, 5, generator=gen) > 0.4
        norm.channels_last(x, mask)
        mean, var = _masked_stats(x, mask)
        means.append(mean)
        variances.append(var)
    torch.testing.assert_close(norm.running_mean, torch.stack(means).mean(0))
    torch.testing.assert_close(norm.running_var, torch.stack(variances).mean(0))
    assert norm.batches_seen == 3


def _batches():
    clips = [make_clip(f"c{i}", num_agents=1 + i % 4, seed=i) for i in range(6)]
    return [collate(clips[:3]), collate(clips[3:])]


def _norm_stats(model):
    return [torch.cat([m.running_mean, m.running_var]).clone()
            for m in model.modules() if isinstance(m, MaskedBatchNorm)]


def test_recomputed_statistics_are_the_mean_over_batches_of_each_batch_statistics():
    model = tiny_model(seed=1, num_layers=3).eval()
    b1, b2 = _batches()
    params = {k: v.clone() for k, v in model.named_parameters()}
    for norm in model.modules():
        if isinstance(norm, MaskedBatchNorm):
            norm.running_var.fill_(1e3)  # stale statistics, to be replaced
    assert recompute_batch_norm(model, [b1, b2]) == 2
    both = _norm_stats(model)
    recompute_batch_norm(model, [b1])
    one = _norm_stats(model)
    recompute_batch_norm(model, [b2])
    two = _norm_stats(model)
    for s, a, b in zip(both, one, two, strict=True):
        torch.testing.assert_close(s, (a + b) / 2)
    assert not model.training  # mode, momenta and weights are as before
    assert all(m.momentum == 0.1 for m in model.modules() if isinstance(m, MaskedBatchNorm))
    for k, v in model.named_parameters():
        assert torch.equal(v, params[k])
    # one batch: what a training forward with momentum 1 leaves, layer after layer
    reference = tiny_model(seed=1, num_layers=3).train()
    for norm in reference.modules():
        if isinstance(norm, MaskedBatchNorm):
            norm.momentum = 1.0
    with torch.no_grad():
        reference(b1)
    for s, r in zip(one, _norm_stats(reference), strict=True):
        torch.testing.assert_close(s, r)


def test_recompute_without_batches_is_an_error_and_keeps_the_statistics():
    model = tiny_model(seed=2)
    before = _norm_stats(model)
    with pytest.raises(ValueError, match="no batches"):
        recompute_batch_norm(model, [])
    for a, b in zip(before, _norm_stats(model), strict=True):
        assert torch.equal(a, b)
