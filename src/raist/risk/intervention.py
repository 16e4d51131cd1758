"""Causal risk identification by intervention (paper Sec. IV).

Two-stage inference: the network predicts Stop/Go for the clip; when ``P(Stop) >= delta`` the
risk object is the track whose removal makes Go most likely,
``o = argmax_i s_i`` with ``s_i = P(Go | clip without track i)``.

Removing track i is done by masking its node (``mask[:, :, i] = False``), which the network
guarantees to be exactly the same as rebuilding the clip without the track; so all removals of
a clip are rows of one batched forward, and those rows reuse the forward of the full clip
wherever the masking does not reach (``raist.model.reuse``). Risk groups: the agents that
interact most strongly with the ego node in the last layer's graph are the candidates, and
every subset of the given sizes is removed in one manipulation (also batched).

A network with a removal head (``ModelConfig.removal_head``) also predicts, from the full clip,
``f_i`` = P(removing i lets the ego go | Stop), trained on the outcomes of the simulator's
counterfactual branches, where the other agents react to the removal (a car queued behind the
removed crossing car drives on). Masking cannot show that reaction: the rest of the masked clip
is still as observed. Its estimate of the same interventional quantity is
``h_i = P(Go) + P(Stop) f_i``, and the single-track score is the blend
``s_i = (1 - w) P(Go | clip without i) + w h_i`` (``head_weight`` w; 0 is masking alone).

**Queue release** (``queue_release``) is a hand-built model of that reaction for masking: the
road users that stand in the ego's path just ahead (``track_features.stopped_in_path``) are
taken to wait for what is in front of them, so removing track i also removes the ones of them
nearer to the ego than i (``queue_held``): without the crossing car, the car queued for it
drives on and leaves the ego's path. The nearest of them and anything nearer than the queue
are removed alone, as without the option. With ``queue_gate`` g and a removal head, only the
queued road users k whose own removal the head gives less than g (``f_k < g``) are released
with the track: a queue member that the head holds responsible itself (a car parked in the
lane, the head of a jam) stays. Given a ``raist.risk.release.ReleaseModel`` instead of True,
the release is learnt: removing i removes the queued road users that the model, fitted on the
simulator's branch records of who drove on without whom, gives at least its threshold.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from torch import Tensor, nn

from raist.config import RiskConfig
from raist.data.batch import Batch, collate
from raist.data.clip import Clip
from raist.data.intent import INTENT_SOURCES, intent_vector
from raist.data.vocab import AGENT_CAUSES, CAUSE_CLASSES
from raist.model import RAIST, reuse
from raist.risk.predictions import RiskGroup, RiskPrediction
from raist.risk.release import ReleaseModel
from raist.risk.track_features import stopped_in_path, track_features

if TYPE_CHECKING:
    from raist.methods.spec import StopGoNetwork

#: ``RiskPrediction.method`` of the network's identifications.
METHOD = "raist"
#: What ``queue_release`` takes: off, the hand-built rule (True) or a learnt release model.
QueueRelease = bool | ReleaseModel


@contextmanager
def _inference(model: nn.Module) -> Iterator[None]:
    """Eval mode and no_grad, restoring the model's training flag afterwards."""
    was_training = model.training
    model.eval()
    try:
        with torch.no_grad():
            yield
    finally:
        model.train(was_training)


def _device(model: nn.Module) -> torch.device:
    return next(model.parameters()).device


def _go_probability(
    model: StopGoNetwork, batch: Batch, rows: Tensor, removals: Sequence[Sequence[int]]
) -> Tensor:
    """P(Go) of ``batch`` rows ``rows[r]`` with the nodes ``removals[r]`` masked out.

    Shape:
        rows (R,) -> (R,).
    """
    mask = batch.mask.index_select(0, rows).clone()  # (R, T, V)
    for r, nodes in enumerate(removals):
        mask[r, :, list(nodes)] = False
    context = None if batch.context is None else batch.context.index_select(0, rows)
    out = model.forward_tensors(
        batch.appearance.index_select(0, rows),  # (R, D, T, V)
        batch.position.index_select(0, rows),  # (R, 3, T, V)
        mask,
        batch.vulnerable.index_select(0, rows),  # (R, V)
        context,
        category=batch.category.index_select(0, rows),  # (R, V)
        ego_pose=batch.ego_pose.index_select(0, rows),  # (R, T, 3)
        **({"removal": False, "intent": _rows_of(batch.intent, rows)}
           if isinstance(model, RAIST) else {}),
    )
    return torch.softmax(out.stop_logits, dim=1)[:, 0]  # (R,)


