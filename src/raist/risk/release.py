"""Learned queue release: which queued road users drive on when one agent is removed.

Masking a node leaves every other track as it was, so in the clip without the crossing car the
car queued for it still stands in the ego's path. Queue release (``raist.risk.intervention``)
removes such queued road users with the track. Its hand-built rule releases every queue member
nearer to the ego than the removed track; this module learns the release from the simulator's
counterfactual branches instead, one (removed track, queued track) pair at a time.

**Pairs.** The queued tracks of a clip are ``track_features.stopped_in_path`` (road users at
the key frame within 2 m of the ego's straight path, 0 to 15 m ahead, slower than 1 m/s in the
world frame). Every other track of the clip is a removal candidate for each of them. A pair's
row (``PAIR_FEATURE_NAMES``) is the removed track's whole ``FEATURE_NAMES`` row, the queued
track's class and key-frame position and speed, and how the two relate: their offsets in the
key frame's axes, how many queue members stand between them, where the removed track reaches
the ego's path relative to the queued one, and its constant-velocity closest approach to it.
Nothing in a row comes from the labels: the model runs on a dashcam clip's tracks as on a
simulated one.

**Labels.** Each counterfactual branch records how far every other candidate vehicle drove from
the fork frame F to the key frame K, and the unchanged world the same
(``meta["counterfactual"]["branches"][b]["moved"]``, ``["factual_moved"]``;
``docs/dataset.md``). A queued track k is *released* by track j when the branch that removed j
alone let k drive at least ``ReleaseConfig.release`` metres farther than in the unchanged
world. A pair is labelled only where both are counterfactual candidates (a branch removed j and
recorded k); other pairs, and clips simulated before the records existed, give no rows.

**Model.** A gradient-boosted classifier (``raist.risk.trees``) gives P(k released | j removed);
its number of boosting iterations is chosen on the validation pairs by log loss (the fewest on
a tie). At identification, removing j also removes the queued tracks whose probability is at
least ``threshold`` (``ReleaseModel.held``). A model is saved as ``.npz`` (trees as arrays and a
JSON header, no pickle).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from tqdm import tqdm

from raist.data.clip import Clip
from raist.data.vocab import CATEGORIES
from raist.risk.track_features import (
    FEATURE_NAMES,
    TrackFeatures,
    closest_approach,
    stopped_in_path,
    track_features,
)
from raist.risk.trees import (
    TreeEnsemble,
    check_header,
    fit_boosted,
    read_model_file,
    write_model_file,
)

#: ``format`` and ``version`` in a saved model's header.
MODEL_FORMAT = "raist-queue-release"
MODEL_VERSION = 1

PAIR_FEATURE_NAMES: tuple[str, ...] = (
    *(f"removed_{n}" for n in FEATURE_NAMES),
    *(f"queued_is_{c}" for c in CATEGORIES),
    "queued_x_key", "queued_z_key", "queued_speed_world", "queued_rank", "queue_size",
    "dx_key",  # removed minus queued, key-frame axes [m]
    "dz_key",  # [m]; > 0: the removed track is farther ahead
    "pair_distance",  # [m]
    "removed_in_queue",  # 0/1
    "queue_between",  # queue members strictly between the two in z_key
    "cross_ahead",  # removed track's z_cross minus the queued z_key [m]; NaN if it does not cross
    "pair_tca",  # removed track's closest approach to the queued track's position [s]
    "pair_dca",  # distance at that time [m]
)  # fmt: skip


@dataclass(frozen=True)
class ReleaseConfig:
    """Fitting the release model (defaults: the values used in ``docs/results.md``)."""

    release: float = 1.0  # released: at least this much farther from F to K without j [m]
    iterations: tuple[int, ...] = (25, 50, 100, 200, 400)  # boosting iterations tried on val
    learning_rate: float = 0.1
    max_leaf_nodes: int = 15
    min_samples_leaf: int = 20
    l2_regularization: float = 1.0
    threshold: float = 0.5  # release where P >= this
    seed: int = 0  # random_state of the classifier (fitting draws nothing)


def queued_tracks(clip: Clip, tf: TrackFeatures) -> list[int]:
    """Rows of the clip's queued tracks (``stopped_in_path``), nearest to the ego first."""
    z = tf.column("z_key")
    return sorted(stopped_in_path(clip, tf), key=lambda k: (z[k], k))


