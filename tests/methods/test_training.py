"""Training the other methods' networks with raist train's fit; their model files."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from raist.config import ModelConfig, RiskConfig, TrainConfig
from raist.methods import identify
from raist.methods.attention_selector import AttentionSelector, AttentionSelectorConfig
from raist.model import RAIST
from raist.train.checkpoint import CheckpointError, load_method, read_checkpoint, save_model
from raist.train.run import fit
from raist.viz.plots import read_epoch_metrics
from tests.methods.helpers import labelled_clips


def test_fit_trains_the_attention_selector_with_val_macc_and_weight_averaging(tmp_path):
    clips = labelled_clips() + [dataclasses.replace(c, clip_id=f"{c.clip_id}v")
                                for c in labelled_clips()]
    cfg = TrainConfig(epochs=2, batch_size=2, progress_bar=False, accelerator="cpu",
                      devices="1", monitor="val/macc", average_from=0)
    fit(clips[:4], clips[4:], tmp_path, AttentionSelectorConfig(hidden_dim=8), cfg)
    method, model, record = load_method(tmp_path / "best.pt")
    assert method == "attention-selector" and isinstance(model, AttentionSelector)
    assert record["method"] == "attention-selector" and record["weights"] == "average"
    assert read_checkpoint(tmp_path / "best.pt")["model_config"] == AttentionSelectorConfig(
        input_dim=8, hidden_dim=8)
    assert 0.0 < record["delta"] < 1.0
    metrics = read_epoch_metrics(tmp_path / "logs" / "fit-0" / "metrics.csv")
    assert sorted(metrics["val/macc"]) == [0, 1] and sorted(metrics["val/stop_loss"]) == [0, 1]
    assert "val/goal_loss" not in metrics  # Stop/Go only
    lightning = read_checkpoint(next((tmp_path / "checkpoints").glob("best-*.ckpt")))
    assert lightning["method"] == "attention-selector"
    preds = identify(method, model, clips[4:], RiskConfig(delta=record["delta"]))
    assert [p.method for p in preds] == ["attention-selector"] * 4


def test_model_files_without_a_method_are_raist(tmp_path):
    torch.manual_seed(0)
    config = ModelConfig(input_dim=8, hidden_dim=8, num_layers=1)
    save_model(tmp_path / "m.pt", RAIST(config).state_dict(), config, {"x": 1})
    payload = torch.load(tmp_path / "m.pt", weights_only=True)
    assert payload["method"] == "raist"
    del payload["method"]  # as written before there were other methods
    torch.save(payload, tmp_path / "old.pt")
    method, model, record = load_method(tmp_path / "old.pt")
    assert method == "raist" and isinstance(model, RAIST) and record == {"x": 1}
    payload["method"] = "pixel-attention"
    torch.save(payload, tmp_path / "unknown.pt")
    with pytest.raises(CheckpointError, match="method 'pixel-attention'.*li2020"):
        read_checkpoint(tmp_path / "unknown.pt")
