"""Each off switch of ModelConfig changes exactly what it names."""

from __future__ import annotations

import pytest
import torch

from raist.model.layers import EdgeFunction
from tests.model.helpers import random_inputs, tiny_config, tiny_model


def _logits(model, inp):
    out = model.forward_tensors(**inp)
    return torch.cat([out.stop_logits, out.goal_logits, out.cause_logits], dim=1)


def test_fourier_mapping_off_leaves_b_unused():
    inp = random_inputs()
    for fourier, should_change in ((True, True), (False, False)):
        model = tiny_model(fourier_mapping=fourier).eval()
        before = _logits(model, inp)
        for layer in model.layers:
            layer.edge.fourier.mul_(1.7)
        changed = not torch.allclose(before, _logits(model, inp))
        assert changed == should_change
    assert tiny_model(fourier_mapping=False).layers[0].edge.w_p.in_features == 3  # d


def test_distance_gate_off_lets_a_far_pair_interact():
    cfg_on, cfg_off = tiny_config(distance_threshold=3.0), tiny_config(
        distance_threshold=3.0, distance_gate=False)
    pos = torch.zeros(1, 3, 1, 2)
    pos[0, 2, 0, 1] = 50.0  # 50 units ahead of the ego
    mask = torch.ones(1, 1, 2, dtype=torch.bool)
    vul = torch.zeros(1, 2, dtype=torch.bool)
    feats = torch.randn(1, 8, 1, 2)
    graphs = []
    for cfg in (cfg_on, cfg_off):
        torch.manual_seed(0)
        edge = EdgeFunction(8, cfg)
        with torch.no_grad():
            edge.theta.weight.zero_()  # f_p independent of position: only the gate differs
            edge.w_p.bias.fill_(10.0)
        graphs.append(edge(feats, pos, mask, vul)[0, 0])
    assert graphs[0][0, 1] == 0 and graphs[0][1, 0] == 0
    assert graphs[1][0, 1] > 0 and graphs[1][1, 0] > 0
    torch.testing.assert_close(graphs[0].diagonal(), torch.ones(2))


def test_context_off_ignores_context_and_on_uses_it_for_agents_only():
    inp = random_inputs()
    other = dict(inp, context=torch.randn_like(inp["context"]))
    on, off = tiny_model(context=True).eval(), tiny_model(context=False).eval()
    assert torch.equal(_logits(off, inp), _logits(off, other))
    assert torch.equal(_logits(off, inp), _logits(off, dict(inp, context=None)))
    assert not torch.allclose(_logits(on, inp), _logits(on, other))
    ego_only = random_inputs(V=1)
    ego_other = dict(ego_only, context=torch.randn_like(ego_only["context"]))
    torch.testing.assert_close(_logits(on, ego_only), _logits(on, ego_other))


def test_temporal_conv_off_keeps_frames_apart():
    inp = random_inputs(T=6)
    t = 2
    poked = dict(inp, appearance=inp["appearance"].clone())
    poked["appearance"][:, :, t] += 1.0
    for temporal, others_change in ((False, False), (True, True)):
        model = tiny_model(temporal_conv=temporal).eval()
        a, _ = model.encode(**inp)
        b, _ = model.encode(**poked)
        diff = (a - b).abs().amax(dim=(0, 1, 3))  # (T,)
        assert diff[t] > 1e-4
        others = torch.cat([diff[:t], diff[t + 1:]])
        assert bool((others > 1e-6).any()) == others_change
    assert tiny_model(temporal_conv=False).layers[0].temporal.convs[0].kernel_size == (1,)


def test_vulnerability_weights_off_shares_theta_and_temporal_conv():
    inp = random_inputs()
    flipped = dict(inp, vulnerable=inp["vulnerable"].clone())
    flipped["vulnerable"][:, 1:] = ~flipped["vulnerable"][:, 1:]
    shared, separate = (tiny_model(vulnerability_weights=False).eval(),
                        tiny_model(vulnerability_weights=True).eval())
    assert torch.equal(_logits(shared, inp), _logits(shared, flipped))
    assert not torch.allclose(_logits(separate, inp), _logits(separate, flipped))
    layer_s, layer_v = shared.layers[0], separate.layers[0]
    assert len(layer_s.temporal.convs) == 1 and len(layer_v.temporal.convs) == 2
    assert layer_s.edge.theta.out_features == 3 and layer_v.edge.theta.out_features == 6


