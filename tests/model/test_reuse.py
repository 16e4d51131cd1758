"""Forwards of masked copies that reuse the full clips' forward equal plain forwards."""

from __future__ import annotations

import pytest
import torch

from raist.model import reuse
from tests.model.helpers import random_inputs, tiny_model


def _masked_copies(inp: dict[str, torch.Tensor]) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
    """Every single-node removal (nodes 1..V-1) of every clip, and each copy's clip row."""
    B, _, _, V = inp["appearance"].shape
    rows = torch.arange(B).repeat_interleave(V - 1)  # (R,)
    copies = {k: v.index_select(0, rows) for k, v in inp.items()}
    mask = copies["mask"].clone()
    mask[torch.arange(len(rows)), :, torch.arange(1, V).repeat(B)] = False
    mask[::3, 1:3, 2] = False  # some copies also lose single frames of another node
    copies["mask"] = mask
    return copies, rows


@pytest.mark.parametrize(
    "overrides",
    [
        {},
        {"distance_threshold": 2.0},  # sparse graph: most entries are copied
        {"temporal_conv": False},
        {"vulnerability_weights": False},
        {"distance_gate": False},
        {"temporal_kernel": 5, "num_layers": 3},
        {"motion_features": True, "position_features": True, "motion_frame": "key"},
    ],
)
def test_reusing_the_full_forward_equals_plain_forwards(overrides):
    model = tiny_model(seed=4, **overrides).eval()
    inp = random_inputs(B=3, T=7, V=6, seed=2)
    copies, rows = _masked_copies(inp)
    with torch.no_grad():
        with reuse.recording(model) as recorded:
            model.forward_tensors(**inp)
        plain = model.forward_tensors(**copies, return_adjacency=True)
        with reuse.reusing(model, recorded, rows):
            reused = model.forward_tensors(**copies, return_adjacency=True)
        feats_plain, _ = model.encode(**copies)
        with reuse.reusing(model, recorded, rows):
            feats_reused, _ = model.encode(**copies)
    torch.testing.assert_close(feats_reused, feats_plain, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(reused.adjacency, plain.adjacency, atol=1e-6, rtol=1e-5)
    torch.testing.assert_close(reused.stop_logits, plain.stop_logits, atol=1e-5, rtol=1e-5)
    assert not torch.allclose(plain.stop_logits[0], plain.stop_logits[1], atol=1e-4)


def test_reusing_needs_a_recording_of_matching_shape():
    model = tiny_model().eval()
    inp = random_inputs(B=2, T=5, V=5)
    with torch.no_grad(), pytest.raises(ValueError, match="recording"), \
            reuse.reusing(model, [], torch.zeros(2, dtype=torch.long)):
        model.forward_tensors(**inp)
    with torch.no_grad():
        with reuse.recording(model) as recorded:
            model.forward_tensors(**inp)
        with pytest.raises(ValueError, match="does not match"), \
                reuse.reusing(model, recorded, torch.zeros(3, dtype=torch.long)):
            model.forward_tensors(**inp)
    model.train()
    with pytest.raises(ValueError, match="eval mode"), \
            reuse.reusing(model, recorded, torch.arange(2)):
        model.forward_tensors(**inp)
