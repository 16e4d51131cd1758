"""``benchmarks/score_stacking.py``: RAIST's scores blended or stacked with a reference."""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from raist.risk.predictions import RiskPrediction, read_predictions, write_predictions
from tests.bench.folders import crossing_vehicle_clips, write_dataset

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from score_stacking import (  # noqa: E402
    Scored,
    blended,
    cross_fitted,
    main,
    network_folds,
    stacker_rows,
)


def _raist(clip_id: str, masked: dict[int, float], frees: dict[int, float],
           scores: dict[int, float] | None = None) -> RiskPrediction:
    scores = dict(masked) if scores is None else scores
    return RiskPrediction(clip_id, "raist", True, p_stop=0.9, scores=scores,
                          risk_id=max(scores, key=scores.__getitem__),
                          extra={"masked": dict(masked), "frees": dict(frees)})


def _items(n: int, networks: int = 8) -> list[Scored]:
    """``n`` crossing-vehicle clips (risk object: track 10 of 10, 11, 12) on ``networks``
    networks: masking ranks track 11 first, the removal head track 10."""
    items = []
    for k, clip in enumerate(crossing_vehicle_clips(n)):
        clip = dataclasses.replace(clip, meta={"network": f"net-{k % networks}"})
        jitter = 0.01 * (k % 5)
        pred = _raist(clip.clip_id, {10: 0.3 + jitter, 11: 0.6, 12: 0.1},
                      {10: 0.8, 11: 0.2 + jitter, 12: 0.1})
        items.append(Scored(clip, pred, {10: 0.2, 11: 0.1, 12: 0.7}, "val"))
    return items


def test_the_blend_mixes_the_scores_and_the_rank_blend_their_ranks():
    (item,) = _items(1)
    assert blended(item, 0.0).scores == pytest.approx({10: 0.3, 11: 0.6, 12: 0.1})
    half = blended(item, 0.5)
    assert half.scores == pytest.approx({10: 0.25, 11: 0.35, 12: 0.4})
    assert half.risk_id == 12 and half.method == "raist"
    # ranks: RAIST 11 > 10 > 12 -> (0.5, 1, 0); the reference 12 > 10 > 11 -> (0.5, 0, 1)
    assert blended(item, 0.25, rank=True).scores == pytest.approx(
        {10: 0.5, 11: 0.75, 12: 0.25})


def test_stacker_rows_hold_each_score_with_its_rank_gap_and_margin():
    (item,) = _items(1)
    rows = stacker_rows(item, reference=True, tracks=False)
    assert rows.shape == (3, 3 * 4 + 2 + 1)
    # the masking score of tracks 10, 11, 12: 0.3, 0.6, 0.1
    np.testing.assert_allclose(rows[:, 0:4], [[0.3, 0.5, 0.3, -0.0], [0.6, 1.0, 0.0, 0.3],
                                              [0.1, 0.0, 0.5, -0.2]], atol=1e-12)
    np.testing.assert_allclose(rows[:, 12:], [[0.9, 3, 0.2], [0.9, 3, 0.1], [0.9, 3, 0.7]])
    assert stacker_rows(item, reference=False, tracks=True).shape[1] > 14
    bare = dataclasses.replace(item, prediction=dataclasses.replace(item.prediction, extra={}))
    with pytest.raises(ValueError, match="kept no masked and head scores"):
        stacker_rows(bare, reference=False, tracks=False)


def test_folds_keep_each_network_in_one_fold():
    items = _items(24, networks=6)
    fold = network_folds(items, 3)
    for net in range(6):
        assert len({fold[k] for k in range(net, 24, 6)}) == 1
    assert sorted(set(fold.tolist())) == [0, 1, 2]
    with pytest.raises(ValueError, match="6 network"):
        network_folds(items, 7)


def test_a_cross_fitted_stacker_learns_to_follow_the_head_where_masking_errs():
    items = _items(160)
    assert all(it.prediction.risk_id == 11 for it in items)  # the input always misses
    stacked = cross_fitted(items, 4, reference=False, tracks=False)
    assert [p.clip_id for p in stacked] == [it.clip.clip_id for it in items]
    assert all(p.risk_id == 10 for p in stacked)


def test_main_writes_every_row(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    items = _items(40)
    write_dataset(tmp_path / "data", {"val": [it.clip for it in items]})
    write_predictions(tmp_path / "raist.val.jsonl", [it.prediction for it in items])
    write_predictions(tmp_path / "ref.val.jsonl", [
        RiskPrediction(it.clip.clip_id, "ref", True, p_stop=0.9, scores=dict(it.reference),
                       risk_id=12) for it in items])
    out = tmp_path / "rows.json"
    assert main(["--data", str(tmp_path / "data"), "--predictions", str(tmp_path / "raist"),
                 "--reference", str(tmp_path / "ref"), "--grid", "0", "1", "--rank",
                 "--out", str(out)]) == 0
    table = capsys.readouterr().out
    assert "| input | 0.00 | 0.0 |" in table  # the input names track 11 everywhere
    rows = json.loads(out.read_text())["rows"]
    assert list(rows) == ["input", "blend a = 0", "blend a = 1", "rank blend a = 0",
                          "rank blend a = 1"]
    assert rows["blend a = 1"]["val"]["crossing_vehicle"] == 0.0  # the reference names 12
    # the reference names the risk object on half the clips: the best blend is then a = 1
    write_predictions(tmp_path / "ref.val.jsonl", [
        RiskPrediction(it.clip.clip_id, "ref", True, p_stop=0.9, scores={10: 0.9, 11: 0.1, 12: 0.0}
                       if k % 2 else dict(it.reference), risk_id=10) for k, it in enumerate(items)])
    assert main(["--data", str(tmp_path / "data"), "--splits", "val", "--predictions",
                 str(tmp_path / "raist"), "--reference", str(tmp_path / "ref"), "--grid", "0",
                 "1", "--write", str(tmp_path / "best"), "--write-splits", "val"]) == 0
    assert "best on the pooled splits: blend a = 1" in capsys.readouterr().out
    written = read_predictions(tmp_path / "best.val.jsonl")
    assert [p.risk_id for p in written] == [12 if k % 2 == 0 else 10 for k in range(40)]
    assert {p.method for p in written} == {"raist+reference"}
    assert main(["--data", str(tmp_path / "data"), "--predictions", str(tmp_path / "none")]) == 2
    assert "none.val.jsonl" in capsys.readouterr().err
