"""Risk-identification baselines that need no training: random selection and range.

Both look only at the agents present at the clip's key frame and fire whenever there is one (they
have no notion of Stop/Go, so ``p_stop`` is null and they fire on Go clips too, which the
false-alarm rate shows). A clip with no agent present at the key frame gets ``fired = False``.

- random selection (paper Table I, "Random Selection"): a uniformly random present agent; each
  present agent gets a score drawn from U(0, 1) and the highest wins, which is a uniform choice.
- range: the nearest present agent in 3-D (norm of ``tracks.position`` at the key frame); its
  score is 1 / distance.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import numpy as np
from tqdm import tqdm

from raist.data.clip import Clip
from raist.risk.predictions import RiskPrediction

#: Names of the baselines, as written in the ``method`` field.
BASELINES: tuple[str, ...] = ("random", "range")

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


def random_baseline(clip: Clip, rng: np.random.Generator) -> RiskPrediction:
    """A uniformly random agent among those present at the key frame.

    Args:
        clip: the clip.
        rng: the random generator (seeded by the caller).
    """
    rows = np.flatnonzero(clip.tracks.present[:, clip.key_frame])
    return _pick(clip, "random", rng.random(rows.size), rows)


def range_baseline(clip: Clip) -> RiskPrediction:
    """The agent present at the key frame nearest to the camera in 3-D (score 1 / distance)."""
    kf = clip.key_frame
    rows = np.flatnonzero(clip.tracks.present[:, kf])
    dist = np.linalg.norm(clip.tracks.position[rows, kf].astype(np.float64), axis=-1)
    return _pick(clip, "range", 1.0 / np.maximum(dist, MIN_DISTANCE), rows)


def run_baseline(
    clips: Iterable[Clip], method: str, seed: int = 0, *, progress: bool = False
) -> list[RiskPrediction]:
    """Run one baseline over clips (in the order given).

    Args:
        clips: the clips.
        method: ``"random"`` or ``"range"``.
        seed: seed of the generator of ``random`` (one generator for the whole run).
        progress: show a progress bar.

    Raises:
        ValueError: for an unknown ``method``.
    """
    rng = np.random.default_rng(seed)
    table: dict[str, Callable[[Clip], RiskPrediction]] = {
        "random": lambda c: random_baseline(c, rng),
        "range": range_baseline,
    }
    if method not in table:
        raise ValueError(f"unknown baseline {method!r}; expected one of {BASELINES}")
    fn = table[method]
    bar = tqdm(clips, desc=f"baseline {method}", unit="clip", disable=not progress)
    return [fn(c) for c in bar]
