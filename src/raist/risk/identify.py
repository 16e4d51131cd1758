"""``raist identify``: a trained model + a dataset split (or a video) -> risk predictions.

The checkpoint's record names the features the network was trained on (backbone, weights,
context); the same extractor is rebuilt here, so a model only ever sees features of its kind.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

from raist.config import RiskConfig
from raist.data.clip import Clip
from raist.features.cache import FeatureExtractor, build_extractor
from raist.features.config import FeatureConfig
from raist.features.weights import WeightsUnavailableError
from raist.risk.intervention import identify_risk
from raist.risk.predictions import RiskPrediction, write_predictions
from raist.train.checkpoint import CheckpointError, load_model

if TYPE_CHECKING:
    from raist.perception.config import ExtractConfig
    from raist.perception.extract import FrontEnd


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


def _load(ckpt: str | os.PathLike[str]) -> tuple[Any, dict[str, Any]]:
    """The network and its record, or an ``IdentifyError`` naming what is wrong."""
    try:
        return load_model(ckpt)
    except CheckpointError as err:
        raise IdentifyError(str(err)) from None


def identify_dataset(
    ckpt: str | os.PathLike[str],
    data: str | os.PathLike[str],
    split: str,
    out: str | os.PathLike[str],
    *,
    delta: float | None = None,
    delta_for: str = "f1",
    groups: bool = True,
    cache_dir: str | os.PathLike[str] | None = None,
    feature_weights: str | None = None,
) -> str:
    """Identify risk objects on a dataset split and write the predictions as JSON lines.

    ``delta`` None uses the checkpoint's threshold validated for ``delta_for``
    (``recorded_delta``).

    Returns:
        A one-line summary.
    """
    from raist.data.store import ClipStore
    from raist.features.dataset import default_cache_dir, load_with_features

    model, record = _load(ckpt)
    try:
        store = ClipStore(data)
        ids = store.ids(split)
    except (FileNotFoundError, ValueError, KeyError) as err:
        raise IdentifyError(err.args[0] if err.args else str(err)) from None
    if not ids:
        raise IdentifyError(f"split {split!r} of {data} holds no clips")
    extractor = feature_extractor_for(record, cache_dir or default_cache_dir(data),
                                      feature_weights=feature_weights)
    clips = load_with_features(store, ids, extractor, desc=split)
    delta = recorded_delta(record, delta, delta_for)
    preds = identify_risk(model, clips, delta=delta, groups=groups)
    n = write_predictions(out, preds)
    fired = sum(p.fired for p in preds)
    return f"{n} clips of {data} [{split}], {fired} fired (P(stop) >= {delta}) -> {out}"


def identify_video(
    ckpt: str | os.PathLike[str],
    video: str | os.PathLike[str],
    out: str | os.PathLike[str],
    config: ExtractConfig,
    front: FrontEnd,
    *,
    intrinsics_file: str | os.PathLike[str] | None = None,
    delta: float | None = None,
    delta_for: str = "f1",
    groups: bool = True,
    feature_weights: str | None = None,
) -> str:
    """Video -> clips (detect, track, depth, 3-D) -> risk identification -> annotated mp4.

    Writes ``out`` (the mp4), a JSON of the same stem (per-frame boxes, scores and P(stop)) and
    ``<stem>.predictions.jsonl`` (one prediction per clip).

    Returns:
        A one-line summary.
    """
    from raist.perception.errors import PerceptionError
    from raist.perception.extract import extract_clips

    if Path(out).suffix.lower() != ".mp4":
        raise IdentifyError(f"--out {out}: with --video the output is an .mp4 file")
    model, record = _load(ckpt)  # before decoding, so a bad checkpoint fails at once
    extractor = feature_extractor_for(record, None, feature_weights=feature_weights)
    delta = recorded_delta(record, delta, delta_for)
    try:
        clips = extract_clips(video, config, front.detector, front.tracker, front.depth,
                              intrinsics_file=intrinsics_file)
    except (PerceptionError, ValueError) as err:
        raise IdentifyError(str(err)) from None
    preds = identify_risk(model, extractor.with_features(clips), delta=delta, groups=groups)
    stem = Path(out).with_suffix("")
    write_predictions(f"{stem}.predictions.jsonl", preds)
    json_path = annotate_video_clips(clips, preds, out, delta=delta,
                                     meta={"video": str(video), "checkpoint": str(ckpt)})
    fired = [p for p in preds if p.fired]
    return (f"{len(clips)} clips of {video}, {len(fired)} Stop (P(stop) >= {delta}) -> {out}, "
            f"{json_path}")


def annotate_video_clips(
    clips: list[Clip], preds: list[RiskPrediction], out: str | os.PathLike[str],
    *, delta: float, meta: dict[str, Any] | None = None,
) -> Path:
    """One annotated mp4 over consecutive clips: per-clip risk scores, P(stop) per frame."""
    import numpy as np

    from raist.viz.video import write_annotated_video

    frames, boxes, ids, scores, chosen, p_stop = [], [], [], [], [], []
    for clip, pred in zip(clips, preds, strict=True):
        if clip.frames is None:
            raise IdentifyError(f"clip {clip.clip_id!r} has no frames to draw")
        for t in range(clip.num_frames):
            rows = np.flatnonzero(clip.tracks.present[:, t])
            frames.append(clip.frames[t])
            boxes.append(clip.tracks.boxes[rows, t])
            ids.append(clip.tracks.track_ids[rows])
            scores.append(pred.scores)
            chosen.append(pred.risk_id)
            p_stop.append(pred.p_stop if pred.p_stop is not None else float("nan"))
    return write_annotated_video(np.stack(frames), boxes, ids, scores, chosen,
                                 np.asarray(p_stop), out, threshold=delta, meta=meta)
