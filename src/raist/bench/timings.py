"""``OUT/timings.json``: the wall time of each stage and run, kept across sessions.

Only the benchmark's main process writes it, after each finished step, atomically. The time
of a step that an interruption cut short is not counted: a training that was interrupted and
resumed counts the process that finished it, from its checkpoint on.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from raist.io import read_json_object, write_json


class Timings:
    """The timings of one benchmark folder.

    Args:
        path: the ``timings.json`` to read (if it exists) and write.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.data: dict[str, Any] = read_json_object(
            path, "delete it to go on (every run is then identified again, and the trainings' "
            "times come from their train.json)") if path.is_file() else {}
        for key in ("train_s", "fit_s", "identify"):
            self.data.setdefault(key, {})

    def save(self) -> None:
        """Write the file."""
        write_json(self.path, self.data)

    def stage(self, name: str, seconds: float) -> None:
        """Add ``seconds`` to stage ``name`` (``simulate_s``, ``features_s``, ...) and save."""
        self.data[name] = self.data.get(name, 0.0) + seconds
        self.save()

    def add_training(self, run: str, seconds: float) -> None:
        """Record the wall time of the training process that finished ``run``, and save."""
        self.data["train_s"][run] = self.data["train_s"].get(run, 0.0) + seconds
        self.save()

    def forget_training(self, run: str) -> None:
        """Drop ``run``'s training time, as it trains again from its first epoch, and save."""
        if self.data["train_s"].pop(run, None) is not None:
            self.save()

    def add_fit(self, run: str, seconds: float) -> None:
        """Record the fitting time of a method trained in this process, and save."""
        self.data["fit_s"][run] = seconds
        self.save()

    def add_identification(self, run: str, record: dict[str, Any]) -> None:
        """Record a run's identification (``{split}_s``, ``{split}_clips``, ...), and save."""
        self.data["identify"][run] = record
        self.save()

    def identified(self, run: str) -> bool:
        """Whether ``run``'s identification finished in some session."""
        return run in self.data["identify"]

    def training_seconds(self, run: str, folder: Path | None) -> float | None:
        """The training time of ``run``: its processes here, else its fit time in train.json.

        None for a method that is not trained.
        """
        if run in self.data["train_s"]:
            return float(self.data["train_s"][run])
        if run in self.data["fit_s"]:
            return float(self.data["fit_s"][run])
        if folder is not None and (folder / "train.json").is_file():
            return float(json.loads((folder / "train.json").read_text())["seconds"])
        return None
