"""``benchmarks/macc_by_family.py`` on a hand-built benchmark folder: exact cells."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

from raist.data.clip import Labels
from raist.metrics.evaluate import gt_boxes
from raist.risk.predictions import RiskPrediction
from tests.bench.folders import write_test_split
from tests.conftest import make_clip

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from macc_by_family import main  # noqa: E402

#: (clip id, family, cause, what the method names: "risk", "other" or None for no firing).
CLIPS = [("a0", "grid", "crossing_vehicle", "risk"), ("a1", "grid", "crossing_vehicle", "other"),
         ("b0", "suburb", "crossing_vehicle", "risk"), ("b1", "suburb", "congestion", None),
         ("b2", "suburb", None, "other")]


def _bench(tmp_path: Path) -> tuple[Path, Path]:
    clips, preds = [], []
    for k, (cid, fam, cause, named) in enumerate(CLIPS):
        clip = make_clip(cid, seed=k)
        stim = np.full(clip.num_frames, 0 if cause is None else 1, np.int64)
        clip = dataclasses.replace(clip, meta={**clip.meta, "family": fam}, labels=Labels(
            stimulus=stim, goal="cruising", cause=cause,
            risk_ids=(10,) if cause is not None else ()))
        clips.append(clip)
        tid = 10 if named == "risk" else 11
        box = tuple(map(float, gt_boxes(clip)[0])) if named == "risk" else (0.0, 0.0, 1.0, 1.0)
        preds.append(RiskPrediction(cid, "raist/s1", named is not None, p_stop=0.9,
                                    scores={tid: 0.9}, risk_id=tid if named else None,
                                    risk_box=box if named else None))
    return write_test_split(tmp_path, clips, preds, {})


def test_cells_pool_the_clips_of_one_family_and_cause(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bench, data = _bench(tmp_path)
    assert main(["--bench", str(bench), "--data", str(data), "--runs", "raist/s1"]) == 0
    out = capsys.readouterr().out
    assert "| grid | 50.0 (n 2) | - | - | - |" in out
    assert "| suburb | 100.0 (n 1) | - | - | 0.0 (n 1) |" in out


def test_a_missing_prediction_is_named(tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    bench, data = _bench(tmp_path)
    path = bench / "predictions" / "raist-s1.test.jsonl"
    path.write_text("".join(path.read_text().splitlines(keepends=True)[1:]))
    assert main(["--bench", str(bench), "--data", str(data), "--runs", "raist/s1"]) == 2
    assert "no prediction for clip a0" in capsys.readouterr().err


def test_prediction_files_give_the_same_cells(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    bench, data = _bench(tmp_path)
    path = bench / "predictions" / "raist-s1.test.jsonl"
    assert main(["--data", str(data), "--predictions", str(path)]) == 0
    out = capsys.readouterr().out
    assert "| grid | 50.0 (n 2) | - | - | - |" in out
    assert "| suburb | 100.0 (n 1) | - | - | 0.0 (n 1) |" in out
    with pytest.raises(SystemExit):
        main(["--data", str(data), "--runs", "raist/s1"])
    assert "--bench" in capsys.readouterr().err
