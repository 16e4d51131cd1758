"""Corrupt files, swept byte by byte: truncated and bit-flipped clips, a manifest torn in the
middle, and what a resumed ``raist simulate`` does with them (nothing already written is lost).

The CI sweeps sample the positions; the slow-marked sweeps try every byte (and every bit).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from raist.data.clip import Clip, ClipValidationError, load_clip, save_clip
from raist.data.store import ClipStore
from raist.sim.config import SimConfig
from raist.sim.generate import generate_dataset
from tests.conftest import make_clip


def _clip() -> Clip:
    rng = np.random.default_rng(3)
    clip = make_clip("corrupt", num_agents=2, num_frames=3, dim=4)
    return dataclasses.replace(clip, frames=rng.integers(0, 256, (3, 4, 5, 3), dtype=np.uint8),
                               depth=rng.uniform(1, 50, (3, 4, 5)).astype(np.float32),
                               meta={"family": "grid_small"})


def _same(a: Clip, b: Clip) -> bool:
    arrays = [(a.tracks.boxes, b.tracks.boxes), (a.tracks.position, b.tracks.position),
              (a.frames, b.frames), (a.depth, b.depth), (a.ego_speed, b.ego_speed),
              (a.features.agent, b.features.agent)]  # type: ignore[union-attr]
    return (a.clip_id == b.clip_id and a.meta == b.meta
            and all(np.array_equal(x, y, equal_nan=True) for x, y in arrays))


def _sweep(tmp_path: Path, step: int, bits: range) -> dict[str, int]:
    path = tmp_path / "c.npz"
    save_clip(_clip(), path)
    raw = path.read_bytes()
    original = load_clip(path)
    bad = tmp_path / "bad.npz"
    counts = {"truncated_refused": 0, "flipped_refused": 0, "flipped_unchanged": 0}
    for k in range(0, len(raw), step):
        bad.write_bytes(raw[:k])
        with pytest.raises(ClipValidationError, match=str(bad)):
            load_clip(bad)
        counts["truncated_refused"] += 1
        for bit in bits:
            flipped = bytearray(raw)
            flipped[k] ^= 1 << ((k + bit) % 8)
            bad.write_bytes(bytes(flipped))
            try:
                back = load_clip(bad)
            except ClipValidationError as err:
                assert str(bad) in str(err)
                counts["flipped_refused"] += 1
                continue
            assert _same(original, back), f"byte {k} flipped loads other data"
            counts["flipped_unchanged"] += 1
    return counts


def test_truncated_and_bit_flipped_clips_are_refused_or_load_unchanged(tmp_path: Path) -> None:
    counts = _sweep(tmp_path, step=13, bits=range(1))
    assert counts["truncated_refused"] > 100 and counts["flipped_refused"] > 50


@pytest.mark.slow
def test_every_truncation_and_every_bit_flip_of_a_clip(tmp_path: Path) -> None:
    counts = _sweep(tmp_path, step=1, bits=range(8))
    print(json.dumps(counts))


def _rows(n: int) -> list[dict[str, object]]:
    return [{"clip_id": f"s0-{i:06d}", "index": i, "family": "grid_small", "network": f"n{i}",
             "path": f"clips/s0-{i:06d}.npz", "scenario": "go", "stop": False, "cause": None,
             "risk_ids": [], "risk_groups": [], "classes": {}} for i in range(n)]


def _folder(root: Path, n: int) -> dict[str, bytes]:
    """A finished dataset folder of ``n`` clips; returns the bytes of its clips."""
    for row in _rows(n):
        clip = dataclasses.replace(_clip(), clip_id=str(row["clip_id"]))
        save_clip(clip, root / str(row["path"]))
    (root / "manifest.jsonl").write_text("".join(json.dumps(r, sort_keys=True) + "\n"
                                                 for r in _rows(n)))
    return {p.name: p.read_bytes() for p in (root / "clips").iterdir()}


def test_a_manifest_torn_in_the_middle_is_named_and_a_resume_leaves_the_folder(
        tmp_path: Path) -> None:
    cfg = SimConfig(out=str(tmp_path), clips=3, networks_per_family=2, workers=1)
    clips = _folder(tmp_path, 3)
    generate_dataset(cfg, progress=False)  # finished: nothing to simulate
    manifest = tmp_path / "manifest.jsonl"
    lines = manifest.read_text().splitlines(keepends=True)
    torn = lines[0] + lines[1][:25] + "\n" + lines[2]
    manifest.write_text(torn)
    with pytest.raises(ValueError, match=r"manifest.jsonl: line 2 is not JSON.*delete that line"):
        ClipStore(tmp_path)
    with pytest.raises(ValueError, match=r"line 2 is not JSON"):
        generate_dataset(cfg, progress=False)  # a resume stops before simulating anything
    assert manifest.read_text() == torn
    assert {p.name: p.read_bytes() for p in (tmp_path / "clips").iterdir()} == clips


def test_a_resume_into_a_folder_with_a_corrupt_clip_keeps_every_file(tmp_path: Path) -> None:
    cfg = SimConfig(out=str(tmp_path), clips=3, networks_per_family=2, workers=1)
    clips = _folder(tmp_path, 3)
    bad = tmp_path / "clips" / "s0-000001.npz"
    bad.write_bytes(clips[bad.name][:200])  # a clip cut short, e.g. by a failed copy
    clips[bad.name] = bad.read_bytes()
    manifest = (tmp_path / "manifest.jsonl").read_bytes()
    generate_dataset(cfg, progress=False)
    assert {p.name: p.read_bytes() for p in (tmp_path / "clips").iterdir()} == clips
    assert (tmp_path / "manifest.jsonl").read_bytes() == manifest
    store = ClipStore(tmp_path)
    assert store.load("s0-000000").clip_id == "s0-000000"
    with pytest.raises(ClipValidationError, match="s0-000001.npz is not a raist clip file or is "
                                                  "damaged.*delete the file and its manifest line"):
        store.load("s0-000001")
