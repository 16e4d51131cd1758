"""The benchmark's trainings: one ``raist train`` process per network run, several at once.

Each run trains in its own process (``python -m raist train``), so ``--strategy ddp`` can
launch its own processes as it does from the command line, with one torch thread
(``OMP_NUM_THREADS=1``): two small graph networks side by side on 2 cores finish sooner than
one after the other with two threads each (docs/benchmarks.md). A run is its folder
``OUT/<run>`` (``OUT/raist-s1``, ``OUT/li2020-s2``):

- with ``best.pt`` it is finished and not trained again; ``bench.json`` there holds the flags
  it was trained with and a digest of the ids of the training and validation clips, and a
  rerun that would train it with other flags (placement aside: ``--accelerator``,
  ``--devices``, ``--strategy``) or on other clips (a dataset grown by a larger ``--clips``,
  another ``--data``) stops and says so, rather than mixing budgets or datasets in one table;
- without it, ``raist train`` resumes from ``checkpoints/last.ckpt`` where an interrupted
  session left one.

The process's output goes to ``OUT/<run>/train.log``; the wall time of each finished
process is added to ``timings.json`` (``train_s``).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from tqdm import tqdm

import raist
from raist.bench.config import BenchmarkConfig, Run, train_flags, what_it_trains
from raist.bench.timings import Timings
from raist.io import digest_ids, read_json_object, write_json

#: Seconds between redraws of the training bar when no epoch ended (its elapsed time).
REFRESH_S = 10.0


def plural(n: int, word: str) -> str:
    """``1 network``, ``2 networks``."""
    return f"{n} {word}{'' if n == 1 else 's'}"


class BenchmarkError(Exception):
    """A failure of the benchmark the user can act on (a run that failed, mixed settings)."""


def run_dir(out: Path, run: Run) -> Path:
    """The training run folder of ``run``: ``OUT/<run>`` (``OUT/raist-s1``)."""
    return out / run.stem


def split_digests(data: Path) -> dict[str, str]:
    """A digest of the set of clip ids of each split of dataset ``data`` (train, val, test)."""
    from raist.data.store import ClipStore

    store = ClipStore(data)
    return {split: digest_ids(sorted(store.ids(split))) for split in ("train", "val", "test")}


def train_command(cfg: BenchmarkConfig, data: Path, out: Path, run: Run) -> list[str]:
    """The command line that trains ``run`` (``python -m raist train ...``)."""
    return [sys.executable, "-m", "raist", "train", "--data", str(data), "--out",
            str(run_dir(out, run)), *train_flags(cfg, run)]


def _environment() -> dict[str, str]:
    """One torch thread, and this process's raist first on the path of the child."""
    src = str(Path(raist.__file__).resolve().parents[1])
    path = os.environ.get("PYTHONPATH", "")
    return {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
            "PYTHONPATH": src + (os.pathsep + path if path else "")}


def _check_finished(folder: Path, flags: list[str], clips: dict[str, str] | None = None) -> None:
    """Refuse a finished run trained with other flags or on other clips.

    Other flags than ``flags`` (placement aside), other training or validation clips than
    ``clips`` (``split_digests``; None: unchecked).
    """
    record = folder / "bench.json"
    if not record.is_file():
        return  # trained by hand: taken as it is
    try:
        written = read_json_object(record, "delete it to take the run as it is, unchecked, or "
                                   "delete the folder to train it again")
    except ValueError as err:
        raise BenchmarkError(str(err)) from None
    made = written.get("flags", [])
    before = written.get("clips")  # a record from before the digests: unchecked
    if clips is not None and before is not None:
        changed = [s for s in ("train", "val") if before.get(s) != clips[s]]
        if changed:
            raise BenchmarkError(
                f"{folder} was trained on other {' and '.join(changed)} clips than the dataset "
                "holds now (it grew or was replaced since); use another --out to train on "
                "these clips, delete the folder to train it again, or give the --data and "
                "--clips it was made with")
    old, new = _options(what_it_trains(made)), _options(what_it_trains(flags))
    if old != new:
        diff = [f for f in new if f not in old] + [f"(was {f})" for f in old if f not in new]
        raise BenchmarkError(
            f"{folder} was trained with other flags than this benchmark asks: {', '.join(diff)}; "
            "rerun with the settings it was made with, or use another --out (or delete the "
            "folder) to train it again")


