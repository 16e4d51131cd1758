"""The benchmark's predictions: every run names a risk object on every validation and test clip.

Each run identifies at delta = 0, so that every clip with agents fires and names one (the
Table I rule); the thresholds are chosen afterwards on the validation predictions and applied
to the test ones (``raist.risk.threshold``), without running a network again. The files are
``OUT/predictions/<run>.<split>.jsonl``, with ``method`` = the run's name (``raist/s1``); a run
whose files exist, newer than its model and made on the clips the dataset holds now (its
record in ``timings.json`` keeps a digest of each split's clip ids), is not identified again.

How each method runs, from its registry entry (``raist.methods.METHODS``):

- a network: its ``best.pt`` (``raist.train.checkpoint.load_method``), on
  ``BenchmarkConfig.identify_device``; several runs at once (``BenchmarkConfig.parallel``),
  each in a process with one torch thread that loads the clips once and keeps them for its
  next runs (here, one after the other, for a split too small to repay a process's start);
- a method with ``fit``: fitted here on the training and validation clips (its training time);
- an untrained method: its ``identify`` with the run's seed.

Identification time per clip is the wall time of the method's identification of the test
split (no loading) over its clips, with one torch thread.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from tqdm import tqdm

from raist.bench.config import BenchmarkConfig, Run
from raist.bench.timings import Timings
from raist.bench.train import BenchmarkError, run_dir
from raist.config import RiskConfig
from raist.data.clip import Clip
from raist.risk.predictions import RiskPrediction, write_predictions

#: The splits every run predicts: validation (thresholds) and test (the table).
SPLITS: tuple[str, ...] = ("val", "test")

#: Fewest clips per network (val + test) for which identification runs in worker processes: a
#: worker's start (imports, loading the clips) costs seconds, which only a longer run repays.
MIN_CLIPS_FOR_PROCESSES = 200


def prediction_path(out: Path, run: Run, split: str) -> Path:
    """Where ``run``'s predictions of ``split`` are written."""
    return out / "predictions" / f"{run.stem}.{split}.jsonl"


@dataclass(frozen=True)
class _NetworkJob:
    """What a process needs to identify with one trained network (picklable)."""

    name: str  # the run's name, written as the predictions' method
    model: str  # its best.pt
    outputs: tuple[tuple[str, str], ...]  # (split, predictions file)
    data: str  # the dataset folder
    device: str  # torch device of identification
    groups: bool  # RAIST's risk groups


#: Clips of a process, by (dataset, split, feature settings), kept for its next jobs.
_CLIPS: dict[tuple[str, str, str], list[Clip]] = {}


def _features_key(settings: Any) -> str:
    return json.dumps(settings, sort_keys=True)


def _clips(data: str, split: str, record: dict[str, Any]) -> list[Clip]:
    """The clips of ``split`` with the features the network was trained on (kept)."""
    key = (data, split, _features_key(record.get("features")))
    if key not in _CLIPS:
        from raist.data.store import ClipStore
        from raist.features.dataset import default_cache_dir, load_with_features
        from raist.risk.identify import feature_extractor_for

        store = ClipStore(data)
        extractor = feature_extractor_for(record, default_cache_dir(data))
        _CLIPS[key] = load_with_features(store, store.ids(split), extractor, progress=False)
    return _CLIPS[key]


def _timed(identify: Callable[[Sequence[Clip]], list[RiskPrediction]], clips: Sequence[Clip],
           name: str, path: str | Path, split: str, timing: dict[str, float]) -> None:
    start = time.perf_counter()
    preds = identify(clips)
    timing[f"{split}_s"] = time.perf_counter() - start
    timing[f"{split}_clips"] = len(clips)
    write_predictions(path, [dataclasses.replace(p, method=name) for p in preds])


def _identify_network(job: _NetworkJob) -> dict[str, float]:
    """Identify every split of ``job`` (in this process); return its timing record."""
    from raist.methods import identify
    from raist.risk.identify import IdentifyError
    from raist.train.checkpoint import load_method

    method, model, record = load_method(job.model)
    model = model.to(job.device)
    config = RiskConfig(delta=0.0, groups=job.groups)
    timing: dict[str, float] = {}
    for split, path in job.outputs:
        try:
            clips = _clips(job.data, split, record)
        except IdentifyError as err:
            raise BenchmarkError(f"run {job.name} ({job.model}): {err}") from None
        _timed(lambda c: identify(method, model, c, config), clips, job.name, path, split,
               timing)
    return timing


