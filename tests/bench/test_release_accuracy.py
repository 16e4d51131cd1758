"""``benchmarks/release_accuracy.py``: a release model and the rule against branch labels."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from raist.risk.release import ReleaseConfig, fit_release
from tests.bench.folders import write_dataset
from tests.risk.test_release import _jittered, _queue_scene

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from release_accuracy import main  # noqa: E402


def test_the_table_scores_the_rule_and_each_model_and_an_old_dataset_is_refused(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    model = fit_release([_jittered(s) for s in range(40)], [_jittered(s) for s in range(40, 50)],
                        ReleaseConfig(iterations=(10, 30), min_samples_leaf=5))
    model.save(tmp_path / "m.npz")
    write_dataset(tmp_path / "data", {"val": [_jittered(s) for s in range(60, 64)]})
    assert main(["--data", str(tmp_path / "data"), "--model", str(tmp_path / "m.npz")]) == 0
    out = capsys.readouterr().out
    # per clip 6 labelled pairs, 2 released (the crossing car releases both queued ones)
    assert "24 labelled pairs of 4 clips" in out and "33.3 % released" in out
    assert "| m.npz (P >= 0.5) | 33.3 | 100.0 | 100.0 | 1.000 |" in out
    rule = next(line for line in out.splitlines() if line.startswith("| rule"))
    assert rule.split("|")[4].strip() == "100.0"  # the rule releases every true pair ...
    assert float(rule.split("|")[3]) < 70.0  # ... and the parked car's and the bicycle's too
    write_dataset(tmp_path / "old", {"val": [_queue_scene()]})
    assert main(["--data", str(tmp_path / "old")]) == 2
    assert "simulate it again" in capsys.readouterr().err
