"""RAIST network: equivariance, removal == masking, padding invariance, gradients, errors."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from raist.data.batch import collate
from raist.model import RAIST, ModelOutput
from tests.conftest import make_clip
from tests.model.helpers import random_inputs, tiny_model


def _logits(out: ModelOutput) -> torch.Tensor:
    return torch.cat([out.stop_logits, out.goal_logits, out.cause_logits], dim=1)


def test_output_shapes_and_adjacency_per_layer():
    model = tiny_model(num_layers=3).eval()
    inp = random_inputs()
    out = model.forward_tensors(**inp, return_adjacency=True)
    assert out.stop_logits.shape == (2, 2)
    assert out.goal_logits.shape == (2, 3) and out.cause_logits.shape == (2, 4)
    assert out.adjacency is not None and out.adjacency.shape == (2, 3, 5, 5, 5)
    assert model.forward_tensors(**inp).adjacency is None
    # layers rebuild G from their own features: the three layers' graphs differ
    assert not torch.allclose(out.adjacency[:, 0], out.adjacency[:, 1])


@pytest.mark.parametrize("train", [False, True])
def test_permuting_agents_permutes_nodes_and_keeps_logits(train):
    model = tiny_model().train(train)
    inp = random_inputs(V=6)
    perm = torch.tensor([0, 3, 5, 1, 4, 2])
    permuted = {
        "appearance": inp["appearance"][..., perm],
        "position": inp["position"][..., perm],
        "mask": inp["mask"][..., perm],
        "vulnerable": inp["vulnerable"][:, perm],
        "context": inp["context"],
    }
    feats, adj = model.encode(**inp)
    feats_p, adj_p = model.encode(**permuted)
    torch.testing.assert_close(feats_p, feats[..., perm], atol=1e-5, rtol=1e-5)
    for g, g_p in zip(adj, adj_p, strict=True):
        torch.testing.assert_close(g_p, g[..., perm, :][..., perm], atol=1e-6, rtol=1e-5)
    torch.testing.assert_close(_logits(model.forward_tensors(**permuted)),
                               _logits(model.forward_tensors(**inp)), atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("readout", ["mean", "max", "ego", "last", "mean+last"])
@pytest.mark.parametrize("train", [False, True])
@pytest.mark.parametrize("frame", ["camera", "key"])
def test_removing_a_track_equals_masking_its_node(train, readout, frame):
    model = tiny_model(distance_threshold=30.0, readout=readout, motion_features=True,
                       category_features=True, position_features=frame == "key",
                       motion_frame=frame)
    clips = [make_clip("a", num_agents=4, seed=1), make_clip("b", num_agents=3, seed=2)]
    clips[0].meta["yaw_rate"] = [0.0, 0.2, 0.4, 0.4, 0.3]  # the ego turns left [rad/s]
    for i in range(3):
        full = collate(clips)
        masked_mask = full.mask.clone()
        masked_mask[0, :, i + 1] = False  # node i+1 of clip a = its track i
        removed = [clips[0].without_tracks([int(clips[0].tracks.track_ids[i])]), clips[1]]
        model.train(train)
        torch.manual_seed(0)
        masked = model.forward_tensors(full.appearance, full.position, masked_mask,
                                       full.vulnerable, full.context, category=full.category,
                                       ego_pose=full.ego_pose)
        torch.manual_seed(0)
        ref = model(collate(removed))
        torch.testing.assert_close(_logits(masked), _logits(ref), atol=1e-5, rtol=1e-5)
        full_out = model.forward_tensors(full.appearance, full.position, full.mask,
                                         full.vulnerable, full.context, category=full.category,
                                         ego_pose=full.ego_pose)
        assert not torch.allclose(_logits(full_out), _logits(ref), atol=1e-4)


@pytest.mark.parametrize("readout", ["mean", "max", "ego", "last", "mean+last"])
def test_batched_equals_per_clip_with_padding(readout):
    model = tiny_model(distance_threshold=30.0, readout=readout, motion_features=True,
                       category_features=True).eval()
    clips = [make_clip(f"c{n}", num_agents=n, seed=n) for n in (0, 1, 4, 2)]
    batched = model(collate(clips, num_nodes=7))
    for b, clip in enumerate(clips):
        single = model(collate([clip]))
        torch.testing.assert_close(_logits(batched)[b], _logits(single)[0], atol=1e-5,
                                   rtol=1e-5)


def test_padding_does_not_change_training_mode_statistics():
    model = tiny_model(distance_threshold=30.0).train()
    clips = [make_clip("a", num_agents=2, seed=1), make_clip("b", num_agents=3, seed=2)]
    tight, padded = model(collate(clips)), model(collate(clips, num_nodes=9))
    torch.testing.assert_close(_logits(tight), _logits(padded), atol=1e-5, rtol=1e-5)


def test_every_parameter_gets_a_nonzero_gradient():
    model = tiny_model(input_dim=6, distance_threshold=30.0).train()
    inp = random_inputs(B=3, D=6, V=6)
    out = model.forward_tensors(**inp)
    loss = (_logits(out) * torch.randn_like(_logits(out))).sum()
    loss.backward()
    for name, p in model.named_parameters():
        assert p.grad is not None, name
        assert torch.isfinite(p.grad).all(), name
        assert p.grad.abs().sum() > 0, name


def test_ego_only_batch_gives_finite_logits_and_gradients():
    model = tiny_model().train()
    batch = collate([make_clip("lonely", num_agents=0, seed=0)])
    assert batch.appearance.shape[-1] == 1
    out = model(batch, return_adjacency=True)
    assert torch.isfinite(_logits(out)).all()
    _logits(out).sum().backward()
    assert all(torch.isfinite(p.grad).all() for p in model.parameters() if p.grad is not None)
    assert out.adjacency is not None and out.adjacency.shape == (1, 2, 5, 1, 1)


def test_masked_entries_with_garbage_do_not_matter():
    model = tiny_model().eval()
    inp = random_inputs()
    dirty = {k: v.clone() for k, v in inp.items()}
    hidden = ~inp["mask"][:, None].expand_as(inp["position"])
    dirty["position"][hidden] = float("nan")
    dirty["appearance"][~inp["mask"][:, None].expand_as(inp["appearance"])] = float("nan")
    torch.testing.assert_close(_logits(model.forward_tensors(**dirty)),
                               _logits(model.forward_tensors(**inp)))


# ------------------------------------------------------------------------------- bad inputs


def _bad(**changes):
    inp = random_inputs()
    inp.update(changes)
    return inp


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"appearance": torch.zeros(2, 8, 5)}, "appearance"),
        ({"appearance": torch.zeros(2, 7, 5, 5)}, "appearance"),
        ({"position": torch.zeros(2, 2, 5, 5)}, "position"),
        ({"position": torch.zeros(2, 3, 5, 4)}, "position"),
        ({"mask": torch.ones(2, 5, 5)}, "mask"),
        ({"mask": torch.ones(2, 5, 4, dtype=torch.bool)}, "mask"),
        ({"vulnerable": torch.zeros(2, 4, dtype=torch.bool)}, "vulnerable"),
        ({"vulnerable": torch.zeros(2, 5)}, "vulnerable"),
        ({"context": torch.zeros(2, 8, 4)}, "context"),
        ({"position": torch.zeros(2, 3, 5, 5, dtype=torch.long)}, "position"),
    ],
)
def test_bad_shapes_name_the_field(changes, field):
    model = tiny_model()
    with pytest.raises(ValueError, match=f"'{field}'"):
        model.forward_tensors(**_bad(**changes))


def test_wrong_feature_size_says_how_to_fix():
    model = tiny_model(input_dim=16)
    with pytest.raises(ValueError, match=r"'appearance'.*D_in=16.*input_dim"):
        model.forward_tensors(**random_inputs(D=8))


def test_nan_position_of_a_present_node_is_reported_with_its_place():
    inp = random_inputs()
    assert inp["mask"][1, 2, 3]
    inp["position"][1, 0, 2, 3] = float("nan")
    with pytest.raises(ValueError, match=r"'position'.*batch 1, frame 2, node 3"):
        tiny_model().forward_tensors(**inp)
    inp = random_inputs()
    inp["appearance"][0, 4, 0, 2] = float("inf")
    with pytest.raises(ValueError, match=r"'appearance'.*batch 0, frame 0, node 2"):
        tiny_model().forward_tensors(**inp)


def test_absent_ego_is_rejected():
    inp = random_inputs()
    inp["mask"][0, 1, 0] = False
    with pytest.raises(ValueError, match="ego"):
        tiny_model().forward_tensors(**inp)


def test_default_config_is_the_papers():
    model = RAIST()
    layer = model.layers[0]
    assert len(model.layers) == 3
    assert layer.edge.fourier.shape == (30, 5)
    assert layer.edge.theta.out_features == 2 * 5
    assert layer.temporal.convs[0].kernel_size == (3,)
    assert model.input_proj is None and model.stop_head.in_features == 256
    assert np.isclose(float(layer.edge.fourier.std()), 10.0, rtol=0.2)


@pytest.mark.parametrize(("field", "value", "expected"), [
    ("distance_threshold", float("nan"), r"ModelConfig.distance_threshold \(--distance-threshold\) "
                                         r"is a distance > 0 .*, got nan"),
    ("distance_threshold", -3.0, r"\(--distance-threshold\) is a distance > 0 .*, got -3.0"),
    ("distance_threshold", 0.0, r"\(--distance-threshold\) is a distance > 0 .*, got 0.0"),
    ("distance_threshold", float("inf"), r"\(--distance-threshold\) .*--no-distance-gate.*got inf"),
    ("position_scale", float("nan"), r"ModelConfig.position_scale \(--position-scale\) is a "
                                     r"finite scale > 0, got nan"),
    ("position_scale", -0.05, r"\(--position-scale\) is a finite scale > 0, got -0.05"),
    ("position_scale", 0.0, r"\(--position-scale\) is a finite scale > 0, got 0.0"),
    ("position_scale", float("inf"), r"\(--position-scale\) is a finite scale > 0, got inf"),
    ("fourier_sigma", float("nan"), r"ModelConfig.fourier_sigma is a finite standard deviation "
                                    r"> 0, got nan"),
    ("fourier_sigma", 0.0, r"ModelConfig.fourier_sigma .* > 0, got 0.0"),
    ("dropout", 1.0, r"ModelConfig.dropout \(--dropout\) is a probability in \[0, 1\), got 1.0"),
    ("dropout", -0.1, r"ModelConfig.dropout \(--dropout\) .*, got -0.1"),
    ("dropout", float("nan"), r"ModelConfig.dropout \(--dropout\) .*, got nan"),
    ("input_dim", 0, r"ModelConfig.input_dim is a size >= 1, got 0"),
    ("hidden_dim", 0, r"ModelConfig.hidden_dim \(--hidden-dim\) is a size >= 1, got 0"),
    ("pos_embed_dim", 0, r"ModelConfig.pos_embed_dim is a size >= 1, got 0"),
    ("fourier_features", 0, r"ModelConfig.fourier_features is a size >= 1, got 0"),
    ("num_layers", 0, r"ModelConfig.num_layers \(--layers\) is a number of layers >= 1, got 0"),
    ("num_goals", 0, r"ModelConfig.num_goals is a number of classes >= 1, got 0"),
    ("num_causes", -1, r"ModelConfig.num_causes is a number of classes >= 1, got -1"),
    ("interaction_rounds", 0, r"ModelConfig.interaction_rounds \(--interaction-rounds\) is a "
                              r"number of rounds >= 1, got 0"),
    ("temporal_kernel", 2, r"ModelConfig.temporal_kernel \(--temporal-kernel\) is a positive "
                           r"odd number of frames, got 2"),
])
def test_out_of_range_settings_name_the_field_flag_and_range(field, value, expected):
    from tests.model.helpers import tiny_config

    with pytest.raises(ValueError, match=expected):
        RAIST(tiny_config(**{field: value}))


def test_settings_at_the_ends_of_their_ranges_still_build():
    for overrides in ({"dropout": 0.0}, {"dropout": 0.99}, {"distance_threshold": 1e6},
                      {"position_scale": 1e-3}, {"temporal_kernel": 1},
                      {"temporal_kernel": 2, "temporal_conv": False}, {"num_layers": 1}):
        tiny_model(**overrides)