def _run_here(run: Run, out: Path, splits: dict[str, list[Clip]],
              timings: Timings) -> dict[str, float]:
    """Fit (for a method with ``fit``) and identify with a method that has no network."""
    from raist.methods import get_method

    spec = get_method(run.row.method)
    model = None
    if spec.fit is not None:
        start = time.perf_counter()
        model = spec.fit(splits["train"], splits["val"])
        timings.add_fit(run.stem, time.perf_counter() - start)
    seed = 0 if run.seed is None else run.seed
    config = RiskConfig(delta=0.0)
    timing: dict[str, float] = {}
    for split in SPLITS:
        _timed(lambda c: spec.identify(model, c, config=config, seed=seed), splits[split],
               run.name, prediction_path(out, run, split), split, timing)
    return timing


def _init_worker() -> None:
    torch.set_num_threads(1)


@contextmanager
def _one_thread() -> Iterator[None]:
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def is_predicted(out: Path, run: Run, timings: Timings, groups: bool,
                 clips: dict[str, str] | None = None) -> bool:
    """Whether ``run``'s predictions are complete, made with ``groups``, newer than its model.

    With ``clips`` (``raist.bench.train.split_digests``), also made on those clips: a method
    fitted here read the training split, every method predicted val and test.
    """
    paths = [prediction_path(out, run, s) for s in SPLITS]
    if not timings.identified(run.name) or not all(p.is_file() for p in paths):
        return False
    record = timings.data["identify"][run.name]
    if record.get("groups", groups) != groups:
        return False
    if clips is not None and record.get("clips", clips) != clips:
        return False
    model = run_dir(out, run) / "best.pt"
    return not model.is_file() or model.stat().st_mtime <= min(p.stat().st_mtime for p in paths)


def predict_runs(
    cfg: BenchmarkConfig,
    data: Path,
    out: Path,
    runs: Sequence[Run],
    splits: dict[str, list[Clip]],
    timings: Timings,
    log: Callable[[str], None],
    clips: dict[str, str] | None = None,
) -> None:
    """Write the validation and test predictions of every run (see the module docstring).

    ``splits`` holds the train, val and test clips with the benchmark's features; they are
    this process's clips for the networks trained on those features. ``clips``: their
    ``split_digests``, kept in each run's identification record (None: not kept).
    """
    from raist.bench.config import feature_config
    from raist.methods import get_method

    todo = [run for run in runs if not is_predicted(out, run, timings, cfg.groups, clips)]
    if len(todo) < len(runs):
        log(f"   {len(runs) - len(todo)} of {len(runs)} runs already identified, not again")
    if not todo:
        return
    (out / "predictions").mkdir(parents=True, exist_ok=True)
    features = _features_key(feature_config(cfg).as_dict())
    for split in SPLITS:  # the networks trained on these features reuse the loaded clips
        _CLIPS[(str(data), split, features)] = splits[split]
    per_run = sum(len(splits[s]) for s in SPLITS)
    networks = [run for run in todo if get_method(run.row.method).network is not None]
    try:
        _predict(cfg, data, out, todo, networks, splits, timings, per_run,
                 {} if clips is None else {"clips": clips})
    finally:
        _CLIPS.clear()


def _predict(cfg: BenchmarkConfig, data: Path, out: Path, todo: Sequence[Run],
             networks: Sequence[Run], splits: dict[str, list[Clip]], timings: Timings,
             per_run: int, record: dict[str, Any]) -> None:
    """``predict_runs``' work: the runs without a network here, then the networks.

    ``record`` is added to each run's identification record.
    """
    with tqdm(total=per_run * len(todo), desc="identify", unit="clip",
              dynamic_ncols=True) as bar, _one_thread():
        for run in todo:
            if run not in networks:
                timings.add_identification(run.name, {**_run_here(run, out, splits, timings),
                                                      **record})
                bar.update(per_run)
        jobs = [_NetworkJob(run.name, str(run_dir(out, run) / "best.pt"),
                            tuple((s, str(prediction_path(out, run, s))) for s in SPLITS),
                            str(data), cfg.identify_device, cfg.groups) for run in networks]
        processes = cfg.parallel if per_run >= MIN_CLIPS_FOR_PROCESSES else 1
        for job, timing in _identify_all(jobs, processes):
            timings.add_identification(job.name, {**timing, "groups": job.groups, **record})
            bar.update(per_run)


def _identify_all(jobs: Sequence[_NetworkJob],
                  parallel: int) -> Iterator[tuple[_NetworkJob, dict[str, float]]]:
    """Each job's timing as it finishes: in worker processes, or here for one at a time."""
    if parallel <= 1 or len(jobs) <= 1:
        for job in jobs:
            yield job, _identify_network(job)
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    context = multiprocessing.get_context("spawn")  # no forked torch state
    with ProcessPoolExecutor(max_workers=min(parallel, len(jobs)), mp_context=context,
                             initializer=_init_worker) as pool:
        futures = {pool.submit(_identify_network, job): job for job in jobs}
        for future in as_completed(futures):
            yield futures[future], future.result()
