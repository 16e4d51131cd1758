"""``raist benchmark`` end to end: data, features, trainings, predictions, the table.

Every stage resumes: the dataset (``raist.sim.generate``), the feature cache, each training
run (``raist.bench.train``), each run's predictions (``raist.bench.predict``); the table is
made again from the predictions each time, which is cheap.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from raist.bench.aggregate import RULES, ensemble_runs, evaluate_benchmark, spread
from raist.bench.config import (
    RAIST_RECIPE,
    BenchmarkConfig,
    Row,
    Run,
    feature_config,
    plan_rows,
    plan_runs,
)
from raist.bench.predict import SPLITS, is_predicted, predict_runs, prediction_path
from raist.bench.report import machine, plot_causes, results_markdown
from raist.bench.timings import Timings
from raist.bench.train import BenchmarkError, plural, run_dir, split_digests, train_runs
from raist.data.clip import Clip
from raist.io import write_json, write_text


def _say(message: str) -> None:
    print(message, flush=True)


def prepare_data(cfg: BenchmarkConfig, out: Path, timings: Timings,
                 log: Callable[[str], None]) -> Path:
    """The dataset folder: ``cfg.data`` as it is, or a preset simulated (resumed) into it.

    Raises:
        BenchmarkError: ``cfg.data`` is not a dataset and no preset is to be simulated there.
    """
    data = Path(cfg.data) if cfg.data is not None else out / "data"
    preset = cfg.preset or (None if cfg.data is not None else cfg.default_preset)
    if preset is None:
        if not (data / "splits.json").is_file():
            raise BenchmarkError(f"--data {data}: no dataset there (no splits.json); give a "
                                 "folder made by raist simulate, or add --preset standard to "
                                 "simulate the benchmark into it")
        return data
    from raist.sim.config import preset_config
    from raist.sim.generate import generate_dataset

    overrides: dict[str, Any] = {"out": str(data), "workers": cfg.sim_workers}
    if cfg.clips is not None:
        overrides["clips"] = cfg.clips
    sim = preset_config(preset, **overrides)
    log(f"== simulate the {preset} preset ({sim.clips} clips) into {data}")
    start = time.perf_counter()
    generate_dataset(sim, progress=True)
    timings.stage("simulate_s", time.perf_counter() - start)
    return data


def load_splits(cfg: BenchmarkConfig, data: Path, timings: Timings, *,
                features: bool) -> tuple[dict[str, list[Clip]], dict[str, int]]:
    """The clips of the benchmark, and the size of every split.

    With ``features``: the train, val and test clips with the benchmark's features (extracted
    once into the dataset's cache, which every training reads). Without (nothing left to train
    or identify): the val and test clips alone, their labels and tracks, for the table.

    Raises:
        BenchmarkError: a split without clips.
    """
    from tqdm import tqdm

    from raist.data.store import ClipStore
    from raist.features.cache import build_extractor
    from raist.features.dataset import default_cache_dir, load_with_features

    store = ClipStore(data)
    ids = {name: store.ids(name) for name in ("train", "val", "test")}
    empty = [name for name, v in ids.items() if not v]
    if empty:
        raise BenchmarkError(f"--data {data}: split(s) {empty} hold no clips; the benchmark "
                             "trains on train, chooses on val and reports test")
    shared_clips, shared_roads = store.split_leaks()
    if shared_clips:
        raise BenchmarkError(f"--data {data}: the splits are not apart: "
                             f"{'; '.join(shared_clips)}; a clip belongs to one split: "
                             "remake the splits (raist simulate, "
                             "benchmarks/add_training_clips.py) or give another dataset")
    if shared_roads:
        _say(f"   note: {shared_roads[0]}; its test scores are not those of roads never seen")
    sizes = {name: len(v) for name, v in ids.items()}
    if not features:
        wanted = {name: ids[name] for name in SPLITS}
        with tqdm(total=sum(len(v) for v in wanted.values()), desc="clips", unit="clip",
                  dynamic_ncols=True) as bar:
            return {name: [store.load(i, images=False) for i in bar_over(bar, v)]
                    for name, v in wanted.items()}, sizes
    extractor = build_extractor(feature_config(cfg), default_cache_dir(data), progress=False)
    start = time.perf_counter()
    with tqdm(total=sum(sizes.values()), desc="features", unit="clip",
              dynamic_ncols=True) as bar, feature_threads(cfg.parallel):
        splits = {name: load_with_features(store, v, extractor, bar=bar)
                  for name, v in ids.items()}
    if extractor.computed:
        timings.stage("features_s", time.perf_counter() - start)
    return splits, sizes


@contextmanager
def feature_threads(parallel: int) -> Iterator[int]:
    """Torch threads for the feature stage: at least ``parallel``, the cores the trainings get.

    The features are extracted in this one process before any training starts, so it may use
    the cores that ``--parallel`` trainings share later. Under ``OMP_NUM_THREADS=1`` (one
    thread per process, for trainings side by side) it would otherwise use one of them: on 2
    cores the MobileNetV2 features run 1.8x faster with 2 threads (``docs/benchmarks.md``).
    The previous number of threads is restored after.

    Yields:
        The number of threads in use.
    """
    import torch

    before = torch.get_num_threads()
    threads = max(before, int(parallel))
    torch.set_num_threads(threads)
    try:
        yield threads
    finally:
        torch.set_num_threads(before)


def bar_over(bar: Any, items: list[str]) -> Iterator[str]:
    """``items``, advancing ``bar`` by one for each."""
    for item in items:
        yield item
        bar.update()


def _timing(runs: list[Run], out: Path, timings: Timings,
            aggregate: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Per aggregate row: training seconds and identification ms per clip, over its runs."""
    from raist.methods import get_method

    out_rows: dict[str, dict[str, Any]] = {}
    for key, a in aggregate.items():
        mine = [r for r in runs if r.row.name == a["row"]]
        source = mine[0].row.ensemble_of
        if source is not None:  # an ensemble: what its members cost together
            mine = [r for r in runs if r.row.name in source and r.seed is not None]
        network = get_method(mine[0].row.method).network is not None
        trained = [timings.training_seconds(r.stem, run_dir(out, r) if network else None)
                   for r in mine]
        ident = [timings.data["identify"].get(r.name, {}) for r in mine]
        ms = [1000.0 * t["test_s"] / t["test_clips"] if t.get("test_clips") else None
              for t in ident]
        if source is not None:
            trained = [None if None in trained else sum(t for t in trained if t is not None)]
            ms = [None if None in ms else sum(t for t in ms if t is not None)]
        out_rows[key] = {"train_s": spread(trained), "identify_ms": spread(ms)}
    return out_rows


