"""The pictures of a demo run: loss curves, mAcc breakdowns, example frames with removal bars.

What each file shows (``draw_pictures``):

- ``loss_curves.png``: training and validation losses per epoch of the first network;
- ``macc_per_cause.png``: mAcc per cause, one bar per method, with its 95 % bootstrap interval;
- ``macc_vs_distance.png``: mAcc per method against the risk object's distance to the ego;
- ``macc_vs_agents.png``: mAcc per method against the number of agents in view;
- ``examples/<clip>.png``: a few test clips of distinct causes (agent causes first): the key
  frame with boxes coloured by removal score, the strongest edges of G, and beside it a bar
  chart of P(Go) after removing each track, the true risk objects' names in bold.

The mAcc-against-IoU curve (``plot_macc_vs_iou``) is not drawn here: on simulated data the
predicted and true boxes come from the same tracks, so IoU is 1 or about 0 and the curve is
flat. ``raist evaluate --iou-plot`` draws it for detected boxes.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
from tqdm import tqdm

from raist.data.batch import collate
from raist.data.clip import Clip
from raist.data.store import ClipStore
from raist.data.vocab import AGENT_CAUSES
from raist.io import atomic_write
from raist.metrics.evaluate import METHOD_TITLES, gt_risk_ids
from raist.risk.predictions import RiskPrediction
from raist.viz.interactions import draw_interactions
from raist.viz.plots import plot_macc_by_bins, plot_macc_per_cause

#: Breakdown (``raist.metrics.breakdown.BREAKDOWNS``) -> (file, axis title, unit, is a count).
BREAKDOWN_PLOTS: dict[str, tuple[str, str, str, bool]] = {
    "risk_distance": ("macc_vs_distance.png", "distance of the risk object to the ego [m]",
                      " m", False),
    "agents_in_view": ("macc_vs_agents.png", "agents in view at the key frame", "", True),
}


def choose_examples(
    clips: Sequence[Clip], predictions: Sequence[RiskPrediction], count: int
) -> list[Clip]:
    """Up to ``count`` fired clips with agents, of distinct causes, in clip order.

    Clips whose risk object is an agent (the causes of Table I) come first: their removal
    scores say which agent frees the ego; other clips fill the rest.
    """
    if count <= 0:  # otherwise the first clip would already pass the count
        return []
    by_id = {p.clip_id: p for p in predictions}
    chosen: list[Clip] = []
    causes: set[str | None] = set()
    for agent_first in (True, False):
        for clip in clips:
            pred = by_id.get(clip.clip_id)
            cause = clip.labels.cause if clip.labels else None
            if (pred is None or not pred.fired or cause in causes or clip.num_agents == 0
                    or (cause in AGENT_CAUSES and bool(gt_risk_ids(clip))) != agent_first):
                continue
            chosen.append(clip)
            causes.add(cause)
            if len(chosen) == count:
                return chosen
    return chosen


def draw_example(
    model: torch.nn.Module,
    clip: Clip,
    prediction: RiskPrediction,
    out: Path,
    store: ClipStore | None = None,
) -> Path:
    """One example frame: scores, the edges of ``model``'s last-layer G, the removal bars."""
    with torch.no_grad():
        adjacency = model(collate([clip]), return_adjacency=True).adjacency
    g = adjacency[0, -1, clip.key_frame].cpu().numpy()  # last layer, key frame: (V, V)
    full = clip
    if clip.frames is None and store is not None:
        full = dataclasses.replace(clip, frames=store.load(clip.clip_id).frames)
    lab = clip.labels
    truth = gt_risk_ids(clip) if lab is not None else ()
    note = None
    if lab is not None:
        note = (lab.cause or "go").replace("_", " ")
        if truth:
            note += (f", risk object{'s' if len(truth) > 1 else ''} "
                     f"{', '.join(map(str, truth))}")
    return draw_interactions(full, g, out, risk_scores=prediction.scores,
                             chosen=prediction.risk_id, p_stop=prediction.p_stop, bars=True,
                             truth=truth, note=note)


def draw_examples(
    model: torch.nn.Module,
    clips: Sequence[Clip],
    predictions: Sequence[RiskPrediction],
    out_dir: Path,
    count: int,
    store: ClipStore | None = None,
) -> list[Path]:
    """Draw up to ``count`` fired test clips of distinct causes (``draw_example``)."""
    by_id = {p.clip_id: p for p in predictions}
    return [draw_example(model, clip, by_id[clip.clip_id], out_dir / f"{clip.clip_id}.png",
                         store) for clip in choose_examples(clips, predictions, count)]


def draw_pictures(
    out: Path,
    run_dir: Path,
    breakdowns: Mapping[str, Any],
    model: torch.nn.Module,
    clips: Sequence[Clip],
    predictions: Sequence[RiskPrediction],
    examples: int,
    store: ClipStore | None = None,
    *,
    results: Mapping[str, Any] | None = None,
) -> list[Path]:
    """Write the demo's pictures into ``out`` (module docstring), with one progress bar.

    Args:
        out: the demo folder.
        run_dir: the first network's run folder (its ``loss_curves.png`` is copied).
        breakdowns: ``raist.metrics.breakdown.breakdown_results``.
        model: the network whose G the examples draw.
        clips: the test clips.
        predictions: RAIST's predictions of ``clips`` (every clip fired).
        examples: how many example clips.
        store: the dataset, for the frames of the examples.
        results: ``evaluate_predictions``'s output, for ``macc_per_cause.png`` (none without).

    Returns:
        The files written.
    """
    chosen = choose_examples(clips, predictions, examples)
    by_id = {p.clip_id: p for p in predictions}
    plots = [name for name in BREAKDOWN_PLOTS if name in breakdowns]
    written: list[Path] = []
    with tqdm(total=1 + (results is not None) + len(plots) + len(chosen), desc="pictures",
              unit="file", dynamic_ncols=True) as bar:
        if results is not None:
            plot_macc_per_cause(results, out / "macc_per_cause.png")
            written.append(out / "macc_per_cause.png")
            bar.update()
        if (run_dir / "loss_curves.png").is_file():
            with atomic_write(out / "loss_curves.png") as handle:  # never half-copied
                handle.write((run_dir / "loss_curves.png").read_bytes())
            written.append(out / "loss_curves.png")
        bar.update()
        for name in plots:
            file, xlabel, unit, integer = BREAKDOWN_PLOTS[name]
            plot_macc_by_bins(breakdowns[name], out / file, xlabel=xlabel, unit=unit,
                              integer=integer, titles=METHOD_TITLES)
            written.append(out / file)
            bar.update()
        for clip in chosen:
            written.append(draw_example(model, clip, by_id[clip.clip_id],
                                        out / "examples" / f"{clip.clip_id}.png", store))
            bar.update()
    return written
