"""Every method of the registry builds, trains one step on tiny clips and predicts in the schema."""

from __future__ import annotations

import dataclasses
import json

import pytest
import torch

from raist.config import RiskConfig, TrainConfig
from raist.data.batch import collate
from raist.methods import (
    METHODS,
    build_network,
    get_method,
    method_of_config,
    network_config,
    network_methods,
)
from raist.risk.predictions import RiskPrediction, read_predictions, write_predictions
from raist.train.module import RaistModule
from tests.methods.helpers import labelled_clips


@pytest.mark.parametrize("name", list(METHODS))
def test_every_method_builds_trains_one_step_and_predicts_in_the_schema(name, tmp_path):
    torch.manual_seed(0)
    spec = METHODS[name]
    clips = labelled_clips()
    model = None
    if spec.network is not None:
        config = network_config(name, input_dim=8, hidden_dim=8)
        module = RaistModule(dataclasses.asdict(config), dataclasses.asdict(TrainConfig()),
                             method=name)
        model = module.model
        assert isinstance(model, torch.nn.Module)
        before = [p.detach().clone() for p in model.parameters()]
        optimiser = module.configure_optimizers()
        losses = module.losses(collate(clips))
        assert {f"{task}_loss" for task in spec.network.tasks} <= set(losses)
        assert torch.isfinite(losses["loss"])
        losses["loss"].backward()
        optimiser.step()
        changed = [not torch.equal(a, p) for a, p in zip(before, model.parameters(), strict=True)]
        assert any(changed)
    elif spec.fit is not None:
        model = spec.fit(clips, clips)
    preds = spec.identify(model, clips, config=RiskConfig(delta=0.0), seed=0)
    assert [p.clip_id for p in preds] == [c.clip_id for c in clips]
    for clip, pred in zip(clips, preds, strict=True):
        assert pred.method == name
        assert set(pred.scores) <= set(clip.tracks.track_ids.tolist())
        assert pred.p_stop is None or 0.0 <= pred.p_stop <= 1.0
        if pred.risk_id is not None:
            assert pred.fired and pred.risk_id in pred.scores and pred.risk_box is not None
        assert RiskPrediction.from_dict(json.loads(json.dumps(pred.to_dict()))) == pred
    assert any(p.risk_id is not None for p in preds)
    write_predictions(tmp_path / "p.jsonl", preds)
    assert read_predictions(tmp_path / "p.jsonl") == preds


def test_each_network_config_names_one_method():
    assert set(network_methods()) == {"raist", "li2020", "attention-selector"}
    for name in network_methods():
        network = METHODS[name].network
        assert network is not None
        fields = {f.name for f in dataclasses.fields(network.config)}
        assert {"input_dim", "dropout"} <= fields
        assert method_of_config(network.config()) == name
        assert set(network.tasks) <= {"stop", "goal", "cause"} and "stop" in network.tasks


def test_network_config_takes_the_fields_it_has_and_keeps_defaults_for_none():
    cfg = network_config("li2020", hidden_dim=16, dropout=None, num_layers=2)
    assert (cfg.hidden_dim, cfg.dropout) == (16, 0.1)
    assert network_config("raist", num_layers=2).num_layers == 2


def test_registry_errors_name_what_is_known():
    with pytest.raises(ValueError, match="unknown method 'nope'.*li2020"):
        get_method("nope")
    with pytest.raises(ValueError, match="no network.*raist"):
        network_config("range")
    with pytest.raises(ValueError, match="builds from a Li2020Config, got a ModelConfig"):
        build_network("li2020", network_config("raist"))
    with pytest.raises(ValueError, match="no method"):
        method_of_config(RiskConfig())
