"""``benchmarks/compare_benchmarks.py``: a row of one benchmark against a row of another."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from raist.metrics.evaluate import gt_boxes
from raist.risk.predictions import RiskPrediction
from tests.bench.folders import crossing_vehicle_clips, write_test_split

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from compare_benchmarks import main  # noqa: E402


def _benches(tmp_path: Path) -> tuple[Path, Path, Path]:
    """Two benchmarks on 12 crossing-vehicle clips: A names the risk object, B a wrong box."""
    clips = crossing_vehicle_clips(12)
    benches = []
    for name, right in (("a", True), ("b", False)):
        named = 10 if right else 11
        preds = [RiskPrediction(c.clip_id, "raist/s1", True, p_stop=0.9, scores={named: 0.9},
                                risk_id=named,
                                risk_box=tuple(map(float, gt_boxes(c)[0])) if right
                                else (0.0, 0.0, 1.0, 1.0)) for c in clips]
        bench, data = write_test_split(tmp_path / name, clips, preds, {})
        benches.append(bench)
    return benches[0], benches[1], data


def test_the_better_row_beats_the_other_on_the_same_clips(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a, b, data = _benches(tmp_path)
    assert main(["--data", str(data), "--a", str(a), "raist", "--b", str(b), "raist",
                 "--seeds", "1"]) == 0
    out = capsys.readouterr().out
    assert f"raist ({a}) beats raist ({b}) on Crossing Vehicle (+100.0 [+100.0, +100.0])" in out


def test_a_row_without_predictions_is_named(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    a, b, data = _benches(tmp_path)
    assert main(["--data", str(data), "--a", str(a), "raist", "--b", str(b), "raist",
                 "--seeds", "2"]) == 2
    assert "raist-s2.test.jsonl" in capsys.readouterr().err
