"""``benchmarks/release_pairs.py``: who waits for whom, from hand-written branch records."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import pytest

from raist.data.clip import Labels
from tests.bench.folders import crossing_vehicle_clips, write_dataset

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from release_pairs import main, released_pairs  # noqa: E402

#: The lead stood (0.2 m); without the crossing car it drives 5 m, without the bus 0.5 m.
CHAIN = {"counterfactual": {
    "fork_frame": 1,
    "factual_moved": {"lead": 0.2, "foe": 20.0, "bus": 0.0},
    "branches": [
        {"removed": ["foe"], "freed": True, "moved": {"lead": 5.2, "bus": 0.0}},
        {"removed": ["bus"], "freed": False, "moved": {"lead": 0.7, "foe": 20.0}},
        {"removed": ["lead"], "freed": False, "moved": {"foe": 20.0, "bus": 0.0}},
        {"removed": ["foe", "bus"], "freed": True, "moved": {"lead": 9.0}},
    ]},
    "risk_sumo_ids": ["foe"]}


def test_a_stood_vehicle_is_released_by_the_single_removals_that_let_it_drive_on() -> None:
    # the bus stood too, and nothing releases it; the pair removal does not count
    assert released_pairs(CHAIN) == {"lead": ["foe"], "bus": []}
    assert released_pairs(CHAIN, release=0.4) == {"lead": ["foe", "bus"], "bus": []}
    assert released_pairs(CHAIN, stood=0.1) == {"bus": []}
    assert released_pairs({"counterfactual": {"branches": []}}) == {}  # no records


def test_the_table_counts_per_cause_and_an_old_dataset_is_refused(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    clips = crossing_vehicle_clips(2)
    clips[0] = dataclasses.replace(clips[0], meta={**clips[0].meta, **CHAIN})
    clips[1] = dataclasses.replace(clips[1], labels=Labels(
        clips[1].labels.stimulus, goal="cruising", cause="congestion", risk_ids=(10,)),
        meta={**clips[1].meta, **CHAIN, "risk_sumo_ids": ["bus"]})
    write_dataset(tmp_path / "data", {"test": clips})
    assert main(["--data", str(tmp_path / "data")]) == 0
    out = capsys.readouterr().out
    assert f"F to K: {clips[0].key_frame - 1} frames at the median" in out
    assert "| congestion | 1 | 2 | 1 (50 %) | 0 (0 %) |" in out  # the bus releases nobody
    assert "| crossing_vehicle | 1 | 2 | 1 (50 %) | 1 (50 %) |" in out
    old = crossing_vehicle_clips(1)
    write_dataset(tmp_path / "old", {"test": old})
    assert main(["--data", str(tmp_path / "old")]) == 2
    assert "no Stop clip" in capsys.readouterr().err
