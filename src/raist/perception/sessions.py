"""HDD sessions to labelled clips: the video front end on a session's frames, HDD labels attached.

``prepare_session`` reads a session with ``raist.data.hdd.load_session`` (frames nearest to each
3 fps tick, CAN speed and yaw rate, ELAN labels), runs detection, tracking, depth and lifting
once over all its frames (so a track keeps its id across the session's clips) and cuts two kinds
of clips:

* **grid clips** (``meta["kind"] = "grid"``), every ``stride`` frames from the first: their
  labels come from ELAN: the per-frame stimulus, and the goal and cause of the key frame (the
  last frame); a cause is kept only when the key frame is a Stop or Deviate. They have no risk
  ids.
* **risk clips** (``meta["kind"] = "risk"``), one per (annotated frame, cause) of Li et al.'s
  risk-object lists: the ``clip_len`` frames that end at the annotated frame, whose image
  replaces the one chosen for its nearest tick (so the boxes lie on the frame they were drawn
  on). The cause is the list's; stimulus and goal come from ELAN; the annotated boxes are
  matched to the tracks at the key frame (``raist.data.risk_match``), which fills ``risk_ids``
  and keeps every box in ``meta["risk_boxes"]``.

Whatever cannot be used is returned as notes (``Unused``) with the reason, never dropped silently:
risk samples whose frame is not in the session or has fewer than ``clip_len - 1`` frames before
it, annotated frames where ELAN's stimulus is Go (kept, noted), and boxes without a track
(counted by ``MatchCounts``).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image
from tqdm import tqdm

from raist.data.clip import Clip, Labels
from raist.data.hdd import (
    DEFAULT_LABELS,
    DEFAULT_LAYOUT,
    HDDFormatError,
    HDDLabelMap,
    HDDLayout,
    HDDSession,
    RiskObjectSample,
    load_session,
)
from raist.data.risk_match import MatchConfig, MatchCounts, annotate_clip
from raist.data.vocab import GOALS, STIMULI
from raist.perception.config import ExtractConfig
from raist.perception.detect import GivenDetector, read_detections_csv
from raist.perception.extract import FrontEnd, Perceived, cut_clip, perceive
from raist.perception.video import (
    DecodedVideo,
    clip_windows,
    intrinsics_from_hfov,
    load_intrinsics,
)

#: Default MatchConfig (frozen, shared).
DEFAULT_MATCH = MatchConfig()


def read_frames(paths: list[Path], height: int, width: int, *, progress: bool = True
                ) -> tuple[np.ndarray, tuple[int, int]]:
    """Load and resize images to uint8 [K, H, W, 3] RGB; returns them and the source (H0, W0).

    Raises:
        HDDFormatError: naming an image that cannot be read (missing, truncated, not an image).
    """
    frames = np.zeros((len(paths), height, width, 3), np.uint8)
    size = (0, 0)
    for k, p in enumerate(tqdm(paths, desc="frames", unit="frame", disable=not progress)):
        try:
            with Image.open(p) as img:
                size = (img.height, img.width)
                frames[k] = np.asarray(img.convert("RGB").resize((width, height),
                                                                 Image.Resampling.BILINEAR))
        except (OSError, ValueError, SyntaxError) as err:
            raise HDDFormatError(
                f"frame image {p} cannot be read, it is missing or damaged "
                f"({type(err).__name__}: {err}); copy it again from the HDD release") from None
    return frames, size


@dataclass(frozen=True)
class Unused:
    """Something of the HDD copy that could not be used (or was used with a caveat).

    Attributes:
        what: ``"session"``, ``"risk sample"`` or ``"risk clip"``.
        item: which one (a session id, or ``session clip_folder frame_id cause``).
        reason: why, in words a user can act on.
    """

    what: str
    item: str
    reason: str


@dataclass
class SessionResult:
    """The clips of one session and what could not be used."""

    clips: list[Clip]
    matches: MatchCounts = field(default_factory=MatchCounts)
    unused: list[Unused] = field(default_factory=list)


def _risk_item(s: RiskObjectSample) -> str:
    return f"{s.session} {s.clip} {s.frame} {s.cause}"


def _key_ticks(session: HDDSession, samples: Sequence[RiskObjectSample], layout: HDDLayout,
               fps: float, unused: list[Unused]) -> dict[int, list[RiskObjectSample]]:
    """``{key tick: samples}``; an annotated camera frame goes to its nearest tick."""
    out: dict[int, list[RiskObjectSample]] = {}
    K = len(session.times)
    for s in samples:
        if layout.risk_frame == "tick":
            k = s.frame
        else:
            hit = np.flatnonzero(session.source_frames == s.frame)
            if hit.size == 0:
                unused.append(Unused("risk sample", _risk_item(s),
                                     f"camera frame {s.frame} is not in the session's "
                                     f"{layout.timestamps_name}"))
                continue
            t = float(session.source_times[hit[0]])
            k = int(np.argmin(np.abs(session.times - t)))  # the earlier tick on a tie
            if K and t > session.times[-1] + 0.5 / fps:
                k = K  # after the part of the session that was read
        if not 0 <= k < K:
            unused.append(Unused("risk sample", _risk_item(s),
                                 f"frame {s.frame} is beyond the {K} frames read from the "
                                 "session (--quick and --max-seconds read only its start)"))
            continue
        out.setdefault(k, []).append(s)
    return out


def _place_annotated_frames(session: HDDSession, keys: dict[int, list[RiskObjectSample]],
                            layout: HDDLayout) -> None:
    """Put each annotated camera frame at its key tick (layout.risk_frame = "frame")."""
    if layout.risk_frame != "frame":
        return
    for k, samples in keys.items():
        frame = samples[0].frame
        session.frame_numbers[k] = frame
        session.frame_paths[k] = session.frame_path(frame, layout)


def _labels(session: HDDSession, start: int, end: int, cause: str | None) -> Labels:
    lab = session.labels
    key = end - 1
    stim = lab.stimulus[start:end].astype(np.int64)
    return Labels(stimulus=stim, goal=GOALS[int(lab.goal[key])], cause=cause, key_frame=-1)


def _session_meta(clip: Clip, session: HDDSession, start: int, end: int, kind: str,
                  config: ExtractConfig, layout: HDDLayout) -> dict[str, Any]:
    """The clip's meta: provenance, and the odometry ``raist.data.egomotion`` integrates."""
    meta = {**clip.meta, "source": "hdd", "session": session.session_id, "kind": kind,
            "source_frames": [int(f) for f in session.frame_numbers[start:end]],
            "frame_interval_s": 1.0 / config.video.fps,
            "camera_forward_m": float(layout.camera_forward_m)}
    yaw = session.yaw_rate
    if yaw is not None:
        meta["yaw_rate"] = [None if not np.isfinite(v) else float(v) for v in yaw[start:end]]
    return meta


