"""ClipStore and make_splits on hand-built dataset folders."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from raist.data.clip import Clip, Labels, Tracks, save_clip
from raist.data.splits import make_splits
from raist.data.store import DATASET_FORMAT_VERSION, ClipStore, read_manifest
from raist.io import write_json


def _clip(cid: str, T: int = 4) -> Clip:
    tracks = Tracks(
        track_ids=np.array([3, 7], np.int64), category=np.array([0, 2], np.int64),
        boxes=np.tile(np.array([10, 20, 30, 60], np.float32), (2, T, 1)),
        present=np.ones((2, T), bool), position=np.ones((2, T, 3), np.float32),
        visibility=np.full((2, T), 0.5, np.float32))
    labels = Labels(stimulus=np.array([0, 0, 1, 1]), goal="left_turn",
                    cause="crossing_pedestrian", risk_ids=(3,), risk_groups=((3, 7),))
    return Clip(cid, np.eye(3, dtype=np.float32), tracks, np.arange(T, dtype=np.float32),
                labels, frames=np.full((T, 5, 6, 3), 9, np.uint8), meta={"scenario": "x"})


def _dataset(root: Path, n: int = 3, torn: bool = False) -> list[dict[str, object]]:
    rows = []
    for i in range(n):
        cid = f"s0-{i:06d}"
        save_clip(_clip(cid), root / "clips" / f"{cid}.npz")
        rows.append({"clip_id": cid, "index": i, "family": "grid_small" if i else "suburb",
                     "network": f"net{i}", "path": f"clips/{cid}.npz"})
    text = "".join(json.dumps(r) + "\n" for r in rows)
    if torn:
        text += '{"clip_id": "s0-0000'
    (root / "manifest.jsonl").write_text(text)
    write_json(root / "dataset.json", {"format_version": DATASET_FORMAT_VERSION, "config": {}})
    write_json(root / "splits.json", {"train": ["s0-000001", "s0-000002"], "val": [],
                                      "test": ["s0-000000"]})
    return rows


def test_round_trip(tmp_path: Path) -> None:
    rows = _dataset(tmp_path)
    store = ClipStore(tmp_path)
    assert len(store) == 3
    assert store.ids() == [r["clip_id"] for r in rows]
    assert store.ids("test") == ["s0-000000"] and store.ids("train") == ["s0-000001", "s0-000002"]
    assert store.entries("test")[0]["family"] == "suburb"
    clip = store.load("s0-000002")
    ref = _clip("s0-000002")
    assert clip.labels is not None and clip.labels.risk_groups == ((3, 7),)
    np.testing.assert_array_equal(clip.tracks.boxes, ref.tracks.boxes)
    assert clip.frames is not None and clip.frames.dtype == np.uint8
    assert store.load("s0-000002", images=False).frames is None
    assert clip.meta == {"scenario": "x"}


def test_torn_last_line_is_skipped(tmp_path: Path) -> None:
    _dataset(tmp_path, torn=True)
    assert len(read_manifest(tmp_path / "manifest.jsonl")) == 3
    assert len(ClipStore(tmp_path)) == 3


def test_errors_name_the_problem(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="does not exist"):
        ClipStore(tmp_path / "nothing")
    with pytest.raises(ValueError, match="not a raist dataset"):
        ClipStore(tmp_path)
    _dataset(tmp_path)
    store = ClipStore(tmp_path)
    with pytest.raises(KeyError, match="not in the manifest"):
        store.load("s9-999999")
    with pytest.raises(KeyError, match="known"):
        store.ids("holdout")
    write_json(tmp_path / "dataset.json", {"format_version": 99})
    with pytest.raises(ValueError, match="version 99"):
        ClipStore(tmp_path)


def _rows(families: list[str], per_net: int = 2) -> list[dict[str, str]]:
    rows = []
    for f in families:
        for net in range(4):
            for k in range(per_net):
                rows.append({"clip_id": f"{f}-{net}-{k}", "family": f, "network": f"{f}-{net}"})
    return rows


def test_splits_hold_out_families() -> None:
    rows = _rows(["grid_small", "suburb", "arterial"])
    split = make_splits(rows, test_families=["suburb"], val_fraction=0.25, seed=1)
    assert split["test"] == [r["clip_id"] for r in rows if r["family"] == "suburb"]
    train_nets = {c.rsplit("-", 1)[0] for c in split["train"]}
    val_nets = {c.rsplit("-", 1)[0] for c in split["val"]}
    assert len(val_nets) == 2 and not train_nets & val_nets  # 25 % of 8 networks, disjoint
    assert sorted(split["train"] + split["val"] + split["test"]) == sorted(
        r["clip_id"] for r in rows)


def test_splits_by_network_without_test_families() -> None:
    rows = _rows(["grid_small", "arterial"])
    a = make_splits(rows, val_fraction=0.25, seed=0)
    assert a == make_splits(rows, val_fraction=0.25, seed=0)
    nets = {k: {c.rsplit("-", 1)[0] for c in v} for k, v in a.items()}
    assert len(nets["val"]) == 2 and len(nets["test"]) == 2
    assert not (nets["train"] & nets["val"]) and not (nets["train"] & nets["test"])
    with pytest.raises(ValueError, match="val_fraction"):
        make_splits(rows, val_fraction=1.0)
    with pytest.raises(ValueError, match="below 0.5 without test families"):
        make_splits(rows, val_fraction=0.5)  # val and test would take every network
    assert make_splits(rows, test_families=["arterial"], val_fraction=0.5)["train"]


def test_a_listed_clip_whose_file_is_missing_says_how_to_remake_it(tmp_path: Path) -> None:
    _dataset(tmp_path)
    (tmp_path / "clips" / "s0-000001.npz").unlink()
    with pytest.raises(FileNotFoundError, match=(
            r"s0-000001.npz does not exist, though the manifest of .* lists clip 's0-000001'; "
            r"restore the file, or delete its manifest line and rerun `raist simulate`")):
        ClipStore(tmp_path).load("s0-000001")


def test_splits_keep_a_network_for_training() -> None:
    rows = [{"clip_id": f"c{i}", "family": "f", "network": f"n{i % 4}"} for i in range(8)]
    # 40 % of 4 networks is 2 for val and 2 for test, which left training none
    assert make_splits(rows, val_fraction=0.4) == {
        "train": ["c1", "c3", "c5", "c7"], "val": ["c2", "c6"], "test": ["c0", "c4"]}
    two = [{"clip_id": f"c{i}", "family": "f", "network": "n0"} for i in range(2)]
    assert make_splits(two) == {"train": ["c1"], "val": ["c0"], "test": []}  # split by clip
    held = [{"clip_id": "c0", "family": "f", "network": "n0"},
            {"clip_id": "c1", "family": "g", "network": "n1"}]
    assert make_splits(held, test_families=["g"], val_fraction=0.6) == {
        "train": ["c0"], "val": [], "test": ["c1"]}


def test_a_stopped_simulation_or_a_shard_says_how_to_finish_it(tmp_path: Path) -> None:
    _dataset(tmp_path)
    (tmp_path / "splits.json").unlink()
    write_json(tmp_path / "dataset.json", {"format_version": DATASET_FORMAT_VERSION,
                                           "config": {"clips": 5, "shard": [0, 1]}})
    with pytest.raises(KeyError, match=r"incomplete: 3 of 5 clips .* rerun `raist simulate`"):
        ClipStore(tmp_path).ids("test")
    write_json(tmp_path / "dataset.json", {"format_version": DATASET_FORMAT_VERSION,
                                           "config": {"clips": 6, "shard": [1, 2]}})
    with pytest.raises(KeyError, match=r"shard 1/2 of a dataset.*`raist merge-shards`"):
        ClipStore(tmp_path).ids("test")
    write_json(tmp_path / "dataset.json", {"format_version": DATASET_FORMAT_VERSION,
                                           "config": {"clips": 3}})
    with pytest.raises(KeyError, match=r"known: none \(no splits.json\)"):  # complete, no splits
        ClipStore(tmp_path).ids("test")
    for config in (["clips", 5], {"clips": "5", "shard": ["1", 2]}, {"shard": [True, 2]}):
        write_json(tmp_path / "dataset.json", {"format_version": DATASET_FORMAT_VERSION,
                                               "config": config})  # edited by hand
        with pytest.raises(KeyError, match=r"known: none \(no splits.json\)"):
            ClipStore(tmp_path).ids("test")


def test_split_leaks_name_shared_clips_and_test_networks_seen_in_training(
        tmp_path: Path) -> None:
    _dataset(tmp_path, n=4)
    assert ClipStore(tmp_path).split_leaks() == ([], [])  # test: net0, no other split's
    write_json(tmp_path / "splits.json", {"train": ["s0-000001", "s0-000002"],
                                          "val": ["s0-000002"], "test": ["s0-000000"]})
    assert ClipStore(tmp_path).split_leaks() == (
        ["1 clip(s) are in both train and val (e.g. s0-000002)"], [])
    rows = [json.loads(line) for line in (tmp_path / "manifest.jsonl").read_text().splitlines()]
    rows[3]["network"] = "net0"  # a validation clip on the test clip's road network
    (tmp_path / "manifest.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    write_json(tmp_path / "splits.json", {"train": ["s0-000001"], "val": ["s0-000003"],
                                          "test": ["s0-000000", "s0-000001"]})
    assert ClipStore(tmp_path).split_leaks() == (
        ["1 clip(s) are in both train and test (e.g. s0-000001)"],
        ["2 road network(s) of test are in train or val too (e.g. net0, net1)"])


def test_a_benchmark_refuses_splits_that_are_not_apart(tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]
                                                       ) -> None:
    from raist.cli import main

    _dataset(tmp_path / "data", n=3)
    write_json(tmp_path / "data" / "splits.json", {
        "train": ["s0-000001"], "val": ["s0-000002"], "test": ["s0-000000", "s0-000002"]})
    assert main(["benchmark", "--data", str(tmp_path / "data"), "--out", str(tmp_path / "b"),
                 "--methods", "range", "--ablations", "--no-paper-row"]) == 2
    err = capsys.readouterr().err
    assert "the splits are not apart: 1 clip(s) are in both val and test (e.g. s0-000002)" in err
