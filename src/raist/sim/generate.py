"""``generate_dataset``: make a simulated dataset with worker processes, resumable and shardable.

Clip ``i`` is a pure function of ``(seed, i)``, so a run that was killed resumes by skipping the
clips already in a manifest of the folder (its own or another shard's). A clip's row is
appended as soon as its file is written (workers finish clips out of index order: they work
network by network), and the manifest is rewritten in index order when the run ends, so an
interrupted and resumed run gives the same bytes as an uninterrupted one and a kill loses only
the clips in flight.
"""

from __future__ import annotations

import dataclasses
import json
import os
import selectors
import subprocess
import sys
from collections import Counter
from pathlib import Path
from typing import Any

from tqdm import tqdm

from raist.data.splits import make_splits
from raist.data.store import DATASET_FORMAT_VERSION, manifest_name, read_manifest
from raist.io import write_json, write_text
from raist.sim.config import SimConfig

#: Settings a run may change when it resumes into an existing dataset folder: how it runs and
#: how many clips the dataset will hold (clip ``i`` does not depend on it).
_FREE = ("workers", "shard", "out", "clips")
#: Settings that must match when a run resumes into an existing dataset folder: every other
#: one changes what a clip holds or how the dataset splits.
_FIXED = tuple(f.name for f in dataclasses.fields(SimConfig) if f.name not in _FREE)


class SimulationError(RuntimeError):
    """A run cannot start or a worker failed; the message says why and how to fix it."""


_NOT_A_DATASET = ("it is not the record of a `raist simulate` dataset: use another --out (or "
                  "delete the file if the folder holds no clips)")


