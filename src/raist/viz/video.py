"""Annotated video: boxes coloured by risk score, the chosen risk object, P(stop) over time.

Each output frame is the input frame scaled by ``scale`` with, per visible track, a box coloured
from green (risk score 0) through yellow to red (score 1) and a label ``#id s``; the chosen risk
object gets a thick white-outlined box and the tag ``RISK``. Under the frame a strip plots
P(stop) from the first frame to the current one, with the decision threshold as a dashed line and
the current value as text. A JSON file with the same stem holds every number drawn.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping, Sequence
from fractions import Fraction
from pathlib import Path
from typing import Any

import av
import cv2
import numpy as np
from tqdm import tqdm

from raist.io import atomic_write, write_json

STRIP_HEIGHT = 56  # height of the P(stop) strip [px, output scale]


def risk_colour(score: float | None) -> tuple[int, int, int]:
    """RGB colour of a risk score in [0, 1]: green -> yellow -> red; grey when unknown."""
    if score is None or not np.isfinite(score):
        return (160, 160, 160)
    s = float(np.clip(score, 0.0, 1.0))
    if s < 0.5:
        return (int(round(510 * s)), 200, 0)
    return (255, int(round(200 * (2 - 2 * s))), 0)


def _per_frame(boxes: Any, track_ids: Any, T: int
               ) -> list[tuple[np.ndarray, np.ndarray]]:
    """Normalise boxes / ids to one (ids [M_t], boxes [M_t, 4]) pair per frame."""
    if isinstance(boxes, np.ndarray) and boxes.ndim == 3:
        ids = np.asarray(track_ids, np.int64)
        if boxes.shape[:2] != (ids.shape[0], T) or boxes.shape[2] != 4:
            raise ValueError(f"boxes: expected [N={ids.shape[0]}, T={T}, 4], got {boxes.shape}")
        out = []
        for t in range(T):
            ok = np.isfinite(boxes[:, t]).all(axis=1) & (boxes[:, t, 2] > boxes[:, t, 0])
            out.append((ids[ok], boxes[ok, t]))
        return out
    boxes, track_ids = list(boxes), list(track_ids)
    if len(boxes) != T or len(track_ids) != T:
        raise ValueError(f"boxes and track_ids: expected {T} per-frame entries, "
                         f"got {len(boxes)} and {len(track_ids)}")
    return [(np.asarray(i, np.int64).reshape(-1), np.asarray(b, np.float64).reshape(-1, 4))
            for i, b in zip(track_ids, boxes, strict=True)]


def _per_frame_risk(risk_scores: Any, chosen: Any, T: int
                    ) -> tuple[list[dict[int, float]], list[int | None]]:
    """Risk scores and chosen id per frame, from one value or T values each."""
    if isinstance(risk_scores, Mapping):
        scores = [{int(k): float(v) for k, v in risk_scores.items()}] * T
    else:
        seq = list(risk_scores)
        if len(seq) != T:
            raise ValueError(f"risk_scores: expected a mapping or {T} per-frame mappings, "
                             f"got {len(seq)}")
        scores = [{int(k): float(v) for k, v in m.items()} for m in seq]
    if chosen is None or isinstance(chosen, int | np.integer):
        ids = [None if chosen is None else int(chosen)] * T
    else:
        seq = list(chosen)
        if len(seq) != T:
            raise ValueError(f"chosen_risk_id: expected one id or {T} per-frame ids, "
                             f"got {len(seq)}")
        ids = [None if c is None else int(c) for c in seq]
    return scores, ids


def _draw_frame(img: np.ndarray, ids: np.ndarray, boxes: np.ndarray,
                scores: Mapping[int, float], chosen: int | None, scale: int) -> np.ndarray:
    out = cv2.resize(img, (img.shape[1] * scale, img.shape[0] * scale),
                     interpolation=cv2.INTER_NEAREST)
    order = sorted(range(len(ids)), key=lambda k: int(ids[k]) == chosen)  # chosen on top
    for k in order:
        tid = int(ids[k])
        x1, y1, x2, y2 = (np.asarray(boxes[k]) * scale).round().astype(int)
        colour = risk_colour(scores.get(tid))
        if tid == chosen:
            cv2.rectangle(out, (x1 - 2, y1 - 2), (x2 + 2, y2 + 2), (255, 255, 255), 2)
        cv2.rectangle(out, (x1, y1), (x2, y2), colour, 3 if tid == chosen else 1)
        s = scores.get(tid)
        label = f"#{tid}" + ("" if s is None else f" {s:.2f}") + (" RISK" if tid == chosen else "")
        (w, h), _ = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, 0.4, 1)
        ty = max(y1, h + 4)
        cv2.rectangle(out, (x1, ty - h - 4), (x1 + w + 4, ty), colour, -1)
        cv2.putText(out, label, (x1 + 2, ty - 3), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1,
                    cv2.LINE_AA)
    return out


def _draw_strip(width: int, p_stop: np.ndarray | None, t: int, threshold: float) -> np.ndarray:
    strip = np.full((STRIP_HEIGHT, width, 3), 24, np.uint8)
    if p_stop is None:
        cv2.putText(strip, "P(stop): n/a", (6, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                    (220, 220, 220), 1, cv2.LINE_AA)
        return strip
    T = len(p_stop)
    left, right, top, bottom = 110, width - 8, 6, STRIP_HEIGHT - 6

    def xy(k: int, v: float) -> tuple[int, int]:
        x = left + (right - left) * (k / max(T - 1, 1))
        return int(round(x)), int(round(bottom - (bottom - top) * float(np.clip(v, 0, 1))))

    ty = xy(0, threshold)[1]
    for x in range(left, right, 8):
        cv2.line(strip, (x, ty), (min(x + 4, right), ty), (120, 120, 120), 1)
    cv2.rectangle(strip, (left, top), (right, bottom), (90, 90, 90), 1)
    known = [k for k in range(t + 1) if np.isfinite(p_stop[k])]
    pts = np.array([xy(k, p_stop[k]) for k in known], np.int32).reshape(-1, 2)
    if len(pts) > 1:
        cv2.polylines(strip, [pts], False, (255, 210, 60), 2, cv2.LINE_AA)
    value = float(p_stop[t])
    if not np.isfinite(value):
        cv2.putText(strip, "P(stop) n/a", (6, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                    (220, 220, 220), 1, cv2.LINE_AA)
        return strip
    cv2.circle(strip, tuple(int(v) for v in pts[-1]), 3, (255, 80, 60), -1)
    colour = (255, 90, 70) if value >= threshold else (120, 220, 120)
    cv2.putText(strip, f"P(stop) {value:.2f}", (6, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.45, colour,
                1, cv2.LINE_AA)
    cv2.putText(strip, "STOP" if value >= threshold else "GO", (6, 46),
                cv2.FONT_HERSHEY_SIMPLEX, 0.5, colour, 1, cv2.LINE_AA)
    return strip


def write_annotated_video(
    frames: np.ndarray | Iterable[np.ndarray],
    boxes: np.ndarray | Sequence[np.ndarray],
    track_ids: np.ndarray | Sequence[np.ndarray],
    risk_scores: Mapping[int, float] | Sequence[Mapping[int, float]],
    chosen_risk_id: int | None | Sequence[int | None],
    p_stop: Sequence[float] | np.ndarray | None,
    out_path: str | os.PathLike[str],
    *,
    fps: float = 3.0,
    threshold: float = 0.5,
    scale: int = 2,
    num_frames: int | None = None,
    times: Sequence[float] | None = None,
    meta: Mapping[str, Any] | None = None,
    progress: bool = True,
) -> Path:
    """Write an annotated H.264 mp4 and a JSON of the same stem; returns the JSON path.

    Args:
        frames: uint8 [T, H, W, 3] RGB, or an iterable of T such frames.
        boxes: float [N, T, 4] (x1, y1, x2, y2 px; NaN where absent) with ``track_ids`` [N],
            or a sequence of T arrays [M_t, 4] with ``track_ids`` a sequence of T arrays [M_t].
        track_ids: see ``boxes``.
        risk_scores: s_i per track id (P(Go) once the track is removed), in [0, 1]; one
            mapping for all frames or a sequence of T mappings (e.g. consecutive clips).
        chosen_risk_id: the identified risk object, or None (no Stop / nothing chosen); one
            value or a sequence of T values.
        p_stop: P(stop) per frame [T] (NaN where unknown), or None.
        out_path: the ``.mp4`` to write (atomically).
        fps: frame rate of the output [frames/s].
        threshold: the Stop decision threshold delta drawn in the strip.
        scale: integer upscaling of the frames.
        num_frames: T when ``frames`` is an iterator without a length.
        times: each frame's time in the source video [s] (T values), written in the JSON.
        meta: extra fields for the JSON (e.g. clip id, checkpoint).
        progress: show a tqdm bar.
    """
    out = Path(out_path)
    if isinstance(frames, np.ndarray):
        T = frames.shape[0] if num_frames is None else num_frames
    elif num_frames is not None:
        T = num_frames
    else:
        frames = list(frames)
        T = len(frames)
    per_frame = _per_frame(boxes, track_ids, T)
    ps = None if p_stop is None else np.asarray(p_stop, np.float64).reshape(-1)
    if ps is not None and ps.shape[0] != T:
        raise ValueError(f"p_stop: expected {T} values (one per frame), got {ps.shape[0]}")
    scores_t, chosen_t = _per_frame_risk(risk_scores, chosen_risk_id, T)
    if times is not None and len(times) != T:
        raise ValueError(f"times: expected {T} values (one per frame), got {len(times)}")
    if not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps: expected a frame rate > 0, got {fps}")
    written = 0
    with atomic_write(out, "wb") as handle, av.open(handle, "w", format="mp4") as container:
        stream = None
        for t, img in enumerate(tqdm(frames, total=T, desc=f"video {out.name}", unit="frame",
                                     disable=not progress)):
            if t >= T:
                break
            ids, bx = per_frame[t]
            canvas = np.concatenate([
                _draw_frame(np.asarray(img, np.uint8), ids, bx, scores_t[t], chosen_t[t], scale),
                _draw_strip(img.shape[1] * scale, ps, t, threshold)], axis=0)
            # H.264 wants even sides: pad an odd one by a black row or column (a crop would
            # leave nothing of a 1-pixel side)
            canvas = np.pad(canvas, ((0, canvas.shape[0] % 2), (0, canvas.shape[1] % 2), (0, 0)))
            if stream is None:
                # a rational rate, so that 2.5 or 29.97 fps play at their own speed
                stream = container.add_stream("libx264",
                                              rate=Fraction(fps).limit_denominator(1001))
                stream.width, stream.height = canvas.shape[1], canvas.shape[0]
                stream.pix_fmt = "yuv420p"
                stream.options = {"crf": "18"}
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(canvas), format="rgb24")
            for packet in stream.encode(frame):
                container.mux(packet)
            written += 1
        if stream is None:
            raise ValueError("frames: no frame to write")
        if written != T:  # before the rename: the mp4 of an earlier run is kept, as its JSON
            raise ValueError(f"frames: expected {T} frames, got {written}")
        for packet in stream.encode():
            container.mux(packet)
    constant = all(c == chosen_t[0] for c in chosen_t) and all(
        sc == scores_t[0] for sc in scores_t)
    summary = {
        "video": out.name,
        "fps": fps,
        "num_frames": T,
        "threshold": threshold,
        "p_stop": None if ps is None else [None if not np.isfinite(v) else round(float(v), 6)
                                           for v in ps],
        "chosen_risk_id": chosen_t[0] if constant else None,
        "risk_scores": {str(k): v for k, v in sorted(scores_t[0].items())} if constant else None,
        "frames": [{"t": t, **({} if times is None else {"time": float(times[t])}),
                    "track_ids": ids.tolist(), "boxes": np.round(bx, 2).tolist(),
                    "chosen_risk_id": chosen_t[t],
                    "risk_scores": {str(k): v for k, v in sorted(scores_t[t].items())}}
                   for t, (ids, bx) in enumerate(per_frame)],
        **(dict(meta) if meta else {}),
    }
    json_path = out.with_suffix(".json")
    write_json(json_path, summary)
    return json_path
