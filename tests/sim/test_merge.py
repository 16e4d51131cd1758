"""Shards made in separate folders merge into the dataset one run would make."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from raist.cli import main
from raist.data.store import ClipStore
from raist.sim.config import SimConfig
from raist.sim.generate import SimulationError, generate_dataset
from raist.sim.merge import merge_shards


def _cfg(out: Path, shard: tuple[int, int]) -> SimConfig:
    return SimConfig(out=str(out), clips=4, seed=3, families=("grid_small",),
                     networks_per_family=1, render=False, shard=shard)


def test_shards_from_two_machines_merge(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                        ) -> None:
    for i in range(2):
        generate_dataset(_cfg(tmp_path / f"machine{i}", (i, 2)), progress=False)
    merged = tmp_path / "merged"
    with pytest.raises(SimulationError, match="2 of 4 clips are missing"):
        merge_shards(merged, [tmp_path / "machine0"])
    assert main(["merge-shards", str(merged), str(tmp_path / "machine1")]) == 0
    assert "4 clips from 2 manifest(s)" in capsys.readouterr().out
    store = ClipStore(merged)
    assert [e["index"] for e in store.entries()] == [0, 1, 2, 3]
    split = json.loads((merged / "splits.json").read_text())
    assert sorted(sum(split.values(), [])) == store.ids()
    # the merged clips are the bytes one unsharded run makes
    whole = tmp_path / "whole"
    generate_dataset(_cfg(whole, (0, 1)), progress=False)
    for cid in store.ids():
        name = f"clips/{cid}.npz"
        assert (merged / name).read_bytes() == (whole / name).read_bytes()
    assert merge_shards(merged)["copied"] == 0  # merging again copies nothing


def test_a_folder_of_other_settings_is_refused(tmp_path: Path) -> None:
    generate_dataset(_cfg(tmp_path / "a", (0, 2)), progress=False)
    other = _cfg(tmp_path / "b", (1, 2))
    other.seed = 4
    generate_dataset(other, progress=False)
    with pytest.raises(SimulationError, match="seed"):
        merge_shards(tmp_path / "a", [tmp_path / "b"])