def read_dataset_record(info: Path) -> dict[str, Any]:
    """The JSON object of a dataset folder's ``dataset.json``, with its ``config`` object.

    Raises:
        SimulationError: the file cannot be read, is not JSON or holds no ``config`` object.
    """
    try:
        record = json.loads(info.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as err:
        problem = f"cannot be read as JSON ({type(err).__name__})"
    else:
        if isinstance(record, dict) and isinstance(record.get("config"), dict):
            return record
        problem = 'holds no settings (a JSON object with a "config" object)'
    raise SimulationError(f"{info} {problem}; {_NOT_A_DATASET}")


def _check_folder(cfg: SimConfig) -> Path:
    out = Path(cfg.out)
    try:
        (out / "clips").mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise SimulationError(f"cannot create output folder {out}: {err.strerror}; "
                              "choose a writable --out") from err
    if not os.access(out, os.W_OK):
        raise SimulationError(f"output folder {out} is not writable; choose a writable --out")
    info = out / "dataset.json"
    mine = cfg.to_dict()
    if info.is_file():
        # a setting a dataset predates reads as its default
        recorded = read_dataset_record(info)["config"]
        try:
            old = SimConfig.from_dict(recorded).to_dict()
        except (TypeError, ValueError) as err:
            raise SimulationError(f"{info}: its settings cannot be read ({err}); "
                                  f"{_NOT_A_DATASET}") from None
        diff = [k for k in _FIXED if old.get(k) != mine.get(k)]
        if diff:
            raise SimulationError(
                f"{out} holds a dataset made with other settings ({', '.join(diff)} differ: "
                f"{ {k: old.get(k) for k in diff} }); use another --out or the same settings")
    keep = {k: v for k, v in mine.items() if k not in ("workers", "shard", "out")}
    write_json(info, {"format": "raist-sim", "format_version": DATASET_FORMAT_VERSION,
                      "config": keep})
    return out


def _append(path: Path, row: dict[str, Any]) -> None:
    """Append one manifest line with a single write + fsync (a torn last line is ignored)."""
    data = manifest_line(row).encode()
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.write(fd, data)
        os.fsync(fd)
    finally:
        os.close(fd)


def _repair(path: Path) -> None:
    """Drop a torn last line left by a killed run."""
    if not path.is_file():
        return
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        with open(path, "r+b") as handle:
            handle.truncate(data.rfind(b"\n") + 1)


def generate_dataset(cfg: SimConfig, *, progress: bool = True) -> dict[str, Any]:
    """Make (or finish) the clips of ``cfg`` in ``cfg.out``; return a summary.

    Raises:
        ValueError: bad settings (named).
        SimulationError: unwritable folder, mismatching existing dataset, a failed worker.
    """
    cfg.validate()
    out = _check_folder(cfg)
    manifest = out / manifest_name(cfg.shard)
    _repair(manifest)
    # clips in any manifest of the folder are done: a run with other shards (or none) that
    # finishes a dataset makes only the clips no shard made
    done = {int(r["index"]) for r in _all_rows(out)}
    i, n = cfg.shard
    todo = [k for k in range(cfg.clips) if k % n == i and k not in done]
    workers = max(1, min(cfg.workers, len(todo)))
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    src = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = src + os.pathsep + env.get("PYTHONPATH", "")
    procs: list[subprocess.Popen[bytes]] = []
    sel = selectors.DefaultSelector()
    for indices in _partition(cfg, todo, workers) if todo else []:
        job = {"config": cfg.to_dict(), "indices": indices}
        p = subprocess.Popen([sys.executable, "-m", "raist.sim.worker"], stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE, env=env)
        assert p.stdin is not None and p.stdout is not None
        p.stdin.write(json.dumps(job).encode())
        p.stdin.close()
        procs.append(p)
        sel.register(p.stdout, selectors.EVENT_READ, p)
    bar = tqdm(total=len(todo), desc="simulate", unit="clip", disable=not progress)
    buffers: dict[int, bytes] = {}
    try:
        open_streams = len(procs)
        while open_streams:
            for key, _ in sel.select():
                stream = key.fileobj
                chunk = os.read(stream.fileno(), 1 << 16)  # type: ignore[union-attr]
                fd = stream.fileno()  # type: ignore[union-attr]
                if not chunk:
                    sel.unregister(stream)
                    open_streams -= 1
                    continue
                buffers[fd] = buffers.get(fd, b"") + chunk
                *lines, buffers[fd] = buffers[fd].split(b"\n")
                for line in lines:
                    msg = json.loads(line)
                    if not msg["ok"]:
                        raise SimulationError(f"clip {msg['index']} failed: {msg['error']}")
                    _append(manifest, msg["row"])
                    bar.update(1)
        for p in procs:
            if p.wait() != 0:
                raise SimulationError(f"simulation worker exited with status {p.returncode}")
    finally:
        bar.close()
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    _sort_manifest(manifest)
    all_rows = _all_rows(out)
    write_json(out / "splits.json", dataset_splits(cfg, all_rows))
    return summarize(all_rows)


def dataset_splits(cfg: SimConfig, rows: list[dict[str, Any]]) -> dict[str, list[str]]:
    """Splits of a dataset's manifest rows: by the roles of its networks (``network_roles``).

    Settings with fewer than 3 networks per family (tiny test sets) give the networks no
    roles: ``make_splits`` splits them by network, by clip where there are fewer than 3 in all
    (a negative master seed, which numpy's generators refuse, seeds that split by its hash).
    """
    from raist.sim.plan import network_roles, stable_hash

    rows = sorted(unique_rows(rows), key=lambda r: (int(r["index"]), r["clip_id"]))
    if cfg.networks_per_family < 3:
        seed = cfg.seed if cfg.seed >= 0 else stable_hash("splits", cfg.seed)
        return make_splits(rows, test_families=cfg.test_families, val_fraction=cfg.val_fraction,
                           seed=seed)
    return make_splits(rows, roles=network_roles(cfg))


def unique_rows(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The first row of each clip id, in order (a clip listed by two manifests counts once)."""
    seen: dict[str, dict[str, Any]] = {}
    for r in rows:
        seen.setdefault(r["clip_id"], r)
    return list(seen.values())


def manifest_line(row: dict[str, Any]) -> str:
    """One manifest row as its line (keys sorted, so that equal rows are equal lines)."""
    return json.dumps(row, sort_keys=True) + "\n"


def _sort_manifest(path: Path) -> list[dict[str, Any]]:
    """Rewrite the manifest in index order (atomically, only when out of order); its rows."""
    rows = read_manifest(path)
    ordered = sorted(rows, key=lambda r: int(r["index"]))
    if ordered != rows:
        write_text(path, "".join(manifest_line(r) for r in ordered))
    return ordered


def _partition(cfg: SimConfig, todo: list[int], workers: int) -> list[list[int]]:
    """Clip indices per worker, each list in index order.

    Whole networks go to one worker (balanced by clip count), so each worker starts fewer
    simulations and builds fewer renderers.
    """
    from raist.sim.plan import clip_plan

    by_net: dict[tuple[str, int], list[int]] = {}
    for i in todo:
        fam, net_seed, _ = clip_plan(cfg, i)
        by_net.setdefault((fam, net_seed), []).append(i)
    loads: list[list[int]] = [[] for _ in range(workers)]
    for key in sorted(by_net, key=lambda n: (-len(by_net[n]), n)):
        min(loads, key=len).extend(by_net[key])
    return [sorted(part) for part in loads if part]


def _all_rows(out: Path) -> list[dict[str, Any]]:
    """The rows of every manifest of the folder, each clip once."""
    from raist.data.store import all_manifests

    return unique_rows([r for path in all_manifests(out) for r in read_manifest(path)])


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Counts per cause, per template, per agent class, and labelled risk objects."""
    rows = unique_rows(rows)
    classes: Counter[str] = Counter()
    for r in rows:
        classes.update(r.get("classes", {}))
    return {
        "clips": len(rows),
        "stop_clips": sum(1 for r in rows if r["stop"]),
        "per_cause": dict(sorted(Counter(str(r["cause"]) for r in rows).items())),
        "per_template": dict(sorted(Counter(r["scenario"] for r in rows).items())),
        "per_class": dict(sorted(classes.items())),
        "risk_objects": sum(len(r["risk_ids"]) for r in rows),
        "risk_groups": sum(len(r["risk_groups"]) for r in rows),
        "risk_out_of_view": sum(int(r.get("risk_out_of_view", 0)) for r in rows),
        "stop_clips_with_risk": dict(sorted(Counter(
            r["cause"] for r in rows if r["risk_ids"] or r["risk_groups"]).items())),
    }