def pair_rows(clip: Clip, tf: TrackFeatures | None = None
              ) -> tuple[list[tuple[int, int]], np.ndarray]:
    """Every (removed row j, queued row k) pair of a clip and its ``PAIR_FEATURE_NAMES`` rows.

    Returns:
        (pairs, X): pairs in order of the queued track, then of the removed one; X float64
        [len(pairs), len(PAIR_FEATURE_NAMES)] (NaN where a number is undefined).
    """
    tf = track_features(clip) if tf is None else tf
    queue = queued_tracks(clip, tf)
    pairs = [(j, k) for k in queue for j in range(clip.num_agents) if j != k]
    X = np.full((len(pairs), len(PAIR_FEATURE_NAMES)), np.nan)
    if not pairs:
        return pairs, X
    col = tf.column
    xk, zk, speed = col("x_key"), col("z_key"), col("speed_world")
    vx, vz = col("vx_world"), col("vz_world")
    z_cross = col("z_cross")
    rank = {k: r for r, k in enumerate(queue)}
    F = len(FEATURE_NAMES)
    for p, (j, k) in enumerate(pairs):
        row = X[p]
        row[:F] = tf.values[j]
        row[F:F + len(CATEGORIES)] = [clip.tracks.category[k] == c
                                      for c in range(len(CATEGORIES))]
        dx, dz = xk[j] - xk[k], zk[j] - zk[k]
        lo, hi = sorted((zk[j], zk[k]))
        between = sum(1 for m in queue if m not in (j, k) and lo < zk[m] < hi)
        tca, dca = closest_approach(np.array([dx, dz]), np.array([vx[j], vz[j]]))
        row[F + len(CATEGORIES):] = [
            xk[k], zk[k], speed[k], rank[k], len(queue), dx, dz, math.hypot(dx, dz),
            float(j in rank), between, z_cross[j] - zk[k], tca, dca]
    return pairs, X


def rule_releases(X: np.ndarray) -> np.ndarray:
    """The hand-built rule's release of each pair row (``raist identify --queue-release``).

    It releases where the removed track is farther ahead than the queued one. A queued track is
    present at the key frame, so its ``queued_z_key`` is its camera ``z`` there, which the rule
    compares.
    """
    return X[:, PAIR_FEATURE_NAMES.index("removed_z")] > X[
        :, PAIR_FEATURE_NAMES.index("queued_z_key")]


def has_records(meta: dict[str, Any]) -> bool:
    """Whether a clip's counterfactual evidence holds the branch records (``factual_moved``)."""
    return "factual_moved" in (meta.get("counterfactual") or {})


def release_label(moved: dict[str, float], factual: dict[str, float], sid: str,
                  release: float = 1.0) -> int:
    """Whether vehicle ``sid`` was released in a branch: 1, 0, or -1 without a record of it.

    Released: it drove at least ``release`` metres farther in the branch (``moved``) than in the
    unchanged world (``factual``).
    """
    if sid not in moved or sid not in factual:
        return -1
    return int(moved[sid] - factual[sid] >= release)


def pair_labels(clip: Clip, pairs: Sequence[tuple[int, int]], *,
                release: float = ReleaseConfig.release) -> np.ndarray:
    """1 (released), 0 (not) or -1 (no record) for every (removed, queued) row pair."""
    out = np.full(len(pairs), -1, np.int64)
    meta = clip.meta
    sumo = meta.get("sumo_ids")
    if not pairs or not has_records(meta) or sumo is None:
        return out
    cf = meta["counterfactual"]
    factual = cf["factual_moved"]
    single = {b["removed"][0]: b.get("moved", {}) for b in cf.get("branches", [])
              if len(b["removed"]) == 1}
    for p, (j, k) in enumerate(pairs):
        moved = single.get(sumo[j])
        if moved is not None:
            out[p] = release_label(moved, factual, sumo[k], release)
    return out


