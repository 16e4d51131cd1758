"""A one-picture summary of a clip: a strip of frames with boxes and a bird's-eye view.

Top row: evenly spaced frames of the clip (and its key frame) with every present track's box,
coloured by class (or by a risk score) and labelled with its track id; the risk object(s) of the
labels are drawn thick in red (members of risk groups dashed). Bottom: a bird's-eye view of the
camera frame (x right, z forward; in metres, or in relative depth for clips whose
``meta["depth_units"]`` is ``"relative"``) with each track's trail over the clip, its position
at the key frame, the ego at the origin, the camera's field of view, and the clip's labels as
text.
Frames are optional: without them the boxes are drawn on a grey canvas of the camera's size.
"""

from __future__ import annotations

import io
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib import colormaps  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Polygon, Rectangle  # noqa: E402

from raist.data.clip import Clip  # noqa: E402
from raist.data.vocab import CATEGORIES, STIMULI  # noqa: E402
from raist.io import atomic_write  # noqa: E402

#: Box colour per class (``vocab.CATEGORIES`` order).
CLASS_COLORS: dict[str, str] = {
    "person": "#2ecc71",
    "bicycle": "#f1c40f",
    "car": "#3498db",
    "motorcycle": "#1abc9c",
    "bus": "#9b59b6",
    "truck": "#e67e22",
}
#: Colour of the labelled risk object(s).
RISK_COLOR = "#ff1744"
#: Width of one frame panel and height of the frame row and of the bird's-eye row [in].
PANEL_WIDTH, FRAME_HEIGHT, BEV_HEIGHT = 3.56, 2.3, 4.2


def select_frames(num_frames: int, key_frame: int, k: int) -> list[int]:
    """``k`` evenly spaced frame indices over the clip, plus the key frame when not among them."""
    if k < 1:
        raise ValueError(f"frames must be >= 1, got {k}")
    picks = {int(round(v)) for v in np.linspace(0, num_frames - 1, min(k, num_frames))}
    picks.add(int(key_frame))
    return sorted(picks)


def strip_size(num_panels: int, dpi: int = 100) -> tuple[int, int]:
    """Pixel size (width, height) of the PNG ``show_clip`` writes for ``num_panels`` frames."""
    width = max(num_panels, 3) * PANEL_WIDTH
    return int(round(width * dpi)), int(round((FRAME_HEIGHT + BEV_HEIGHT) * dpi))


def _risk_sets(clip: Clip) -> tuple[set[int], set[int]]:
    if clip.labels is None:
        return set(), set()
    groups = {i for g in clip.labels.risk_groups for i in g}
    return set(clip.labels.risk_ids), groups - set(clip.labels.risk_ids)


def show_clip(
    clip: Clip,
    out: str | os.PathLike[str],
    *,
    frames: int = 4,
    risk_scores: Mapping[int, float] | None = None,
    dpi: int = 100,
) -> Path:
    """Draw ``clip`` as a PNG strip of frames with boxes plus a bird's-eye view.

    Args:
        clip: the clip (frames optional).
        out: path of the PNG to write (atomically); its folder is created.
        frames: number of evenly spaced frames (the key frame is added when not among them).
        risk_scores: optional ``{track_id: score in [0, 1]}``; boxes are then coloured by score
            (a colour bar is added) instead of by class.
        dpi: resolution; the size is ``strip_size(len(select_frames(...)), dpi)``.

    Returns:
        The path written.

    Raises:
        ValueError: ``out`` is not a ``.png`` path or ``frames`` < 1.
        OSError: the output folder cannot be created or written.
    """
    path = Path(out)
    if path.suffix.lower() != ".png":
        raise ValueError(f"output {path} must be a .png file; pass e.g. --out clip.png")
    picks = select_frames(clip.num_frames, clip.key_frame, frames)
    width_px, height_px = strip_size(len(picks), dpi)
    fig = plt.figure(figsize=(width_px / dpi, height_px / dpi), dpi=dpi)
    try:
        _draw(fig, clip, picks, risk_scores)
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=dpi)
    finally:
        plt.close(fig)
    with atomic_write(path) as handle:
        handle.write(buf.getvalue())
    return path


