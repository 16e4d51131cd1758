"""``benchmarks/miss_breakdown.py``: hit rates per kind of clip on hand-built tracks."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

from raist.data.clip import Labels
from raist.data.vocab import STIMULI
from raist.risk.predictions import RiskPrediction, write_predictions
from tests.bench.folders import write_dataset
from tests.bench.test_track_cue_probe import _queue_scene
from tests.risk.test_track_features import clip_of

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from miss_breakdown import breakdown, clip_buckets, main  # noqa: E402


def _crossing(clip_id: str, *, intent: str = "left", gone_at_key: bool = False):
    """The queue scene (track 1 stopped 8 m ahead in the path, track 2 crossing 18 m ahead at
    4 m/s, track 3 stopped 20 m ahead off the path), track 2 the risk object."""
    clip = clip_of(_queue_scene(), poses=[[0.0, 0.0, 0.0]] * 5, category=(2, 2, 2))
    if gone_at_key:
        clip.tracks.present[1, -1] = False
    clip.labels = Labels(np.full(5, STIMULI.index("stop"), np.int64), cause="crossing_vehicle",
                         risk_ids=(2,))
    return dataclasses.replace(clip, clip_id=clip_id, meta={**clip.meta, "ego_intent": intent})


def test_buckets_describe_the_risk_object_and_name_the_queued_car_of_a_miss():
    clip = _crossing("a")
    # the crossing car is 18.1 m away at the key frame, moving at 4 m/s; three tracks
    hit = clip_buckets(clip, named=2)
    assert hit == {"present at the key frame": "yes", "distance": "15-25 m", "moving": "yes",
                   "tracks": "up to 5", "intent": "left"}
    assert clip_buckets(clip, named=1)["queued car named"] == "yes"
    assert clip_buckets(clip, named=3)["queued car named"] == "no"
    gone = clip_buckets(_crossing("b", gone_at_key=True), named=2)
    assert gone["present at the key frame"] == "no"


def test_breakdown_counts_hits_per_bucket_and_the_chain_errors_among_misses():
    clips = [_crossing("a"), _crossing("b", intent="right"),
             _crossing("c", intent="right", gone_at_key=True)]
    preds = [RiskPrediction("a", "m", True, risk_id=2), RiskPrediction("b", "m", True, risk_id=1),
             RiskPrediction("c", "m", False, risk_id=2)]  # c does not fire: a miss
    table = breakdown(clips, preds, "crossing_vehicle")
    assert table[("all", "all")] == (1, 3)
    assert table[("intent", "left")] == (1, 1)
    assert table[("intent", "right")] == (0, 2)
    assert table[("present at the key frame", "no")] == (0, 1)
    assert table[("queued car named", "yes")] == (1, 0)  # b named the queued car
    assert table[("queued car named", "no")] == (1, 0)  # c named no one
    assert breakdown(clips, preds, "congestion") == {}
    with pytest.raises(ValueError, match="no prediction for clip 'c'"):
        breakdown(clips, preds[:2], "crossing_vehicle")


def test_main_prints_the_table(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    clips = [_crossing("a"), _crossing("b")]
    write_dataset(tmp_path / "data", {"val": clips})
    write_predictions(tmp_path / "p.jsonl", [RiskPrediction("a", "m", True, risk_id=2),
                                             RiskPrediction("b", "m", True, risk_id=3)])
    args = ["--data", str(tmp_path / "data"), "--predictions", str(tmp_path / "p.jsonl")]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "| all | all | 1 / 2 | 50.0 |" in out
    assert "| queued car named (of the 1 misses) | no | 1 | - |" in out
    assert main([*args, "--cause", "congestion"]) == 2
    assert "no congestion clip with a risk object" in capsys.readouterr().err
