"""Video input: decode any container PyAV reads, resample by timestamps, resize, cut into clips.

Resampling picks, for every tick ``t_k = t_0 + k / fps`` before the end of the video, the decoded
frame whose presentation time is nearest to ``t_k`` (ties go to the earlier frame). The end of the
video is the last frame's time plus one source frame period, so a 4 s video at 10 fps gives the
ticks 0, 1/3, ..., 11/3 s: 12 frames at 3 fps.

Intrinsics (camera matrix K at the *output* resolution) come from, in order of precedence:

1. an explicit 3 x 3 array;
2. a file: JSON ``{"K": [[...], [...], [...]]}`` or ``{"fx", "fy", "cx", "cy"}``, optionally with
   ``"width"`` and ``"height"`` of the image those numbers refer to (default: the source video's
   resolution), or a text file holding the 3 x 3 matrix at the source resolution;
3. the default: a pinhole with horizontal field of view ``hfov_deg`` (default 90 deg), so
   ``fx = W / 2 / tan(hfov / 2)`` (178 px at W = 356), ``fy = fx * (H / H0) / (W / W0)`` (square
   source pixels), ``cx = W / 2``, ``cy = H / 2``.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import av
import numpy as np
from tqdm import tqdm

from raist.perception.config import VideoConfig
from raist.perception.errors import IntrinsicsError, VideoError

#: Default VideoConfig (frozen, shared).
DEFAULT_VIDEO = VideoConfig()


@dataclass
class DecodedVideo:
    """Frames of one video resampled to a fixed rate.

    Attributes:
        frames: uint8 [F, H, W, 3] RGB frames at the output resolution.
        times: float64 [F] tick times [s] from the start of the video.
        source_times: float64 [F] presentation times of the chosen source frames [s].
        source_size: (H0, W0) of the source video [px].
        source_fps: average frame rate of the source stream [frames/s].
        path: the video file.
    """

    frames: np.ndarray
    times: np.ndarray
    source_times: np.ndarray
    source_size: tuple[int, int]
    source_fps: float
    path: Path

    @property
    def num_frames(self) -> int:
        """F."""
        return int(self.frames.shape[0])


def _open(path: Path) -> av.container.InputContainer:
    if not path.exists():
        raise VideoError(f"video file {path} does not exist; check the --video path")
    if not path.is_file():
        raise VideoError(f"video path {path} is not a file")
    if path.stat().st_size == 0:
        raise VideoError(f"video file {path} is empty (0 bytes); re-export or re-download it")
    try:
        container = av.open(str(path))
    except av.error.EOFError as err:
        raise VideoError(f"video file {path} holds no decodable frames (empty video)") from err
    except (av.FFmpegError, OSError, UnicodeDecodeError) as err:
        raise VideoError(
            f"cannot read video file {path}: {err}; expected a container FFmpeg reads "
            "(mp4, mkv, avi, mov, webm, ...)"
        ) from err
    if not container.streams.video:
        container.close()
        raise VideoError(f"video file {path} has no video stream")
    if container.streams.video[0].codec_context is None:  # e.g. an mp4 cut inside its header
        container.close()
        raise VideoError(f"video file {path} is truncated or damaged: its video stream has no "
                         "codec settings; re-export or re-download it")
    return container


def _iter_source(
    container: av.container.InputContainer, path: Path
) -> Iterator[tuple[float, av.VideoFrame]]:
    stream = container.streams.video[0]
    stream.thread_type = "AUTO"
    t0: float | None = None
    last = -math.inf
    untimed = 0
    try:
        for n, frame in enumerate(container.decode(stream)):
            if frame.pts is None and frame.time is None:
                untimed += 1
                continue
            t = float(frame.time) if frame.time is not None else 0.0
            if t0 is None:
                t0 = t
            if t < last - 1e-3:  # the resampler would drop every frame until the time is passed
                raise VideoError(
                    f"video file {path}: the presentation times go back from {last - t0:.3f} s "
                    f"to {t - t0:.3f} s at decoded frame {n} (recordings joined end to end?); "
                    "cut it there, or give it new times, e.g. `ffmpeg -i IN -vf "
                    "setpts=N/FRAME_RATE/TB OUT.mp4`")
            last = t
            yield t - t0, frame
    except av.FFmpegError as err:
        raise VideoError(f"video file {path} is corrupt or truncated: {err}") from err
    if t0 is None and untimed:
        raise VideoError(
            f"video file {path}: its {untimed} decoded frames carry no timestamps (a raw "
            "H.264 / H.265 stream has none); put it in a container at its frame rate first, "
            "e.g. `ffmpeg -framerate 30 -i IN -c copy OUT.mp4`")


def iter_resampled(
    path: str | os.PathLike[str], config: VideoConfig = DEFAULT_VIDEO
) -> Iterator[tuple[float, float, np.ndarray]]:
    """Yield ``(tick_time, source_time, frame)`` at ``config.fps``, resized to H x W.

    Frames are RGB uint8 [H, W, 3]. Times are seconds from the first decoded frame.

    Raises:
        VideoError: for a missing, empty, corrupt or frameless file.
    """
    p = Path(path)
    container = _open(p)
    try:
        stream = container.streams.video[0]
        rate = float(stream.average_rate) if stream.average_rate else 30.0
        period = 1.0 / config.fps
        limit = math.inf if config.max_seconds is None else float(config.max_seconds)
        prev: tuple[float, av.VideoFrame] | None = None
        k = 0
        count = 0

        def emit(t: float, frame: av.VideoFrame) -> tuple[float, float, np.ndarray]:
            rotation = float(getattr(frame, "rotation", 0) or 0)
            turn = round(rotation) % 360
            if turn not in (0, 180):
                raise VideoError(f"{p} is to be shown turned by {rotation:g} degrees (its rotation "
                                 "metadata), which raist does not apply: turn the video upright "
                                 "first (e.g. `ffmpeg -i IN -c:a copy OUT` applies it)")
            img: np.ndarray = frame.reformat(width=config.width, height=config.height,
                                             format="rgb24").to_ndarray()
            if turn == 180:  # a camera mounted upside down: read as it is shown
                img = np.ascontiguousarray(img[::-1, ::-1])
            return k * period, t, img

        for t, frame in _iter_source(container, p):
            count += 1
            while k * period <= t and k * period < limit:
                tick = k * period
                if prev is not None and abs(prev[0] - tick) <= abs(t - tick):
                    yield emit(*prev)
                else:
                    yield emit(t, frame)
                k += 1
            prev = (t, frame)
            if k * period >= limit:
                break
        if count == 0:
            raise VideoError(f"video file {p} holds no decodable frames (empty video)")
        if prev is not None:
            end = min(prev[0] + 1.0 / rate, limit)
            while k * period < end - 1e-9:
                yield emit(*prev)
                k += 1
    finally:
        container.close()


def read_video(
    path: str | os.PathLike[str], config: VideoConfig = DEFAULT_VIDEO, *, progress: bool = True
) -> DecodedVideo:
    """Decode ``path`` and resample it to ``config.fps`` at ``config.height x config.width``.

    **Shape**: ``frames`` [F, H, W, 3] uint8, ``times`` [F].

    Raises:
        VideoError: for a missing, empty, corrupt or frameless file.
    """
    p = Path(path)
    container = _open(p)
    stream = container.streams.video[0]
    size = (int(stream.codec_context.height), int(stream.codec_context.width))
    fps = float(stream.average_rate) if stream.average_rate else float("nan")
    total = None
    if stream.duration is not None and stream.time_base is not None:
        total = int(float(stream.duration * stream.time_base) * config.fps) + 1
    container.close()
    frames, times, src = [], [], []
    bar = tqdm(total=total, desc=f"decode {p.name}", unit="frame", disable=not progress)
    with bar:
        for tick, t, img in iter_resampled(p, config):
            frames.append(img)
            times.append(tick)
            src.append(t)
            bar.update(1)
    return DecodedVideo(
        frames=np.stack(frames).astype(np.uint8, copy=False),
        times=np.asarray(times, np.float64),
        source_times=np.asarray(src, np.float64),
        source_size=size,
        source_fps=fps,
        path=p,
    )


def clip_windows(num_frames: int, clip_len: int, stride: int, *, source: str = "video",
                 fps: float = 3.0, cover_tail: bool = False) -> list[tuple[int, int]]:
    """Frame windows ``[start, end)`` of the clips cut from ``num_frames`` frames.

    They start at 0, ``stride``, ``2 stride``, ...; ``cover_tail`` adds a last window ending at
    the last frame where those leave frames after the last window (it overlaps the one before),
    so that every frame of the video's end is in a clip.

    Raises:
        VideoError: when fewer than ``clip_len`` frames are available.
        ValueError: for a non-positive ``clip_len`` or ``stride``.
    """
    if clip_len < 1 or stride < 1:
        raise ValueError(f"clip_len and stride must be >= 1, got {clip_len} and {stride}")
    if num_frames < clip_len:
        raise VideoError(
            f"{source} gives {num_frames} frames at {fps:g} fps ({num_frames / fps:.2f} s); "
            f"a clip needs {clip_len} frames ({clip_len / fps:.2f} s); use a longer video "
            f"or a smaller --clip-len"
        )
    windows = [(s, s + clip_len) for s in range(0, num_frames - clip_len + 1, stride)]
    if cover_tail and windows[-1][1] < num_frames:
        windows.append((num_frames - clip_len, num_frames))
    return windows


def intrinsics_from_hfov(height: int, width: int, hfov_deg: float = 90.0,
                         source_size: tuple[int, int] | None = None) -> np.ndarray:
    """Pinhole K for a horizontal field of view (see the module docstring).

    Raises:
        IntrinsicsError: for a field of view outside (0, 180) deg.
    """
    if not 0.0 < hfov_deg < 180.0:
        raise IntrinsicsError(f"--hfov must be in (0, 180) degrees, got {hfov_deg}")
    fx = width / 2.0 / math.tan(math.radians(hfov_deg) / 2.0)
    fy = fx
    if source_size is not None:
        sy, sx = height / source_size[0], width / source_size[1]
        fy = fx * sy / sx
    return np.array([[fx, 0.0, width / 2.0], [0.0, fy, height / 2.0], [0.0, 0.0, 1.0]],
                    np.float32)


def scale_intrinsics(K: np.ndarray, from_size: tuple[float, float],
                     to_size: tuple[float, float]) -> np.ndarray:
    """K of an image resized from ``from_size`` (H, W) to ``to_size`` (H, W)."""
    sy, sx = to_size[0] / from_size[0], to_size[1] / from_size[1]
    S = np.diag([sx, sy, 1.0])
    return (S @ np.asarray(K, np.float64)).astype(np.float32)


def load_intrinsics(path: str | os.PathLike[str], source_size: tuple[int, int],
                    out_size: tuple[int, int]) -> np.ndarray:
    """Read K from a JSON or text file and scale it to ``out_size`` (H, W).

    Raises:
        IntrinsicsError: naming the file and the expected format.
    """
    K, size = read_intrinsics(path)
    return scale_intrinsics(K, size or source_size, out_size)


def read_intrinsics(path: str | os.PathLike[str]) -> tuple[np.ndarray, tuple[float, float] | None]:
    """K from a JSON or text file, and the size (H, W) of the image it refers to, if given.

    None: K is at the video's own size. Read before a video is decoded, so that a bad file
    is named before the work.

    Raises:
        IntrinsicsError: naming the file and the expected format.
    """
    p = Path(path)
    fmt = ('JSON {"K": 3x3} or {"fx", "fy", "cx", "cy"[, "width", "height"]}, '
           "or a text file with a 3x3 matrix")
    if not p.is_file():
        raise IntrinsicsError(f"intrinsics file {p} does not exist; expected {fmt}")
    size: tuple[object, object] | None = None
    try:
        if p.suffix.lower() == ".json":
            obj = json.loads(p.read_text())
            if "K" in obj:
                K = np.asarray(obj["K"], np.float64)
            else:
                K = np.array([[obj["fx"], 0, obj["cx"]], [0, obj["fy"], obj["cy"]], [0, 0, 1]],
                             np.float64)
            if "width" in obj or "height" in obj:
                size = (obj.get("height"), obj.get("width"))
        else:
            K = np.loadtxt(p, dtype=np.float64)
    except (ValueError, KeyError, TypeError) as err:
        raise IntrinsicsError(f"cannot read intrinsics file {p} ({err}); expected {fmt}") from err
    if K.shape != (3, 3) or not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise IntrinsicsError(
            f"intrinsics file {p}: expected a finite 3x3 K with fx, fy > 0, got {K.tolist()}"
        )
    if size is not None:
        dims = [v for v in size if isinstance(v, int | float) and not isinstance(v, bool)
                and math.isfinite(v) and v > 0]
        if len(dims) != 2:
            raise IntrinsicsError(
                f"intrinsics file {p}: \"width\" and \"height\" are the size [px] of the "
                f"image K refers to, two numbers > 0, got width {size[1]!r} and height "
                f"{size[0]!r}; give both, or neither when K is at the video's own size")
        return K, (dims[0], dims[1])
    return K, None
