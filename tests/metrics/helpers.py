"""Hand-built clips and predictions of the evaluator's tests."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from raist.data.clip import Clip, Labels, Tracks
from raist.data.vocab import AGENT_CAUSES, STIMULI
from raist.risk.predictions import RiskPrediction

T = 4
K = np.array([[178, 0, 178], [0, 178, 100], [0, 0, 1]], np.float32)


def hand_clip(clip_id, boxes, cause=None, risk_ids=(), risk_groups=(), present=None,
              stop=True):
    """Tracks with ids 1..N and a fixed box each (boxes: {id: [x1, y1, x2, y2]})."""
    ids = sorted(boxes)
    N = len(ids)
    arr = np.zeros((N, T, 4), np.float32)
    for n, i in enumerate(ids):
        arr[n] = boxes[i]
    pres = np.ones((N, T), bool)
    for i, frames in (present or {}).items():
        pres[ids.index(i)] = False
        pres[ids.index(i), frames] = True
        arr[ids.index(i), ~pres[ids.index(i)]] = np.nan
    stim = np.zeros(T, np.int64)
    if stop:
        stim[2:] = STIMULI.index("stop")  # from the key frame on
    tracks = Tracks(
        track_ids=np.array(ids, np.int64), category=np.full(N, 2, np.int64), boxes=arr,
        present=pres, position=np.ones((N, T, 3), np.float32),
    )
    labels = Labels(stim, cause=cause, risk_ids=risk_ids, risk_groups=risk_groups, key_frame=2)
    return Clip(clip_id, K, tracks, np.zeros(T, np.float32), labels)


def pred(clip_id, method, fired, risk_id=None, box=None, p_stop=None):
    """A prediction of ``method`` for ``clip_id``."""
    return RiskPrediction(clip_id, method, fired, p_stop=p_stop, risk_id=risk_id, risk_box=box)


#: The risk object's box and the other agent's box of ``two_agent_set``.
RISK_BOX, OTHER_BOX = (0, 0, 100, 100), (200, 0, 300, 100)


def two_agent_set(
    per_cause: int | Sequence[int] = 5,
    no_agent: Sequence[str | None] = (None, "sign", "red_light"),
    unscorable: int = 0,
) -> list[Clip]:
    """Clips with agents 1 (the risk object, at ``RISK_BOX``) and 2 (at ``OTHER_BOX``).

    ``per_cause`` clips of each cause of ``AGENT_CAUSES`` (ids ``CAUSE-k``), one no-agent clip per
    entry of ``no_agent`` (ids ``none-k``: cause None is a Go clip), and ``unscorable`` crossing
    vehicle clips without a risk id (ids ``unscorable-k``).
    """
    counts = [per_cause] * len(AGENT_CAUSES) if isinstance(per_cause, int) else list(per_cause)
    boxes = {1: list(RISK_BOX), 2: list(OTHER_BOX)}
    clips = [hand_clip(f"{cause}-{k}", boxes, cause, (1,))
             for cause, n in zip(AGENT_CAUSES, counts, strict=True) for k in range(n)]
    clips += [hand_clip(f"none-{k}", boxes, cause, stop=cause is not None)
              for k, cause in enumerate(no_agent)]
    clips += [hand_clip(f"unscorable-{k}", boxes, "crossing_vehicle") for k in range(unscorable)]
    return clips


def name(clip: Clip, method: str, agent: int | None) -> RiskPrediction:
    """A prediction of ``method`` that names ``agent`` (1 or 2) with its box, or does not fire."""
    if agent is None:
        return pred(clip.clip_id, method, False)
    return pred(clip.clip_id, method, True, agent, RISK_BOX if agent == 1 else OTHER_BOX)


def always_right(clips: Sequence[Clip], method: str = "right") -> list[RiskPrediction]:
    """Names the risk object on every clip with one, and fires on no other clip."""
    return [name(c, method, 1 if c.labels and c.labels.risk_ids else None) for c in clips]


def always_wrong(clips: Sequence[Clip], method: str = "wrong") -> list[RiskPrediction]:
    """Names agent 2 on every clip (a false alarm on every no-agent clip)."""
    return [name(c, method, 2) for c in clips]
