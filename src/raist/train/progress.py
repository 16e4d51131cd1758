"""Epoch progress of training runs: one tqdm bar over the epochs, one line per epoch.

``EpochReporter`` is a Lightning callback that sends a ``FitStart`` when a fit begins (from
the epoch where a resumed run goes on) and an ``EpochEnd`` with the epoch's training loss and
validation metrics after every epoch, to any callable: directly to a ``TrainingBar`` in the
same process, or through a queue from training processes (``raist.demo.fit_in_processes``).
``TrainingBar`` counts the epochs of one or several runs on one bar (rate and ETA) and prints
one line per epoch and run above it, which reads the same in a terminal and in a log file.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import lightning as L
from tqdm import tqdm

#: Metrics shown per epoch (``trainer.callback_metrics`` keys) and their short names.
SHOWN: dict[str, str] = {
    "train/loss": "train loss",
    "val/loss": "val loss",
    "val/stop_loss": "val stop loss",
    "val/stop_acc": "val stop acc",
    "val/macc": "val mAcc",
}


@dataclasses.dataclass(frozen=True)
class FitStart:
    """A fit of run ``name`` begins at epoch ``start`` (0, or where a resumed run stopped)."""

    name: str
    start: int  # first epoch this fit runs (0-based)
    epochs: int  # the run's last epoch + 1 (max_epochs)


@dataclasses.dataclass(frozen=True)
class EpochEnd:
    """Run ``name`` finished epoch ``epoch`` (0-based) of ``epochs``."""

    name: str
    epoch: int
    epochs: int
    metrics: dict[str, float]  # the ``SHOWN`` metrics that were logged
    seconds: float  # wall time of the epoch, validation included [s]


FitEvent = FitStart | EpochEnd


class EpochReporter(L.Callback):
    """Sends ``FitStart`` and ``EpochEnd`` events of the run ``name`` to ``send``."""

    def __init__(self, name: str, send: Callable[[FitEvent], None]) -> None:
        self.name = name
        self.send = send
        self._start = time.perf_counter()

    def on_train_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        """Report where the fit begins."""
        if trainer.is_global_zero:
            self.send(FitStart(self.name, int(trainer.current_epoch),
                               int(trainer.max_epochs or 0)))

    def on_train_epoch_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        """Start the epoch's clock."""
        self._start = time.perf_counter()

    def on_train_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        """Report the epoch's training loss and validation metrics (validation ran before)."""
        if not trainer.is_global_zero:
            return
        logged = trainer.callback_metrics
        metrics = {key: float(logged[key]) for key in SHOWN if key in logged}
        self.send(EpochEnd(self.name, int(trainer.current_epoch), int(trainer.max_epochs or 0),
                           metrics, time.perf_counter() - self._start))


def format_epoch(event: EpochEnd) -> str:
    """One line: ``<name> epoch  3/25  train loss 1.234  val loss 1.456 ...  (12.3 s)``."""
    width = len(str(event.epochs))
    parts = [f"{event.name} epoch {event.epoch + 1:>{width}}/{event.epochs}"]
    for key, short in SHOWN.items():
        if key in event.metrics:
            value = event.metrics[key]
            parts.append(f"{short} {value:.1f} %" if key == "val/macc" else
                         f"{short} {value:.3f}")
    return "  ".join(parts) + f"  ({event.seconds:.1f} s)"


class TrainingBar:
    """One tqdm bar over the epochs of the runs ``names``, and a line per finished epoch.

    Args:
        names: the runs (their ``EpochReporter`` names).
        epochs: epochs of each run.
        desc: the bar's label.
        file: where the bar and the lines go (default: stderr).
        bar_kwargs: further tqdm arguments (e.g. ``disable``).
    """

    def __init__(self, names: Sequence[str], epochs: int, *, desc: str = "train",
                 file: Any = None, **bar_kwargs: Any) -> None:
        self.names = list(names)
        self.file = file
        self.bar = tqdm(total=len(self.names) * epochs, desc=desc, unit="epoch", file=file,
                        **bar_kwargs)
        self.last: dict[str, Mapping[str, float]] = {}

    def __call__(self, event: FitEvent) -> None:
        """Take one event of a run."""
        if isinstance(event, FitStart):
            # a resumed run has fewer epochs to go; a finished one none
            self.bar.total = max(self.bar.n, (self.bar.total or 0) - event.start)
            self.bar.refresh()
            return
        self.bar.update(1)
        self.last[event.name] = event.metrics
        if "val/stop_loss" in event.metrics:
            self.bar.set_postfix_str(", ".join(
                f"{name} val stop loss {m['val/stop_loss']:.3f}" for name, m in self.last.items()
                if "val/stop_loss" in m))
        self.bar.write(format_epoch(event), file=self.file or sys.stderr)

    def close(self, *, finished: bool = False) -> None:
        """Close the bar.

        With ``finished`` (every run is done), the total shrinks to the epochs that ran: a run
        that had nothing left to train sent no events.
        """
        if finished and self.bar.n < (self.bar.total or 0):
            self.bar.total = self.bar.n
            self.bar.refresh()
        self.bar.close()

    def __enter__(self) -> TrainingBar:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        self.close(finished=exc_type is None)
