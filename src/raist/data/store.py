"""``ClipStore``: read a dataset folder written by ``raist simulate`` (see ``docs/dataset.md``).

Layout: ``dataset.json`` (format version, settings), ``manifest.jsonl`` (one JSON object per
finished clip; sharded runs write ``manifest.shard-<i>-of-<n>.jsonl``), ``splits.json``
(``{"train": [...], "val": [...], "test": [...]}``) and ``clips/<clip_id>.npz``
(``raist.data.clip.save_clip``).
"""

from __future__ import annotations

import json
import os
from collections.abc import Collection
from pathlib import Path
from typing import Any

from raist.data.clip import Clip, load_clip

#: Version of the dataset folder layout.
DATASET_FORMAT_VERSION = 1


def manifest_name(shard: tuple[int, int]) -> str:
    """File name of the manifest a run with ``shard`` = (i, n) writes."""
    i, n = shard
    return "manifest.jsonl" if n == 1 else f"manifest.shard-{i}-of-{n}.jsonl"


def all_manifests(root: str | Path) -> list[Path]:
    """The manifest files of a dataset folder (unsharded first, then shards by name)."""
    root = Path(root)
    main = [root / "manifest.jsonl"] if (root / "manifest.jsonl").is_file() else []
    return main + sorted(root.glob("manifest.shard-*-of-*.jsonl"))


def read_manifest(path: str | Path) -> list[dict[str, Any]]:
    """Rows of one manifest file; a torn last line (from a killed run) is skipped."""
    p = Path(path)
    if not p.is_file():
        return []
    rows = []
    lines = p.read_text(encoding="utf-8").split("\n")
    for n, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            if n == len(lines) - 1:  # torn last line
                break
            raise ValueError(f"{p}: line {n + 1} is not JSON; the manifest is damaged") from None
    return rows


class ClipStore:
    """Read-only access to a dataset folder.

    Raises (constructor):
        FileNotFoundError: the folder does not exist.
        ValueError: the folder is not a raist dataset or has an unsupported version.
    """

    def __init__(self, root: str | os.PathLike[str]) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise FileNotFoundError(
                f"dataset folder {self.root} does not exist; make one with `raist simulate --out`")
        info = self.root / "dataset.json"
        if not info.is_file():
            raise ValueError(f"{self.root} is not a raist dataset (no dataset.json); "
                             "point to a folder written by `raist simulate`")
        self.info: dict[str, Any] = json.loads(info.read_text(encoding="utf-8"))
        version = self.info.get("format_version")
        if version != DATASET_FORMAT_VERSION:
            raise ValueError(f"{info}: dataset format version {version} is not supported "
                             f"(this raist reads version {DATASET_FORMAT_VERSION})")
        seen: dict[str, dict[str, Any]] = {}
        for path in all_manifests(self.root):
            for row in read_manifest(path):
                seen.setdefault(row["clip_id"], row)
        self._rows = sorted(seen.values(), key=lambda r: (int(r.get("index", 0)), r["clip_id"]))
        self._by_id = {r["clip_id"]: r for r in self._rows}
        splits = self.root / "splits.json"
        self.splits: dict[str, list[str]] = (
            json.loads(splits.read_text(encoding="utf-8")) if splits.is_file() else {})

    def ids(self, split: str | None = None) -> list[str]:
        """Clip ids in manifest order, all or of one split ("train", "val", "test")."""
        return [r["clip_id"] for r in self.entries(split)]

    def entries(self, split: str | None = None) -> list[dict[str, Any]]:
        """Manifest rows in manifest order, all or of one split."""
        if split is None:
            return list(self._rows)
        if split not in self.splits:
            known = sorted(self.splits) or "none (no splits.json)"
            raise KeyError(f"split {split!r} not in {self.root}/splits.json; known: {known}")
        members = set(self.splits[split])
        return [r for r in self._rows if r["clip_id"] in members]

    def load(self, clip_id: str, *, images: bool | Collection[str] = True) -> Clip:
        """Load one clip.

        ``images`` as in ``raist.data.clip.load_clip``: False for no frames, depth or instance,
        or a collection of the fields to read.
        """
        row = self._by_id.get(clip_id)
        if row is None:
            raise KeyError(f"clip {clip_id!r} is not in the manifest of {self.root}")
        return load_clip(self.root / row["path"], images=images)

    def __len__(self) -> int:
        return len(self._rows)
