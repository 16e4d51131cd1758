"""``ClipStore``: read a dataset folder written by ``raist simulate`` (see ``docs/dataset.md``).

Layout: ``dataset.json`` (format version, settings), ``manifest.jsonl`` (one JSON object per
finished clip; sharded runs write ``manifest.shard-<i>-of-<n>.jsonl``), ``splits.json``
(``{"train": [...], "val": [...], "test": [...]}``) and ``clips/<clip_id>.npz``
(``raist.data.clip.save_clip``).
"""

from __future__ import annotations

import json
import os
import warnings
from collections.abc import Collection
from pathlib import Path
from typing import Any

from raist.data.clip import Clip, load_clip

#: Version of the dataset folder layout that ``raist simulate`` writes.
DATASET_FORMAT_VERSION = 2

#: Versions ``ClipStore`` reads (1: networks seeded 0 .. n - 1 per family, splits by network
#: without held-out networks of the training families; 2: see ``docs/dataset.md``).
READABLE_FORMAT_VERSIONS = (1, 2)


def manifest_name(shard: tuple[int, int]) -> str:
    """File name of the manifest a run with ``shard`` = (i, n) writes."""
    i, n = shard
    return "manifest.jsonl" if n == 1 else f"manifest.shard-{i}-of-{n}.jsonl"


def all_manifests(root: str | Path) -> list[Path]:
    """The manifest files of a dataset folder (unsharded first, then shards by name)."""
    root = Path(root)
    main = [root / "manifest.jsonl"] if (root / "manifest.jsonl").is_file() else []
    return main + sorted(root.glob("manifest.shard-*-of-*.jsonl"))


def _row_error(row: Any) -> tuple[str, str, Any] | None:
    """(field, expected, got) of the first bad field of a manifest row, or None."""
    if not isinstance(row, dict):
        return "row", "a JSON object", row
    cid, path, index = row.get("clip_id"), row.get("path"), row.get("index", 0)
    if not isinstance(cid, str) or not cid:
        return "clip_id", "a non-empty string", cid
    if (not isinstance(path, str) or not path or "\0" in path or Path(path).is_absolute()
            or ".." in Path(path).parts):
        return "path", "a relative path inside the dataset folder, e.g. clips/<id>.npz", path
    if not isinstance(index, int) or isinstance(index, bool) or index < 0:
        return "index", "an integer >= 0 (the clip's index in its run)", index
    return None


