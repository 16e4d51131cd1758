"""HDD sessions to labelled clips: the video front end on a session's frames, HDD labels attached.

``session_clips`` reads a session with ``raist.data.hdd.load_session`` (frames nearest to each
3 fps tick, CAN speed, ELAN labels), runs detection, tracking, depth and lifting on the frames, and
fills each clip's ``Labels`` from the session: the per-frame stimulus, and the goal and cause of
the key frame (the last frame). A cause is kept only when the key frame is a Stop or Deviate.
Risk ids are left empty: matching the risk-object lists of Li et al. to tracks is a separate step.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
from PIL import Image
from tqdm import tqdm

from raist.data.clip import Clip, Labels
from raist.data.hdd import DEFAULT_LABELS, DEFAULT_LAYOUT, HDDLabelMap, HDDLayout, load_session
from raist.data.vocab import GOALS, STIMULI
from raist.perception.config import ExtractConfig
from raist.perception.extract import FrontEnd, clips_from_video
from raist.perception.video import DecodedVideo, intrinsics_from_hfov


def read_frames(paths: list[Path], height: int, width: int, *, progress: bool = True
                ) -> tuple[np.ndarray, tuple[int, int]]:
    """Load and resize images to uint8 [K, H, W, 3] RGB; returns them and the source (H0, W0)."""
    frames = np.zeros((len(paths), height, width, 3), np.uint8)
    size = (0, 0)
    for k, p in enumerate(tqdm(paths, desc="frames", unit="frame", disable=not progress)):
        with Image.open(p) as img:
            size = (img.height, img.width)
            frames[k] = np.asarray(img.convert("RGB").resize((width, height),
                                                             Image.Resampling.BILINEAR))
    return frames, size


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
    """Labelled clips of one HDD session (see the module docstring).

    Args:
        root: the HDD root folder (layout in ``raist.data.hdd``).
        session_id: the session folder name.
        config: video (rate, size, clip length, stride) and model settings.
        front: detector, tracker and depth source.
        intrinsics: K [3, 3] at the output size; default from ``config.video.hfov_deg``.
        layout: where the session's files live.
        label_map: HDD label names -> raist vocabularies.
        progress: show tqdm bars.

    Raises:
        HDDFormatError: a missing or malformed session file.
        VideoError: a session shorter than one clip.
    """
    vc = config.video
    session = load_session(Path(root), session_id, fps=vc.fps, layout=layout,
                           label_map=label_map)
    frames, size = read_frames(session.frame_paths, vc.height, vc.width, progress=progress)
    video = DecodedVideo(frames=frames, times=session.times, source_times=session.times,
                         source_size=size, source_fps=float("nan"),
                         path=Path(root) / layout.camera_dir / session_id)
    K = intrinsics if intrinsics is not None else intrinsics_from_hfov(
        vc.height, vc.width, vc.hfov_deg, size)
    clips = clips_from_video(video, config, front.detector, front.tracker, front.depth, K,
                             progress=progress)
    go = STIMULI.index("go")
    lab = session.labels
    out = []
    for clip in clips:
        start = int(round(clip.meta["start_time"] * vc.fps))
        end = start + clip.num_frames
        key = end - 1
        stim = lab.stimulus[start:end].astype(np.int64)
        labels = Labels(stimulus=stim, goal=GOALS[int(lab.goal[key])],
                        cause=lab.cause[key] if int(stim[-1]) != go else None, key_frame=-1)
        meta = {**clip.meta, "source": "hdd", "session": session_id}
        out.append(dataclasses.replace(
            clip, clip_id=f"{session_id}_{start:06d}", labels=labels, meta=meta,
            ego_speed=session.ego_speed[start:end].astype(np.float32)))
    return out
