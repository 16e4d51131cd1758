"""Lightning's banners, tips and one known third-party deprecation, silenced where they arise.

Each context manager silences one kind of output for the block it wraps and restores the
previous state on exit; with ``verbose`` they change nothing. No filter is installed for the
whole process, so any other warning still shows.

- ``lightning_info_off``: the INFO messages that Lightning logs through its rank-zero loggers
  while a ``Trainer`` is built and fits: "GPU available: ...", "TPU available: ...", the
  "💡 Tip: ... litlogger" advertisement, "`Trainer.fit` stopped: `max_epochs=...` reached",
  "Restoring states from the checkpoint path ...". Warnings (``rank_zero_warn`` goes through
  the ``warnings`` module, not these loggers) are not touched.
- ``leafspec_deprecation_off``: the ``FutureWarning`` "`isinstance(treespec, LeafSpec)` is
  deprecated" that torch >= 2.10 raises when Lightning 2.6's ``CombinedLoader`` flattens the
  data loaders with ``LeafSpec()``; nothing in raist can avoid it.
- ``resume_warning_off``: Lightning's "Checkpoint directory DIR exists and is not empty" for
  the one folder a resumed run continues from, where those checkpoints are expected.
"""

from __future__ import annotations

import logging
import os
import re
import warnings
from collections.abc import Iterator
from contextlib import contextmanager

#: Loggers of Lightning's ``rank_zero_info`` (the Trainer's banners and tips).
LIGHTNING_INFO_LOGGERS: tuple[str, ...] = (
    "lightning.pytorch.utilities.rank_zero",
    "lightning.fabric.utilities.rank_zero",
)

#: Start of the message of torch's deprecation of ``LeafSpec`` (a regular expression).
LEAFSPEC_DEPRECATION = r"`isinstance\(treespec, LeafSpec\)` is deprecated"


@contextmanager
def lightning_info_off(verbose: bool = False) -> Iterator[None]:
    """Raise Lightning's rank-zero loggers to WARNING for the block (unless ``verbose``)."""
    if verbose:
        yield
        return
    loggers = [logging.getLogger(name) for name in LIGHTNING_INFO_LOGGERS]
    levels = [log.level for log in loggers]
    for log in loggers:
        log.setLevel(logging.WARNING)
    try:
        yield
    finally:
        for log, level in zip(loggers, levels, strict=True):
            log.setLevel(level)


@contextmanager
def leafspec_deprecation_off(verbose: bool = False) -> Iterator[None]:
    """Ignore exactly torch's ``LeafSpec`` deprecation in the block (unless ``verbose``)."""
    with warnings.catch_warnings():
        if not verbose:
            warnings.filterwarnings("ignore", message=LEAFSPEC_DEPRECATION,
                                    category=FutureWarning)
        yield


@contextmanager
def resume_warning_off(checkpoint_dir: str | os.PathLike[str],
                       verbose: bool = False) -> Iterator[None]:
    """Ignore "Checkpoint directory ``checkpoint_dir`` exists and is not empty" in the block."""
    with warnings.catch_warnings():
        if not verbose:
            warnings.filterwarnings(
                "ignore", category=UserWarning,
                message=f"Checkpoint directory {re.escape(os.fspath(checkpoint_dir))} exists "
                        "and is not empty")
        yield