def _draw(fig: plt.Figure, clip: Clip, picks: list[int],
          risk_scores: Mapping[int, float] | None) -> None:
    n = max(len(picks), 3)
    top = FRAME_HEIGHT / (FRAME_HEIGHT + BEV_HEIGHT)
    cmap = colormaps["RdYlGn_r"]
    K = clip.intrinsics
    W, H = int(round(2 * K[0, 2])), int(round(2 * K[1, 2]))
    if clip.frames is not None:
        H, W = clip.frames.shape[1:3]
    risk, group = _risk_sets(clip)
    tr = clip.tracks
    for p, t in enumerate(picks):
        ax = fig.add_axes((p / n + 0.004, 1 - top + 0.02, 1 / n - 0.008, top - 0.07))
        if clip.frames is not None:
            ax.imshow(clip.frames[t], interpolation="nearest")
        else:
            ax.imshow(np.full((H, W, 3), 90, np.uint8))
        ax.set_xlim(0, W)
        ax.set_ylim(H, 0)
        ax.set_xticks([])
        ax.set_yticks([])
        stim = STIMULI[int(clip.labels.stimulus[t])] if clip.labels is not None else ""
        title = f"t={t}" + (" (key)" if t == clip.key_frame else "") + (f"  {stim}" if stim else "")
        ax.set_title(title, fontsize=8, pad=2, color=RISK_COLOR if t == clip.key_frame else "k")
        for i in np.flatnonzero(tr.present[:, t]):
            tid = int(tr.track_ids[i])
            x1, y1, x2, y2 = (float(v) for v in tr.boxes[i, t])
            if x2 <= x1 or y2 <= y1:
                continue
            color: Any
            if risk_scores is not None and tid in risk_scores:
                color, label = cmap(float(risk_scores[tid])), f"{tid}:{risk_scores[tid]:.2f}"
            else:
                color, label = CLASS_COLORS[CATEGORIES[int(tr.category[i])]], str(tid)
            lw, style = 1.0, "-"
            if tid in risk or tid in group:
                color, lw, style = RISK_COLOR, 2.5, "-" if tid in risk else "--"
            vis = 1.0 if tr.visibility is None else float(tr.visibility[i, t])
            if vis < 0.1 and tid not in risk:
                style = ":"
            ax.add_patch(Rectangle((x1, y1), x2 - x1, y2 - y1, fill=False, edgecolor=color,
                                   linewidth=lw, linestyle=style))
            ax.text(x1 + 1, max(y1 - 1, 6), label, fontsize=5.5, color="white", va="bottom",
                    bbox={"facecolor": color, "edgecolor": "none", "pad": 0.6})
    if risk_scores is not None:
        cax = fig.add_axes((0.4, 0.1, 0.2, 0.02))
        sm = plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(0.0, 1.0))
        fig.colorbar(sm, cax=cax, orientation="horizontal").set_label("risk score", fontsize=7)
        cax.tick_params(labelsize=6)
    rect = (0.04, 0.08, 0.3, 1 - top - 0.15)
    bev = fig.add_axes(rect)
    fw, fh = fig.get_size_inches()
    _draw_bev(bev, clip, risk, group, risk_scores, cmap, (rect[2] * fw) / (rect[3] * fh))
    info = fig.add_axes((0.4, 0.07, 0.58, 1 - top - 0.14))
    info.axis("off")
    info.text(0.0, 1.0, _summary(clip), va="top", ha="left", fontsize=8, family="monospace")
    handles = [Line2D([], [], color=c, linewidth=2, label=name) for name, c in CLASS_COLORS.items()]
    handles.append(Line2D([], [], color=RISK_COLOR, linewidth=3, label="risk object"))
    handles.append(Line2D([], [], color=RISK_COLOR, linewidth=2, linestyle="--",
                          label="risk group member"))
    info.legend(handles=handles, loc="center left", fontsize=7, ncol=2, frameon=False)


