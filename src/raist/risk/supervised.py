"""``supervised-tracks``: a per-track classifier trained on the risk labels, as a reference.

RAIST learns from Stop/Go and tactical labels and finds the risk object by intervention; this
reference is told the risk objects. It sees nothing but the numbers of
``raist.risk.track_features`` (class, position, distance rank, ego-compensated motion, closest
approach, ...), so its score says how far plain track numbers go: the ceiling that a model of
track geometry reaches with full supervision.

Three stages, each learnt or chosen on labelled clips:

1. **Stop**: P(Stop) of the clip from a gradient-boosted classifier on ``CLIP_FEATURE_NAMES``
   (``raist.risk.track_features``: the ego's speed history and yaw rate, how many agents, the
   nearest and the leading one), trained on every training clip with the Stop class of
   ``Labels.is_stop``. The clip fires when P(Stop) >= delta. The ego's own speed is an input
   here, which RAIST's network does not get.
2. **Who**: P(risk object) of every track from a second classifier on the track features,
   trained with the risk objects of the training clips as positives (``risk_ids`` and every
   member of a ``risk_groups`` group) and every other track of every training clip as negatives
   (``negatives="stop"``: only the other tracks of the clips that have a risk object; on
   validation that choice named the right track less often, see ``docs/results.md``). A fired
   clip names the track of highest probability (the first on a tie), with its box at the key
   frame (or the nearest frame where it is present).
3. **Naming no one**: a fired clip names nobody when that highest probability is below epsilon
   (a stop at a sign or a red light predicts Stop but has no risk object to name).

Choices made here, all on the validation split: the number of boosting iterations of each
classifier (``SupervisedTracksConfig.iterations``; the track classifier's by top-1 accuracy on
the validation clips with a risk object, the Stop classifier's by log loss; the fewest on a
tie), then delta and epsilon together for the best validation F1 (``delta_for="f1"``) or mean
mAcc (``"macc"``); ties go to fewer false alarms, then to the firing decision that agrees with
Stop/Go on more clips, then to the smaller thresholds. Fitting has no
randomness (no subsampling, no early stopping): the same clips give the same model.

Epsilon here is a track probability; RAIST's epsilon (``raist.risk.threshold``) is a rise of
P(Go) under removal, so ``threshold.with_threshold`` does not apply to these predictions: to
re-decide them, predict again from a saved model with other ``delta`` / ``epsilon``.

A model is saved as ``.npz`` (``save`` / ``load_model``): the trees as plain arrays
(``raist.risk.trees``) and a JSON header with format, version and feature names, no pickle.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from tqdm import tqdm

from raist.data.clip import Clip
from raist.risk.predictions import RiskPrediction
from raist.risk.threshold import DELTA_GRID
from raist.risk.track_features import (
    CLIP_FEATURE_NAMES,
    FEATURE_NAMES,
    TrackFeatures,
    clip_features,
    track_features,
)
from raist.risk.trees import (
    TreeEnsemble,
    check_header,
    fit_boosted,
    read_model_file,
    write_model_file,
)

#: Name of the method in the prediction files.
METHOD = "supervised-tracks"
#: ``format`` and ``version`` in a saved model's header.
MODEL_FORMAT = "raist-supervised-tracks"
MODEL_VERSION = 1
#: Threshold candidates of delta and epsilon (0 = always).
THRESHOLD_GRID: tuple[float, ...] = (0.0, *DELTA_GRID)

@dataclass(frozen=True)
class SupervisedTracksConfig:
    """The supervised track reference (defaults: the values used in ``docs/results.md``)."""

    seed: int = 0  # random_state of the classifiers (fitting draws nothing; kept for record)
    learning_rate: float = 0.1  # shrinkage of each boosting step
    iterations: tuple[int, ...] = (25, 50, 100, 200, 400)  # boosting iterations tried on val
    max_leaf_nodes: int = 15  # leaves per tree
    min_samples_leaf: int = 20  # samples per leaf, at least [rows]
    l2_regularization: float = 1.0  # L2 penalty on leaf values
    negatives: str = "all"  # negatives: "all" other tracks, or "stop": those of risk clips
    world_frame: bool = True  # ego-compensated motion where meta["ego_xy"] allows
    delta_for: str = "f1"  # validation objective of delta and epsilon: "f1" or "macc"
    ego_intent: bool = False  # the track classifier also reads the ego's intended manoeuvre
    # (``intent_columns``; raist.data.intent), as RAIST does with ModelConfig.ego_intent


def risk_track_ids(clip: Clip) -> set[int]:
    """The clip's risk objects: ``risk_ids`` and every member of a ``risk_groups`` group."""
    lab = clip.labels
    if lab is None:
        return set()
    return set(lab.risk_ids) | {i for g in lab.risk_groups for i in g}