def read_manifest(path: str | Path) -> list[dict[str, Any]]:
    """Rows of one manifest file; a torn last line (from a killed run) is skipped.

    Every row is a JSON object with ``clip_id`` (non-empty string), ``path`` (relative to the
    dataset folder) and optionally ``index`` (integer >= 0); other fields are kept.

    Raises:
        ValueError: naming the file, the line and the field of a damaged line before the last.
    """
    p = Path(path)
    if not p.is_file():
        return []
    rows = []
    lines = p.read_bytes().split(b"\n")
    for n, raw in enumerate(lines):
        if not raw.strip():
            continue
        try:
            row = json.loads(raw.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as err:
            if n == len(lines) - 1:  # torn last line (no newline yet)
                break
            raise ValueError(
                f"{p}: line {n + 1} is not JSON ({type(err).__name__}); the manifest is "
                "damaged: delete that line (its clip is remade by rerunning `raist simulate` "
                "with the same settings) or restore the file") from None
        bad = _row_error(row)
        if bad is not None:
            field, expected, got = bad
            raise ValueError(f"{p}: line {n + 1}: field {field!r} expected {expected}, got "
                             f"{got!r:.80}; fix or delete that line")
        rows.append(row)
    return rows


def _read_json(path: Path, what: str) -> Any:
    try:
        return json.loads(path.read_bytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as err:
        raise ValueError(f"{path} is not valid JSON ({type(err).__name__}: {err}); {what}"
                         ) from None


def _check_splits(path: Path, splits: Any) -> dict[str, list[str]]:
    """``splits.json`` as ``{split: [clip ids]}``, or a ValueError naming the bad split."""
    if not isinstance(splits, dict):
        raise ValueError(f"{path}: expected a JSON object {{split: [clip ids]}}, got "
                         f"{type(splits).__name__}")
    for name, ids in splits.items():
        if not isinstance(ids, list) or not all(isinstance(i, str) for i in ids):
            raise ValueError(f"{path}: split {name!r} expected a list of clip id strings, got "
                             f"{ids!r:.80}; fix the file or delete it to use no splits")
    return splits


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
            partial = any(self.root.glob("clips/*.npz")) or (self.root / "manifest.jsonl").exists()
            hint = ("it holds clips but no dataset.json, which is written last: a `raist "
                    "simulate`, `raist extract` or `raist hdd prepare` into it was stopped; "
                    "rerun it with the same settings" if partial else
                    "point to a folder written by `raist simulate`, `raist extract` or "
                    "`raist hdd prepare`")
            raise ValueError(f"{self.root} is not a raist dataset (no dataset.json); {hint}")
        self.info: dict[str, Any] = _read_json(
            info, "restore it or rerun `raist simulate` with the same settings")
        if not isinstance(self.info, dict):
            raise ValueError(f"{info}: expected a JSON object, got {type(self.info).__name__}; "
                             "point to a folder written by `raist simulate`")
        version = self.info.get("format_version")
        if version not in READABLE_FORMAT_VERSIONS:
            raise ValueError(f"{info}: dataset format version {version} is not supported "
                             f"(this raist reads versions "
                             f"{', '.join(map(str, READABLE_FORMAT_VERSIONS))})")
        seen: dict[str, dict[str, Any]] = {}
        for path in all_manifests(self.root):
            for row in read_manifest(path):
                seen.setdefault(row["clip_id"], row)
        self._rows = sorted(seen.values(), key=lambda r: (int(r.get("index", 0)), r["clip_id"]))
        self._by_id = {r["clip_id"]: r for r in self._rows}
        self._warned: set[str] = set()
        splits = self.root / "splits.json"
        self.splits: dict[str, list[str]] = (
            _check_splits(splits, _read_json(splits, "fix it or delete it to use no splits"))
            if splits.is_file() else {})

    def ids(self, split: str | None = None) -> list[str]:
        """Clip ids in manifest order, all or of one split ("train", "val", "test")."""
        return [r["clip_id"] for r in self.entries(split)]

    def entries(self, split: str | None = None) -> list[dict[str, Any]]:
        """Manifest rows in manifest order, all or of one split."""
        if split is None:
            return list(self._rows)
        if split not in self.splits:
            if not self.splits:
                config = self.info.get("config")
                config = config if isinstance(config, dict) else {}  # info.json is hand-editable
                expected, shard = config.get("clips"), config.get("shard")
                if (isinstance(shard, list) and len(shard) == 2
                        and all(isinstance(v, int) and not isinstance(v, bool) for v in shard)
                        and shard[1] > 1):
                    raise KeyError(f"{self.root} is shard {shard[0]}/{shard[1]} of a dataset, "
                                   "with no splits yet; join the shards with `raist "
                                   "merge-shards` and read the merged folder")
                if isinstance(expected, int) and len(self._rows) < expected:
                    raise KeyError(f"{self.root} is incomplete: {len(self._rows)} of {expected} "
                                   "clips and no splits.json yet (its simulation was stopped); "
                                   "rerun `raist simulate` with the same settings to finish it")
            known = sorted(self.splits) or "none (no splits.json)"
            raise KeyError(f"split {split!r} not in {self.root}/splits.json; known: {known}")
        members = set(self.splits[split])
        missing = members - self._by_id.keys()
        if missing and split not in self._warned:
            self._warned.add(split)
            warnings.warn(f"split {split!r} of {self.root} lists {len(missing)} clip(s) that its "
                          f"manifest does not hold (e.g. {sorted(missing)[:3]}); they are left "
                          "out. Rerun `raist simulate` with the same settings to remake them",
                          stacklevel=2)
        return [r for r in self._rows if r["clip_id"] in members]

    def load(self, clip_id: str, *, images: bool | Collection[str] = True) -> Clip:
        """Load one clip.

        ``images`` as in ``raist.data.clip.load_clip``: False for no frames, depth or instance,
        or a collection of the fields to read.

        Raises:
            KeyError: the manifest does not list ``clip_id``.
            FileNotFoundError: the manifest lists it, its file is missing.
            ClipValidationError: the file is damaged (``raist.data.clip.load_clip``).
        """
        row = self._by_id.get(clip_id)
        if row is None:
            raise KeyError(f"clip {clip_id!r} is not in the manifest of {self.root}")
        path = self.root / row["path"]
        if not path.is_file():  # a rerun remakes only the clips that no manifest lists
            raise FileNotFoundError(
                f"clip file {path} does not exist, though the manifest of {self.root} lists "
                f"clip {clip_id!r}; restore the file, or delete its manifest line and rerun "
                "`raist simulate` with the same settings to remake it")
        return load_clip(path, images=images)

    def __len__(self) -> int:
        return len(self._rows)

    def split_leaks(self, train: str = "train", val: str = "val",
                    test: str = "test") -> tuple[list[str], list[str]]:
        """What the splits share, in words.

        The clips in two splits, and the test split's road networks that training or
        validation holds too (the manifest's ``network``, where the rows have one). A clip in
        two splits is a leak. A shared network is one where the split is by clip (a dataset of
        fewer than 3 networks per family, ``docs/dataset.md``): its test scores are not those
        of roads never seen.

        Returns:
            ``(shared clips, shared networks)``, each empty when the splits are apart.
        """
        members = {name: set(self.splits.get(name, ())) for name in (train, val, test)}
        clips = []
        for a, b in ((train, val), (train, test), (val, test)):
            shared = sorted(members[a] & members[b])
            if shared:
                clips.append(f"{len(shared)} clip(s) are in both {a} and {b} (e.g. "
                             f"{', '.join(shared[:3])})")

        def networks(name: str) -> set[str]:
            return {str(self._by_id[c]["network"]) for c in members[name]
                    if c in self._by_id and self._by_id[c].get("network") is not None}

        seen = sorted(networks(test) & (networks(train) | networks(val)))
        roads = ([f"{len(seen)} road network(s) of {test} are in {train} or {val} too (e.g. "
                  f"{', '.join(seen[:3])})"] if seen else [])
        return clips, roads
