"""Risk-identification baselines in one registry: random selection, range, a supervised reference.

Random and range need no training. Both look only at the agents present at the clip's key frame
and fire whenever there is one (they have no notion of Stop/Go, so ``p_stop`` is null and they
fire on Go clips too, which the false-alarm rate shows). A clip with no agent present at the key
frame gets ``fired = False``.

- random selection (paper Table I, "Random Selection"): a uniformly random present agent; each
  present agent gets a score drawn from U(0, 1) and the highest wins, which is a uniform choice.
  Each clip draws from its own generator, seeded by the run's seed and the clip's id
  (``clip_generator``), so a clip's pick does not depend on which clips come before it: a
  subset, or the same clips in another order, gets the same picks.
- range: the nearest present agent in 3-D (norm of ``tracks.position`` at the key frame); its
  score is 1 / distance.

``supervised-tracks`` (``raist.risk.supervised``) is trained on the dataset's training split and
chooses its thresholds on validation: a per-track classifier told the risk objects, reported as
the ceiling that plain track numbers give. ``BASELINES`` maps each name to a function of the
clips to predict and a ``BaselineContext``; adding a baseline adds one entry.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from tqdm import tqdm

from raist.data.clip import Clip
from raist.risk.predictions import RiskPrediction
from raist.risk.supervised import SupervisedTracksConfig

#: Smallest distance used in the range score 1 / distance [m], so that the score stays finite.
MIN_DISTANCE = 1e-3


def _pick(clip: Clip, method: str, scores: np.ndarray, rows: np.ndarray) -> RiskPrediction:
    """The prediction naming the present agent of highest score (``rows`` are track rows)."""
    kf = clip.key_frame
    tr = clip.tracks
    if rows.size == 0:
        return RiskPrediction(clip.clip_id, method, fired=False, key_frame=kf)
    best = int(rows[int(np.argmax(scores))])
    box = tr.boxes[best, kf]
    return RiskPrediction(
        clip_id=clip.clip_id,
        method=method,
        fired=True,
        scores={int(tr.track_ids[r]): float(s) for r, s in zip(rows, scores, strict=True)},
        risk_id=int(tr.track_ids[best]),
        risk_box=(float(box[0]), float(box[1]), float(box[2]), float(box[3])),
        key_frame=kf,
    )


def clip_generator(seed: int, clip_id: str) -> np.random.Generator:
    """The random baseline's generator for one clip: a function of the seed and the clip id only.

    The id enters through the first 8 bytes of its SHA-256, so the stream is the same in every
    process and Python version (``hash`` of a string is salted per process).
    """
    if seed < 0:
        raise ValueError(f"random baseline: seed {seed} is negative; use a seed >= 0")
    digest = hashlib.sha256(clip_id.encode("utf-8")).digest()
    return np.random.default_rng((int(seed), int.from_bytes(digest[:8], "little")))


def random_baseline(clip: Clip, seed: int = 0) -> RiskPrediction:
    """A uniformly random agent among those present at the key frame.

    Args:
        clip: the clip.
        seed: the run's seed; with the clip id it seeds the clip's own generator
            (``clip_generator``), so the pick is the same whatever clips are run beside it.
    """
    rows = np.flatnonzero(clip.tracks.present[:, clip.key_frame])
    return _pick(clip, "random", clip_generator(seed, clip.clip_id).random(rows.size), rows)


def range_baseline(clip: Clip) -> RiskPrediction:
    """The agent present at the key frame nearest to the camera in 3-D (score 1 / distance)."""
    kf = clip.key_frame
    rows = np.flatnonzero(clip.tracks.present[:, kf])
    dist = np.linalg.norm(clip.tracks.position[rows, kf].astype(np.float64), axis=-1)
    return _pick(clip, "range", 1.0 / np.maximum(dist, MIN_DISTANCE), rows)


@dataclass(frozen=True)
class BaselineContext:
    """What a baseline may use besides the clips it predicts."""

    seed: int = 0  # seed of the random baseline (with each clip's id, ``clip_generator``)
    train: Callable[[], list[Clip]] | None = None  # labelled training clips, loaded on demand
    val: Callable[[], list[Clip]] | None = None  # labelled validation clips, loaded on demand
    delta: float | None = None  # Stop threshold of a method with P(Stop) (None: chosen on val)
    epsilon: float | None = None  # its naming threshold (None: chosen on val)
    model_in: str | None = None  # a saved model to use instead of training one
    model_out: str | None = None  # where to save the trained model
    progress: bool = False  # show progress bars
    supervised: SupervisedTracksConfig = field(default_factory=SupervisedTracksConfig)
    # settings of supervised-tracks


def _random(clips: Sequence[Clip], ctx: BaselineContext) -> list[RiskPrediction]:
    bar = tqdm(clips, desc="baseline random", unit="clip", disable=not ctx.progress)
    return [random_baseline(c, ctx.seed) for c in bar]


def _range(clips: Sequence[Clip], ctx: BaselineContext) -> list[RiskPrediction]:
    bar = tqdm(clips, desc="baseline range", unit="clip", disable=not ctx.progress)
    return [range_baseline(c) for c in bar]


def _supervised_tracks(clips: Sequence[Clip], ctx: BaselineContext) -> list[RiskPrediction]:
    from raist.risk.supervised import run_supervised_tracks

    trained = ctx.model_in is None
    if trained and (ctx.train is None or ctx.val is None):
        raise ValueError("supervised-tracks needs the training and validation clips (or a "
                         "saved model)")
    return run_supervised_tracks(
        clips, train=ctx.train() if trained and ctx.train else None,
        val=ctx.val() if trained and ctx.val else None,
        cfg=ctx.supervised, delta=ctx.delta,
        epsilon=ctx.epsilon, model_in=ctx.model_in, model_out=ctx.model_out,
        progress=ctx.progress)


#: The baselines by the name written in the ``method`` field.
BASELINES: dict[str, Callable[[Sequence[Clip], BaselineContext], list[RiskPrediction]]] = {
    "random": _random,
    "range": _range,
    "supervised-tracks": _supervised_tracks,
}


def run_baseline(
    clips: Sequence[Clip], method: str, seed: int = 0, *, progress: bool = False,
    context: BaselineContext | None = None,
) -> list[RiskPrediction]:
    """Run one baseline over clips (in the order given).

    Args:
        clips: the clips.
        method: a key of ``BASELINES``.
        seed: seed of ``random`` (each clip's pick depends on it and the clip id only);
            ignored with ``context``.
        progress: show a progress bar; ignored with ``context``.
        context: training data, thresholds and files of a trained baseline.

    Raises:
        ValueError: for an unknown ``method``, or a trained one without its data.
    """
    if method not in BASELINES:
        raise ValueError(f"unknown baseline {method!r}; expected one of {tuple(BASELINES)}")
    ctx = context or BaselineContext(seed=seed, progress=progress)
    return BASELINES[method](list(clips), ctx)