@dataclass(frozen=True)
class ClipScores:
    """What the model says about one clip before thresholds are applied."""

    p_stop: float  # P(Stop)
    track_p: np.ndarray  # float64 [N]: P(risk object) per track, in track order
    world_frame: bool  # whether the features are ego-compensated


def _box_at(clip: Clip, row: int) -> tuple[float, float, float, float]:
    """The track's box at the key frame, or at the nearest frame where it is present."""
    frames = np.flatnonzero(clip.tracks.present[row])
    t = int(frames[np.argmin(np.abs(frames - clip.key_frame))])
    b = clip.tracks.boxes[row, t]
    return (float(b[0]), float(b[1]), float(b[2]), float(b[3]))


def decide(clip: Clip, s: ClipScores, delta: float, epsilon: float) -> RiskPrediction:
    """The three-stage rule (module docstring) on one clip's scores."""
    fired = s.p_stop >= delta
    ids = clip.tracks.track_ids.tolist()
    scores = {int(t): float(p) for t, p in zip(ids, s.track_p, strict=True)}
    risk_id = risk_box = None
    if fired and ids:
        best = int(np.argmax(s.track_p))
        if s.track_p[best] >= epsilon:
            risk_id, risk_box = int(ids[best]), _box_at(clip, best)
    return RiskPrediction(
        clip_id=clip.clip_id, method=METHOD, fired=fired, p_stop=float(s.p_stop), scores=scores,
        risk_id=risk_id, risk_box=risk_box, key_frame=clip.key_frame,
        extra={"delta": delta, "epsilon": epsilon, "world_frame": s.world_frame})


#: Columns that ``SupervisedTracksConfig.ego_intent`` appends to every track's features: the
#: clip's intent vector (``raist.data.intent.intent_vector``), then its manoeuvre flags times
#: the track's lateral position at the key frame and times its lateral world velocity (a tree
#: splits on one column at a time, so where the track is and where it goes, per manoeuvre).
INTENT_COLUMNS: tuple[str, ...] = (
    "intent_left", "intent_right", "intent_straight", "intent_unknown",
    "left_x_key", "right_x_key", "straight_x_key",
    "left_vx_world", "right_vx_world", "straight_vx_world",
)  # fmt: skip


def intent_columns(clip: Clip, feats: TrackFeatures) -> np.ndarray:
    """float64 [N, len(INTENT_COLUMNS)] of ``clip``'s tracks (undefined products as NaN)."""
    from raist.data.intent import INTENTS, clip_intent, intent_vector

    vector = intent_vector(clip_intent(clip)).astype(np.float64)
    names = list(FEATURE_NAMES)
    x = feats.values[:, names.index("x_key")]
    vx = feats.values[:, names.index("vx_world")]
    n = len(INTENTS)
    out = np.empty((len(feats.values), len(INTENT_COLUMNS)))
    out[:, : n + 1] = vector
    out[:, n + 1 : 2 * n + 1] = vector[None, :n] * x[:, None]
    out[:, 2 * n + 1 :] = vector[None, :n] * vx[:, None]
    return out


