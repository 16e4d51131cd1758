"""Stochastic weight averaging: the mean of the weights over epochs, with batch norm recomputed.

Averaging weights (Izmailov et al., 2018) gives a network whose batch-norm statistics no
single epoch ever measured: the running means and variances of the epochs' networks describe
the activations of those networks, not of their average. So the callback averages everything
(resumable, as part of the Lightning checkpoint), and the network written as ``best.pt`` gets
its running statistics recomputed by one pass over the training batches in training mode,
with each batch's statistics weighted equally (``torch.optim.swa_utils.update_bn``, whose
``isinstance`` test does not see ``MaskedBatchNorm``).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING, Any

import lightning as L
import torch
from torch import Tensor

from raist.data.batch import Batch
from raist.data.clip import Clip
from raist.model.layers import MaskedBatchNorm

if TYPE_CHECKING:
    from raist.train.module import ClipDataModule, RaistModule


class WeightAveraging(L.Callback):
    """The uniform average of the network's weights at the end of every epoch from ``start`` on.

    Stochastic weight averaging at the training learning rate: the removal scores of one
    epoch's weights swing from epoch to epoch, their average much less. Buffers (the
    batch-norm running statistics) are averaged with the parameters here; ``averaged_network``
    replaces them by statistics recomputed on the averaged weights. The average is part of the
    callback's state, so it is saved in every checkpoint and a resumed run goes on averaging
    where it stopped.
    """

    def __init__(self, start: int) -> None:
        if start < 0:
            raise ValueError(f"WeightAveraging: start epoch must be >= 0, got {start}")
        self.start = start
        self.count = 0
        self.average: dict[str, Tensor] = {}

    def on_train_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        """Fold this epoch's weights into the average."""
        if trainer.current_epoch < self.start:
            return
        self.count += 1
        model = pl_module.model
        assert isinstance(model, torch.nn.Module)
        for key, value in model.state_dict().items():
            value = value.detach().to("cpu", copy=True)
            if key not in self.average or not value.is_floating_point():
                self.average[key] = value  # first epoch, or integer buffers: keep the latest
            else:
                self.average[key] += (value - self.average[key]) / self.count

    def state_dict(self) -> dict[str, Any]:
        """The average so far (saved in Lightning checkpoints)."""
        return {"start": self.start, "count": self.count, "average": self.average}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        """Continue the average of a resumed run."""
        self.count = int(state_dict["count"])
        self.average = dict(state_dict["average"])


def recompute_batch_norm(model: torch.nn.Module, batches: Iterable[Batch]) -> int:
    """Set every ``MaskedBatchNorm``'s running statistics from a pass over ``batches``.

    The network runs in training mode without gradients, each norm with ``momentum=None``, so
    its running mean and variance become the means over the batches of each batch's mean and
    unbiased variance (over its valid entries), measured with the network's present weights;
    the earlier running statistics do not matter. Modes and momenta are restored. Batches are
    moved to the device of the model's parameters.

    Returns:
        The number of batches.

    Raises:
        ValueError: when ``batches`` is empty.
    """
    norms = [m for m in model.modules() if isinstance(m, MaskedBatchNorm)]
    momenta = [norm.momentum for norm in norms]
    was_training = model.training
    device = next(model.parameters()).device
    saved = [(norm.running_mean.clone(), norm.running_var.clone()) for norm in norms]
    for norm in norms:
        norm.reset_running_stats()
        norm.momentum = None
    count = 0
    try:
        model.train()
        with torch.no_grad():
            for batch in batches:
                model(batch.to(device))
                count += 1
    finally:
        for norm, momentum in zip(norms, momenta, strict=True):
            norm.momentum = momentum
        model.train(was_training)
    if count == 0:
        for norm, (mean, var) in zip(norms, saved, strict=True):
            norm.running_mean.copy_(mean)
            norm.running_var.copy_(var)
        raise ValueError("recompute_batch_norm: no batches; pass the training loader")
    return count


def validation_scores(
    module: RaistModule, weights: dict[str, Tensor], loader: Iterable[Batch],
    clips: Sequence[Clip], device: torch.device,
) -> dict[str, float]:
    """``val/loss``, ``val/stop_loss`` and ``val/macc`` (mean mAcc at delta = 0, %) of ``weights``.

    The losses are the training objective's weighted sum and its Stop/Go term, averaged over
    clips as Lightning's epoch mean does; mAcc comes from risk identification on ``clips``
    without groups.
    ``module`` only lends its losses and class weights: the weights go into a fresh copy.
    """
    from raist.config import RiskConfig
    from raist.methods import identify
    from raist.metrics.evaluate import evaluate_predictions
    from raist.risk.threshold import mean_macc
    from raist.train.module import RaistModule

    scorer = RaistModule(**module.hparams).to(device)
    scorer.model.load_state_dict(weights)
    scorer.eval()
    total, stop, clips_seen = 0.0, 0.0, 0
    with torch.no_grad():
        for batch in loader:
            batch = batch.to(device)
            losses = scorer.losses(batch)
            total += float(losses["loss"]) * batch.size
            stop += float(losses["stop_loss"]) * batch.size
            clips_seen += batch.size
    preds = identify(scorer.method, scorer.model, list(clips),
                     RiskConfig(delta=0.0, groups=False))
    method = next(iter(evaluate_predictions(list(clips), preds,
                                            resamples=0)["methods"].values()))
    macc = mean_macc(method)
    seen = max(clips_seen, 1)
    return {"val/loss": total / seen, "val/stop_loss": stop / seen, "val/macc": float(macc)}


def averaged_network(
    averaging: WeightAveraging,
    module: RaistModule,
    data: ClipDataModule,
    val_clips: Sequence[Clip],
    device: torch.device,
) -> tuple[dict[str, Tensor], dict[str, Any]]:
    """The averaged weights with batch norm recomputed on the training batches, on the CPU.

    The record also holds the validation scores (``validation_scores``) of the
    averaged weights with the recomputed statistics and with the averaged ones, so every
    averaged run shows what the recomputation changed.

    Returns:
        The state dict, and what to add to the model file's record.
    """
    from raist.methods import build_network

    model = build_network(module.method, module.model_config)
    model.load_state_dict(averaging.average)
    model.to(device)
    batches = recompute_batch_norm(model, data.train_dataloader())
    state = {k: v.detach().to("cpu", copy=True) for k, v in model.state_dict().items()}
    record: dict[str, Any] = {
        "weights": "average", "averaged_epochs": averaging.count,
        "average_from": averaging.start, "batch_norm": "recomputed",
        "batch_norm_batches": batches}
    for name, weights in (("recomputed", state), ("averaged", averaging.average)):
        record[f"val_with_{name}_batch_norm"] = validation_scores(
            module, weights, data.val_dataloader(), val_clips, device)
    return state, record
