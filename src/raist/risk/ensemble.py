"""Risk identification with an ensemble of independently trained networks.

Each member scores every clip as in ``identify_risk``; the ensemble's predictive distribution is
the members' mean: ``P(Stop) = mean_k P_k(Stop)`` and ``s_i = mean_k P_k(Go | clip without
track i)``. The two-stage rule then applies to these means, so an ensemble fires, ranks and
names its risk object exactly as one network would, with less of the variance that a single
training run carries over from its seed. Members with a removal head: the ensemble's masked
scores and ``f_i`` are the members' means, blended as one network's
(``raist.risk.intervention.blend_scores``), and kept in ``extra`` for ``reblend``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from raist.config import RiskConfig
from raist.data.clip import Clip
from raist.model import RAIST
from raist.risk.intervention import (
    QueueRelease,
    blend_scores,
    decide,
    head_parts,
    identify_risk,
)
from raist.risk.predictions import RiskGroup, RiskPrediction


def average_predictions(
    clips: Sequence[Clip], members: Sequence[Sequence[RiskPrediction]], delta: float = 0.5,
    head_weight: float = RiskConfig.head_weight,
) -> list[RiskPrediction]:
    """The mean of several members' predictions of the same clips, decided at ``delta``.

    Args:
        clips: the clips, in the members' order.
        members: one prediction list per member, each made at delta = 0 (so every clip with
            agents has all its scores) in the order of ``clips``.
        delta: Stop threshold applied to the mean P(Stop).
        head_weight: w of the blend when every member kept the parts of one (module docstring).

    Returns:
        One prediction per clip (``method`` = "raist"). A group's score is its mean over the
        members that tried it.

    Raises:
        ValueError: no members, a member of another length or clip order, or a member without
            P(Stop).
    """
    if not members:
        raise ValueError("average_predictions: no member predictions to average")
    for k, preds in enumerate(members):
        if len(preds) != len(clips):
            raise ValueError(f"ensemble member {k} has {len(preds)} predictions for "
                             f"{len(clips)} clips; identify the same clips with every member")
    out = []
    for c, clip in enumerate(clips):
        row = [preds[c] for preds in members]
        for k, p in enumerate(row):
            if p.clip_id != clip.clip_id:
                raise ValueError(f"ensemble member {k} predicts clip {p.clip_id!r} where "
                                 f"{clip.clip_id!r} was expected; keep the clips in one order")
            if p.p_stop is None:
                raise ValueError(f"ensemble member {k} has no P(stop) for clip {p.clip_id!r}")
            missing = [t for t in clip.tracks.track_ids.tolist() if t not in p.scores]
            if missing:
                raise ValueError(f"ensemble member {k} has no removal score for tracks "
                                 f"{missing[:5]} of clip {p.clip_id!r}; identify every "
                                 "member's clips with identify_risk (a score for every track)")
        p_stop = sum(float(p.p_stop) for p in row if p.p_stop is not None) / len(row)
        ids = clip.tracks.track_ids.tolist()
        scores = {tid: sum(p.scores[tid] for p in row) / len(row) for tid in ids}
        tried: dict[tuple[int, ...], list[float]] = {}
        for p in row:
            for g in p.groups:
                tried.setdefault(g.track_ids, []).append(g.score)
        groups = tuple(RiskGroup(key, sum(v) / len(v)) for key, v in tried.items())
        agent = [p.p_agent_cause for p in row]
        p_agent = (None if any(a is None for a in agent)
                   else sum(float(a) for a in agent if a is not None) / len(agent))
        parts: dict[str, dict[int, float]] = {}
        kept = [head_parts(p) for p in row]
        if ids and all(k is not None for k in kept):
            parts = {key: {tid: sum(k[i][tid] for k in kept if k is not None) / len(row)
                           for tid in ids} for i, key in enumerate(("masked", "frees"))}
            scores = blend_scores(parts["masked"], parts["frees"], p_stop, head_weight)
        prediction = decide(clip, p_stop, scores, groups, delta, p_agent_cause=p_agent)
        prediction.extra.update(parts)
        out.append(prediction)
    return out


def identify_risk_ensemble(
    models: Sequence[RAIST],
    clips: Sequence[Clip],
    *,
    delta: float = 0.5,
    groups: bool = True,
    group_sizes: Sequence[int] = (2, 3),
    group_candidates: int = 4,
    batch_size: int = 64,
    progress: Callable[[int], object] | None = None,
    head_weight: float = RiskConfig.head_weight,
    intent: str = RiskConfig.intent,
    queue_release: QueueRelease = RiskConfig.queue_release,
    queue_gate: float | None = RiskConfig.queue_gate,
) -> list[RiskPrediction]:
    """Two-stage causal risk identification with the members' mean (module docstring).

    Every member runs ``identify_risk`` at delta = 0 (its groups on every clip), then
    ``average_predictions`` decides at ``delta``. One model is ``identify_risk`` itself.
    ``progress`` is called with the number of clips each member has done after each chunk
    (``len(models) * len(clips)`` in all).
    """
    if not models:
        raise ValueError("identify_risk_ensemble: no models")
    if len(models) == 1:
        return identify_risk(models[0], clips, delta=delta, groups=groups,
                             group_sizes=group_sizes, group_candidates=group_candidates,
                             batch_size=batch_size, progress=progress,
                             head_weight=head_weight, intent=intent,
                             queue_release=queue_release, queue_gate=queue_gate)
    members = [identify_risk(m, clips, delta=0.0, groups=groups, group_sizes=group_sizes,
                             group_candidates=group_candidates, batch_size=batch_size,
                             progress=progress, intent=intent, queue_release=queue_release,
                             queue_gate=queue_gate)
               for m in models]
    return average_predictions(clips, members, delta=delta, head_weight=head_weight)
