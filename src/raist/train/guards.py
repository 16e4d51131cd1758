"""Stop training on a non-finite loss or weights, before any checkpoint can hold them.

A NaN or Inf loss would, after ``backward`` and the optimiser step, spread into every weight,
and the next epoch's checkpoints (``last.ckpt``, ``best.pt``) would be full of NaN. So the
loss of every training step is checked before its backward pass, and the weights once more at
the end of every validation epoch, where Lightning's checkpoint callbacks (which always run
after the other callbacks) are about to save them. A weight can become non-finite with a
finite loss only through an infinite gradient, and then the next step's loss is not finite.
"""

from __future__ import annotations

import math

import lightning as L
import torch
from torch import Tensor, nn

#: What usually makes the loss of this network diverge, in the order to try.
LIKELY_CAUSES = (
    "a learning rate too high for these features (lower --lr / TrainConfig.learning_rate)",
    "NaN or Inf in the clips' features or positions (re-extract the features)",
    "features of a very large scale (check the backbone's output)",
    "reduced precision overflowing (try --precision 32-true)",
)

_NEXT = ("nothing from this step was saved: the checkpoints already in the run folder hold "
         "finished epochs with finite weights. Fix the cause and train into a new run folder "
         "(resuming this one restores its optimiser state, learning rate included)")


class NonFiniteLossError(ValueError):
    """Training produced a NaN or Inf loss or weight; the run was stopped."""


def check_finite_loss(losses: dict[str, Tensor], *, epoch: int, step: int, batch: int) -> None:
    """Raise ``NonFiniteLossError`` when ``losses["loss"]`` is NaN or Inf.

    Args:
        losses: the step's loss terms (``"loss"`` is their weighted sum).
        epoch: the epoch (from 0).
        step: the optimiser step of the run (from 0).
        batch: the batch of the epoch (from 0).
    """
    value = float(losses["loss"].detach())
    if math.isfinite(value):
        return
    parts = ", ".join(f"{k}={float(v.detach()):.4g}" for k, v in losses.items()
                      if k.endswith("_loss"))
    raise NonFiniteLossError(
        f"training stopped: the loss is {value} at epoch {epoch}, step {step} (batch {batch} "
        f"of the epoch); its terms: {parts}. Likely causes: {'; '.join(LIKELY_CAUSES)}. "
        f"The step was not applied; {_NEXT}"
    )


def non_finite_weights(model: nn.Module) -> list[str]:
    """Names of the parameters and floating-point buffers holding a NaN or Inf."""
    named = [*model.named_parameters(), *model.named_buffers()]
    return [name for name, value in named
            if value.is_floating_point() and not bool(torch.isfinite(value).all())]


class FiniteWeights(L.Callback):
    """Stops the run when a weight is not finite at the end of a validation epoch.

    It runs before the checkpoint callbacks of the same hook, so no checkpoint gets the weights.
    """

    def on_validation_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        """Check every parameter and buffer."""
        if trainer.sanity_checking:
            return
        bad = non_finite_weights(pl_module)
        if bad:
            raise NonFiniteLossError(
                f"training stopped: after epoch {trainer.current_epoch} (step "
                f"{trainer.global_step}) {len(bad)} weights hold NaN or Inf, e.g. {bad[:3]}. "
                f"Likely causes: {'; '.join(LIKELY_CAUSES)}. {_NEXT[0].upper()}{_NEXT[1:]}"
            )
