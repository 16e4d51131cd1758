"""A key frame with boxes coloured by risk score and the strongest edges of the graph G."""

from __future__ import annotations

import io
import os
from collections.abc import Collection, Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from raist.data.clip import Clip  # noqa: E402
from raist.data.vocab import CATEGORIES  # noqa: E402
from raist.io import atomic_write  # noqa: E402


def strongest_edges(adjacency: np.ndarray, k: int) -> list[tuple[int, int, float]]:
    """The ``k`` largest off-diagonal entries of one frame's G.

    Args:
        adjacency: G_t, float [V, V] (node 0 = ego).
        k: number of edges.

    Returns:
        ``(i, j, weight)`` triples, strongest first; zero entries are never returned.
    """
    g = np.array(adjacency, dtype=np.float64, copy=True)
    np.fill_diagonal(g, 0.0)
    order = np.argsort(g, axis=None)[::-1][:max(k, 0)]  # k < 0 would slice from the end
    rows, cols = np.unravel_index(order, g.shape)
    return [(int(i), int(j), float(g[i, j])) for i, j in zip(rows, cols, strict=True)
            if g[i, j] > 0]


def _removal_bars(
    ax: plt.Axes, clip: Clip, scores: Mapping[int, float], chosen: int | None,
    p_stop: float | None, cmap: matplotlib.colors.Colormap, truth: Collection[int] = (),
) -> None:
    """Horizontal bars of P(Go | clip without track i), highest first, named by id and class."""
    order = sorted(scores, key=lambda k: -scores[k])
    tracks = clip.tracks
    names = {int(t): CATEGORIES[int(c)] for t, c in zip(tracks.track_ids, tracks.category,
                                                         strict=True)}
    ys = np.arange(len(order))
    values = [float(scores[k]) for k in order]
    ax.barh(ys, values, color=[cmap(float(np.clip(v, 0.0, 1.0))) for v in values],
            edgecolor=["black" if k == chosen else "none" for k in order],
            linewidth=[1.5 if k == chosen else 0.0 for k in order])
    ax.set_yticks(ys, [f"{k} {names.get(k, '')}" for k in order], fontsize=6)
    for label, k in zip(ax.get_yticklabels(), order, strict=True):
        if k in truth:
            label.set_fontweight("bold")
    ax.invert_yaxis()
    ax.set_xlim(0, 1)
    if p_stop is not None:
        ax.axvline(1.0 - p_stop, color="0.3", ls="--", lw=1.0, label="P(Go), no removal")
        ax.legend(fontsize=6, loc="lower right")
    ax.set_xlabel("P(Go) after removing the track", fontsize=7)
    ax.set_ylabel("track", fontsize=7)
    ax.tick_params(axis="x", labelsize=6)
    ax.grid(axis="x", alpha=0.3)


def draw_interactions(
    clip: Clip,
    adjacency: np.ndarray,
    out: str | os.PathLike[str],
    *,
    risk_scores: Mapping[int, float] | None = None,
    chosen: int | None = None,
    p_stop: float | None = None,
    num_edges: int = 8,
    bars: bool = False,
    truth: Collection[int] = (),
    note: str | None = None,
) -> Path:
    """Draw the key frame with boxes coloured by risk score and the strongest edges of G.

    Args:
        clip: the clip (its frames, if present, are the background).
        adjacency: G at the key frame, float [V, V], nodes ordered ego, then the clip's tracks.
        out: PNG path (written atomically).
        risk_scores: ``{track_id: s_i}``; boxes without a score are grey.
        chosen: track id of the identified risk object (drawn thick).
        p_stop: P(Stop) of the clip, shown in the title.
        num_edges: edges drawn.
        bars: beside the frame, a bar chart of ``risk_scores`` (P(Go) after removing each
            track), the chosen track's bar outlined, and the clip's own P(Go) = 1 - P(Stop)
            as a dashed line.
        truth: the true risk objects' track ids (their bars' names in bold).
        note: appended to the title (e.g. the cause).

    Returns:
        The path written.
    """
    V = clip.num_agents + 1
    if adjacency.shape != (V, V):
        raise ValueError(f"adjacency expected shape ({V}, {V}) for clip {clip.clip_id!r} with "
                         f"{clip.num_agents} agents, got {adjacency.shape}")
    t = clip.key_frame
    K = clip.intrinsics
    width = int(round(2 * K[0, 2])) if clip.frames is None else clip.frames.shape[2]
    height = int(round(2 * K[1, 2])) if clip.frames is None else clip.frames.shape[1]
    side = bars and bool(risk_scores)
    if side:
        fig, (ax, bar_ax) = plt.subplots(
            1, 2, figsize=(width / 50 + 3.2, max(height / 50, 0.28 * clip.num_agents + 1.2)),
            dpi=100, gridspec_kw={"width_ratios": [width / 50, 3.0]})
    else:
        fig, ax = plt.subplots(figsize=(width / 50, height / 50), dpi=100)
    if clip.frames is not None:
        ax.imshow(clip.frames[t])
    else:
        ax.imshow(np.full((height, width, 3), 235, np.uint8))
    cmap = plt.get_cmap("RdYlGn_r")
    centres = {0: (width / 2.0, height - 4.0)}  # the ego, drawn at the bottom centre
    tracks = clip.tracks
    for n in range(clip.num_agents):
        if not tracks.present[n, t]:
            continue
        x1, y1, x2, y2 = tracks.boxes[n, t]
        centres[n + 1] = ((x1 + x2) / 2.0, (y1 + y2) / 2.0)
        tid = int(tracks.track_ids[n])
        score = None if risk_scores is None else risk_scores.get(tid)
        colour = "0.6" if score is None else cmap(float(np.clip(score, 0.0, 1.0)))
        lw = 3.0 if tid == chosen else 1.2
        ax.add_patch(plt.Rectangle((x1, y1), x2 - x1, y2 - y1, fill=False, ec=colour, lw=lw))
        label = f"{tid}" if score is None else f"{tid}: {score:.2f}"
        ax.text(x1, y1 - 2, label, color="white", fontsize=6,
                bbox={"fc": colour, "ec": "none", "pad": 1})
    edges = [(i, j, w) for i, j, w in strongest_edges(adjacency, 4 * num_edges)
             if i in centres and j in centres][:num_edges]
    top = max((w for _, _, w in edges), default=1.0)
    for i, j, w in edges:
        (xa, ya), (xb, yb) = centres[i], centres[j]
        ax.annotate("", xy=(xb, yb), xytext=(xa, ya),
                    arrowprops={"arrowstyle": "->", "color": "cyan", "alpha": 0.9,
                                "lw": 0.5 + 2.5 * w / top})
    ax.plot(*centres[0], marker="^", color="cyan", ms=6)
    title = f"{clip.clip_id}  t={t}"
    if p_stop is not None:
        title += f"  P(stop)={p_stop:.2f}"
    if note:
        title += f"  ({note})"
    ax.set_title(title, fontsize=8)
    ax.set_xlim(0, width)
    ax.set_ylim(height, 0)
    ax.axis("off")
    if side:
        assert risk_scores is not None
        _removal_bars(bar_ax, clip, risk_scores, chosen, p_stop, cmap, truth)
        fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", bbox_inches="tight")
    plt.close(fig)
    path = Path(out)
    with atomic_write(path) as handle:
        handle.write(buffer.getvalue())
    return path