def released_by(clip: Clip, removed: Sequence[int], *, tf: TrackFeatures | None = None,
                release: float = ReleaseConfig.release) -> tuple[int, ...]:
    """Track ids of the queued tracks that the branch removing exactly ``removed`` released.

    ``removed`` are track ids; the branch is the one whose removed SUMO ids are theirs (a
    single agent or a risk group). A queued track (``queued_tracks``) is released when it drove
    at least ``release`` metres farther from F to K there than in the unchanged world. Empty
    without branch records or without such a branch. Counterfactual training
    (``TrainConfig.counterfactual_release``) removes these with the agents. ``tf``: the clip's
    ``track_features`` (computed when None).
    """
    meta = clip.meta
    sumo = meta.get("sumo_ids")
    if not removed or sumo is None or not has_records(meta):
        return ()
    rows = [clip.tracks.index_of(t) for t in removed]
    wanted = {sumo[r] for r in rows}
    cf = meta["counterfactual"]
    branch = next((b for b in cf.get("branches", []) if set(b["removed"]) == wanted), None)
    if branch is None:
        return ()
    factual, moved = cf["factual_moved"], branch.get("moved", {})
    ids = clip.tracks.track_ids
    queue = queued_tracks(clip, track_features(clip) if tf is None else tf)
    return tuple(int(ids[k]) for k in queue
                 if k not in rows and release_label(moved, factual, sumo[k], release) == 1)


