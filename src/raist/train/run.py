"""``raist train``: features for a dataset's splits, Lightning fit, best model file, loss curves."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import lightning as L
import torch
from torch.utils.data import Dataset

from raist.config import TrainConfig
from raist.data.clip import Clip
from raist.io import digest_ids, read_json_object, write_json
from raist.methods import method_of_config
from raist.train.averaging import WeightAveraging, averaged_network
from raist.train.checkpoint import atomic_checkpoint_io, save_model
from raist.train.guards import FiniteWeights
from raist.train.mirror import MirrorDataset
from raist.train.module import (
    ClipDataModule,
    CounterfactualDataset,
    HiddenFramesDataset,
    TrainingEpochs,
    ValidationRiskIdentification,
    class_weights,
    module_from_configs,
)
from raist.train.progress import EpochReporter, FitEvent
from raist.train.quiet import leafspec_deprecation_off, lightning_info_off, resume_warning_off

log = logging.getLogger(__name__)


@dataclasses.dataclass
class TrainResult:
    """What a training run left behind."""

    best_model: Path  # best.pt: config + weights + record
    best_checkpoint: Path  # the Lightning checkpoint with the best value of ``monitor``
    monitor: str  # the validation metric that picked best_checkpoint (TrainConfig.monitor)
    best_monitor: float  # its value there (a loss, or a mAcc in percent)
    epochs_run: int
    seconds: float
    clips_per_second: float  # training throughput (train clips x epochs this fit trained /
    # fit time; 0 for a resumed run that had no epoch left)

    @property
    def best_val_loss(self) -> float:
        """The former name of ``best_monitor``, which is a loss only when ``monitor`` is one."""
        return self.best_monitor


def _devices(value: str) -> Any:
    if value == "auto":
        return "auto"
    if "," in value:
        return [int(v) for v in value.split(",") if v]
    return int(value)


def _choose_delta(
    weights: dict[str, torch.Tensor], config: Any, val_clips: Sequence[Clip]
) -> dict[str, float]:
    """Stop thresholds chosen on validation, for the best F1 and for the best mean mAcc.

    ``delta`` (best F1) is what ``raist identify`` uses by default; ``delta_macc`` is the one
    for the paper's Table I metric. ``config``'s type names the method (``raist.methods``).
    """
    from raist.config import RiskConfig
    from raist.methods import build_network, identify, method_of_config
    from raist.risk.threshold import choose_delta

    method = method_of_config(config)
    model = build_network(method, config)
    model.load_state_dict(weights)
    preds = identify(method, model.eval(), val_clips, RiskConfig(delta=0.0, groups=False))
    delta, f1 = choose_delta(val_clips, preds, objective="f1")
    delta_macc, macc = choose_delta(val_clips, preds, objective="macc")
    return {"delta": delta, "val_f1_at_delta": f1, "delta_macc": delta_macc,
            "val_macc_at_delta_macc": macc}


#: Validation metrics that pick the best checkpoint; ``MAXIMISED`` ones are better when higher.
MONITORS: tuple[str, ...] = ("val/loss", "val/stop_loss", "val/macc")
MAXIMISED: tuple[str, ...] = ("val/macc",)


def check_intent_settings(model_config: Any, train_config: TrainConfig) -> None:
    """Refuse intent settings that would do nothing: cheap, so callers check before loading.

    Raises:
        ValueError: the network reads the ego's intent without a removal head, its node
            inputs read it without ``ego_intent``, or
            ``intent_dropout`` > 0 for a network that does not read it.
    """
    reads = getattr(model_config, "ego_intent", False)
    if reads and not getattr(model_config, "removal_head", False):
        raise ValueError("ModelConfig.ego_intent (--ego-intent): only the removal head reads "
                         "the ego's intent; train with --removal-head too")
    if getattr(model_config, "intent_features", False) and not reads:
        raise ValueError("ModelConfig.intent_features (--intent-features): the node inputs "
                         "read the intent of --ego-intent; train with --ego-intent too")
    if train_config.intent_dropout > 0 and not reads:
        raise ValueError(f"TrainConfig.intent_dropout (--intent-dropout "
                         f"{train_config.intent_dropout}) hides the ego's intent, and the "
                         "network does not read it; add --ego-intent or leave it at 0")


#: TrainConfig fields a resumed run may change: how long it runs and on what hardware.
RESUMABLE_CHANGES = frozenset({"epochs", "num_workers", "accelerator", "devices", "strategy",
                               "precision", "progress_bar"})
#: the run folder's record of what its checkpoints were trained with, written before the first
#: epoch and compared on every resume.
SETTINGS_FILE = "settings.json"


def run_settings(model_config: Any, train_config: TrainConfig, record: dict[str, Any],
                 train_clips: Sequence[Clip], val_clips: Sequence[Clip]) -> dict[str, Any]:
    """What a resumed run must share with the run it resumes (JSON values).

    The clips are compared by their ids (a digest of the training and the validation ids), so
    that the same dataset under another path still resumes.
    """
    train = {k: v for k, v in dataclasses.asdict(train_config).items()
             if k not in RESUMABLE_CHANGES}
    data = {"features": record.get("features"), "n_train": len(train_clips),
            "n_val": len(val_clips),
            "clip_ids": digest_ids([c.clip_id for c in train_clips],
                                   [c.clip_id for c in val_clips])}
    return json.loads(json.dumps({"model_config": dataclasses.asdict(model_config),
                                  "train_config": train, **data}, default=str))


def check_resume(out: Path, settings: dict[str, Any], epochs: int | None = None) -> None:
    """Raise ValueError when ``out``'s checkpoints were trained with other ``settings``.

    Also when ``out/checkpoints/last.ckpt`` cannot be read, or has trained more epochs than
    ``epochs`` (a run that trained exactly ``epochs`` is finished, and is reused). A run
    folder from before ``SETTINGS_FILE`` existed is resumed unchecked.
    """
    last = out / "checkpoints" / "last.ckpt"
    try:
        ckpt = torch.load(last, map_location="cpu", weights_only=True, mmap=True)
    except Exception as err:  # noqa: BLE001 - any failure to read it means the same to the user
        raise ValueError(f"{last} is damaged ({type(err).__name__}: {err}); delete it, or train "
                         "again with --no-resume: the run then starts from its first epoch"
                         ) from None
    trained = _epochs_trained(ckpt)
    if epochs is not None and trained is not None and trained > epochs:
        raise ValueError(f"{out} holds a run that trained {trained} epochs, more than "
                         f"--epochs {epochs}; give --epochs {trained} or more to reuse or "
                         "continue it, or train into another --out (or with --no-resume to "
                         "start this one again)")
    path = out / SETTINGS_FILE
    if not path.exists():
        return
    before = read_json_object(path, "delete it to resume unchecked, or train again with "
                              "--no-resume")
    changed = []
    for part in ("model_config", "train_config"):
        old, new = before.get(part, {}), settings[part]
        changed += [f"{part}.{k}: {old.get(k)!r} -> {new.get(k)!r}"
                    for k in sorted(set(old) | set(new)) if old.get(k) != new.get(k)]
    changed += [f"{k}: {before.get(k)!r} -> {v!r}" for k, v in settings.items()
                if k not in ("model_config", "train_config") and before.get(k) != v]
    if changed:
        raise ValueError(f"{out} holds a run trained with other settings ({'; '.join(changed[:4])}"
                         f"{'; ...' if len(changed) > 4 else ''}); train into another --out, or "
                         "with --no-resume to start this one again")


def _epochs_trained(ckpt: Any) -> int | None:
    """Epochs a Lightning checkpoint has finished: what its fit loop counts as processed."""
    try:
        return int(ckpt["loops"]["fit_loop"]["epoch_progress"]["current"]["processed"])
    except (KeyError, TypeError, ValueError):
        epoch = ckpt.get("epoch") if isinstance(ckpt, dict) else None
        return int(epoch) + 1 if isinstance(epoch, int) else None


def _model_file_of(path: Path, epochs: int) -> bool:
    """``path`` is a model file written by a fit of ``epochs`` epochs.

    A run extended to more epochs and stopped after its last epoch, before its model file was
    written again, still holds the shorter run's file: that one is not this run's.
    """
    if not path.is_file():
        return False
    from raist.train.checkpoint import CheckpointError, read_checkpoint

    try:
        record = read_checkpoint(path)["record"]
    except CheckpointError:
        return False
    return (record.get("train_config") or {}).get("epochs") == epochs


def _set_aside_logs(out: Path) -> None:
    """Move the ``fit-K`` log folders of an earlier run of ``out`` into ``earlier-N/``.

    ``loss_curves.png`` reads every ``logs/fit-K`` as one run's sessions; a run started again
    from epoch 0 (``--no-resume``, or an old run stopped before its first epoch ended) would
    show the old run's later epochs as its own. Nothing is deleted.
    """
    for name in ("logs", "tensorboard"):
        folder = out / name
        old = sorted(folder.glob("fit-*")) if folder.is_dir() else []
        if not old:
            continue
        aside = folder / f"earlier-{len(list(folder.glob('earlier-*')))}"
        aside.mkdir()
        for path in old:
            path.rename(aside / path.name)


def check_train_config(cfg: TrainConfig) -> None:
    """Reject training settings that would silently do nothing or break."""
    if cfg.epochs < 1:
        raise ValueError(f"TrainConfig.epochs (--epochs) is a number of passes >= 1, "
                         f"got {cfg.epochs}")
    if cfg.average_from is not None and not 0 <= cfg.average_from < cfg.epochs:
        raise ValueError(f"TrainConfig.average_from (--average-from) is an epoch in "
                         f"[0, {cfg.epochs}), got {cfg.average_from}: with --epochs "
                         f"{cfg.epochs}, give --average-from 0 to {cfg.epochs - 1}, or none "
                         "for the best checkpoint")
    if cfg.monitor not in MONITORS:
        raise ValueError(f"TrainConfig.monitor (--monitor) must be one of {MONITORS}, "
                         f"got {cfg.monitor!r}")
    if not 0.0 <= cfg.mirror <= 1.0:
        raise ValueError(f"TrainConfig.mirror (--mirror) is a probability in [0, 1], "
                         f"got {cfg.mirror}")
    if not 0.0 <= cfg.late_entry <= 1.0:
        raise ValueError(f"TrainConfig.late_entry (--late-entry) is a probability in [0, 1], "
                         f"got {cfg.late_entry}")
    if not 0.0 <= cfg.early_exit <= 1.0:
        raise ValueError(f"TrainConfig.early_exit (--early-exit) is a probability in [0, 1], "
                         f"got {cfg.early_exit}")
    if not cfg.removal_head_weight >= 0:  # NaN included
        raise ValueError(f"TrainConfig.removal_head_weight (--removal-head-weight) is a loss "
                         f"weight >= 0, got {cfg.removal_head_weight}")
    if not 0.0 <= cfg.intent_dropout <= 1.0:
        raise ValueError(f"TrainConfig.intent_dropout (--intent-dropout) is a probability in "
                         f"[0, 1], got {cfg.intent_dropout}")
    if not cfg.head_listwise >= 0:  # NaN included
        raise ValueError(f"TrainConfig.head_listwise (--head-listwise) is a loss weight >= 0, "
                         f"got {cfg.head_listwise}")
    if not cfg.removal_ranking >= 0:  # NaN included
        raise ValueError(f"TrainConfig.removal_ranking (--removal-ranking) is a loss weight "
                         f">= 0, got {cfg.removal_ranking}")
    if cfg.removal_ranking > 0 and cfg.ranking_candidates < 2:
        raise ValueError(f"TrainConfig.ranking_candidates (--ranking-candidates) must be >= 2 "
                         f"to rank anything, got {cfg.ranking_candidates}")
    if not cfg.others_near >= 0:  # NaN included
        raise ValueError(f"TrainConfig.others_near (--others-near) is a distance scale >= 0 "
                         f"(0: uniform draws), got {cfg.others_near}")
    if not cfg.size_pool >= 0:  # NaN included
        raise ValueError(f"TrainConfig.size_pool (--size-pool) is a number of batches >= 0 "
                         f"(0: shuffled batches), got {cfg.size_pool}")
    if cfg.size_pool > 0 and "ddp" in cfg.strategy:
        raise ValueError(f"TrainConfig.size_pool (--size-pool) {cfg.size_pool} pools batches "
                         f"in one process; with --strategy {cfg.strategy} use --size-pool 0")
    if cfg.counterfactual_others < 0:
        raise ValueError(f"TrainConfig.counterfactual_others (--counterfactual-others) must be "
                         f">= 0, got {cfg.counterfactual_others}")


def fit(
    train_clips: Sequence[Clip],
    val_clips: Sequence[Clip],
    out_dir: str | os.PathLike[str],
    model_config: Any,
    train_config: TrainConfig,
    *,
    record: dict[str, Any] | None = None,
    resume: bool = True,
    report: Callable[[FitEvent], None] | None = None,
    name: str = "train",
    verbose: bool = False,
) -> TrainResult:
    """Train a method's network on clips that carry features; write the run folder.

    ``model_config`` is the config of a network of ``raist.methods`` and its type names the
    method: ``ModelConfig`` trains RAIST, ``Li2020Config`` Li et al. 2020, and so on.

    Run folder: ``checkpoints/`` (``last.ckpt``, ``best-*.ckpt``), ``logs/fit-K/metrics.csv``
    (one per call),
    ``best.pt`` (see ``raist.train.checkpoint``; its record holds the Stop threshold delta with
    the best validation F1 of risk identification), ``loss_curves.png``, ``train.json``.
    A run whose ``checkpoints/last.ckpt`` exists continues from it when ``resume`` is true;
    otherwise that file is deleted before the run starts again.

    ``model_config.input_dim`` is taken from the clips' features (it is what the backbone
    made, which the CLI does not know), and a different value is replaced, with a log line.
    ``train_config.monitor`` picks ``best-*.ckpt``; ``best.pt`` holds those weights, or with
    ``average_from`` the averaged weights whatever the monitor (``raist.train.averaging``).
    A NaN or Inf loss stops the run before any checkpoint holds it (``raist.train.guards``).
    ``report`` receives a ``FitStart`` and one ``EpochEnd`` per epoch of the run ``name``
    (e.g. a ``raist.train.progress.TrainingBar``). Lightning's banners and tips and torch's
    ``LeafSpec`` deprecation are silenced (``raist.train.quiet``) unless ``verbose``.

    Raises:
        ValueError: when a split is empty, clips lack features or labels or have features
            of different sizes, a training setting is out of range, or the run to resume
            trained more epochs than ``train_config.epochs`` (``check_resume``).
        NonFiniteLossError: (a ValueError) when the training loss or the weights stop being
            finite.
    """
    check_train_config(train_config)
    if not train_clips or not val_clips:
        raise ValueError(
            f"training needs clips in both splits, got {len(train_clips)} train and "
            f"{len(val_clips)} validation clips; simulate more clips or change the split"
        )
    missing = [c.clip_id for c in (*train_clips, *val_clips) if c.features is None]
    if missing:
        raise ValueError(f"clips without features: {missing[:5]}; extract features first")
    dims = {c.clip_id: c.features.dim for c in (*train_clips, *val_clips)}  # type: ignore[union-attr]
    dim = dims[train_clips[0].clip_id]
    other = next((cid for cid, d in dims.items() if d != dim), None)
    if other is not None:
        raise ValueError(f"clip {other!r}: features of size {dims[other]}, but clip "
                         f"{train_clips[0].clip_id!r} has {dim}; extract every split with the "
                         f"same backbone")
    if dim != model_config.input_dim:
        log.info("%s.input_dim %d replaced by the features' size %d",
                 type(model_config).__name__, model_config.input_dim, dim)
        model_config = dataclasses.replace(model_config, input_dim=dim)
    check_intent_settings(model_config, train_config)
    if train_config.head_listwise > 0 and not getattr(model_config, "removal_head", False):
        raise ValueError("TrainConfig.head_listwise (--head-listwise) is a loss of the removal "
                         "head, and the network has none; train with --removal-head")
    features = (record or {}).get("features")
    for switch in ("relational_cues", "head_track_cues", "agent_interactions"):
        if getattr(model_config, switch, False) and features is not None and not \
                features.get("track_cues", False):
            raise ValueError(f"ModelConfig.{switch} (--{switch.replace('_', '-')}) reads the "
                             "track-cue channels of the features, and these were extracted "
                             "without them; train with --track-cues")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    L.seed_everything(train_config.seed, workers=True, verbose=False)
    record = dict(record or {})
    record.update(method=method_of_config(model_config), n_train=len(train_clips),
                  n_val=len(val_clips))
    train_set: list[Clip] | Dataset[Clip] = list(train_clips)
    labelled: list[Clip] = list(train_clips)
    if train_config.counterfactual_training:
        train_set = CounterfactualDataset(train_clips, seed=train_config.seed,
                                          others_per_clip=train_config.counterfactual_others,
                                          others_near=train_config.others_near,
                                          release=train_config.counterfactual_release)
        record["n_counterfactual"] = train_set.num_counterfactual
        labelled = train_set.epoch_clips()
    if train_config.late_entry > 0 or train_config.early_exit > 0:
        train_set = HiddenFramesDataset(train_set, train_config.late_entry,
                                        train_config.early_exit, seed=train_config.seed)
    if train_config.mirror > 0:
        cues = bool((record.get("features") or {}).get("track_cues", False))
        train_set = MirrorDataset(train_set, train_config.mirror, seed=train_config.seed,
                                  track_cues=cues)
    module = module_from_configs(model_config, train_config,
                                 class_weights(labelled, model_config, train_config.mirror),
                                 record)
    data = ClipDataModule(train_set, val_clips, train_config)
    ckpt_dir = out / "checkpoints"
    best_cb = L.pytorch.callbacks.ModelCheckpoint(
        dirpath=ckpt_dir, filename="best-{epoch:03d}", monitor=train_config.monitor,
        mode="max" if train_config.monitor in MAXIMISED else "min", save_top_k=1,
    )
    # every epoch, so a resumed run goes on from where it stopped; Lightning's save_last only
    # writes when the best checkpoint does
    last_cb = L.pytorch.callbacks.ModelCheckpoint(
        dirpath=ckpt_dir, filename="last", save_top_k=1, enable_version_counter=False,
    )
    last = ckpt_dir / "last.ckpt"
    resuming = resume and last.exists()
    if not resuming:  # the run starts from epoch 0: its curves must not read the old epochs
        _set_aside_logs(out)
    # one log folder per fit call, so a resumed run keeps the earlier epochs' metrics
    version = f"fit-{len(list((out / 'logs').glob('fit-*')))}"
    loggers: list[Any] = [L.pytorch.loggers.CSVLogger(out, name="logs", version=version)]
    try:
        import tensorboard  # noqa: F401

        loggers.append(L.pytorch.loggers.TensorBoardLogger(out, name="tensorboard",
                                                           version=version))
    except ImportError:
        pass
    epochs = TrainingEpochs()
    callbacks: list[L.Callback] = [best_cb, last_cb, epochs, FiniteWeights()]
    if report is not None:
        callbacks.append(EpochReporter(name, report))
    if train_config.monitor == "val/macc":  # identification costs about a validation epoch
        callbacks.append(ValidationRiskIdentification(val_clips))
    averaging = None
    if train_config.average_from is not None:
        averaging = WeightAveraging(train_config.average_from)
        callbacks.append(averaging)
    with lightning_info_off(verbose):
        trainer = L.Trainer(
            max_epochs=train_config.epochs,
            accelerator=train_config.accelerator,
            devices=_devices(train_config.devices),
            strategy=train_config.strategy,
            precision=train_config.precision,  # type: ignore[arg-type]
            logger=loggers,
            callbacks=callbacks,
            enable_progress_bar=train_config.progress_bar,
            enable_model_summary=False,
            log_every_n_steps=1,
            deterministic=False,
            num_sanity_val_steps=0,
            plugins=[atomic_checkpoint_io()],
        )
    settings = run_settings(model_config, train_config, record, train_clips, val_clips)
    if resuming:
        check_resume(out, settings, train_config.epochs)
    elif last.exists():
        # the run starts again: a later resume must not take the old run's epochs for its own
        last.unlink()
    write_json(out / SETTINGS_FILE, settings)
    start = time.perf_counter()
    with lightning_info_off(verbose), leafspec_deprecation_off(verbose), (
            resume_warning_off(ckpt_dir, verbose) if resuming else contextlib.nullcontext()):
        trainer.fit(module, datamodule=data, ckpt_path=str(last) if resuming else None)
    seconds = time.perf_counter() - start
    best_path = Path(best_cb.best_model_path or last)
    score = best_cb.best_model_score
    best_score = float(score) if score is not None else float("nan")
    result = TrainResult(
        best_model=out / "best.pt",
        best_checkpoint=best_path,
        monitor=train_config.monitor,
        best_monitor=best_score,
        epochs_run=int(trainer.current_epoch),
        seconds=seconds,
        clips_per_second=len(labelled) * epochs.trained / max(seconds, 1e-9),
    )
    if epochs.trained == 0 and _model_file_of(result.best_model, train_config.epochs):
        # A finished run trained nothing: its model file stands. Remaking it would redraw the
        # batch-norm pass over the averaged weights (augmented batches, dropout on) from
        # another random state, and change the network of a run that did not change. A run
        # stopped after the model file and before its summary gets the summary now.
        from raist.train.checkpoint import read_checkpoint

        saved = read_checkpoint(result.best_model)
        if trainer.is_global_zero and not _summary_of(out / "train.json", saved["record"]):
            fit_time = saved["record"].get("fit") or {}
            result = dataclasses.replace(
                result, seconds=fit_time.get("seconds", result.seconds),
                clips_per_second=fit_time.get("clips_per_second", result.clips_per_second))
            _write_summary(out, result, saved["model_config"], saved["record"])
        return result
    if trainer.is_global_zero:
        state = torch.load(best_path, map_location="cpu", weights_only=True)
        weights = {k.removeprefix("model."): v for k, v in state["state_dict"].items()
                   if k.startswith("model.")}
        record.update(monitor=train_config.monitor, best_monitor=best_score,
                      best_epoch=int(state.get("epoch", -1)),
                      train_config=dataclasses.asdict(train_config))
        if averaging is not None and averaging.count > 0:
            weights, averaged = averaged_network(averaging, module, data, val_clips,
                                                 trainer.strategy.root_device)
            record.update(averaged)
        record.update(_choose_delta(weights, model_config, val_clips))
        # the fit's time in the model file too, so that a summary lost to a stop is rebuilt
        record["fit"] = {"seconds": result.seconds,
                         "clips_per_second": result.clips_per_second}
        save_model(result.best_model, weights, model_config, record)
        _write_summary(out, result, model_config, record)
    return result


def _summary_of(path: Path, record: dict[str, Any]) -> bool:
    """``path`` is a readable ``train.json`` of the model file whose record is ``record``.

    A run extended to more epochs and stopped before its summary was written keeps the
    shorter run's; the records (the model file's, and the summary's copy) then differ.
    """
    try:
        written = json.loads(path.read_text(encoding="utf-8")).get("record")
    except (OSError, ValueError, AttributeError):  # missing, torn, or not an object
        return False
    return json.dumps(written, sort_keys=True) == json.dumps(record, sort_keys=True)


def _write_summary(out: Path, result: TrainResult, model_config: Any,
                   record: dict[str, Any]) -> None:
    """``loss_curves.png`` and ``train.json`` of a run whose model file is written."""
    from raist.viz.plots import fit_logs, plot_loss_curves

    logs = fit_logs(out)
    if logs:
        plot_loss_curves(logs, out / "loss_curves.png")
    write_json(out / "train.json", {
        **{k: str(v) if isinstance(v, Path) else v
           for k, v in dataclasses.asdict(result).items()},
        "model_config": dataclasses.asdict(model_config),
        "record": record,
    })
