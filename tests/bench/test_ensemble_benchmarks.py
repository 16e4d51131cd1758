"""``benchmarks/ensemble_benchmarks.py``: the networks of rows of two benchmarks as one."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import pytest

from raist.data.clip import Clip
from raist.risk.predictions import RiskPrediction, read_predictions, write_predictions
from tests.bench.folders import crossing_vehicle_clips, write_dataset

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from ensemble_benchmarks import main  # noqa: E402


def _dataset(root: Path) -> dict[str, list[Clip]]:
    """Four crossing-vehicle clips (risk object: track 10), two in val and two in test."""
    clips = crossing_vehicle_clips(4)
    splits = {"val": clips[:2], "test": clips[2:]}
    write_dataset(root, splits)
    return splits


def _bench(root: Path, splits: dict[str, list[Clip]], p_stop: float,
           scores: dict[int, float], seeds: int = 1,
           extra: dict[str, Any] | None = None) -> Path:
    """A benchmark folder whose row raist has ``seeds`` runs predicting ``scores`` everywhere
    (with ``extra``, e.g. the parts of a removal-head blend)."""
    (root / "predictions").mkdir(parents=True)
    for seed in range(1, seeds + 1):
        for split, clips in splits.items():
            write_predictions(root / "predictions" / f"raist-s{seed}.{split}.jsonl", [
                RiskPrediction(c.clip_id, f"raist/s{seed}", True, p_stop=p_stop,
                               scores=dict(scores), risk_id=max(scores, key=scores.__getitem__),
                               extra=dict(extra or {}))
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
    # the operating point: every validation clip names its risk object at P(Stop) 0.7, so F1 is
    # 100 at any delta up to 0.7, and the smallest is taken; test is decided there
    assert info["thresholds"]["val_f1"] == pytest.approx(100.0)
    assert info["thresholds"]["delta"] <= 0.7
    decided = read_predictions(out / "both.test.at-val.jsonl")
    assert [p.clip_id for p in decided] == [c.clip_id for c in splits["test"]]
    assert all(p.method == "both@f1" and p.fired and p.risk_id == 10 for p in decided)


def test_the_blend_of_the_mean_head_parts_is_chosen_on_validation(tmp_path: Path) -> None:
    splits = _dataset(tmp_path / "data")
    # masking alone (w = 0) names track 11, the head's "frees" names track 10 (the label).
    # Mean parts: masked {10: 0.2, 11: 0.6}, frees {10: 0.9, 11: 0.1}; at P(Stop) = 1 the
    # blend is (1 - w) masked + w frees, and track 10 leads for w > 1/3: the grid's 0.5.
    a = _bench(tmp_path / "a", splits, 1.0, {10: 0.1, 11: 0.7, 12: 0.0},
               extra={"masked": {10: 0.1, 11: 0.7, 12: 0.0}, "frees": {10: 1.0, 11: 0.0, 12: 0.0}})
    b = _bench(tmp_path / "b", splits, 1.0, {10: 0.3, 11: 0.5, 12: 0.0},
               extra={"masked": {10: 0.3, 11: 0.5, 12: 0.0}, "frees": {10: 0.8, 11: 0.2, 12: 0.0}})
    out = tmp_path / "out"
    assert main(["--data", str(tmp_path / "data"), "--member", str(a), "raist",
                 "--member", str(b), "raist", "--seeds", "1", "--name", "head",
                 "--out", str(out)]) == 0
    info = json.loads((out / "head.json").read_text())
    assert info["head_weight"] == 0.5
    assert info["val_mean_macc"] == pytest.approx(100.0)
    for p in read_predictions(out / "head.test.jsonl"):
        assert p.risk_id == 10
        assert p.scores == pytest.approx({10: 0.55, 11: 0.35, 12: 0.0})


def test_the_blend_can_be_chosen_on_validation_splits_pooled(tmp_path: Path) -> None:
    clips = crossing_vehicle_clips(8)
    splits = {"val": clips[:2], "test": clips[2:4], "val_family": clips[4:]}
    write_dataset(tmp_path / "data", splits)
    # masking names the label (track 10) on val's 2 clips, the head on val_family's 4; at
    # P(Stop) = 1 only w = 0 names it on val (w < 1/6) and only w = 1 on val_family (w > 5/6)
    right, wrong = {10: 0.6, 11: 0.4, 12: 0.0}, {10: 0.0, 11: 1.0, 12: 0.0}
    parts = {"val": (right, wrong), "test": (right, wrong), "val_family": (wrong, right)}
    benches = []
    for name in ("a", "b"):
        (tmp_path / name / "predictions").mkdir(parents=True)
        for split, of_split in splits.items():
            masked, frees = parts[split]
            write_predictions(tmp_path / name / "predictions" / f"raist-s1.{split}.jsonl", [
                RiskPrediction(c.clip_id, "raist/s1", True, p_stop=1.0, scores=dict(masked),
                               risk_id=10, extra={"masked": masked, "frees": frees})
                for c in of_split])
        benches += ["--member", str(tmp_path / name), "raist"]
    args = ["--data", str(tmp_path / "data"), *benches, "--seeds", "1"]
    assert main([*args, "--name", "v", "--out", str(tmp_path / "v")]) == 0
    assert json.loads((tmp_path / "v" / "v.json").read_text())["head_weight"] == 0.0
    assert not (tmp_path / "v" / "v.val_family.jsonl").exists()
    # pooled, val_family's four clips outvote val's two: the head alone (the grid's top w)
    assert main([*args, "--name", "p", "--out", str(tmp_path / "p"),
                 "--choose-on", "val", "val_family"]) == 0
    info = json.loads((tmp_path / "p" / "p.json").read_text())
    assert info["head_weight"] == 1.0
    assert info["val_mean_macc"] == pytest.approx(100.0 * 4 / 6)
    assert info["chosen_on"] == ["val", "val_family"]
    assert info["macc"]["val"]["crossing_vehicle"] == pytest.approx(0.0)
    assert info["macc"]["val_family"]["crossing_vehicle"] == pytest.approx(100.0)
    family = read_predictions(tmp_path / "p" / "p.val_family.jsonl")
    assert [p.clip_id for p in family] == [c.clip_id for c in splits["val_family"]]
    assert all(p.risk_id == 10 for p in family)
    # a fixed blend is not chosen: the head alone, though validation alone would take w = 0
    assert main([*args, "--name", "h", "--out", str(tmp_path / "h"), "--head-weight", "1"]) == 0
    fixed = json.loads((tmp_path / "h" / "h.json").read_text())
    assert fixed["head_weight"] == 1.0 and fixed["val_mean_macc"] == pytest.approx(0.0)
    assert main([*args, "--name", "t", "--out", str(tmp_path / "t"),
                 "--choose-on", "val", "test"]) == 2
    # validation only: the members' test files are not needed, and none is written
    for name in ("a", "b"):
        (tmp_path / name / "predictions" / "raist-s1.test.jsonl").unlink()
    assert main([*args, "--name", "n", "--out", str(tmp_path / "n")]) == 2
    assert main([*args, "--name", "n", "--out", str(tmp_path / "n"), "--no-test",
                 "--choose-on", "val", "val_family"]) == 0
    assert sorted(f.name for f in (tmp_path / "n").iterdir()) == [
        "n.json", "n.val.jsonl", "n.val_family.jsonl"]
    assert json.loads((tmp_path / "n" / "n.json").read_text())["head_weight"] == 1.0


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


def test_the_blend_is_chosen_where_only_a_pooled_split_has_the_head_parts(
        tmp_path: Path) -> None:
    clips = crossing_vehicle_clips(6)
    splits = {"val": clips[:1], "test": clips[1:2], "val_family": clips[2:]}
    write_dataset(tmp_path / "data", splits)
    # val's clip came without the parts of a blend (as a clip without agents does); the
    # head names the label on val_family, masking does not
    wrong, right = {10: 0.0, 11: 1.0, 12: 0.0}, {10: 0.6, 11: 0.4, 12: 0.0}
    benches = []
    for name in ("a", "b"):
        (tmp_path / name / "predictions").mkdir(parents=True)
        for split, of_split in splits.items():
            extra = {} if split == "val" else {"masked": wrong, "frees": right}
            write_predictions(tmp_path / name / "predictions" / f"raist-s1.{split}.jsonl", [
                RiskPrediction(c.clip_id, "raist/s1", True, p_stop=1.0, scores=dict(wrong),
                               risk_id=11, extra=dict(extra))
                for c in of_split])
        benches += ["--member", str(tmp_path / name), "raist"]
    assert main(["--data", str(tmp_path / "data"), *benches, "--seeds", "1", "--name", "p",
                 "--out", str(tmp_path / "p"), "--choose-on", "val", "val_family"]) == 0
    assert json.loads((tmp_path / "p" / "p.json").read_text())["head_weight"] == 1.0
    assert all(p.risk_id == 10 for p in read_predictions(tmp_path / "p" / "p.val_family.jsonl"))
