"""The training bar of ``raist benchmark``: its last line counts every network finished."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from raist.bench import train as bench_train
from raist.bench.config import BenchmarkConfig, Row, Run
from raist.bench.timings import Timings


class _Done:
    """A ``raist train`` process that runs for one poll after its last epoch, then exits 0."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.polls = 0

    def poll(self) -> int | None:
        self.polls += 1
        return None if self.polls == 1 else 0


class _Bar:
    """A tqdm stand-in that records the postfix of every redraw."""

    shown: list[str] = []

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.n, self.postfix = 0, ""

    def set_postfix_str(self, text: str, refresh: bool = True) -> None:
        self.postfix = text

    def refresh(self) -> None:
        _Bar.shown.append(f"{self.n} {self.postfix}")

    def close(self) -> None:
        _Bar.shown.append(f"{self.n} {self.postfix} (closed)")


def test_the_bar_counts_the_last_networks_that_finish(tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = BenchmarkConfig(epochs=1, parallel=2)
    runs = [Run(Row("raist", "raist", "RAIST"), seed) for seed in (1, 2)]
    monkeypatch.setattr(bench_train.subprocess, "Popen", _Done)
    monkeypatch.setattr(bench_train, "tqdm", _Bar)
    # each run logged its one epoch before its process exited
    monkeypatch.setattr(bench_train, "_epochs_done", lambda folder: 1)
    monkeypatch.setattr(bench_train.time, "sleep", lambda s: None)
    _Bar.shown = []
    bench_train.train_runs(cfg, tmp_path / "data", tmp_path / "out", runs,
                           Timings(tmp_path / "timings.json"), log=lambda line: None)
    assert _Bar.shown[-1] == "2 2/2 networks (closed)"
