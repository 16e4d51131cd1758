"""``benchmarks/false_alarms_by_cause.py`` on a hand-built benchmark folder: exact counts."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

from raist.data.clip import Labels
from raist.risk.predictions import RiskPrediction
from tests.bench.folders import write_test_split
from tests.conftest import make_clip

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from false_alarms_by_cause import false_alarms, main  # noqa: E402

#: (clip id, cause, P(stop), P(agent cause)) of the no-agent clips, and one scorable clip.
CLIPS = [("go", None, 0.2, 0.9), ("sign", "sign", 0.9, 0.9), ("red1", "red_light", 0.9, 0.9),
         ("red2", "red_light", 0.9, 0.1), ("cv", "crossing_vehicle", 0.9, 0.9)]


def _bench(tmp_path: Path) -> tuple[Path, Path]:
    clips, preds = [], []
    for k, (cid, cause, p_stop, p_agent) in enumerate(CLIPS):
        clip = make_clip(cid, seed=k)
        stim = np.full(clip.num_frames, 0 if cause is None else 1, np.int64)
        clips.append(dataclasses.replace(clip, labels=Labels(
            stimulus=stim, goal="cruising", cause=cause,
            risk_ids=(10,) if cause == "crossing_vehicle" else ())))
        preds.append(RiskPrediction(cid, "raist/s1", True, p_stop=p_stop, scores={10: 0.9},
                                    risk_id=10, p_agent_cause=p_agent))
    return write_test_split(tmp_path, clips, preds, {"raist/s1": {
        "delta": 0.5, "epsilon": 0.0, "tau": 0.5, "head_weight": None}})


def test_false_alarms_are_counted_per_cause_at_the_runs_thresholds(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bench, data = _bench(tmp_path)
    # go: does not fire (0.2 < delta); sign and red1 name an agent; red2 is held back by tau
    assert false_alarms(bench, data, "test", "raist/s1") == {
        "go": (1, 0), "red_light": (2, 1), "sign": (1, 1)}
    assert main(["--bench", str(bench), "--data", str(data), "--runs", "raist/s1"]) == 0
    row = "| raist/s1 | test | 25 / 0.0 | 25 / 100.0 | 50 / 50.0 | 50.0 |"
    assert row in capsys.readouterr().out


def test_a_run_without_thresholds_is_named(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    bench, data = _bench(tmp_path)
    assert main(["--bench", str(bench), "--data", str(data), "--runs", "raist/s9"]) == 2
    assert "no thresholds for run 'raist/s9'; known: raist/s1" in capsys.readouterr().err