def _rows_of(value: Tensor | None, rows: Tensor) -> Tensor | None:
    return None if value is None else value.index_select(0, rows.to(value.device))


def removal_scores(model: RAIST, batch_one_clip: Batch) -> Tensor:
    """s_i = P(Go | clip without track i) for every track, all in one batched forward.

    Args:
        model: the network (run in eval mode without gradients).
        batch_one_clip: ``collate([clip])`` of one clip (padding allowed).

    Returns:
        s_i in the order of the clip's tracks (nodes 1..N).

    Shape:
        -> (N,).
    """
    if batch_one_clip.size != 1:
        raise ValueError(
            f"removal_scores: batch_one_clip expected one clip, got a batch of "
            f"{batch_one_clip.size}; use identify_risk for several clips"
        )
    batch = batch_one_clip.to(_device(model))
    nodes = torch.nonzero(batch.track_ids[0] >= 0).flatten().tolist()
    if not nodes:
        return torch.zeros(0)
    with _inference(model):
        rows = torch.zeros(len(nodes), dtype=torch.long, device=batch.mask.device)
        return _go_probability(model, batch, rows, [[n] for n in nodes]).cpu()


def removal_scores_looped(model: RAIST, clip: Clip) -> Tensor:
    """Reference for ``removal_scores``: rebuild the clip without each track, one forward each.

    Shape:
        -> (N,).
    """
    device = _device(model)
    scores = []
    with _inference(model):
        for tid in clip.tracks.track_ids.tolist():
            out = model(collate([clip.without_tracks([tid])]).to(device))
            scores.append(torch.softmax(out.stop_logits, dim=1)[0, 0].cpu())
    return torch.stack(scores) if scores else torch.zeros(0)


def _box_at(clip: Clip, row: int, frame: int) -> tuple[float, float, float, float]:
    """The box of track ``row`` at ``frame``, or at the nearest frame where it is present."""
    present = np.flatnonzero(clip.tracks.present[row])
    nearest = int(present[np.argmin(np.abs(present - frame))])
    x1, y1, x2, y2 = (float(x) for x in clip.tracks.boxes[row, nearest])
    return (x1, y1, x2, y2)


def _group_removals(
    ego_strength: Tensor, num_agents: int, sizes: Sequence[int], candidates: int
) -> list[tuple[int, ...]]:
    """Subsets (as node indices) of the ``candidates`` agents interacting most with the ego."""
    top = min(candidates, num_agents)
    order = torch.argsort(ego_strength[1 : num_agents + 1], descending=True, stable=True)
    best = sorted(int(i) + 1 for i in order[:top])
    return [combo for size in sizes if 2 <= size <= top
            for combo in itertools.combinations(best, size)]


def queue_held(clip: Clip, release: ReleaseModel | None = None) -> list[tuple[int, ...]]:
    """For every track row, the rows of the queue it holds (module docstring, queue release).

    The queue of row r: the tracks that stand in the ego's path just ahead
    (``stopped_in_path``), other than r, nearer to the ego than r at its reference frame
    (``track_features``' ``z``). Empty for a track whose ``z`` is undefined. With a
    ``release`` model: the queued tracks that it releases when r is removed
    (``ReleaseModel.held``).
    """
    tf = track_features(clip)
    if release is not None:
        return release.held(clip, tf)
    queue = stopped_in_path(clip, tf)
    z = tf.column("z")
    return [tuple(k for k in queue if k != r and z[k] < z[r]) for r in range(clip.num_agents)]