def _options(flags: list[str]) -> list[str]:
    """``["--epochs", "2", "--no-context"]`` -> ``["--epochs 2", "--no-context"]``."""
    out: list[str] = []
    for token in flags:
        if out and not token.startswith("--") and out[-1].startswith("--") and " " not in out[-1]:
            out[-1] += f" {token}"
        else:
            out.append(token)
    return out


def _epochs_done(folder: Path) -> int:
    """Epochs whose validation the run has logged, over all its sessions."""
    from raist.viz.plots import fit_logs, read_epoch_metrics

    logs = fit_logs(folder)
    if not logs:
        return 0
    try:
        metrics = read_epoch_metrics(logs)
    except (OSError, ValueError):  # a line being written
        return 0
    return len(metrics.get("val/loss", {}))


@dataclass
class _Training:
    run: Run
    process: subprocess.Popen[bytes]
    log: IO[bytes]
    start: float


def train_runs(
    cfg: BenchmarkConfig,
    data: Path,
    out: Path,
    runs: Sequence[Run],
    timings: Timings,
    log: Callable[[str], None],
    clips: dict[str, str] | None = None,
) -> None:
    """Train every unfinished run, ``cfg.parallel`` at a time, with one progress bar of epochs.

    ``clips``: the dataset's ``split_digests``, recorded in each run's ``bench.json`` and
    compared with a finished run's (None: neither).

    Raises:
        BenchmarkError: a finished run was trained with other flags or clips, or a training
            failed (the others still running finish first; the message names each log).
    """
    todo = []
    for run in runs:
        folder = run_dir(out, run)
        if (folder / "best.pt").is_file():
            _check_finished(folder, train_flags(cfg, run), clips)
        else:
            todo.append(run)
    if len(todo) < len(runs):
        log(f"   {len(runs) - len(todo)} of {len(runs)} networks already trained (best.pt), "
            "not trained again")
    if not todo:
        return
    at_once = min(cfg.parallel, len(todo))
    log(f"   {plural(len(todo), 'network')} to train, {at_once} at a time (one "
        f"torch thread each); logs in {out}/<run>/train.log")
    running: list[_Training] = []
    failed: list[str] = []
    waiting = list(todo)
    env = _environment()
    bar = tqdm(total=len(todo) * cfg.epochs, desc="train", unit="epoch", dynamic_ncols=True)
    finished: set[str] = set()
    shown = time.perf_counter()
    try:
        while waiting or running:
            while waiting and len(running) < max(1, cfg.parallel) and not failed:
                run = waiting.pop(0)
                folder = run_dir(out, run)
                folder.mkdir(parents=True, exist_ok=True)
                if not (folder / "checkpoints" / "last.ckpt").is_file():
                    timings.forget_training(run.stem)  # a deleted run, trained again
                command = train_command(cfg, data, out, run)
                record: dict[str, object] = {"flags": train_flags(cfg, run),
                                             "command": command}
                if clips is not None:
                    record["clips"] = {s: clips[s] for s in ("train", "val")}
                write_json(folder / "bench.json", record)
                handle = (folder / "train.log").open("ab")
                running.append(_Training(run, subprocess.Popen(
                    command, env=env, stdout=handle, stderr=subprocess.STDOUT), handle,
                    time.perf_counter()))
            if failed and not running:
                break
            time.sleep(0.5)
            for job in list(running):
                code = job.process.poll()
                if code is None:
                    continue
                job.log.close()
                running.remove(job)
                if code == 0:
                    timings.add_training(job.run.stem, time.perf_counter() - job.start)
                    finished.add(job.run.stem)
                else:
                    failed.append(f"{job.run.name} (exit status {code}; see "
                                  f"{run_dir(out, job.run) / 'train.log'})")
            done = sum(cfg.epochs if r.stem in finished else
                       min(cfg.epochs, _epochs_done(run_dir(out, r))) for r in todo)
            counted = f"{len(finished)}/{len(todo)} networks"
            # a run logs its last epoch before its process exits: redraw for either
            if (done != bar.n or counted != bar.postfix
                    or time.perf_counter() - shown > REFRESH_S):
                bar.n = done
                bar.set_postfix_str(counted, refresh=False)
                bar.refresh()
                shown = time.perf_counter()
    finally:
        bar.close()
        for job in running:  # interrupted: stop the trainings; they resume from last.ckpt
            job.process.terminate()
            job.process.wait()
            job.log.close()
    if failed:
        raise BenchmarkError("training failed: " + "; ".join(failed))
