"""merge_shards on hand-built shard folders (their clip files plain bytes: merging copies them)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from raist.data.store import ClipStore, manifest_name, read_manifest
from raist.sim.config import SimConfig
from raist.sim.generate import SimulationError
from raist.sim.merge import merge_shards


def _row(i: int) -> dict[str, object]:
    return {"clip_id": f"c{i}", "path": f"clips/c{i}.npz", "index": i, "family": "grid_small",
            "network": "grid_small-0", "stop": False, "cause": None, "scenario": "s",
            "risk_ids": [], "risk_groups": []}


def _shard(folder: Path, i: int, indices: list[int]) -> None:
    """Shard i of 2 of a 4-clip dataset, holding the clips of ``indices``."""
    (folder / "clips").mkdir(parents=True, exist_ok=True)
    config = SimConfig(out=str(folder), clips=4, seed=3, families=("grid_small",),
                       networks_per_family=1, render=False, shard=(i, 2)).to_dict()
    (folder / "dataset.json").write_text(json.dumps({"format_version": 2, "config": config}))
    for k in indices:
        (folder / f"clips/c{k}.npz").write_bytes(f"clip {k}".encode())
    (folder / manifest_name((i, 2))).write_text(
        "".join(json.dumps(_row(k), sort_keys=True) + "\n" for k in indices))


def test_a_shard_resumed_after_a_merge_merges(tmp_path: Path) -> None:
    _shard(tmp_path / "m0", 0, [0, 2])
    _shard(tmp_path / "m1", 1, [1])  # stopped before its clip 3
    with pytest.raises(SimulationError, match="1 of 4 clips are missing"):
        merge_shards(tmp_path / "out", [tmp_path / "m0", tmp_path / "m1"])
    _shard(tmp_path / "m1", 1, [1, 3])  # resumed in its own folder
    summary = merge_shards(tmp_path / "out", [tmp_path / "m1"])
    assert (summary["clips"], summary["copied"]) == (4, 2)  # clip 3 and the longer manifest
    assert [r["index"] for r in read_manifest(tmp_path / "out" / manifest_name((1, 2)))] == [1, 3]
    assert ClipStore(tmp_path / "out").ids() == ["c0", "c1", "c2", "c3"]
    assert merge_shards(tmp_path / "out", [tmp_path / "m1"])["copied"] == 0
    # an older copy of the shard adds nothing to the folder
    _shard(tmp_path / "old", 1, [1])
    assert merge_shards(tmp_path / "out", [tmp_path / "old"])["copied"] == 0


def test_a_shard_that_describes_a_clip_otherwise_is_refused(tmp_path: Path) -> None:
    _shard(tmp_path / "m0", 0, [0, 2])
    _shard(tmp_path / "m1", 1, [1, 3])
    merge_shards(tmp_path / "out", [tmp_path / "m0", tmp_path / "m1"])
    manifest = tmp_path / "m1" / manifest_name((1, 2))
    manifest.write_text(manifest.read_text().replace('"stop": false', '"stop": true', 1))
    with pytest.raises(SimulationError, match="describe clip c1 differently"):
        merge_shards(tmp_path / "out", [tmp_path / "m1"])


def test_a_manifest_row_without_an_index_is_named(tmp_path: Path) -> None:
    # the merge counts the shards' clips by their index: a row without one was a KeyError
    _shard(tmp_path / "m0", 0, [0, 2])
    _shard(tmp_path / "m1", 1, [1, 3])
    manifest = tmp_path / "m1" / manifest_name((1, 2))
    rows = [json.loads(line) for line in manifest.read_text().splitlines()]
    del rows[1]["index"]
    manifest.write_text("".join(json.dumps(r, sort_keys=True) + "\n" for r in rows))
    with pytest.raises(SimulationError, match=r"clips \['c3'\] have no 'index'"):
        merge_shards(tmp_path / "out", [tmp_path / "m0", tmp_path / "m1"])
