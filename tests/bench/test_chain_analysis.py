"""``benchmarks/chain_analysis.py``: queued blockers and chain clips on hand-built tracks."""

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
from chain_analysis import chain_clips, main, queued_blockers  # noqa: E402


def _labelled(cause: str | None, risk: tuple[int, ...], clip_id: str):
    clip = clip_of(_queue_scene(), poses=[[0.0, 0.0, 0.0]] * 5, category=(2, 2, 2))
    stimulus = np.full(5, STIMULI.index("stop" if cause else "go"), np.int64)
    clip.labels = Labels(stimulus, cause=cause, risk_ids=risk)
    return dataclasses.replace(clip, clip_id=clip_id)


def test_the_stopped_car_in_the_path_blocks_when_the_crossing_car_is_the_cause():
    # track 1 stands 8 m ahead in the path; track 2 crosses beyond it; track 3 stands off it
    assert queued_blockers(_labelled("crossing_vehicle", (2,), "a")) == [1]
    assert queued_blockers(_labelled("congestion", (1,), "b")) == []  # the cause itself
    assert queued_blockers(_labelled("crossing_vehicle", (2,), "c"), ahead=7.0) == []


def test_chain_clips_are_the_stop_clips_with_an_agent_cause_and_a_blocker():
    clips = [_labelled("crossing_vehicle", (2,), "chain"), _labelled("congestion", (1,), "plain"),
             _labelled(None, (), "go"), _labelled("red_light", (), "light")]
    assert chain_clips(clips) == ["chain"]


def test_head_weight_reblends_the_predictions_first(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    clips = [_labelled("crossing_vehicle", (2,), f"c{k}") for k in range(2)]
    write_dataset(tmp_path / "data", {"test": clips})
    # masking names the blocker (track 1), the head the crossing car (track 2)
    masked, frees = {1: 0.9, 2: 0.2, 3: 0.0}, {1: 0.0, 2: 1.0, 3: 0.0}
    write_predictions(tmp_path / "p.jsonl", [
        RiskPrediction(c.clip_id, "raist", True, p_stop=1.0, scores=dict(frees), risk_id=2,
                       extra={"masked": masked, "frees": frees}) for c in clips])
    args = ["--data", str(tmp_path / "data"), "--predictions", str(tmp_path / "p.jsonl")]
    rows = {}
    for weight in (None, "0", "1"):
        assert main([*args] + ([] if weight is None else ["--head-weight", weight])) == 0
        rows[weight] = capsys.readouterr().out.strip().splitlines()[-1]
    assert rows[None] == rows["1"] == "| raist | 100.0 | 0.0 | nan |"
    assert rows["0"] == "| raist | 0.0 | 100.0 | nan |"
