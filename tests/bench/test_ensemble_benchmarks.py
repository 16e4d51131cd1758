"""``benchmarks/ensemble_benchmarks.py``: the networks of rows of two benchmarks as one."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from raist.data.clip import Clip, save_clip
from raist.data.store import DATASET_FORMAT_VERSION
from raist.risk.predictions import RiskPrediction, read_predictions, write_predictions
from tests.bench.folders import crossing_vehicle_clips

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from ensemble_benchmarks import main  # noqa: E402


def _dataset(root: Path) -> dict[str, list[Clip]]:
    """Four crossing-vehicle clips (risk object: track 10), two in val and two in test."""
    clips = crossing_vehicle_clips(4)
    rows = []
    for k, clip in enumerate(clips):
        save_clip(clip, root / "clips" / f"{clip.clip_id}.npz")
        rows.append({"clip_id": clip.clip_id, "index": k, "path": f"clips/{clip.clip_id}.npz",
                     "cause": "crossing_vehicle"})
    (root / "dataset.json").write_text(json.dumps(
        {"format": "raist-sim", "format_version": DATASET_FORMAT_VERSION, "config": {}}))
    (root / "manifest.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    (root / "splits.json").write_text(json.dumps(
        {"train": [], "val": ["c0", "c1"], "test": ["c2", "c3"]}))
    return {"val": clips[:2], "test": clips[2:]}


def _bench(root: Path, splits: dict[str, list[Clip]], p_stop: float,
           scores: dict[int, float], seeds: int = 1) -> Path:
    """A benchmark folder whose row raist has ``seeds`` runs predicting ``scores`` everywhere."""
    (root / "predictions").mkdir(parents=True)
    for seed in range(1, seeds + 1):
        for split, clips in splits.items():
            write_predictions(root / "predictions" / f"raist-s{seed}.{split}.jsonl", [
                RiskPrediction(c.clip_id, f"raist/s{seed}", True, p_stop=p_stop,
                               scores=dict(scores), risk_id=max(scores, key=scores.__getitem__))
                for c in clips])
    return root


def test_the_ensemble_is_the_mean_of_the_members_of_both_benchmarks(tmp_path: Path) -> None:
    splits = _dataset(tmp_path / "data")
    # A names track 11 by a small margin, B names track 10 by a large one: the mean names 10
    a = _bench(tmp_path / "a", splits, 0.8, {10: 0.40, 11: 0.50, 12: 0.0})
    b = _bench(tmp_path / "b", splits, 0.6, {10: 0.90, 11: 0.10, 12: 0.2})
    out = tmp_path / "out"
    assert main(["--data", str(tmp_path / "data"), "--member", str(a), "raist",
                 "--member", str(b), "raist", "--seeds", "1", "--name", "both",
                 "--out", str(out)]) == 0
    for split, clips in splits.items():
        preds = read_predictions(out / f"both.{split}.jsonl")
        assert [p.clip_id for p in preds] == [c.clip_id for c in clips]
        for p in preds:
            assert p.method == "both"
            assert p.p_stop == pytest.approx(0.7)
            assert p.scores == pytest.approx({10: 0.65, 11: 0.30, 12: 0.10})
            assert p.fired and p.risk_id == 10
    info = json.loads((out / "both.json").read_text())
    assert info["head_weight"] is None  # members without a removal head: nothing to blend
    assert len(info["members"]) == 2


def test_a_missing_member_file_and_a_lone_member_are_refused(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    splits = _dataset(tmp_path / "data")
    a = _bench(tmp_path / "a", splits, 0.8, {10: 0.9, 11: 0.1, 12: 0.0})
    args = ["--data", str(tmp_path / "data"), "--name", "x", "--out", str(tmp_path / "out")]
    assert main([*args, "--member", str(a), "raist", "--seeds", "2"]) == 2
    assert "raist-s2.val.jsonl" in capsys.readouterr().err
    assert main([*args, "--member", str(a), "raist", "--seeds", "1"]) == 2
    assert "two or more member runs" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
