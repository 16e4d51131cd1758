"""``raist hdd prepare``: an HDD copy to a clip dataset in the layout of ``docs/dataset.md``.

Sessions come from the split files (``ROOT/splits/train.txt``, ``test.txt``: Li et al.'s 100/36
split); ``HDDPrepareConfig.val_sessions`` of the training sessions, drawn with
``split_seed``, become the validation split. Each session is turned into grid and risk clips by
``raist.perception.sessions.prepare_session``; a clip's split is its session's.

Written under ``OUT`` (every file atomically)::

    dataset.json                      format, source "hdd", the settings and models that made it
    clips/<clip_id>.npz               one clip (raist.data.clip.save_clip)
    sessions/<session>.json           a finished session: its manifest rows, box matches and
                                      what it could not use (written after its clips)
    manifest.jsonl                    one row per clip of the finished sessions (with --shard i/n,
                                      n > 1: manifest.shard-<i>-of-<n>.jsonl)
    splits.json                       {"train", "val", "test": clip ids} over every finished
                                      session in OUT, whichever shard made it
    report.json                       what this run could not use and why (report.shard-...)

Resuming: a session with ``sessions/<session>.json`` is skipped; a session that failed is not
recorded and is tried again by the next run. ``--shard i/n`` takes the sessions at positions
``i, i + n, ...`` of the plan (train, val, test sessions, each in file order), so shards never
write the same file. A rerun into ``OUT`` must use the same settings (it is refused otherwise).
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from raist.data.clip import Clip, save_clip
from raist.data.hdd import (
    DEFAULT_LABELS,
    DEFAULT_LAYOUT,
    HDDFormatError,
    HDDLabelMap,
    HDDLayout,
    RiskObjectSample,
    read_risk_lists,
    read_split,
)
from raist.data.hdd_settings import settings_record
from raist.data.risk_match import MISS_REASONS, MatchConfig
from raist.data.store import DATASET_FORMAT_VERSION, manifest_name
from raist.data.vocab import CATEGORIES, STIMULI
from raist.io import atomic_write, write_json
from raist.perception.config import ExtractConfig
from raist.perception.errors import PerceptionError
from raist.perception.extract import FrontEnd
from raist.perception.sessions import Unused, prepare_session

#: ``--quick``: sessions per split and seconds per session that are read.
QUICK_MAX_SESSIONS = 2
QUICK_MAX_SECONDS = 60.0

#: Clips per session allowed by the manifest's ``index`` (session position x this + clip).
INDEX_STRIDE = 100_000


@dataclass(frozen=True)
class HDDPrepareConfig:
    """What ``raist hdd prepare`` makes (the module docstring)."""

    front: ExtractConfig = field(default_factory=ExtractConfig)  # the video front end
    profile: str = "accurate"  # name of the front-end profile the settings came from
    layout: HDDLayout = DEFAULT_LAYOUT  # where the parts of the release live
    labels: HDDLabelMap = DEFAULT_LABELS  # HDD label names -> raist vocabularies
    match: MatchConfig = field(default_factory=MatchConfig)  # annotated boxes -> tracks
    val_sessions: int = 10  # training sessions held out for validation
    split_seed: int = 0  # seed of the choice of validation sessions
    grid_clips: bool = True  # cut clips every `stride` frames besides the risk clips
    max_seconds: float | None = None  # read at most this many seconds per session [s]
    max_sessions: int | None = None  # take at most this many sessions of each split

    def __post_init__(self) -> None:
        if self.val_sessions < 0:
            raise ValueError(f"HDDPrepareConfig.val_sessions (--val-sessions) is a number of "
                             f"sessions >= 0, got {self.val_sessions}")
        if self.max_sessions is not None and self.max_sessions < 1:
            raise ValueError(f"HDDPrepareConfig.max_sessions (--max-sessions) is a number of "
                             f"sessions >= 1, got {self.max_sessions}; leave it out to take "
                             "all")


@dataclass
class PrepareSummary:
    """What a run did."""

    made: list[str] = field(default_factory=list)  # sessions processed by this run
    resumed: list[str] = field(default_factory=list)  # sessions finished before, skipped
    failed: list[str] = field(default_factory=list)  # sessions that could not be used
    clips: int = 0  # clips of this shard's finished sessions
    matches: dict[str, int] = field(default_factory=dict)  # MatchCounts over them
    unused: list[Unused] = field(default_factory=list)  # everything not used, with reasons
    manifest: Path | None = None


def plan_sessions(root: str | os.PathLike[str], cfg: HDDPrepareConfig) -> list[tuple[str, str]]:
    """``[(session, split)]``: train, val, test sessions, each in split-file order."""
    split = read_split(Path(root), cfg.layout)
    train = list(split["train"])
    n_val = min(cfg.val_sessions, max(len(train) - 1, 0))
    chosen = set(np.random.default_rng(cfg.split_seed).permutation(len(train))[:n_val].tolist())
    parts = {"train": [s for i, s in enumerate(train) if i not in chosen],
             "val": [s for i, s in enumerate(train) if i in chosen], "test": list(split["test"])}
    out: list[tuple[str, str]] = []
    for name in ("train", "val", "test"):
        ids = parts[name][: cfg.max_sessions] if cfg.max_sessions is not None else parts[name]
        out.extend((s, name) for s in ids)
    return out


def settings_of(cfg: HDDPrepareConfig, models: dict[str, Any]) -> dict[str, Any]:
    """The settings that decide the output (devices and batch sizes left out)."""
    front = dataclasses.asdict(cfg.front)
    for part in ("detector", "depth"):
        front[part].pop("device", None)
        front[part].pop("batch_size", None)
    return {"profile": cfg.profile, "front": front, "match": dataclasses.asdict(cfg.match),
            "hdd": settings_record(cfg.layout, cfg.labels), "val_sessions": cfg.val_sessions,
            "split_seed": cfg.split_seed, "grid_clips": cfg.grid_clips,
            "max_seconds": cfg.max_seconds, "max_sessions": cfg.max_sessions,
            "models": models}


def _check_dataset_json(out: Path, settings: dict[str, Any]) -> None:
    """Write ``dataset.json``, or check that an existing one has the same settings."""
    path = out / "dataset.json"
    info = {"format": "raist-hdd", "format_version": DATASET_FORMAT_VERSION, "source": "hdd",
            "settings": settings}
    if path.is_file():
        try:
            old = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
            raise ValueError(f"{path} is damaged ({err}); delete it to start the folder "
                             "again") from None
        before = old.get("settings", {}) if isinstance(old, dict) else {}
        changed = _differences(before, json.loads(json.dumps(settings)))
        if changed:
            raise ValueError(f"--out {out} was made with other settings ({', '.join(changed)});"
                             " use the same flags to resume it, or another --out")
        return
    write_json(path, info)


def _differences(a: Any, b: Any, prefix: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            out.extend(_differences(a.get(k), b.get(k), f"{prefix}{k}."))
        return out
    return [] if a == b else [prefix.rstrip(".")]


def manifest_row(clip: Clip, split: str, index: int) -> dict[str, Any]:
    """One manifest line of an HDD clip (keys of docs/dataset.md plus the HDD ones)."""
    lab = clip.labels
    assert lab is not None
    stim = STIMULI[int(lab.stimulus[lab.key_frame])]
    classes = Counter(CATEGORIES[int(c)] for c in clip.tracks.category)
    boxes = clip.meta.get("risk_box_track_ids", [])
    return {"clip_id": clip.clip_id, "index": index, "path": f"clips/{clip.clip_id}.npz",
            "split": split, "source": "hdd", "session": clip.meta["session"],
            "kind": clip.meta["kind"], "cause": lab.cause, "goal": lab.goal,
            "stop": stim != "go", "stimulus": stim, "num_agents": clip.num_agents,
            "num_frames": clip.num_frames, "classes": dict(sorted(classes.items())),
            "risk_ids": list(lab.risk_ids), "risk_groups": [],
            "risk_boxes": len(boxes), "risk_boxes_matched": sum(t is not None for t in boxes),
            "start_time": clip.meta.get("start_time"), "end_time": clip.meta.get("end_time")}


def _record_path(out: Path, session: str) -> Path:
    return out / "sessions" / f"{session}.json"


def _read_record(path: Path) -> dict[str, Any] | None:
    try:
        rec = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None  # damaged: the session is made again
    return rec if isinstance(rec, dict) and isinstance(rec.get("rows"), list) else None


def prepare_dataset(
    root: str | os.PathLike[str],
    out: str | os.PathLike[str],
    cfg: HDDPrepareConfig,
    make_front: Callable[[], FrontEnd],
    *,
    models: dict[str, Any] | None = None,
    shard: tuple[int, int] = (0, 1),
    detections: str | os.PathLike[str] | None = None,
    intrinsics_file: str | os.PathLike[str] | None = None,
    progress: bool = True,
) -> PrepareSummary:
    """Turn the sessions of an HDD copy into a clip dataset (see the module docstring).

    Args:
        root: the HDD root folder.
        out: the dataset folder (created; resumed when it exists).
        cfg: what to make.
        make_front: builds the detector, tracker and depth source; called once, and only when
            a session needs them (a finished folder needs no weights).
        models: what the models are (names, weights paths), recorded in ``dataset.json``.
        shard: ``(i, n)``: make the sessions at positions ``i, i + n, ...`` of the plan.
        detections: a folder of per-session detection csv files (``<session>.csv``,
            ``raist.perception.detect.read_detections_csv``) used instead of the detector.
        intrinsics_file: K of the camera images (default: from ``cfg.front.video.hfov_deg``).
        progress: show progress bars.

    Raises:
        HDDFormatError: unreadable split files or risk lists.
        ValueError: a folder made with other settings, or a bad shard.
    """
    i, n = shard
    if not (n >= 1 and 0 <= i < n):
        raise ValueError(f"--shard expected i/n with 0 <= i < n, got {i}/{n}")
    root, out = Path(root), Path(out)
    summary = PrepareSummary()
    plan = plan_sessions(root, cfg)
    risk = _risk_by_session(root, cfg, {s for s, _ in plan}, summary.unused)
    _check_dataset_json(out, settings_of(cfg, models or {}))
    front: FrontEnd | None = None
    mine = [(k, s, split) for k, (s, split) in enumerate(plan) if k % n == i]
    records: dict[str, dict[str, Any]] = {}
    bar = tqdm(mine, desc="sessions", unit="session", disable=not progress)
    for k, session, split in bar:
        bar.set_postfix_str(session)
        done = _read_record(_record_path(out, session))
        if done is not None:
            records[session] = done
            summary.resumed.append(session)
            continue
        if front is None:
            front = make_front()
        det = None if detections is None else Path(detections) / f"{session}.csv"
        try:
            result = prepare_session(
                root, session, cfg.front, front, risk=risk.get(session, []), match=cfg.match,
                grid=cfg.grid_clips, max_seconds=cfg.max_seconds, detections=det,
                intrinsics_file=intrinsics_file, layout=cfg.layout, label_map=cfg.labels,
                progress=False)
        except (HDDFormatError, PerceptionError, FileNotFoundError, ValueError) as err:
            summary.failed.append(session)
            summary.unused.append(Unused("session", session, str(err)))
            continue
        rows = []
        for j, clip in enumerate(result.clips):
            save_clip(clip, out / "clips" / f"{clip.clip_id}.npz")
            rows.append(manifest_row(clip, split, k * INDEX_STRIDE + j))
        records[session] = {"session": session, "split": split, "rows": rows,
                            "matches": result.matches.compute(),
                            "unused": [dataclasses.asdict(u) for u in result.unused]}
        write_json(_record_path(out, session), records[session])
        summary.made.append(session)
    _finish(out, shard, [s for _, s, _ in mine], records, summary)
    return summary


def _risk_by_session(root: Path, cfg: HDDPrepareConfig, planned: set[str],
                     unused: list[Unused]) -> dict[str, list[RiskObjectSample]]:
    folder = root / cfg.layout.risk_dir
    if not folder.is_dir():
        unused.append(Unused("risk lists", str(folder), "folder missing: no clip has risk ids,"
                             " so Table I cannot be made (HDDLayout.risk_dir names it)"))
        return {}
    out: dict[str, list[RiskObjectSample]] = {}
    for samples in read_risk_lists(folder, cfg.labels).values():
        for s in samples:
            if s.session in planned:
                out.setdefault(s.session, []).append(s)
            else:
                unused.append(Unused("risk sample", f"{s.session} {s.clip} {s.frame} {s.cause}",
                                     "its session is in no split that was read (split files,"
                                     " --quick)"))
    return out


def _finish(out: Path, shard: tuple[int, int], mine: list[str],
            records: dict[str, dict[str, Any]], summary: PrepareSummary) -> None:
    """Write the shard's manifest, the splits over every finished session, the report."""
    rows = [r for s in mine if s in records for r in records[s]["rows"]]
    path = out / manifest_name(shard)
    with atomic_write(path, "w") as handle:
        handle.write("".join(json.dumps(r, sort_keys=True) + "\n" for r in rows))
    summary.manifest, summary.clips = path, len(rows)
    splits: dict[str, list[str]] = {"train": [], "val": [], "test": []}
    every = {p.stem: _read_record(p) for p in sorted((out / "sessions").glob("*.json"))}
    every.update(records)
    for rec in sorted((r for r in every.values() if r), key=lambda r: r["rows"][0]["index"]
                      if r["rows"] else 0):
        for r in rec["rows"]:
            splits.setdefault(r["split"], []).append(r["clip_id"])
    write_json(out / "splits.json", splits)
    totals = Counter({k: 0 for k in ("boxes", "matched", "missed", *MISS_REASONS)})
    for s in mine:
        if s in records:
            totals.update(records[s].get("matches", {}))
            summary.unused.extend(Unused(**u) for u in records[s].get("unused", []))
    summary.matches = dict(totals)
    name = "report.json" if shard[1] == 1 else f"report.shard-{shard[0]}-of-{shard[1]}.json"
    write_json(out / name, {"made": summary.made, "resumed": summary.resumed,
                            "failed": summary.failed, "clips": summary.clips,
                            "matches": summary.matches,
                            "unused": [dataclasses.asdict(u) for u in summary.unused]})