def design(clip: Clip, feats: TrackFeatures, ego_intent: bool) -> np.ndarray:
    """The track classifier's rows of ``clip``: its track features [+ ``intent_columns``]."""
    return np.hstack([feats.values, intent_columns(clip, feats)]) if ego_intent else feats.values


@dataclass(frozen=True)
class SupervisedTracksModel:
    """The fitted reference: two tree ensembles and the thresholds chosen on validation."""

    tracks: TreeEnsemble  # P(risk object) from FEATURE_NAMES
    stop: TreeEnsemble  # P(Stop) from CLIP_FEATURE_NAMES
    delta: float  # Stop threshold
    epsilon: float  # naming threshold of the third stage
    world_frame: bool = True  # features with ego-motion compensation (False: camera frame)
    record: dict[str, Any] = field(default_factory=dict)  # config, choices, validation numbers
    ego_intent: bool = False  # the track rows end with ``INTENT_COLUMNS``

    def score(self, clips: Sequence[Clip], *, progress: bool = False) -> list[ClipScores]:
        """P(Stop) and per-track P(risk object) of each clip."""
        feats = [track_features(c, world_frame=self.world_frame) for c in
                 tqdm(clips, desc="track features", unit="clip", disable=not progress)]
        p_stop = (self.stop.predict_proba(np.stack(
            [clip_features(c, f) for c, f in zip(clips, feats, strict=True)]))
            if clips else np.zeros(0))
        rows = [design(c, f, self.ego_intent) for c, f in zip(clips, feats, strict=True)]
        p_all = self.tracks.predict_proba(np.concatenate(rows)) if rows else np.zeros(0)
        ends = np.cumsum([len(r) for r in rows])
        parts = np.split(p_all, ends[:-1]) if rows else []
        return [ClipScores(float(ps), tp, f.world_frame)
                for ps, tp, f in zip(p_stop, parts, feats, strict=True)]

    def predict(self, clips: Sequence[Clip], *, delta: float | None = None,
                epsilon: float | None = None, progress: bool = False) -> list[RiskPrediction]:
        """Predictions at ``delta`` / ``epsilon`` (None: the ones chosen on validation)."""
        d = self.delta if delta is None else float(delta)
        e = self.epsilon if epsilon is None else float(epsilon)
        scored = self.score(clips, progress=progress)
        return [decide(c, s, d, e) for c, s in zip(clips, scored, strict=True)]

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the model as ``.npz`` (trees as arrays, a JSON header; no pickle), atomically."""
        header = {"format": MODEL_FORMAT, "version": MODEL_VERSION,
                  "features": list(FEATURE_NAMES), "clip_features": list(CLIP_FEATURE_NAMES),
                  "delta": self.delta, "epsilon": self.epsilon,
                  "world_frame": self.world_frame, "record": self.record,
                  "ego_intent": self.ego_intent}
        write_model_file(path, header, {**self.tracks.to_arrays("tracks"),
                                        **self.stop.to_arrays("stop")})


def load_model(path: str | os.PathLike[str]) -> SupervisedTracksModel:
    """Read a model written by ``SupervisedTracksModel.save``.

    Raises:
        FileNotFoundError: when ``path`` does not exist.
        ValueError: naming what differs when the file is not such a model, has another format
            version, or was fitted on other features.
    """
    if not os.path.isfile(path):
        raise FileNotFoundError(f"model file {path} does not exist; write one with raist "
                                "baseline --method supervised-tracks --save MODEL")
    fix = f"re-train it with raist baseline --method {METHOD} --save {path}"
    try:
        header, data = read_model_file(path)
    except ValueError as err:
        raise ValueError(f"{path}: not a {MODEL_FORMAT} model file ({err}); {fix}") from None
    check_header(path, header, {"format": MODEL_FORMAT, "version": MODEL_VERSION,
                                "features": list(FEATURE_NAMES),
                                "clip_features": list(CLIP_FEATURE_NAMES)}, fix)
    try:
        return SupervisedTracksModel(
            TreeEnsemble.from_arrays(data, "tracks"), TreeEnsemble.from_arrays(data, "stop"),
            float(header["delta"]), float(header["epsilon"]), bool(header["world_frame"]),
            dict(header.get("record", {})), bool(header.get("ego_intent", False)))
    except KeyError as err:
        raise ValueError(f"{path}: {err.args[0]}; {fix}") from None


# --------------------------------------------------------------------------- fitting


def _fit_trees(X: np.ndarray, y: np.ndarray, cfg: SupervisedTracksConfig) -> TreeEnsemble:
    """A HistGradientBoostingClassifier with ``max(cfg.iterations)`` iterations, as arrays."""
    try:
        return fit_boosted(X, y, cfg)
    except ValueError as err:
        raise ValueError(f"{METHOD}: {err}; train on a dataset with Stop and Go clips and "
                         "labelled risk objects") from None


def _top1(trees: TreeEnsemble, feats: Sequence[TrackFeatures],
          clips: Sequence[Clip], ego_intent: bool = False) -> float:
    """Share of the clips with a risk object whose most probable track is one (0 if none)."""
    hits = n = 0
    for clip, f in zip(clips, feats, strict=True):
        risk = risk_track_ids(clip)
        if not risk or clip.num_agents == 0:
            continue
        n += 1
        p = trees.predict_proba(design(clip, f, ego_intent))
        hits += int(clip.tracks.track_ids[int(np.argmax(p))] in risk)
    return hits / n if n else 0.0


def _log_loss(p: np.ndarray, y: np.ndarray) -> float:
    p = np.clip(p, 1e-6, 1 - 1e-6)
    return float(-np.mean(y * np.log(p) + (1 - y) * np.log(1 - p)))


def choose_delta_epsilon(clips: Sequence[Clip], scored: Sequence[ClipScores],
                      objective: str = "f1",
                      grid: Sequence[float] = THRESHOLD_GRID) -> tuple[float, float, float]:
    """(delta, epsilon, objective value in percent) best on labelled ``clips`` (module doc)."""
    from raist.metrics.evaluate import evaluate_predictions
    from raist.risk.threshold import mean_macc

    if objective not in ("f1", "macc"):
        raise ValueError(f"delta_for: expected 'f1' or 'macc', got {objective!r}")
    stop = np.array([c.labels is not None and c.labels.is_stop for c in clips])
    best: tuple[float, ...] | None = None  # value, -false alarm, Stop accuracy, delta, eps
    for delta in grid:
        for eps in grid:
            preds = [decide(c, s, delta, eps) for c, s in zip(clips, scored, strict=True)]
            m = evaluate_predictions(clips, preds, resamples=0)["methods"][METHOD]
            value = float(m["f1"] or 0.0) if objective == "f1" else mean_macc(m)
            fired_acc = float(np.mean(np.array([p.fired for p in preds]) == stop))
            key = (value, -float(m["false_alarm"] or 0.0), fired_acc, delta, eps)
            if best is None or key[:3] > best[:3]:
                best = key
    assert best is not None
    return best[3], best[4], best[0]


def fit_supervised_tracks(train: Sequence[Clip], val: Sequence[Clip],
                          cfg: SupervisedTracksConfig | None = None, *,
                          progress: bool = False) -> SupervisedTracksModel:
    """Fit both classifiers on ``train`` and choose iterations and thresholds on ``val``.

    Raises:
        ValueError: a clip without labels, an unknown ``cfg.negatives``, or training rows of one
            class only.
    """
    cfg = cfg or SupervisedTracksConfig()
    if cfg.negatives not in ("stop", "all"):
        raise ValueError(f"negatives: expected 'stop' or 'all', got {cfg.negatives!r}")
    for name, clips in (("train", train), ("val", val)):
        unlabelled = [c.clip_id for c in clips if c.labels is None]
        if unlabelled or not clips:
            raise ValueError(f"{METHOD}: the {name} clips must be labelled and non-empty "
                             f"(unlabelled: {unlabelled[:3]}); give a dataset with labels")

    def feats_of(clips: Sequence[Clip], desc: str) -> list[TrackFeatures]:
        bar = tqdm(clips, desc=f"features {desc}", unit="clip", disable=not progress)
        return [track_features(c, world_frame=cfg.world_frame) for c in bar]

    f_train, f_val = feats_of(train, "train"), feats_of(val, "val")
    rows, ys = [], []
    for clip, f in zip(train, f_train, strict=True):
        risk = risk_track_ids(clip)
        if risk or cfg.negatives == "all":
            rows.append(design(clip, f, cfg.ego_intent))
            ys.append(np.isin(clip.tracks.track_ids, sorted(risk)))
    if not rows:
        raise ValueError(f"{METHOD}: no training clip has a risk object; train on Stop clips "
                         "with labelled risk objects")
    full_tracks = _fit_trees(np.concatenate(rows), np.concatenate(ys), cfg)
    top1 = {k: _top1(full_tracks.head(k), f_val, val, cfg.ego_intent) for k in cfg.iterations}
    k_tracks = max(cfg.iterations, key=lambda k: (top1[k], -k))
    tracks = full_tracks.head(k_tracks)

    X_train = np.stack([clip_features(c, f) for c, f in zip(train, f_train, strict=True)])
    X_val = np.stack([clip_features(c, f) for c, f in zip(val, f_val, strict=True)])
    y_train = np.array([c.labels.is_stop for c in train if c.labels is not None])
    y_val = np.array([c.labels.is_stop for c in val if c.labels is not None], np.float64)
    full_stop = _fit_trees(X_train, y_train, cfg)
    loss = {k: _log_loss(full_stop.head(k).predict_proba(X_val), y_val) for k in cfg.iterations}
    k_stop = min(cfg.iterations, key=lambda k: (loss[k], k))
    stop = full_stop.head(k_stop)

    model = SupervisedTracksModel(tracks, stop, 0.0, 0.0, cfg.world_frame,
                                  ego_intent=cfg.ego_intent)
    scored = model.score(val)
    delta, epsilon, value = choose_delta_epsilon(val, scored, cfg.delta_for)
    record = {
        "config": asdict(cfg), "train_clips": len(train), "val_clips": len(val),
        "track_rows": int(sum(len(r) for r in rows)), "track_positives":
            int(sum(int(y.sum()) for y in ys)),
        "iterations_tracks": k_tracks, "val_top1": {str(k): v for k, v in top1.items()},
        "iterations_stop": k_stop, "val_stop_log_loss": {str(k): v for k, v in loss.items()},
        f"val_{cfg.delta_for}": value,
    }
    return SupervisedTracksModel(tracks, stop, delta, epsilon, cfg.world_frame, record,
                                 cfg.ego_intent)


def run_supervised_tracks(
    clips: Sequence[Clip], *, train: Sequence[Clip] | None = None,
    val: Sequence[Clip] | None = None, cfg: SupervisedTracksConfig | None = None,
    delta: float | None = None, epsilon: float | None = None, model_in: str | None = None,
    model_out: str | None = None, progress: bool = False,
) -> list[RiskPrediction]:
    """Fit on ``train`` / ``val`` (or load ``model_in``), optionally save, predict ``clips``.

    ``delta`` / ``epsilon`` override the thresholds chosen on validation.

    Raises:
        ValueError: with neither a model file nor training and validation clips, or as
            ``fit_supervised_tracks`` / ``load_model``.
    """
    if model_in is not None:
        model = load_model(model_in)
    elif train is None or val is None:
        raise ValueError(f"{METHOD} needs training and validation clips, or a saved model")
    else:
        model = fit_supervised_tracks(train, val, cfg, progress=progress)
    if model_out is not None:
        model.save(model_out)
    return model.predict(clips, delta=delta, epsilon=epsilon, progress=progress)
