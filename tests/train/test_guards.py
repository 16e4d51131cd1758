"""A non-finite loss or weight stops training with a message, and no checkpoint holds it."""

from __future__ import annotations

import dataclasses

import lightning as L
import pytest
import torch

from raist.train.guards import (
    FiniteWeights,
    NonFiniteLossError,
    check_finite_loss,
    non_finite_weights,
)
from raist.train.run import fit
from tests.model.helpers import tiny_model
from tests.train.test_train import FAST, TINY, _clips


def test_a_finite_loss_passes_and_a_nan_one_names_its_place_and_terms():
    finite = {"loss": torch.tensor(1.5), "stop_loss": torch.tensor(0.5)}
    check_finite_loss(finite, epoch=0, step=0, batch=0)
    bad = {"loss": torch.tensor(float("nan")), "stop_loss": torch.tensor(float("inf")),
           "goal_loss": torch.tensor(0.25)}
    with pytest.raises(NonFiniteLossError,
                       match=r"loss is nan at epoch 3, step 41 \(batch 5 of the epoch\)") as err:
        check_finite_loss(bad, epoch=3, step=41, batch=5)
    message = str(err.value)
    assert "stop_loss=inf" in message and "goal_loss=0.25" in message
    assert "learning rate" in message and "NaN or Inf in the clips' features" in message


def test_a_huge_learning_rate_stops_the_run_before_any_checkpoint(tmp_path):
    # Adam's first step moves every weight by about the learning rate; the next forward
    # overflows float32 and the loss of step 1 is NaN or Inf
    cfg = dataclasses.replace(FAST, learning_rate=1e30)
    with pytest.raises(NonFiniteLossError, match=r"at epoch 0, step 1 \(batch 1 of the epoch\)"):
        fit(_clips(8), _clips(4, seed=50), tmp_path / "run", TINY, cfg)
    run = tmp_path / "run"
    assert not (run / "best.pt").exists()
    assert not list(run.glob("checkpoints/*.ckpt"))


def test_the_weight_check_names_non_finite_weights_and_stops_a_run():
    model = tiny_model()
    assert non_finite_weights(model) == []
    with torch.no_grad():
        model.layers[1].spatial.weight[0, 0] = float("inf")
        model.layers[0].norm.running_var[2] = float("nan")
    assert non_finite_weights(model) == ["layers.1.spatial.weight", "layers.0.norm.running_var"]

    class Holder(L.LightningModule):
        def __init__(self) -> None:
            super().__init__()
            self.model = model

    trainer = L.Trainer(logger=False, enable_progress_bar=False, enable_checkpointing=False,
                        accelerator="cpu", devices=1)
    with pytest.raises(NonFiniteLossError, match="after epoch 0 .*2 weights hold NaN or Inf"):
        FiniteWeights().on_validation_end(trainer, Holder())
