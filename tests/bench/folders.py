"""Hand-built benchmark folders for the tests of the scripts under ``benchmarks/``."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from raist.data.clip import Clip, Labels, save_clip
from raist.data.store import DATASET_FORMAT_VERSION
from raist.risk.predictions import RiskPrediction, write_predictions
from tests.conftest import make_clip


def crossing_vehicle_clips(n: int) -> list[Clip]:
    """``n`` random clips c0 .. c<n-1>, each a crossing-vehicle stop caused by track 10."""
    clips = []
    for k in range(n):
        clip = make_clip(f"c{k}", seed=k)
        clips.append(dataclasses.replace(clip, labels=Labels(
            stimulus=np.ones(clip.num_frames, np.int64), goal="cruising",
            cause="crossing_vehicle", risk_ids=(10,))))
    return clips


def write_dataset(data: Path, splits: dict[str, Sequence[Clip]]) -> None:
    """A dataset folder at ``data`` holding ``splits`` (split name -> its clips)."""
    rows = []
    for clip in (c for clips in splits.values() for c in clips):
        save_clip(clip, data / "clips" / f"{clip.clip_id}.npz")
        cause = clip.labels.cause if clip.labels is not None else None
        rows.append({"clip_id": clip.clip_id, "index": len(rows),
                     "path": f"clips/{clip.clip_id}.npz", "cause": cause})
    (data / "dataset.json").write_text(json.dumps(
        {"format": "raist-sim", "format_version": DATASET_FORMAT_VERSION, "config": {}}))
    (data / "manifest.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    names = {"train": [], "val": [], "test": []} | {
        split: [c.clip_id for c in clips] for split, clips in splits.items()}
    (data / "splits.json").write_text(json.dumps(names))


def write_test_split(tmp_path: Path, clips: Sequence[Clip], preds: Sequence[RiskPrediction],
                     thresholds: dict[str, Any]) -> tuple[Path, Path]:
    """A dataset whose test split is ``clips`` and a benchmark folder with run raist/s1's
    test predictions ``preds`` and ``thresholds`` (results.json); returns (bench, data)."""
    data, bench = tmp_path / "data", tmp_path / "bench"
    write_dataset(data, {"test": clips})
    (bench / "predictions").mkdir(parents=True)
    write_predictions(bench / "predictions" / "raist-s1.test.jsonl", preds)
    (bench / "results.json").write_text(json.dumps({"thresholds": thresholds}))
    return bench, data