def _draw_bev(ax: plt.Axes, clip: Clip, risk: set[int], group: set[int],
              risk_scores: Mapping[int, float] | None, cmap: object, aspect: float) -> None:
    tr, key = clip.tracks, clip.key_frame
    K = clip.intrinsics
    half = float(K[0, 2] / K[0, 0])  # tan of half the horizontal field of view
    xs: list[float] = [0.0]
    zs: list[float] = [0.0]
    for i in range(tr.num_agents):
        tid = int(tr.track_ids[i])
        cat = CATEGORIES[int(tr.category[i])]
        m = tr.present[i]
        px, pz = tr.position[i, m, 0], tr.position[i, m, 2]
        color: Any
        if tid in risk or tid in group:
            color, size = RISK_COLOR, 60
        elif risk_scores is not None and tid in risk_scores:
            color, size = cmap(float(risk_scores[tid])), 30  # type: ignore[operator]
        else:
            color, size = CLASS_COLORS[cat], 24
        ax.plot(px, pz, "-", color=color, linewidth=1.0, alpha=0.7)
        if tr.present[i, key]:
            x, z = float(tr.position[i, key, 0]), float(tr.position[i, key, 2])
            ax.scatter([x], [z], s=size, color=color, edgecolors="k", linewidths=0.4, zorder=3)
            ax.annotate(str(tid), (x, z), fontsize=6, xytext=(3, 3), textcoords="offset points")
            xs.append(x)
            zs.append(z)
    relative = clip.meta.get("depth_units") == "relative"
    unit = "[relative depth]" if relative else "[m]"
    # metres: far agents are left out of view; relative depth is capped, so all are shown
    zmax = float(np.clip(max(zs) + 5.0, 25.0, max(zs) + 5.0 if relative else 90.0))
    xmax = float(np.clip(max(abs(v) for v in xs) + 5.0, 15.0,
                         max(abs(v) for v in xs) + 5.0 if relative else 60.0))
    zmax = max(zmax, 2.0 * xmax / aspect - 10.0)
    xmax = (zmax + 10.0) * aspect / 2.0  # equal scales that fill the panel
    ax.plot([0, -half * zmax], [0, zmax], "k--", linewidth=0.6, alpha=0.5)
    ax.plot([0, half * zmax], [0, zmax], "k--", linewidth=0.6, alpha=0.5)
    ax.add_patch(Polygon([(-0.9, -5.0), (0.9, -5.0), (0.9, -0.5), (0.0, 0.4), (-0.9, -0.5)],
                         closed=True, facecolor="k", edgecolor="k", zorder=4))
    ax.set_xlim(-xmax, xmax)
    ax.set_ylim(-10.0, zmax)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel(f"x right {unit}", fontsize=7)
    ax.set_ylabel(f"z forward {unit}", fontsize=7)
    ax.tick_params(labelsize=6)
    ax.grid(True, linewidth=0.3, alpha=0.5)
    ax.set_title(f"bird's-eye view at the key frame t={key} (trails over the clip)", fontsize=8)


def _summary(clip: Clip) -> str:
    key = clip.key_frame
    speed = float(clip.ego_speed[key])
    lines = [f"clip     {clip.clip_id}", f"frames   {clip.num_frames}, agents {clip.num_agents}",
             f"ego      {speed:.1f} m/s at t={key}" if math.isfinite(speed) else "ego      -"]
    lab = clip.labels
    if lab is not None:
        lines += [
            f"goal     {lab.goal}",
            f"stimulus {STIMULI[int(lab.stimulus[key])]} at t={key}",
            f"cause    {lab.cause or '-'}",
            f"risk ids {', '.join(map(str, lab.risk_ids)) or '-'}",
        ]
        if lab.risk_groups:
            lines.append("groups   " + "; ".join("{" + ", ".join(map(str, g)) + "}"
                                                 for g in lab.risk_groups))
    return "\n".join(lines)
