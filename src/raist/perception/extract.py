"""Video to Clip objects: decode -> detect -> track -> depth -> lift -> cut into clips.

Tracking runs over the whole resampled video, so a track keeps its id across overlapping
clips; each clip holds the tracks present in at least one of its frames. Clips carry frames,
intrinsics, boxes, presence and 3-D positions; labels are None and ego speed is NaN (unknown).

On disk (``write_dataset``), the dataset layout shared with the simulator::

    DIR/dataset.json        what made the dataset (source, fps, size, models, depth units)
    DIR/manifest.jsonl      one JSON object per clip: clip_id, path, split, num_agents,
                            num_frames, source_video, start_time, end_time [s], has_labels
    DIR/splits.json         {"train": [...], "val": [...], "test": [...]} (all clips in one split)
    DIR/clips/<id>.npz      one clip, written by raist.data.clip.save_clip

``raist.data.store.ClipStore`` reads it.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from raist.data.clip import Clip, Tracks, save_clip
from raist.data.store import DATASET_FORMAT_VERSION
from raist.io import atomic_write, write_json
from raist.perception.config import ExtractConfig
from raist.perception.depth import DepthSource, GivenDepth, TransformersDepth, tiny_dpt
from raist.perception.detect import Detector, FasterRCNNDetector, NoDetector
from raist.perception.lift import lift_tracks
from raist.perception.track import Tracker, tracker_from_name
from raist.perception.video import (
    DecodedVideo,
    clip_windows,
    intrinsics_from_hfov,
    load_intrinsics,
    read_intrinsics,
    read_video,
)


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_-]+", "_", text).strip("_") or "video"


def resolve_intrinsics(video: DecodedVideo, config: ExtractConfig, *,
                       intrinsics: np.ndarray | None = None,
                       intrinsics_file: str | os.PathLike[str] | None = None) -> np.ndarray:
    """K at the output resolution: explicit array, file, or the field-of-view default."""
    out_size = (config.video.height, config.video.width)
    if intrinsics is not None:
        return np.asarray(intrinsics, np.float32)
    if intrinsics_file is not None:
        return load_intrinsics(intrinsics_file, video.source_size, out_size)
    return intrinsics_from_hfov(*out_size, config.video.hfov_deg, video.source_size)


#: Frames per call of a depth network in ``perceive`` (bounds the depth maps held at once).
DEPTH_CHUNK = 64


@dataclass
class Perceived:
    """The front end's output over a whole video or session (F frames, N tracks).

    Attributes:
        video: the decoded frames and their times.
        K: float32 [3, 3] intrinsics at the output size.
        track_ids: int64 [N] (1, 2, ... in order of first appearance).
        category: int64 [N] index into ``CATEGORIES``.
        boxes: float32 [N, F, 4] x1, y1, x2, y2 [px]; 0 where not tracked.
        present: bool [N, F] tracked and given a depth.
        position: float32 [N, F, 3] Eq. 1 in ``units``.
        no_depth: bool [N, F] tracked but without a valid depth (so not present).
        depth: float32 [F, H, W] maps, only with ``ExtractConfig.include_depth`` (unknown
            pixels at their map's far end, ``storable_depth``).
        units: ``"relative"`` or ``"m"``.
        detector: class name of the detector; tracker: of the tracker.
    """

    video: DecodedVideo
    K: np.ndarray
    track_ids: np.ndarray
    category: np.ndarray
    boxes: np.ndarray
    present: np.ndarray
    position: np.ndarray
    no_depth: np.ndarray
    depth: np.ndarray | None
    units: str
    detector: str
    tracker: str


def storable_depth(maps: np.ndarray) -> np.ndarray:
    """Depth maps as a clip stores them: every unknown (NaN / inf) pixel at its map's far end.

    A clip's depth is finite (``raist.data.clip``), as the simulator's, which writes 1000 m for
    the sky; lifting reads the maps before this, with their holes as unknown. A map that holds
    no finite pixel is all unknown and is refused.

    **Shape**: float [F, H, W] -> float32 [F, H, W].
    """
    out = np.asarray(maps, np.float32).copy()
    for t, frame in enumerate(out):
        known = np.isfinite(frame)
        if known.all():
            continue
        if not known.any():
            raise ValueError(f"the depth map of frame {t} holds no finite value, so it cannot be "
                             "stored; check the depth source, or extract without --store-depth")
        frame[~known] = frame[known].max()
    return out


def perceive(
    video: DecodedVideo,
    config: ExtractConfig,
    detector: Detector,
    tracker: Tracker,
    depth: DepthSource,
    K: np.ndarray,
) -> Perceived:
    """Detect, track, estimate depth and lift (Eq. 1) over all frames of ``video``.

    Tracking runs over the whole video, so a track keeps its id across clips. A depth network
    sees ``DEPTH_CHUNK`` frames at a time and only the tracks' depths are kept (given maps are
    used as they are, and checked against the frames before the detector runs).
    """
    frames = video.frames
    given = depth.estimate(frames) if isinstance(depth, GivenDepth) else None
    detections = detector.detect(frames)
    tracks = tracker.track(frames, detections)
    boxes = np.nan_to_num(tracks.boxes, nan=0.0)
    F = frames.shape[0]
    position = np.zeros((tracks.num_tracks, F, 3), np.float32)
    valid = np.zeros((tracks.num_tracks, F), bool)
    keep: list[np.ndarray] | None = [] if config.include_depth else None
    step = F if given is not None else DEPTH_CHUNK
    for s in range(0, F, max(1, step)):
        maps = given if given is not None else depth.estimate(frames[s:s + step])
        position[:, s:s + step], valid[:, s:s + step] = lift_tracks(
            boxes[:, s:s + step], tracks.present[:, s:s + step], maps, K, config.depth.window)
        if keep is not None:
            keep.append(storable_depth(maps))
    return Perceived(
        video=video, K=np.asarray(K, np.float32), track_ids=tracks.track_ids.astype(np.int64),
        category=tracks.category.astype(np.int64), boxes=boxes.astype(np.float32),
        present=tracks.present & valid, position=position, no_depth=tracks.present & ~valid,
        depth=np.concatenate(keep) if keep else None, units=depth.units,
        detector=type(detector).__name__, tracker=type(tracker).__name__)


def cut_clip(p: Perceived, start: int, end: int, config: ExtractConfig, clip_id: str) -> Clip:
    """The clip of frames ``[start, end)``: the tracks present in at least one of them."""
    vc, video = config.video, p.video
    rows = np.flatnonzero(p.present[:, start:end].any(axis=1))
    T = end - start
    tr = Tracks(
        track_ids=p.track_ids[rows],
        category=p.category[rows],
        boxes=p.boxes[rows, start:end].copy(),
        present=p.present[rows, start:end].copy(),
        position=p.position[rows, start:end].copy(),
    )
    meta: dict[str, Any] = {
        "source": "video",
        "source_video": str(video.path),
        "start_time": float(video.times[start]),
        "end_time": float(video.times[end - 1]),
        "frame_times": [float(t) for t in video.times[start:end]],
        "source_times": [float(t) for t in video.source_times[start:end]],
        "fps": vc.fps,
        "depth_units": p.units,
        "detector": p.detector,
        "tracker": p.tracker,
        "dropped_no_depth": int(p.no_depth[:, start:end].sum()),
    }
    return Clip(
        clip_id=clip_id,
        intrinsics=p.K,
        tracks=tr,
        ego_speed=np.full(T, np.nan, np.float32),
        labels=None,
        frames=video.frames[start:end].copy() if config.include_frames else None,
        depth=p.depth[start:end].copy() if p.depth is not None else None,
        meta=meta,
    )


def clips_from_video(
    video: DecodedVideo,
    config: ExtractConfig,
    detector: Detector,
    tracker: Tracker,
    depth: DepthSource,
    K: np.ndarray,
    *,
    progress: bool = True,
) -> list[Clip]:
    """Run the front end on decoded frames and cut clips (see ``extract_clips``)."""
    vc = config.video
    windows = clip_windows(video.num_frames, vc.clip_len, vc.stride, source=str(video.path),
                           fps=vc.fps, cover_tail=True)
    p = perceive(video, config, detector, tracker, depth, K)
    stem = _slug(video.path.stem)
    return [cut_clip(p, start, end, config, f"{stem}_{start:06d}")
            for start, end in tqdm(windows, desc="clips", unit="clip", disable=not progress)]


def extract_clips(
    video_path: str | os.PathLike[str],
    config: ExtractConfig,
    detector: Detector,
    tracker: Tracker,
    depth: DepthSource,
    *,
    intrinsics: np.ndarray | None = None,
    intrinsics_file: str | os.PathLike[str] | None = None,
    progress: bool = True,
) -> list[Clip]:
    """Turn a video file into clips of ``config.video.clip_len`` frames.

    Args:
        video_path: any container / codec FFmpeg decodes.
        config: video, model and output settings.
        detector: per-frame road-agent detector.
        tracker: associates detections into tracklets.
        depth: per-frame depth (network or given maps, frame-aligned with the resampled video).
        intrinsics: K [3, 3] at the output resolution (overrides the file and the default).
        intrinsics_file: JSON or text file with K (see ``raist.perception.video``).
        progress: show tqdm bars.

    Raises:
        VideoError: missing / corrupt / empty / too short video.
        IntrinsicsError: unreadable intrinsics.
    """
    if intrinsics is None and intrinsics_file is not None:
        read_intrinsics(intrinsics_file)  # a bad file is named before the video is decoded
    video = read_video(video_path, config.video, progress=progress)
    K = resolve_intrinsics(video, config, intrinsics=intrinsics, intrinsics_file=intrinsics_file)
    return clips_from_video(video, config, detector, tracker, depth, K, progress=progress)


@dataclass
class FrontEnd:
    """The three models of the front end, built by ``build_front_end``."""

    detector: Detector
    tracker: Tracker
    depth: DepthSource


def build_front_end(
    config: ExtractConfig,
    *,
    detector_weights: str | os.PathLike[str] | None = None,
    allow_download: bool = False,
    random_weights: bool = False,
    tracker: str = "deepsort",
    depth_weights: str | os.PathLike[str] | None = None,
    depth_maps: str | os.PathLike[str] | np.ndarray | None = None,
    detector: bool = True,
    progress: bool = True,
) -> FrontEnd:
    """Detector, tracker and depth source from paths, as ``raist extract`` builds them.

    Args:
        config: the front-end settings (``config.detector.arch`` picks the detector).
        detector_weights: a state dict path; None = torchvision's COCO weights from the cache.
        allow_download: let torchvision download the COCO weights when they are not cached.
        random_weights: random detector and tiny random depth network (plumbing checks only).
        tracker: ``"deepsort"`` or ``"iou"``.
        depth_weights: a ``transformers`` depth-model folder.
        depth_maps: depth [F, H, W] in metres per resampled frame (array or ``.npy`` path).
        detector: build the detector (False: detections come from files; ``NoDetector``).
        progress: show tqdm bars in the models.

    Raises:
        WeightsNotFoundError: detector or depth weights missing.
        ValueError: no depth source, unreadable depth maps, or weights with
            ``random_weights``.
    """
    given = [flag for flag, value in (("--detector-weights", detector_weights),
                                      ("--depth-weights", depth_weights)) if value is not None]
    if random_weights and given:
        raise ValueError(f"--random-weights builds random detector and depth networks, so "
                         f"{' and '.join(given)} would not be read; give one or the other")
    depth: DepthSource
    if depth_maps is not None:
        if isinstance(depth_maps, np.ndarray):
            maps = depth_maps
        else:
            try:
                maps = np.load(depth_maps)
            except (OSError, ValueError) as err:
                raise ValueError(f"depth maps {depth_maps}: {err}; expected a .npy float "
                                 "array [F, H, W]") from err
            if not isinstance(maps, np.ndarray):  # an .npz archive
                names = list(maps.files)
                maps.close()
                raise ValueError(f"depth maps {depth_maps} is an .npz archive (arrays {names});"
                                 " expected a .npy float array [F, H, W], as np.save writes")
        source = "--depth-maps" + ("" if isinstance(depth_maps, np.ndarray) else f" {depth_maps}")
        if maps.dtype.kind not in "iuf":
            raise ValueError(f"{source} holds {maps.dtype} values; expected a float array "
                             "[F, H, W] of depths")
        depth = GivenDepth(np.asarray(maps, np.float32), source=source)
    elif depth_weights is not None:
        depth = TransformersDepth.from_pretrained(depth_weights, config.depth, progress=progress)
    elif random_weights:
        small = dataclasses.replace(config.depth, input_height=64, input_width=64)
        depth = TransformersDepth(tiny_dpt(), small, progress=progress)
    else:
        raise ValueError(
            "no depth source: pass --depth-weights DIR, a transformers depth-model folder "
            "(accurate profile: Intel/dpt-hybrid-midas; cpu profile: "
            "depth-anything/Depth-Anything-V2-Small-hf; on a machine with internet: "
            "`huggingface-cli download <name> --local-dir DIR`), or --depth-maps FILE.npy")
    weights = None if random_weights else (detector_weights or "default")
    det: Detector = FasterRCNNDetector(
        config.detector, weights=weights, allow_download=allow_download,
        progress=progress) if detector else NoDetector()
    trk = tracker_from_name(tracker, config.tracker, progress=progress)
    return FrontEnd(det, trk, depth)


def manifest_entry(clip: Clip, rel_path: str, split: str = "test", index: int = 0
                   ) -> dict[str, Any]:
    """One ``manifest.jsonl`` line for ``clip`` stored at ``rel_path`` (relative to DIR)."""
    return {
        "clip_id": clip.clip_id,
        "index": index,
        "path": rel_path,
        "split": split,
        "num_agents": clip.num_agents,
        "num_frames": clip.num_frames,
        "source_video": clip.meta.get("source_video"),
        "start_time": clip.meta.get("start_time"),
        "end_time": clip.meta.get("end_time"),
        "has_labels": clip.labels is not None,
    }


def check_dataset_folder(out_dir: str | os.PathLike[str]) -> Path:
    """``out_dir`` as a folder ``write_dataset`` may write: new, or holding a video's clips.

    Commands call it before the work. It makes the folder and ``clips/`` in it.

    Raises:
        ValueError: when the folder holds another dataset (``raist simulate``, ``raist hdd
            prepare``: its manifest would be replaced) or a ``dataset.json`` that is not one.
        OSError: naming the path when it is a file or cannot be written.
    """
    from raist.io import check_output_file

    out = Path(out_dir)
    info = out / "dataset.json"
    if info.is_file():
        try:
            source = json.loads(info.read_bytes().decode("utf-8")).get("source")
        except (UnicodeDecodeError, json.JSONDecodeError, RecursionError, AttributeError):
            source = None
        if source != "video":
            raise ValueError(f"{out} holds another dataset ({info} is not that of clips of a "
                             "video), whose clips it lists would be lost; give a new folder")
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(f"{out} is a file; give the dataset folder to write")
    check_output_file(info)  # makes the folder; checks that it can be written
    (out / "clips").mkdir(exist_ok=True)
    return out


def write_dataset(clips: Sequence[Clip], out_dir: str | os.PathLike[str],
                  info: dict[str, Any], *, split: str = "test", progress: bool = True) -> Path:
    """Write ``clips`` in the dataset layout (module docstring); returns the manifest path.

    ``dataset.json`` is written last, and an earlier one is removed first: a write that is
    cut short leaves a folder that readers refuse (no ``dataset.json``) rather than the old
    dataset's files with some of its clips replaced by new ones of the same id.

    Raises:
        ValueError: ``out_dir`` holds another dataset (``check_dataset_folder``).
    """
    out = check_dataset_folder(out_dir)
    (out / "dataset.json").unlink(missing_ok=True)
    lines = []
    for index, clip in enumerate(tqdm(clips, desc="write", unit="clip", disable=not progress)):
        rel = f"clips/{clip.clip_id}.npz"
        save_clip(clip, out / rel)
        lines.append(json.dumps(manifest_entry(clip, rel, split, index)))
    with atomic_write(out / "manifest.jsonl", "w") as handle:
        handle.write("".join(line + "\n" for line in lines))
    splits: dict[str, list[str]] = {"train": [], "val": [], "test": []}
    splits.setdefault(split, [])
    splits[split] = [c.clip_id for c in clips]
    write_json(out / "splits.json", splits)
    write_json(out / "dataset.json", {"format_version": DATASET_FORMAT_VERSION,
                                      "num_clips": len(clips), **info})
    return out / "manifest.jsonl"