def identify_risk(
    model: RAIST,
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
    """Two-stage causal risk identification for every clip (paper Sec. IV).

    Clips go in chunks of ``batch_size``. Stage 1 runs a chunk and keeps P(Stop) and the last
    layer's G. Stage 2 scores every single-track removal of every clip and, for fired clips
    with ``groups``, every subset of sizes ``group_sizes`` of the ``group_candidates`` agents
    with the largest ``sum_t G_t(0, j) + G_t(j, 0)``; all these removals run as rows of batched
    forwards of at most ``batch_size`` rows. These reuse the stage-1 forward
    (``raist.model.reuse``): each layer recomputes its products only at the (node, frame)
    entries that the removal reaches through the graph and the temporal convolution and copies
    the rest, so the stage-1 layer tensors of a chunk are kept for stage 2 (about 13 T V D
    floats per clip).

    Args:
        model: the network (run in eval mode without gradients; its mode is restored).
        clips: clips with features.
        delta: Stop threshold of the first stage.
        groups: also try risk groups on fired clips.
        group_sizes: sizes of the groups tried (sizes below 2 are ignored).
        group_candidates: how many of the strongest ego interactions form the groups.
        batch_size: clips per stage-1 forward and rows per stage-2 forward.
        progress: called with the number of clips done after each chunk (e.g. a tqdm
            bar's ``update``).
        head_weight: w of the blend with the removal head (module docstring); ignored for a
            network without one.
        intent: where a network with ``ModelConfig.ego_intent`` takes the ego's intended
            manoeuvre from (``raist.data.intent.INTENT_SOURCES``): "given" (each clip's
            ``clip_intent``), "predicted" (the network's goal head) or "none" (unknown).
        queue_release: removing a track also removes the queue it holds (``queue_held``): True
            for the hand-built rule, a ``ReleaseModel`` for the learnt release.
        queue_gate: with ``queue_release`` and a removal head, release only the queue members
            whose f is below this (module docstring); None: every member.

    Returns:
        One prediction per clip, in order (``method`` = "raist"): ``p_stop``, ``fired`` =
        ``p_stop >= delta``, ``scores`` = s_i = P(Go | clip without track i) for every track
        of every clip, ``risk_id`` = argmax s_i and its ``risk_box`` at the key frame (the
        nearest frame where it is present) when fired, and the ``groups`` tried. With a
        removal head, ``scores`` are the blend and ``extra`` keeps both parts per track:
        ``"masked"`` (P(Go | clip without i)) and ``"frees"`` (f_i).
    """
    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    if not 0.0 <= head_weight <= 1.0:
        raise ValueError(f"head_weight must be in [0, 1], got {head_weight}")
    if intent not in INTENT_SOURCES:
        raise ValueError(f"intent must be one of {INTENT_SOURCES}, got {intent!r}")
    results: list[RiskPrediction] = []
    for start in range(0, len(clips), batch_size):
        chunk = clips[start : start + batch_size]
        results.extend(_identify_chunk(model, chunk, delta, groups, group_sizes,
                                       group_candidates, batch_size, head_weight, intent,
                                       queue_release, queue_gate))
        if progress is not None:
            progress(len(chunk))
    return results


def _identify_chunk(
    model: RAIST, clips: Sequence[Clip], delta: float, groups: bool,
    group_sizes: Sequence[int], group_candidates: int, batch_size: int,
    head_weight: float = RiskConfig.head_weight, intent: str = RiskConfig.intent,
    queue_release: QueueRelease = RiskConfig.queue_release,
    queue_gate: float | None = RiskConfig.queue_gate,
) -> list[RiskPrediction]:
    """``identify_risk`` of at most ``batch_size`` clips: one stage-1 forward, then stage 2."""
    batch = with_intent_source(collate(clips), intent).to(_device(model))
    with _inference(model), reuse.recording(model) as terms:
        out = model(batch, return_adjacency=True)
    assert out.adjacency is not None
    last = out.adjacency[:, -1]  # (b, T, V, V)
    strength = (last[:, :, 0, :] + last[:, :, :, 0]).sum(dim=1).cpu()  # (b, V) ego interaction
    p_stop = torch.softmax(out.stop_logits, dim=1)[:, 1].cpu().tolist()
    agent_mass = agent_cause_probability(out.cause_logits)
    p_agent = ([None] * len(clips) if agent_mass is None else agent_mass.cpu().tolist())
    frees = (None if out.removal_logits is None
             else torch.sigmoid(out.removal_logits.double()).cpu())  # (b, V)

    # every removal to score: (clip index, node indices, group or not)
    jobs: list[tuple[int, tuple[int, ...], bool]] = []
    learnt = queue_release if isinstance(queue_release, ReleaseModel) else None
    for c, clip in enumerate(clips):
        held = queue_held(clip, learnt) if queue_release else [()] * clip.num_agents
        if queue_gate is not None and frees is not None:
            held = [tuple(k for k in queue if frees[c, k + 1] < queue_gate) for queue in held]
        jobs.extend((c, (n, *(k + 1 for k in held[n - 1])), False)
                    for n in range(1, clip.num_agents + 1))
        if groups and p_stop[c] >= delta:
            jobs.extend((c, combo, True) for combo in _group_removals(
                strength[c], clip.num_agents, group_sizes, group_candidates))
    go: list[float] = []
    with _inference(model):
        for start in range(0, len(jobs), batch_size):
            part = jobs[start : start + batch_size]
            rows = torch.tensor([c for c, _, _ in part], device=batch.mask.device)
            with reuse.reusing(model, terms, rows):
                go.extend(_go_probability(model, batch, rows, [n for _, n, _ in part]).tolist())

    results = []
    for c, clip in enumerate(clips):
        ids = clip.tracks.track_ids.tolist()
        scores: dict[int, float] = {}
        tried: list[RiskGroup] = []
        for (jc, nodes, is_group), s in zip(jobs, go, strict=True):
            if jc != c:
                continue
            if is_group:
                tried.append(RiskGroup(tuple(ids[n - 1] for n in nodes), s))
            else:
                scores[ids[nodes[0] - 1]] = s
        extra: dict[str, Any] = {}
        if frees is not None:
            head = {tid: float(frees[c, n + 1]) for n, tid in enumerate(ids)}
            extra = {"masked": dict(scores), "frees": head}
            scores = blend_scores(scores, head, p_stop[c], head_weight)
        prediction = decide(clip, p_stop[c], scores, tuple(tried), delta,
                            p_agent_cause=p_agent[c])
        prediction.extra.update(extra)
        results.append(prediction)
    return results


def with_intent_source(batch: Batch, source: str) -> Batch:
    """``batch`` with its intent taken from ``source`` (``identify_risk``'s ``intent``)."""
    if source == "given":
        return batch
    if source == "predicted":
        return dataclasses.replace(batch, intent=None)
    unknown = torch.from_numpy(intent_vector(None)).expand(batch.size, -1)
    return dataclasses.replace(batch, intent=unknown)


def head_parts(prediction: RiskPrediction) -> tuple[dict[int, float], dict[int, float]] | None:
    """The parts of a removal-head blend a prediction kept: ``(masked, frees)`` by track id.

    None when it kept none. The track ids are ints whether the prediction was made here or
    read back from a predictions file (where JSON made them strings).
    """
    masked, frees = prediction.extra.get("masked"), prediction.extra.get("frees")
    if masked is None or frees is None:
        return None
    return ({int(k): float(v) for k, v in masked.items()},
            {int(k): float(v) for k, v in frees.items()})


def reblend(clips: Sequence[Clip], predictions: Sequence[RiskPrediction],
            head_weight: float) -> list[RiskPrediction]:
    """``predictions`` with their scores blended again at ``head_weight``.

    A prediction that kept the parts of its blend (``extra["masked"]`` and ``extra["frees"]``,
    from a network with a removal head) gets the new scores and, where it named a risk object,
    the new argmax with its box; any other prediction is returned as it is. ``clips`` are the
    predictions' clips (for the boxes), matched by id.
    """
    by_id = {clip.clip_id: clip for clip in clips}
    out = []
    for p in predictions:
        parts = head_parts(p)
        if parts is None or p.p_stop is None:
            out.append(p)
            continue
        if p.clip_id not in by_id:
            raise ValueError(f"reblend: no clip {p.clip_id!r} among the clips given; pass the "
                             "clips the predictions were made on")
        masked, frees = parts
        scores = blend_scores(masked, frees, p.p_stop, head_weight)
        risk_id, risk_box = p.risk_id, p.risk_box
        if risk_id is not None and scores:
            clip = by_id[p.clip_id]
            risk_id = best_track(p.clip_id, scores)
            risk_box = _box_at(clip, clip.tracks.index_of(risk_id), clip.key_frame)
        out.append(dataclasses.replace(p, scores=scores, risk_id=risk_id, risk_box=risk_box))
    return out


def blend_scores(masked: dict[int, float], frees: dict[int, float], p_stop: float,
                 head_weight: float) -> dict[int, float]:
    """``(1 - w) P(Go | without i) + w (P(Go) + P(Stop) f_i)`` per track (module docstring)."""
    return {tid: (1.0 - head_weight) * s + head_weight * ((1.0 - p_stop) + p_stop * frees[tid])
            for tid, s in masked.items()}


def agent_cause_probability(cause_logits: Tensor | None) -> Tensor | None:
    """P(the stop's cause is an agent) from cause logits (B, len(CAUSE_CLASSES)): (B,).

    The softmax mass of ``AGENT_CAUSES`` (crossing vehicle or pedestrian, parked vehicle,
    congestion) against "none", a sign and a red light. None for a head of another size
    (a network whose causes are not ``CAUSE_CLASSES``) or none.
    """
    if cause_logits is None or cause_logits.shape[-1] != len(CAUSE_CLASSES):
        return None
    agent = [CAUSE_CLASSES.index(c) for c in AGENT_CAUSES]
    mass = torch.softmax(cause_logits.double(), dim=1)[:, agent].sum(dim=1)
    return mass.clamp(0.0, 1.0)  # a sum of rounded probabilities can pass 1 by an ulp


def best_track(clip_id: str, scores: dict[int, float]) -> int:
    """``argmax s_i`` over the tracks of ``scores`` (the first on a tie).

    Raises:
        ValueError: naming the clip and the tracks when a score is NaN or infinite, where the
            argmax would depend on the order of the tracks.
    """
    bad = [tid for tid, s in scores.items() if not math.isfinite(s)]
    if bad:
        raise ValueError(f"clip {clip_id!r}: removal scores of tracks {bad[:5]} are not finite "
                         f"({[scores[t] for t in bad[:5]]}); the network or its features hold "
                         "NaN or Inf (check the clip's features and the checkpoint)")
    return max(scores, key=lambda k: scores[k])


def decide(
    clip: Clip, p_stop: float, scores: dict[int, float], groups: tuple[RiskGroup, ...],
    delta: float, method: str = METHOD, p_agent_cause: float | None = None,
) -> RiskPrediction:
    """The two-stage rule on one clip's P(Stop) and removal scores.

    Fires when ``p_stop >= delta``, then names ``argmax s_i`` (the first track on a tie) with
    its box at the key frame (the nearest frame where it is present). ``method`` and
    ``p_agent_cause`` (``agent_cause_probability``) are written in the prediction.
    """
    fired = p_stop >= delta
    risk_id = risk_box = None
    if fired and scores:
        risk_id = best_track(clip.clip_id, scores)
        risk_box = _box_at(clip, clip.tracks.index_of(risk_id), clip.key_frame)
    return RiskPrediction(
        clip_id=clip.clip_id, method=method, fired=fired, p_stop=p_stop, scores=scores,
        risk_id=risk_id, risk_box=risk_box, groups=groups, key_frame=clip.key_frame,
        p_agent_cause=p_agent_cause)


def identify_by_removal(
    model: Any, clips: Sequence[Clip], *, method: str, delta: float = 0.5,
    batch_size: int = 64,
) -> list[RiskPrediction]:
    """The two-stage rule with any Stop/Go network (``raist.methods.spec.StopGoNetwork``).

    Stage 1 runs a chunk of ``batch_size`` clips; stage 2 removes every track of every clip
    alone, by masking its node, as rows of batched forwards of at most ``batch_size`` rows.
    This is ``identify_risk`` without groups and without reusing the stage-1 forward, for
    networks whose removals need no more than the mask.

    Args:
        model: the network (run in eval mode without gradients; its mode is restored).
        clips: clips with features.
        method: the ``method`` written in the predictions.
        delta: Stop threshold of the first stage.
        batch_size: clips per stage-1 forward and rows per stage-2 forward.

    Returns:
        One prediction per clip, in order, as ``identify_risk`` with ``groups=False``.
    """
    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    results: list[RiskPrediction] = []
    for begin in range(0, len(clips), batch_size):
        chunk = clips[begin : begin + batch_size]
        batch = collate(chunk).to(_device(model))
        with _inference(model):
            p_stop = torch.softmax(model(batch).stop_logits, dim=1)[:, 1].cpu().tolist()
        jobs = [(c, n) for c, clip in enumerate(chunk) for n in range(1, clip.num_agents + 1)]
        go: list[float] = []
        with _inference(model):
            for start in range(0, len(jobs), batch_size):
                part = jobs[start : start + batch_size]
                rows = torch.tensor([c for c, _ in part], device=batch.mask.device)
                go.extend(_go_probability(model, batch, rows, [[n] for _, n in part]).tolist())
        scores: list[dict[int, float]] = [{} for _ in chunk]
        for (c, n), s in zip(jobs, go, strict=True):
            scores[c][int(chunk[c].tracks.track_ids[n - 1])] = s
        results.extend(decide(clip, p_stop[c], scores[c], (), delta, method)
                       for c, clip in enumerate(chunk))
    return results