def prepare_session(
    root: str | os.PathLike[str],
    session_id: str,
    config: ExtractConfig,
    front: FrontEnd,
    *,
    risk: Sequence[RiskObjectSample] = (),
    match: MatchConfig = DEFAULT_MATCH,
    grid: bool = True,
    max_seconds: float | None = None,
    detections: str | os.PathLike[str] | None = None,
    intrinsics: np.ndarray | None = None,
    intrinsics_file: str | os.PathLike[str] | None = None,
    layout: HDDLayout = DEFAULT_LAYOUT,
    label_map: HDDLabelMap = DEFAULT_LABELS,
    progress: bool = True,
) -> SessionResult:
    """Grid and risk clips of one HDD session (see the module docstring).

    Args:
        root: the HDD root folder (layout in ``raist.data.hdd``).
        session_id: the session folder name.
        config: video (rate, size, clip length, stride) and model settings.
        front: detector, tracker and depth source.
        risk: the risk-object samples of this session (any cause).
        match: how annotated boxes are matched to tracks.
        grid: also cut clips every ``config.video.stride`` frames.
        max_seconds: read at most this many seconds of the session [s] (None: all).
        detections: a csv of detections made elsewhere (``read_detections_csv``), used instead
            of ``front.detector``; rows below ``config.detector.score_threshold`` are skipped.
        intrinsics: K [3, 3] at the output size; default from ``intrinsics_file``, else from
            ``config.video.hfov_deg``.
        intrinsics_file: K of the camera images (``raist.perception.video.load_intrinsics``).
        layout: where the session's files live.
        label_map: HDD label names -> raist vocabularies.
        progress: show tqdm bars.

    Raises:
        HDDFormatError: a missing or malformed session file or frame image.
        VideoError: a session shorter than one clip.
        IntrinsicsError: an unreadable intrinsics file.
    """
    vc = config.video
    session = load_session(Path(root), session_id, fps=vc.fps, layout=layout,
                           label_map=label_map)
    if max_seconds is not None:
        _truncate(session, int(np.searchsorted(session.times, max_seconds, side="left")))
    unused: list[Unused] = []
    keys = _key_ticks(session, risk, layout, vc.fps, unused)
    _place_annotated_frames(session, keys, layout)
    frames, size = read_frames(session.frame_paths, vc.height, vc.width, progress=progress)
    times = session.times
    when = dict(zip(session.source_frames.tolist(), session.source_times.tolist(), strict=True))
    src = np.array([when.get(int(f), t) for f, t in zip(session.frame_numbers, times,
                                                        strict=True)], np.float64)
    video = DecodedVideo(frames=frames, times=times, source_times=src,
                         source_size=size, source_fps=float("nan"),
                         path=Path(root) / layout.camera_dir / session_id)
    windows = clip_windows(len(times), vc.clip_len, vc.stride, source=f"session {session_id}",
                           fps=vc.fps) if grid else []
    if intrinsics is not None:
        K = np.asarray(intrinsics, np.float32)
    elif intrinsics_file is not None:
        K = load_intrinsics(intrinsics_file, size, (vc.height, vc.width))
    else:
        K = intrinsics_from_hfov(vc.height, vc.width, vc.hfov_deg, size)
    detector = front.detector
    if detections is not None:
        scale = (vc.width / size[1], vc.height / size[0])
        detector = GivenDetector(read_detections_csv(
            detections, session.frame_numbers, scale,
            min_score=config.detector.score_threshold))
    perceived = perceive(video, config, detector, front.tracker, front.depth, K)
    result = SessionResult([], unused=unused)
    go = STIMULI.index("go")
    for start, end in windows:
        stim = session.labels.stimulus[end - 1]
        cause = session.labels.cause[end - 1] if int(stim) != go else None
        result.clips.append(_clip(perceived, session, start, end, config, cause, "grid",
                                  f"{session_id}_{start:06d}", layout))
    for k in sorted(keys):
        by_cause: dict[str, list[RiskObjectSample]] = {}
        for s in keys[k]:
            by_cause.setdefault(s.cause, []).append(s)
        for cause, samples in by_cause.items():
            _risk_clip(perceived, session, k, cause, samples, config, match, result, layout)
    if session.yaw_rate is None:
        result.unused.append(Unused(
            "session", session_id, f"kept, but its CAN file has no column "
            f"{layout.yaw_rate_column!r}: ego poses are a straight drive at the CAN speed "
            "(HDDLayout.yaw_rate_column names the column)"))
    return result