def test_vulnerable_temporal_weights_only_act_on_vulnerable_nodes():
    inp = random_inputs()
    none_vul = dict(inp, vulnerable=torch.zeros_like(inp["vulnerable"]))
    for case, should_change in ((inp, True), (none_vul, False)):
        model = tiny_model().eval()
        before, _ = model.encode(**case)
        with torch.no_grad():
            for layer in model.layers:
                layer.temporal.convs[1].weight.mul_(2.0)  # the vulnerable nodes' conv
        after, _ = model.encode(**case)
        assert (not torch.equal(before, after)) == should_change


def test_position_scale_makes_units_interchangeable():
    # positions in metres with scale 1/10 and mu in metres == positions in decametres
    metres = tiny_model(seed=3, position_scale=0.1, distance_threshold=30.0).eval()
    decametres = tiny_model(seed=3, position_scale=1.0, distance_threshold=3.0).eval()
    inputs = random_inputs(spread=20.0)
    scaled = dict(inputs, position=inputs["position"] / 10.0)
    with torch.no_grad():
        a = metres.forward_tensors(**inputs, return_adjacency=True)
        b = decametres.forward_tensors(**scaled, return_adjacency=True)
    torch.testing.assert_close(a.adjacency, b.adjacency, atol=1e-6, rtol=1e-5)
    torch.testing.assert_close(a.stop_logits, b.stop_logits, atol=1e-5, rtol=1e-5)


def test_position_features_let_a_node_know_where_it_is():
    from torch.utils.flop_counter import FlopCounterMode

    from raist.model import flops_per_clip

    inputs = random_inputs()
    moved = dict(inputs, position=inputs["position"].clone())
    moved["position"][:, 2, :, 3] += 0.5  # node 3 moves 0.5 forward
    aware = tiny_model(seed=1, position_features=True).eval()
    _only_node_3_changes(*_projected_inputs(aware, inputs, moved))  # node 3 sees its own move
    with FlopCounterMode(display=False) as counter, torch.no_grad():
        aware.forward_tensors(**inputs)
    assert counter.get_total_flops() == flops_per_clip(aware.config, 5, 5) * 2
    # off (the paper's network): the input is the appearance alone, no projection here
    assert tiny_model(seed=1).input_proj is None


def _projected_inputs(model, *inputs):  # type: ignore[no-untyped-def]
    """The nodes' projected inputs (B, T, V, D) of ``model`` for each set of inputs."""
    captured = []
    handle = model.input_proj.register_forward_hook(lambda m, i, o: captured.append(o.detach()))
    with torch.no_grad():
        for inp in inputs:
            model.forward_tensors(**inp)
    handle.remove()
    return captured


def _only_node_3_changes(before, after):  # type: ignore[no-untyped-def]
    assert not torch.allclose(before[:, :, 3], after[:, :, 3])
    torch.testing.assert_close(before[:, :, [0, 1, 2, 4]], after[:, :, [0, 1, 2, 4]])


def test_motion_features_carry_each_nodes_own_position_and_step():
    from raist.model.raist import motion_features

    position = torch.zeros(1, 3, 3, 2)  # node 1 at x = 1, 3, 6; absent at frame 1
    position[0, 0, :, 1] = torch.tensor([1.0, 3.0, 6.0])
    mask = torch.tensor([[[True, True], [True, False], [True, True]]])
    got = motion_features(position, mask, scale=0.5)  # (1, T, V, 6)
    torch.testing.assert_close(got[0, :, 1, 0], torch.tensor([0.5, 1.5, 3.0]))
    assert torch.count_nonzero(got[0, :, 1, 3:]) == 0  # no frame with a present predecessor
    mask[0, 1, 1] = True
    step = motion_features(position, mask, scale=0.5)[0, :, 1, 3]
    torch.testing.assert_close(step, torch.tensor([0.0, 1.0, 1.5]))
    assert torch.count_nonzero(motion_features(position, mask, 0.5)[0, :, 0]) == 0  # ego

    inputs = random_inputs()
    moved = dict(inputs, position=inputs["position"].clone())
    moved["position"][:, 0, 2:, 3] += 0.5  # node 3 steps sideways at frame 2
    _only_node_3_changes(*_projected_inputs(tiny_model(seed=1, motion_features=True).eval(),
                                            inputs, moved))