@dataclass(frozen=True)
class ReleaseModel:
    """The fitted release classifier and its threshold."""

    trees: TreeEnsemble  # P(released) from PAIR_FEATURE_NAMES
    threshold: float = ReleaseConfig.threshold
    record: dict[str, Any] = field(default_factory=dict)  # config, choices, validation numbers

    def probabilities(self, clip: Clip, tf: TrackFeatures | None = None) -> np.ndarray:
        """P(queued row k released | row j removed) as float64 [N, N] (NaN: not a pair)."""
        N = clip.num_agents
        out = np.full((N, N), np.nan)
        pairs, X = pair_rows(clip, tf)
        if pairs:
            p = self.trees.predict_proba(X)
            for (j, k), pk in zip(pairs, p, strict=True):
                out[j, k] = pk
        return out

    def held(self, clip: Clip, tf: TrackFeatures | None = None) -> list[tuple[int, ...]]:
        """For every track row j, the queued rows that removing j releases (P >= threshold)."""
        p = self.probabilities(clip, tf)
        with np.errstate(invalid="ignore"):
            release = p >= self.threshold
        return [tuple(np.flatnonzero(release[j]).tolist()) for j in range(clip.num_agents)]

    def with_threshold(self, threshold: float) -> ReleaseModel:
        """The same trees releasing where P >= ``threshold``."""
        if not 0.0 <= threshold <= 1.0:
            raise ValueError(f"release threshold must be in [0, 1], got {threshold}")
        return ReleaseModel(self.trees, float(threshold), self.record)

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the model as ``.npz`` (trees as arrays, a JSON header; no pickle), atomically."""
        header = {"format": MODEL_FORMAT, "version": MODEL_VERSION,
                  "features": list(PAIR_FEATURE_NAMES), "threshold": self.threshold,
                  "record": self.record}
        write_model_file(path, header, self.trees.to_arrays("release"))


def load_release_model(path: str | os.PathLike[str]) -> ReleaseModel:
    """Read a model written by ``ReleaseModel.save``.

    Raises:
        FileNotFoundError: when ``path`` does not exist.
        ValueError: naming what differs when the file is not such a model, has another format
            version, or was fitted on other features.
    """
    fix = f"fit one with raist fit-release --data DATA --out {path}"
    if not os.path.isfile(path):
        raise FileNotFoundError(f"release model {path} does not exist; {fix}")
    try:
        header, data = read_model_file(path)
    except ValueError as err:
        raise ValueError(f"{path}: not a {MODEL_FORMAT} model file ({err}); {fix}") from None
    check_header(path, header, {"format": MODEL_FORMAT, "version": MODEL_VERSION,
                                "features": list(PAIR_FEATURE_NAMES)}, fix)
    try:
        return ReleaseModel(TreeEnsemble.from_arrays(data, "release"),
                            float(header["threshold"]), dict(header.get("record", {})))
    except KeyError as err:
        raise ValueError(f"{path}: {err.args[0]}; {fix}") from None


def labelled_pairs(clips: Sequence[Clip], *, release: float = ReleaseConfig.release,
                   progress: bool = False, desc: str = "pairs") -> tuple[np.ndarray, np.ndarray]:
    """(X, y) of every labelled pair of ``clips`` (rows without a record left out)."""
    rows, ys = [np.zeros((0, len(PAIR_FEATURE_NAMES)))], [np.zeros(0, np.int64)]
    for clip in tqdm(clips, desc=desc, unit="clip", disable=not progress):
        pairs, X = pair_rows(clip)
        y = pair_labels(clip, pairs, release=release)
        rows.append(X[y >= 0])
        ys.append(y[y >= 0])
    return np.concatenate(rows), np.concatenate(ys)


def _log_loss(p: np.ndarray, y: np.ndarray) -> float:
    p = np.clip(p, 1e-6, 1 - 1e-6)
    return float(-np.mean(y * np.log(p) + (1 - y) * np.log(1 - p)))


def roc_auc(p: np.ndarray, y: np.ndarray) -> float | None:
    """Area under the ROC curve of scores ``p`` for labels ``y`` (None without both classes)."""
    from sklearn.metrics import roc_auc_score

    return float(roc_auc_score(y, p)) if len(np.unique(y)) == 2 else None


def _precision_recall(prefix: str, released: np.ndarray, y: np.ndarray) -> dict[str, Any]:
    """Precision and recall of ``released`` against the labels (None where undefined)."""
    return {f"{prefix}_precision": float(y[released].mean()) if released.any() else None,
            f"{prefix}_recall": float(released[y == 1].mean()) if (y == 1).any() else None}


def fit_release(train: Sequence[Clip], val: Sequence[Clip], cfg: ReleaseConfig | None = None,
                *, progress: bool = False) -> ReleaseModel:
    """Fit on the labelled pairs of ``train``; choose the iterations on those of ``val``.

    Raises:
        ValueError: when either split has no labelled pair (no branch records: simulate the
            dataset again with this version of raist) or the training pairs hold one class.
    """
    cfg = cfg or ReleaseConfig()
    X_tr, y_tr = labelled_pairs(train, release=cfg.release, progress=progress, desc="train")
    X_va, y_va = labelled_pairs(val, release=cfg.release, progress=progress, desc="val")
    for name, clips, y in (("train", train, y_tr), ("val", val, y_va)):
        if y.size:
            continue
        recorded = sum(has_records(c.meta) for c in clips)
        if not recorded:
            raise ValueError(f"queue release: none of the {len(clips)} {name} clips has the "
                             "counterfactual branch records ('moved', 'factual_moved'); "
                             "simulate the dataset again with this version of raist")
        raise ValueError(f"queue release: the {name} clips have no labelled pair ({recorded} of "
                         f"{len(clips)} with branch records, none with a road user queued in "
                         "the ego's path); simulate more clips")
    try:
        full = fit_boosted(X_tr, y_tr, cfg)
    except ValueError as err:
        raise ValueError(f"queue release: {err}; fit on clips where some removal releases a "
                         "queued road user") from None
    loss = {k: _log_loss(full.head(k).predict_proba(X_va), y_va) for k in cfg.iterations}
    k_best = min(cfg.iterations, key=lambda k: (loss[k], k))
    trees = full.head(k_best)
    p_va = trees.predict_proba(X_va)
    release_va = p_va >= cfg.threshold
    rule_va = rule_releases(X_va)
    record = {
        "config": {**asdict(cfg), "iterations": list(cfg.iterations)},  # as JSON reads it
        "train_clips": len(train), "val_clips": len(val),
        "train_pairs": int(y_tr.size), "train_released": int(y_tr.sum()),
        "val_pairs": int(y_va.size), "val_released": int(y_va.sum()),
        "iterations": k_best, "val_log_loss": {str(k): v for k, v in loss.items()},
        "val_auc": roc_auc(p_va, y_va),
        **_precision_recall("val", release_va, y_va),
        **_precision_recall("val_rule", rule_va, y_va),
    }
    return ReleaseModel(trees, cfg.threshold, record)
