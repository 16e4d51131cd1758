import logging
import warnings

import lightning as L
from torch.utils._pytree import LeafSpec

from raist.train.quiet import (
    LIGHTNING_INFO_LOGGERS,
    leafspec_deprecation_off,
    lightning_info_off,
    resume_warning_off,
)


class Collect(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.DEBUG)
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.messages.append(record.getMessage())


def _trainer_messages(verbose: bool) -> list[str]:
    handler = Collect()
    log = logging.getLogger(LIGHTNING_INFO_LOGGERS[0])
    log.addHandler(handler)
    try:
        with lightning_info_off(verbose):
            L.Trainer(accelerator="cpu", devices=1, logger=False, enable_checkpointing=False,
                      enable_progress_bar=False, enable_model_summary=False)
    finally:
        log.removeHandler(handler)
    return handler.messages


def test_trainer_banners_and_tip_are_silenced_and_come_back_with_verbose():
    before = logging.getLogger(LIGHTNING_INFO_LOGGERS[0]).level
    assert not any("available" in m or "litlogger" in m for m in _trainer_messages(False))
    loud = _trainer_messages(True)
    assert any(m.startswith("GPU available") for m in loud)
    assert any(m.startswith("TPU available") for m in loud)
    assert any("litlogger" in m for m in loud)
    assert logging.getLogger(LIGHTNING_INFO_LOGGERS[0]).level == before  # restored


def test_only_the_leafspec_deprecation_is_ignored_and_only_inside():
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        with leafspec_deprecation_off():
            LeafSpec()
            warnings.warn("a real warning", FutureWarning, stacklevel=1)
        LeafSpec()
        with leafspec_deprecation_off(verbose=True):
            LeafSpec()
    messages = [str(w.message) for w in seen]
    assert messages[0] == "a real warning"
    assert len(messages) == 3
    assert all(m.startswith("`isinstance(treespec, LeafSpec)` is deprecated")
               for m in messages[1:])




def test_the_resume_warning_is_ignored_for_its_folder_only(tmp_path):
    ours, other = tmp_path / "run" / "checkpoints", tmp_path / "elsewhere"
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        with resume_warning_off(ours):
            for folder in (ours, other):
                warnings.warn(f"Checkpoint directory {folder} exists and is not empty.",
                              UserWarning, stacklevel=1)
    assert [str(w.message) for w in seen] == [
        f"Checkpoint directory {other} exists and is not empty."]
