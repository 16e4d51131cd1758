"""``raist identify``: a trained model + a dataset split (or a video) -> risk predictions.

The checkpoint's record names the features the network was trained on (backbone, weights,
context); the same extractor is rebuilt here, so a model only ever sees features of its kind.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from raist.config import RiskConfig
from raist.data.clip import Clip
from raist.data.intent import INTENT_SOURCES, INTENTS, with_ego_intent
from raist.features.cache import FeatureExtractor, build_extractor
from raist.features.config import FeatureConfig
from raist.features.weights import WeightsUnavailableError
from raist.io import error_message
from raist.risk.ensemble import identify_risk_ensemble
from raist.risk.intervention import QueueRelease
from raist.risk.predictions import RiskPrediction, write_predictions
from raist.train.checkpoint import CheckpointError, load_method

if TYPE_CHECKING:
    from raist.perception.config import ExtractConfig
    from raist.perception.extract import FrontEnd


PathLike = str | os.PathLike[str]


class IdentifyError(Exception):
    """A user-facing failure of identification (bad checkpoint, data, weights)."""


def feature_extractor_for(
    record: dict[str, Any],
    cache_dir: str | os.PathLike[str] | None,
    *,
    feature_weights: str | None = None,
) -> FeatureExtractor:
    """The feature extractor a checkpoint was trained with.

    Raises:
        IdentifyError: the record has no feature settings or their weights are unavailable.
    """
    settings = record.get("features")
    if not isinstance(settings, dict):
        raise IdentifyError("the checkpoint does not record its feature settings; "
                            "train it with raist train")
    if feature_weights is not None:
        settings = {**settings, "weights": None if feature_weights == "none" else feature_weights}
    try:
        return build_extractor(FeatureConfig(**settings), cache_dir, progress=False)
    except (WeightsUnavailableError, TypeError, ValueError) as err:
        raise IdentifyError(f"cannot rebuild the checkpoint's features: {err}") from None


def recorded_delta(record: dict[str, Any], delta: float | None, delta_for: str = "f1") -> float:
    """``delta`` if given, else the threshold ``raist train`` chose on validation, else 0.5.

    ``delta_for``: the validation objective of the recorded threshold, ``"f1"`` (``delta``) or
    ``"macc"`` (``delta_macc``; checkpoints without it fall back to ``delta``).
    """
    if delta is not None:
        return delta
    if delta_for not in ("f1", "macc"):
        raise IdentifyError(f"delta_for: expected 'f1' or 'macc', got {delta_for!r}")
    key = "delta_macc" if delta_for == "macc" and "delta_macc" in record else "delta"
    return float(record.get(key, RiskConfig().delta))


def _load(ckpt: PathLike) -> tuple[str, Any, dict[str, Any]]:
    """The method, network and record, or an ``IdentifyError`` naming what is wrong."""
    try:
        return load_method(ckpt)
    except CheckpointError as err:
        raise IdentifyError(str(err)) from None


def load_members(ckpts: PathLike | Sequence[PathLike]) -> tuple[str, list[Any], dict[str, Any]]:
    """One or several checkpoints (an ensemble): their method, networks, the first's record.

    Raises:
        IdentifyError: no checkpoint, one cannot be loaded, several that are not all RAIST
            networks (an ensemble averages RAIST networks), or they were trained on different
            features (an ensemble's members must all read the same features).
    """
    paths = [ckpts] if isinstance(ckpts, (str, os.PathLike)) else list(ckpts)
    if not paths:
        raise IdentifyError("no checkpoint given: pass --ckpt RUN/best.pt (once per network)")
    loaded = [_load(p) for p in paths]
    methods = [m for m, _, _ in loaded]
    if len(paths) > 1 and set(methods) != {"raist"}:
        raise IdentifyError(
            f"{len(paths)} checkpoints of methods {methods}: an ensemble averages RAIST "
            "networks; identify with the other methods' checkpoints one at a time")
    first = loaded[0][2].get("features")
    for path, (_, _, record) in zip(paths[1:], loaded[1:], strict=True):
        if record.get("features") != first:
            raise IdentifyError(
                f"{path} was trained on other features than {paths[0]} "
                f"({record.get('features')} vs {first}); an ensemble needs one kind of features")
    return methods[0], [model for _, model, _ in loaded], loaded[0][2]


def _identify(method: str, models: Sequence[Any], clips: Sequence[Clip], *, delta: float,
              groups: bool, head_weight: float | None = None,
              intent: str = RiskConfig.intent,
              queue_release: QueueRelease = RiskConfig.queue_release,
              queue_gate: float | None = RiskConfig.queue_gate) -> list[RiskPrediction]:
    """RAIST's (ensemble) identification, or the method's own (``raist.methods``)."""
    from raist.methods import identify

    weight = RiskConfig().head_weight if head_weight is None else head_weight
    if method == "raist":
        return identify_risk_ensemble(models, clips, delta=delta, groups=groups,
                                      head_weight=weight, intent=intent,
                                      queue_release=queue_release, queue_gate=queue_gate)
    return identify(method, models[0], clips, RiskConfig(
        delta=delta, groups=groups, head_weight=weight, intent=intent,
        queue_release=queue_release, queue_gate=queue_gate))


def ensemble_delta(record: dict[str, Any], delta: float | None, delta_for: str,
                   members: int) -> float:
    """``recorded_delta`` for one network; an ensemble needs its own threshold."""
    if members > 1 and delta is None:
        raise IdentifyError(
            f"{members} checkpoints: the thresholds recorded in each do not apply to their mean; "
            "give --delta, or --choose-delta-on SPLIT to choose it on a labelled split (e.g. val)")
    return recorded_delta(record, delta, delta_for)


def check_delta(delta: float | None) -> None:
    """Raise IdentifyError unless ``delta`` is None or a probability in [0, 1]."""
    if delta is not None and not 0.0 <= delta <= 1.0:  # False for NaN too
        raise IdentifyError(f"--delta is a threshold on P(Stop) in [0, 1], got {delta}")


def check_method_reads(method: str, *, head_weight: float | None = None,
                       queue_release: QueueRelease = False,
                       queue_gate: float | None = None) -> None:
    """Raise IdentifyError where a flag is given that ``method``'s identification never reads.

    The flags are RAIST's (``MethodSpec.reads``): ``--head-weight``, ``--queue-release`` or
    ``--release-model``, and ``--queue-gate``; a method that does not read them would give the
    predictions of its own rule under a command that asked for another.
    """
    from raist.methods import get_method

    reads = get_method(method).reads
    given = [(flag, field) for flag, field, value in (
        ("--head-weight", "head_weight", head_weight is not None),
        ("--queue-release / --release-model", "queue_release", bool(queue_release)),
        ("--queue-gate", "queue_gate", queue_gate is not None)) if value]
    unread = [flag for flag, field in given if field not in reads]
    if unread:
        raise IdentifyError(f"{', '.join(unread)}: the checkpoint's method {method!r} does not "
                            "read it (RAIST's identification does); leave it out")


def check_queue_gate(queue_gate: float | None) -> None:
    """Raise IdentifyError unless ``queue_gate`` is None or a probability in [0, 1]."""
    if queue_gate is not None and not 0.0 <= queue_gate <= 1.0:  # False for NaN too
        raise IdentifyError(f"--queue-gate is a threshold on the removal head's P(removing an "
                            f"agent lets the ego go) in [0, 1], got {queue_gate}")


def tuning_grids(delta_for: str, epsilon: float | None,
                 removals: bool) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The epsilons and taus that ``--choose-delta-on`` searches with delta.

    A given ``epsilon`` is the rule applied to the split read, so delta and tau are chosen with
    it; otherwise epsilon is searched only for ``"f1"`` and a method that scores removals. The
    cause gate tau is searched only for ``"f1"`` (mAcc never gains from naming fewer).
    """
    from raist.risk.threshold import EPSILON_GRID, TAU_GRID

    taus = TAU_GRID if delta_for == "f1" else (0.0,)
    if epsilon is not None:
        return (epsilon,), taus
    if delta_for == "f1" and removals:
        return EPSILON_GRID, taus
    return (0.0,), taus


def identify_dataset(
    ckpt: PathLike | Sequence[PathLike],
    data: PathLike,
    split: str,
    out: PathLike,
    *,
    delta: float | None = None,
    delta_for: str = "f1",
    choose_delta_on: str | None = None,
    epsilon: float | None = None,
    head_weight: float | None = None,
    groups: bool = True,
    cache_dir: PathLike | None = None,
    feature_weights: str | None = None,
    name: str | None = None,
    intent: str = RiskConfig.intent,
    queue_release: QueueRelease = RiskConfig.queue_release,
    queue_gate: float | None = RiskConfig.queue_gate,
) -> str:
    """Identify risk objects on a dataset split and write the predictions as JSON lines.

    ``epsilon`` is the third stage's least rise of P(Go) (``raist.risk.threshold``): a fired
    clip whose best removal raises P(Go) by less names nobody. None: 0, or, with
    ``choose_delta_on`` and ``delta_for`` = "f1", chosen on that split with delta.
    ``head_weight`` is the blend of a network with a removal head
    (``raist.risk.intervention``); None: ``RiskConfig.head_weight``, or, with
    ``choose_delta_on``, the one of the best mean mAcc there (before the thresholds).
    ``name`` replaces the method name in the predictions (None: the network's method).
    ``intent`` is where a network that reads the ego's intent takes it from
    (``raist.data.intent.INTENT_SOURCES``), on ``choose_delta_on`` and ``split`` alike, and
    ``queue_release`` and ``queue_gate`` RAIST's queue release
    (``raist.risk.intervention.queue_held``).

    ``ckpt`` is one checkpoint or several (an ensemble: the members' mean P(Stop) and s_i,
    ``raist.risk.ensemble``). ``delta`` None uses, with ``choose_delta_on``, the threshold
    best for ``delta_for`` on that labelled split of ``data``; else the one checkpoint's
    recorded threshold (``recorded_delta``).

    Returns:
        A one-line summary.
    """
    from raist.data.store import ClipStore
    from raist.features.dataset import default_cache_dir, load_with_features
    from raist.methods import get_method
    from raist.risk.intervention import reblend
    from raist.risk.threshold import (
        choose_head_weight,
        choose_thresholds,
        has_head_parts,
        with_threshold,
    )

    if head_weight is not None and not 0.0 <= head_weight <= 1.0:
        raise IdentifyError(f"--head-weight must be in [0, 1], got {head_weight}")
    check_delta(delta)
    check_queue_gate(queue_gate)
    if name is not None and not name.strip():
        raise IdentifyError("--name: give the predictions a method name, e.g. raist-ens")
    if intent not in INTENT_SOURCES:
        raise IdentifyError(f"--intent: expected one of {INTENT_SOURCES}, got {intent!r}")
    method, models, record = load_members(ckpt)
    check_method_reads(method, head_weight=head_weight, queue_release=queue_release,
                       queue_gate=queue_gate)
    removals = get_method(method).removal_scores
    if epsilon and not removals:
        raise IdentifyError(f"--epsilon: method {method!r} does not score removals, so no "
                            "least rise of P(Go) applies; leave --epsilon out")
    if epsilon is not None and not epsilon >= 0:  # NaN too
        raise IdentifyError(f"--epsilon must be >= 0 (a rise of P(Go)), got {epsilon}")
    try:
        store = ClipStore(data)
        ids = store.ids(split)
        tune_ids = store.ids(choose_delta_on) if choose_delta_on is not None else []
    except (FileNotFoundError, ValueError, KeyError) as err:
        raise IdentifyError(error_message(err)) from None
    if not ids:
        raise IdentifyError(f"split {split!r} of {data} holds no clips")
    tau = 0.0  # the cause gate, chosen with the thresholds on --choose-delta-on
    extractor = feature_extractor_for(record, cache_dir or default_cache_dir(data),
                                      feature_weights=feature_weights)
    if choose_delta_on is not None and delta is None:
        if not tune_ids:
            raise IdentifyError(f"--choose-delta-on {choose_delta_on}: that split of {data} "
                                "holds no clips")
        tune = load_with_features(store, tune_ids, extractor, desc=choose_delta_on)
        if not any(c.labels is not None for c in tune):
            raise IdentifyError(f"--choose-delta-on {choose_delta_on}: its clips have no labels")
        scored = _identify(method, models, tune, delta=0.0, groups=False,
                           head_weight=head_weight, intent=intent,
                           queue_release=queue_release, queue_gate=queue_gate)
        if head_weight is None and has_head_parts(scored):
            head_weight, _ = choose_head_weight(tune, scored)
            scored = reblend(tune, scored, head_weight)
        epsilons, taus = tuning_grids(delta_for, epsilon, removals)
        chosen = choose_thresholds(tune, scored, epsilons=epsilons, objective=delta_for,
                                   taus=taus)
        delta = chosen.delta
        epsilon = chosen.epsilon if epsilon is None else epsilon
        tau = chosen.tau
    delta = ensemble_delta(record, delta, delta_for, len(models))
    clips = load_with_features(store, ids, extractor, desc=split)
    if epsilon or tau:
        preds = with_threshold(_identify(method, models, clips, delta=0.0, groups=groups,
                                         head_weight=head_weight, intent=intent,
                                         queue_release=queue_release, queue_gate=queue_gate),
                               delta, epsilon or 0.0, tau)
    else:
        preds = _identify(method, models, clips, delta=delta, groups=groups,
                          head_weight=head_weight, intent=intent,
                          queue_release=queue_release, queue_gate=queue_gate)
    if name is not None:
        preds = [dataclasses.replace(p, method=name) for p in preds]
    n = write_predictions(out, preds)
    fired = sum(p.fired for p in preds)
    networks = f" with the mean of {len(models)} networks" if len(models) > 1 else ""
    third = f", naming one where a removal raises P(Go) by >= {epsilon}" if epsilon else ""
    if tau:
        third += f" and P(agent cause) >= {tau}"
    if has_head_parts(preds):
        third += (f"; removal head blended at w = "
                  f"{RiskConfig().head_weight if head_weight is None else head_weight}")
    return (f"{n} clips of {data} [{split}]{networks}, {fired} fired (P(stop) >= {delta}"
            f"{third}) -> {out}")


def identify_video(
    ckpt: PathLike | Sequence[PathLike],
    video: PathLike,
    out: PathLike,
    config: ExtractConfig,
    front: FrontEnd,
    *,
    intrinsics_file: PathLike | None = None,
    delta: float | None = None,
    delta_for: str = "f1",
    groups: bool = True,
    feature_weights: str | None = None,
    ego_intent: str | None = None,
    intent: str = RiskConfig.intent,
    queue_release: QueueRelease = RiskConfig.queue_release,
    queue_gate: float | None = RiskConfig.queue_gate,
) -> str:
    """Video -> clips (detect, track, depth, 3-D) -> risk identification -> annotated mp4.

    Writes ``out`` (the mp4), a JSON of the same stem (per-frame boxes, scores and P(stop)) and
    ``<stem>.predictions.jsonl`` (one prediction per clip). ``ego_intent`` ("left", "right",
    "straight"; ``raist.data.intent``) is given to every clip, for a network trained with
    ``--ego-intent``; None leaves it unknown. ``intent`` is where such a network takes it from
    (``raist.data.intent.INTENT_SOURCES``). ``queue_release`` and ``queue_gate`` as for
    ``identify_dataset``
    (a video's clips carry no ego poses, so "still" is read in the camera frame, where it
    holds while the ego stands).

    Returns:
        A one-line summary.
    """
    from raist.perception.errors import PerceptionError
    from raist.perception.extract import extract_clips

    if Path(out).suffix.lower() != ".mp4":
        raise IdentifyError(f"--out {out}: with --video the output is an .mp4 file")
    if ego_intent is not None and ego_intent not in INTENTS:
        raise IdentifyError(f"--ego-intent: expected one of {INTENTS}, got {ego_intent!r}")
    if intent not in INTENT_SOURCES:
        raise IdentifyError(f"--intent: expected one of {INTENT_SOURCES}, got {intent!r}")
    check_delta(delta)
    check_queue_gate(queue_gate)
    method, models, record = load_members(ckpt)  # before decoding: a bad checkpoint fails at once
    check_method_reads(method, queue_release=queue_release, queue_gate=queue_gate)
    if ego_intent is not None and not any(getattr(getattr(m, "config", None), "ego_intent",
                                                  False) for m in models):
        raise IdentifyError(
            f"--ego-intent {ego_intent}: {_names(ckpt)} does not read the ego's intent (it was "
            "trained without raist train --ego-intent), so the turn would change nothing; "
            "leave --ego-intent out, or pass a network trained with --ego-intent")
    extractor = feature_extractor_for(record, None, feature_weights=feature_weights)
    delta = ensemble_delta(record, delta, delta_for, len(models))
    try:
        clips = extract_clips(video, config, front.detector, front.tracker, front.depth,
                              intrinsics_file=intrinsics_file)
    except (PerceptionError, ValueError) as err:
        raise IdentifyError(str(err)) from None
    if ego_intent is not None:
        clips = with_ego_intent(clips, ego_intent)
    preds = _identify(method, models, extractor.with_features(clips), delta=delta,
                      groups=groups, intent=intent, queue_release=queue_release,
                      queue_gate=queue_gate)
    pred_path = f"{Path(out).with_suffix('')}.predictions.jsonl"
    write_predictions(pred_path, preds)
    json_path = annotate_video_clips(clips, preds, out, delta=delta, fps=config.video.fps,
                                     meta={"video": str(video), "checkpoint": _names(ckpt)})
    fired = [p for p in preds if p.fired]
    return (f"{len(clips)} clips of {video}, {len(fired)} Stop (P(stop) >= {delta}) -> {out}, "
            f"{json_path}, {pred_path}")


def _names(ckpts: PathLike | Sequence[PathLike]) -> str | list[str]:
    if isinstance(ckpts, (str, os.PathLike)):
        return str(ckpts)
    names = [str(c) for c in ckpts]
    return names[0] if len(names) == 1 else names


def annotate_video_clips(
    clips: list[Clip], preds: list[RiskPrediction], out: str | os.PathLike[str],
    *, delta: float, fps: float = 3.0, meta: dict[str, Any] | None = None,
) -> Path:
    """One annotated mp4 over the clips of a video: risk scores and P(stop) per frame.

    Clips that carry their frames' times (``meta["frame_times"]``, as ``extract_clips`` cuts
    them) are laid out on the video's time line: each frame is drawn once, in time order, with
    the prediction of the latest clip that holds it (overlapping clips, the last window that
    covers the video's end), and its time goes into the JSON. Other clips are drawn one after
    the other. ``fps`` is the frame rate of the clips, and of the mp4.
    """
    import numpy as np

    from raist.viz.video import write_annotated_video

    timed = all(isinstance(c.meta.get("frame_times"), list)
                and len(c.meta["frame_times"]) == c.num_frames for c in clips)
    slots: dict[Any, tuple[int, int]] = {}  # (time or position) -> (clip, frame)
    for k, clip in enumerate(clips):
        if clip.frames is None:
            raise IdentifyError(f"clip {clip.clip_id!r} has no frames to draw")
        for t in range(clip.num_frames):
            slots[round(clip.meta["frame_times"][t], 6) if timed else (k, t)] = (k, t)
    frames, boxes, ids, scores, chosen, p_stop = [], [], [], [], [], []
    for k, t in (slots[key] for key in sorted(slots)):
        clip, pred = clips[k], preds[k]
        rows = np.flatnonzero(clip.tracks.present[:, t])
        frames.append(clip.frames[t])  # type: ignore[index]
        boxes.append(clip.tracks.boxes[rows, t])
        ids.append(clip.tracks.track_ids[rows])
        scores.append(pred.scores)
        chosen.append(pred.risk_id)
        p_stop.append(pred.p_stop if pred.p_stop is not None else float("nan"))
    times = sorted(slots) if timed else None
    return write_annotated_video(np.stack(frames), boxes, ids, scores, chosen,
                                 np.asarray(p_stop), out, fps=fps, threshold=delta,
                                 times=times, meta=meta)