def test_readouts_pool_what_they_name():
    inputs = random_inputs()
    outs = {}
    for readout in ("mean", "max", "ego", "last", "mean+last"):
        model = tiny_model(seed=2, readout=readout).eval()
        with torch.no_grad():
            feats, _ = model.encode(**inputs)
            outs[readout] = (model.readout(feats, inputs["mask"]), feats)
    pooled, feats = outs["ego"]
    torch.testing.assert_close(pooled, feats[..., 0].mean(dim=2))
    pooled, feats = outs["max"]
    b = 1
    torch.testing.assert_close(pooled[b], torch.stack(
        [feats[b, :, s][:, inputs["mask"][b, s]].amax(dim=1) for s in range(5)], 1).mean(1))
    pooled, feats = outs["last"]
    torch.testing.assert_close(pooled[b], feats[b, :, -1][:, inputs["mask"][b, -1]].mean(1))
    pooled, feats = outs["mean"]
    torch.testing.assert_close(pooled[b], feats[b].permute(1, 2, 0)[inputs["mask"][b]].mean(0))
    both, feats = outs["mean+last"]
    mean = feats[b].permute(1, 2, 0)[inputs["mask"][b]].mean(0)
    last = feats[b, :, -1][:, inputs["mask"][b, -1]].mean(1)
    torch.testing.assert_close(both[b], 0.5 * (mean + last))
    with pytest.raises(ValueError, match="readout"):
        tiny_model(readout="sum")


def test_category_features_let_a_node_know_its_class():
    inputs = random_inputs()
    other = dict(inputs, category=inputs["category"].clone())
    other["category"][:, 3] = (other["category"][:, 3] + 1) % 6  # node 3 changes class
    ego = dict(inputs, category=inputs["category"].clone())
    ego["category"][:, 0] = 2  # the ego's entry is ignored
    model = tiny_model(seed=1, category_features=True).eval()
    before, after, with_ego = _projected_inputs(model, inputs, other, ego)
    _only_node_3_changes(before, after)
    torch.testing.assert_close(before, with_ego)
    # off: the class is not an input at all
    plain = tiny_model(seed=1).eval()
    with torch.no_grad():
        torch.testing.assert_close(plain.forward_tensors(**inputs).stop_logits,
                                   plain.forward_tensors(**other).stop_logits)


def test_category_features_need_a_valid_category():
    model = tiny_model(category_features=True).eval()
    inputs = random_inputs()
    with pytest.raises(ValueError, match="category"):
        model.forward_tensors(**dict(inputs, category=None))
    bad = inputs["category"].clone()
    bad[0, 1] = 6
    with pytest.raises(ValueError, match="CATEGORIES"):
        model.forward_tensors(**dict(inputs, category=bad))
    with pytest.raises(ValueError, match="category"):
        model.forward_tensors(**dict(inputs, category=inputs["category"][:, :3]))


@pytest.mark.parametrize("overrides", [{}, {"position_features": True, "motion_features": True}])
def test_ego_feature_off_gives_the_ego_node_an_input_of_zeros(overrides):
    from raist.data.batch import collate
    from raist.risk import identify_risk
    from tests.conftest import make_clip

    inp = random_inputs()
    seen = []
    for ego_feature in (True, False):
        model = tiny_model(seed=4, ego_feature=ego_feature, **overrides).eval()
        handle = model.layers[0].register_forward_pre_hook(lambda m, a: seen.append(a[0]))
        with torch.no_grad():
            model.forward_tensors(**inp)
        handle.remove()
    on, off = seen
    assert torch.count_nonzero(on[..., 0]) > 0
    assert torch.count_nonzero(off[..., 0]) == 0  # (B, D, T): the ego node's input
    torch.testing.assert_close(on[..., 1:], off[..., 1:])  # the agents' inputs are unchanged
    model = tiny_model(seed=4, ego_feature=False, distance_threshold=30.0, **overrides).eval()
    other = dict(inp, appearance=inp["appearance"].clone())
    other["appearance"][..., 0] += 1.0
    assert torch.equal(_logits(model, inp), _logits(model, other))  # the ego feature is unused
    # removing track i is still masking node i
    clip = make_clip("e", num_agents=4, seed=7)
    (pred,) = identify_risk(model, [clip], delta=0.0, groups=False)
    for tid, s in pred.scores.items():
        with torch.no_grad():
            out = model(collate([clip.without_tracks([tid])]))
        assert abs(s - float(torch.softmax(out.stop_logits, 1)[0, 0])) < 1e-5