def _settings(cfg: BenchmarkConfig, split_sizes: dict[str, int], rows: list[Row]) -> str:
    sizes = ", ".join(f"{k} {n}" for k, n in split_sizes.items())
    averaging = ("the best checkpoint by " + cfg.monitor if cfg.average_from is None
                 else f"weights averaged from epoch {cfg.average_from}")
    return (f"Clips: {sizes}. {cfg.seeds} seed(s) per learned method. Every network: "
            f"{plural(cfg.epochs, 'epoch')}, batches of {cfg.batch_size}, "
            f"D = {cfg.hidden_dim}, dropout "
            f"{cfg.dropout:g}, Adam lr {cfg.learning_rate:g} with weight decay "
            f"{cfg.weight_decay:g}, {averaging}; features of the `{cfg.backbone}` backbone "
            f"(weights: {feature_config(cfg).weights or 'none'}, seed {cfg.feature_seed}), "
            "static-scene context "
            f"{'on' if cfg.context else 'off'}."
            + (f" RAIST's recipe: `{' '.join(RAIST_RECIPE)}`."
               if any(r.method == "raist" and r.recipe is None for r in rows) else ""))


def run_benchmark(cfg: BenchmarkConfig, *,
                  log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Run the whole benchmark into ``cfg.out`` (see the module docstring).

    Returns:
        The results (``OUT/results.json``): ``evaluate_predictions``' schema of the test split
        with one entry per run and rule, plus ``aggregate``, ``comparisons``, ``thresholds``,
        ``validation``, ``timing`` and ``timings`` (see ``raist.bench.aggregate``).

    Raises:
        ValueError: unknown methods or ablations, bad settings.
        BenchmarkError: no dataset, a failed training, a run trained with other settings.
    """
    from raist.risk.predictions import read_predictions

    log = log or _say
    out = Path(cfg.out)
    rows, notes = plan_rows(cfg)
    runs = plan_runs(rows, cfg.seeds)
    out.mkdir(parents=True, exist_ok=True)
    timings = Timings(out / "timings.json")
    data = prepare_data(cfg, out, timings, log)

    from raist.methods import get_method

    networks = [r for r in runs if get_method(r.row.method).network is not None]
    if cfg.report_only:
        untrained = [r for r in networks if not (run_dir(out, r) / "best.pt").is_file()]
        if untrained:
            notes.append(f"{plural(len(untrained), 'network run')} without a trained model "
                         f"left out (`--report-only`): {', '.join(r.name for r in untrained)}.")
        runs = [r for r in runs if r not in untrained]
        networks = [r for r in networks if r not in untrained]
    to_train = [r for r in networks if not (run_dir(out, r) / "best.pt").is_file()]
    clips = split_digests(data)
    to_predict = [r for r in runs if not is_predicted(out, r, timings, cfg.groups, clips)]
    log(f"== features ({cfg.backbone}{' + context' if cfg.context else ''}), once for all"
        if to_train or to_predict else "== clips (every run trained and identified)")
    splits, sizes = load_splits(cfg, data, timings, features=bool(to_train or to_predict))
    log("   clips: " + ", ".join(f"{k} {n}" for k, n in sizes.items()))

    log(f"== train {plural(len(networks), 'network')} ({plural(cfg.epochs, 'epoch')} each)")
    train_runs(cfg, data, out, networks, timings, log, clips)

    log(f"== identify val and test with {plural(len(runs), 'run')}")
    predict_runs(cfg, data, out, runs, splits, timings, log, clips)

    log("== thresholds on val, evaluate test")
    predictions = {s: {r.name: read_predictions(prediction_path(out, r, s)) for r in runs}
                   for s in SPLITS}
    leads = cfg.compare
    if cfg.ensembles or cfg.joint_ensembles:
        rows, runs, predictions = ensemble_runs(rows, runs, {s: splits[s] for s in SPLITS},
                                                predictions, per_row=cfg.ensembles,
                                                joint=cfg.joint_ensembles)
        leads += tuple(r.name for r in rows if r.ensemble_of is not None
                       and len(r.ensemble_of) == 1 and r.ensemble_of[0] in cfg.compare
                       and r.name not in leads)
    results = evaluate_benchmark(rows, runs, {s: splits[s] for s in SPLITS}, predictions,
                                 resamples=cfg.resamples, seed=cfg.bootstrap_seed,
                                 leads=leads, max_false_alarm=cfg.max_false_alarm)
    results["timing"] = _timing(runs, out, timings, results["aggregate"])
    results["timings"] = timings.data
    results["rules"] = RULES
    plots = plot_causes(results, out)
    info = {"command": cfg.command, "machine": machine(), "data": str(data),
            "settings": _settings(cfg, sizes, rows), "notes": notes, "plots": plots}
    write_json(out / "results.json", results)
    write_text(out / "results.md", results_markdown(results, info))
    log(f"results in {out}: results.md, results.json, {', '.join(plots)}; predictions/, "
        "timings.json, a folder per training run")
    return results
