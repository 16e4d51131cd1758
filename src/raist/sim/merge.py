"""Merge the shards of a simulated dataset (``raist simulate --shard i/n`` on many machines).

Each shard writes its own manifest (``manifest.shard-<i>-of-<n>.jsonl``) and its own clip
files, so shards never write the same file. ``merge_shards`` copies shard folders made on other
machines into one folder, checks that every shard is complete, and writes ``splits.json`` over
all of them (a shard that finishes writes splits of the shards it can see, which, on a shared
file system, may still miss shards that are running).
"""

from __future__ import annotations

import filecmp
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from raist.data.store import READABLE_FORMAT_VERSIONS, all_manifests, read_manifest
from raist.io import atomic_write, write_json, write_text
from raist.sim.config import SimConfig
from raist.sim.generate import (
    SimulationError,
    dataset_splits,
    manifest_line,
    read_dataset_record,
    summarize,
)

#: Settings that differ between the shards of one dataset (per machine).
_PER_SHARD = ("workers", "shard", "out")


def _config(folder: Path) -> dict[str, Any]:
    info = folder / "dataset.json"
    if not info.is_file():
        raise SimulationError(f"{folder} has no dataset.json; is it a folder written by "
                              "`raist simulate --out`?")
    record = read_dataset_record(info)
    if record.get("format_version") not in READABLE_FORMAT_VERSIONS:
        raise SimulationError(f"{info}: dataset format version {record.get('format_version')} "
                              "is not supported")
    return {k: v for k, v in record["config"].items() if k not in _PER_SHARD}


def _copy(src: Path, dst: Path) -> bool:
    """Copy ``src`` to ``dst`` atomically; False when ``dst`` already holds the same bytes."""
    if dst.is_file():
        if filecmp.cmp(src, dst, shallow=False):
            return False
        raise SimulationError(f"{dst} exists with other contents than {src}; the folders hold "
                              "different datasets (made with other code or settings)")
    with atomic_write(dst) as out, open(src, "rb") as handle:
        shutil.copyfileobj(handle, out)
    return True


def _join_manifest(src: Path, dst: Path) -> bool:
    """Copy the manifest ``src`` to ``dst``, or add to ``dst`` the rows of ``src`` it lacks.

    ``dst`` may hold an earlier copy of a shard that was stopped and then resumed in its own
    folder: its rows are a part of those of ``src``. False when ``dst`` holds every row.
    """
    if not dst.is_file():
        return _copy(src, dst)
    mine = read_manifest(dst)
    rows = {r["clip_id"]: r for r in mine}
    for row in read_manifest(src):
        if rows.setdefault(row["clip_id"], row) != row:
            raise SimulationError(f"{dst} and {src} describe clip {row['clip_id']} differently; "
                                  "the folders hold different datasets (made with other code "
                                  "or settings)")
    if len(rows) == len(mine):
        return False
    ordered = sorted(rows.values(), key=lambda r: (int(r.get("index", 0)), r["clip_id"]))
    write_text(dst, "".join(manifest_line(r) for r in ordered))
    return True


def merge_shards(out: str | Path, sources: Sequence[str | Path] = ()) -> dict[str, Any]:
    """Copy ``sources`` (shard folders) into ``out``, check completeness, write the splits.

    Args:
        out: the dataset folder (it may already hold some or all shards).
        sources: other folders holding shards of the same dataset (same settings).

    Returns:
        ``summarize`` of all clips, plus ``copied`` (files copied) and ``shards`` (n).

    Raises:
        SimulationError: different settings, conflicting files, or missing clips (the message
            lists the shards to run again).
    """
    out = Path(out)
    folders = [Path(s) for s in sources]
    if not (out / "dataset.json").is_file():
        if not folders:
            raise SimulationError(f"{out} has no dataset.json; give the shard folders to merge")
        out.mkdir(parents=True, exist_ok=True)
        _copy(folders[0] / "dataset.json", out / "dataset.json")
    mine = _config(out)
    copied = 0
    for folder in folders:
        theirs = _config(folder)
        diff = sorted(k for k in set(mine) | set(theirs) if mine.get(k) != theirs.get(k))
        if diff:
            raise SimulationError(f"{folder} was made with other settings than {out} "
                                  f"({', '.join(diff)} differ); it is not a shard of this dataset")
        for manifest in all_manifests(folder):
            for row in read_manifest(manifest):
                copied += _copy(folder / row["path"], out / row["path"])
            copied += _join_manifest(manifest, out / manifest.name)
    cfg = SimConfig.from_dict(mine, out=str(out))
    rows = [r for path in all_manifests(out) for r in read_manifest(path)]
    unindexed = [r["clip_id"] for r in rows if "index" not in r]
    if unindexed:
        raise SimulationError(
            f"{out}: the manifest rows of clips {unindexed[:5]} have no 'index', which raist "
            "simulate writes for every clip and the merge counts the shards by; merge the "
            "shard folders raist simulate made (or give those rows their clip's index)")
    done = {int(r["index"]) for r in rows}
    missing = sorted(set(range(cfg.clips)) - done)
    if missing:
        names = sorted({p.name for p in all_manifests(out)})
        raise SimulationError(
            f"{out}: {len(missing)} of {cfg.clips} clips are missing (e.g. indices "
            f"{missing[:5]}); manifests found: {', '.join(names) or 'none'}. Run the missing "
            "shards again (`raist simulate --out DIR --shard i/n` with the same settings "
            "resumes them), then merge again")
    for row in rows:
        if not (out / row["path"]).is_file():
            raise SimulationError(f"{out}: clip file {row['path']} of the manifest is missing; "
                                  "copy it from its shard's folder or run that shard again")
    write_json(out / "splits.json", dataset_splits(cfg, rows))
    shards = {p.name for p in all_manifests(out)}
    return {**summarize(rows), "copied": copied, "shards": len(shards)}