def _truncate(session: HDDSession, K: int) -> None:
    """Keep the first K ticks of a session (in place)."""
    session.frame_paths = session.frame_paths[:K]
    session.times = session.times[:K]
    session.ego_speed = session.ego_speed[:K]
    session.frame_numbers = session.frame_numbers[:K]
    lab = session.labels
    session.labels = dataclasses.replace(lab, times=lab.times[:K], stimulus=lab.stimulus[:K],
                                         goal=lab.goal[:K], cause=lab.cause[:K])
    if session.yaw_rate is not None:
        session.yaw_rate = session.yaw_rate[:K]


def _clip(perceived: Perceived, session: HDDSession, start: int, end: int,
          config: ExtractConfig, cause: str | None, kind: str, clip_id: str,
          layout: HDDLayout) -> Clip:
    clip = cut_clip(perceived, start, end, config, clip_id)
    return dataclasses.replace(
        clip, labels=_labels(session, start, end, cause),
        meta=_session_meta(clip, session, start, end, kind, config, layout),
        ego_speed=session.ego_speed[start:end].astype(np.float32))


def _risk_clip(perceived: Perceived, session: HDDSession, k: int, cause: str,
               samples: list[RiskObjectSample], config: ExtractConfig, match: MatchConfig,
               result: SessionResult, layout: HDDLayout) -> None:
    T = config.video.clip_len
    start, end = k - T + 1, k + 1
    if start < 0:
        for s in samples:
            result.unused.append(Unused("risk sample", _risk_item(s),
                                        f"its frame is tick {k} of the session: a clip of {T} "
                                        f"frames ending there would start before the session"))
        return
    clip = _clip(perceived, session, start, end, config, cause, "risk",
                 f"{session.session_id}_risk_{k:06d}_{cause}", layout)
    H, W = config.video.height, config.video.width
    boxes = np.stack([s.box_xyxy(W, H) for s in samples])
    clip, matches = annotate_clip(clip, boxes, match)
    clip.meta["risk_list"] = [{"clip": s.clip, "frame": s.frame} for s in samples]
    result.matches.update(matches)
    if int(session.labels.stimulus[k]) == STIMULI.index("go"):
        result.unused.append(Unused(
            "risk clip", clip.clip_id, "kept, but ELAN's stimulus at the annotated frame is go "
            "(are the risk lists and the .eaf aligned?)"))
    result.clips.append(clip)


def session_clips(
    root: str | os.PathLike[str],
    session_id: str,
    config: ExtractConfig,
    front: FrontEnd,
    *,
    intrinsics: np.ndarray | None = None,
    layout: HDDLayout = DEFAULT_LAYOUT,
    label_map: HDDLabelMap = DEFAULT_LABELS,
    progress: bool = True,
) -> list[Clip]:
    """The grid clips of one HDD session (``prepare_session`` without risk lists)."""
    return prepare_session(root, session_id, config, front, intrinsics=intrinsics,
                           layout=layout, label_map=label_map, progress=progress).clips
