from __future__ import annotations

import json
import math
from pathlib import Path

import av
import numpy as np
import pytest

from raist.perception.config import VideoConfig
from raist.perception.errors import IntrinsicsError, VideoError
from raist.perception.video import (
    clip_windows,
    intrinsics_from_hfov,
    load_intrinsics,
    read_video,
)
from tests.perception.synth import three_agents, write_video


def _ramp_video(path: Path, fps: float, n: int, codec: str = "libx264") -> Path:
    """Frame i has grey level 5 * i, so the chosen source frame can be read back."""
    frames = np.stack([np.full((48, 64, 3), 5 * i, np.uint8) for i in range(n)])
    return write_video(path, frames, fps, codec)


def test_10fps_4s_gives_12_frames_at_3fps(tmp_path: Path) -> None:
    p = _ramp_video(tmp_path / "ramp.mp4", 10, 40)
    v = read_video(p, VideoConfig(height=48, width=64), progress=False)
    assert v.num_frames == 12
    np.testing.assert_allclose(v.times, np.arange(12) / 3.0)
    # nearest source frame to k/3 s: round(10 k / 3)
    expected_src = np.rint(np.arange(12) * 10 / 3) / 10
    np.testing.assert_allclose(v.source_times, expected_src, atol=1e-9)
    levels = v.frames[:, 24, 32, 0].astype(int)
    np.testing.assert_allclose(levels, 5 * np.rint(np.arange(12) * 10 / 3), atol=3)
    assert v.source_size == (48, 64) and v.source_fps == pytest.approx(10.0)


def test_resize_and_other_container(tmp_path: Path) -> None:
    p = _ramp_video(tmp_path / "ramp.avi", 25, 50, codec="mpeg4")  # 2 s
    v = read_video(p, VideoConfig(height=20, width=30, fps=2.0), progress=False)
    assert v.frames.shape == (4, 20, 30, 3) and v.frames.dtype == np.uint8
    np.testing.assert_allclose(v.times, [0, 0.5, 1.0, 1.5])


def test_upsampling_repeats_frames(tmp_path: Path) -> None:
    p = _ramp_video(tmp_path / "slow.mp4", 2, 4)  # frames at 0, .5, 1, 1.5; end 2 s
    v = read_video(p, VideoConfig(height=48, width=64, fps=3.0), progress=False)
    assert v.num_frames == 6
    np.testing.assert_allclose(v.source_times, [0, 0.5, 0.5, 1.0, 1.5, 1.5])


def test_max_seconds(tmp_path: Path) -> None:
    p = _ramp_video(tmp_path / "ramp.mp4", 10, 40)
    v = read_video(p, VideoConfig(height=48, width=64, max_seconds=2.0), progress=False)
    assert v.num_frames == 6


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(VideoError, match="does not exist"):
        read_video(tmp_path / "nope.mp4", progress=False)


def test_zero_byte_file(tmp_path: Path) -> None:
    p = tmp_path / "empty.mp4"
    p.write_bytes(b"")
    with pytest.raises(VideoError, match="empty"):
        read_video(p, progress=False)


def test_corrupt_file(tmp_path: Path) -> None:
    p = tmp_path / "bad.mp4"
    p.write_bytes(np.random.default_rng(0).integers(0, 256, 5000, dtype=np.uint8).tobytes())
    with pytest.raises(VideoError, match="cannot read|corrupt|no video|no decodable"):
        read_video(p, progress=False)


def test_truncated_file_is_error_or_shorter(tmp_path: Path) -> None:
    good = _ramp_video(tmp_path / "ramp.mp4", 10, 40)
    p = tmp_path / "trunc.mp4"
    p.write_bytes(good.read_bytes()[: 200])
    with pytest.raises(VideoError):
        read_video(p, progress=False)


def test_every_cut_of_an_mp4_is_refused_or_decodes_a_prefix(tmp_path: Path) -> None:
    good = _ramp_video(tmp_path / "ramp.mp4", 10, 40)
    raw, full = good.read_bytes(), read_video(good, progress=False)
    cut = tmp_path / "cut.mp4"
    outcomes = {"refused": 0, "prefix": 0}
    for k in range(0, len(raw), max(1, len(raw) // 150)):
        cut.write_bytes(raw[:k])
        try:
            video = read_video(cut, progress=False)
        except VideoError as err:
            assert str(cut) in str(err)
            outcomes["refused"] += 1
            continue
        assert video.num_frames <= full.num_frames
        np.testing.assert_array_equal(video.frames, full.frames[: video.num_frames])
        outcomes["prefix"] += 1
    assert outcomes["refused"] > 100 and sum(outcomes.values()) > 140


def test_container_without_frames(tmp_path: Path) -> None:
    p = tmp_path / "noframes.mkv"
    with av.open(str(p), "w") as out:
        s = out.add_stream("libx264", rate=10)
        s.width, s.height, s.pix_fmt = 64, 48, "yuv420p"
        out.start_encoding()
    assert p.stat().st_size > 0
    with pytest.raises(VideoError, match="no decodable frames"):
        read_video(p, progress=False)


def _encode(out: av.container.OutputContainer, frames: np.ndarray, fps: int) -> None:
    s = out.add_stream("libx264", rate=fps)
    s.width, s.height, s.pix_fmt = frames.shape[2], frames.shape[1], "yuv420p"
    for img in frames:
        for packet in s.encode(av.VideoFrame.from_ndarray(img, format="rgb24")):
            out.mux(packet)
    for packet in s.encode():
        out.mux(packet)


def test_a_raw_stream_without_timestamps_is_named_as_such(tmp_path: Path) -> None:
    p = tmp_path / "raw.h264"  # an elementary stream: its frames decode without times
    with av.open(str(p), "w", format="h264") as out:
        _encode(out, np.zeros((6, 48, 64, 3), np.uint8), 10)
    with pytest.raises(VideoError, match=r"raw\.h264: its 6 decoded frames carry no "
                                         r"timestamps.*ffmpeg -framerate"):
        read_video(p, progress=False)


def test_times_that_go_back_are_refused_not_spliced(tmp_path: Path) -> None:
    # two recordings joined end to end: the second starts again at 0 s; the resampler took
    # the first one, then skipped the second one's first 3 s without a word
    parts = []
    for level, n in ((40, 30), (200, 60)):
        part = tmp_path / f"{level}.ts"
        with av.open(str(part), "w", format="mpegts") as out:
            _encode(out, np.full((n, 48, 64, 3), level, np.uint8), 10)
        parts.append(part.read_bytes())
    p = tmp_path / "joined.ts"
    p.write_bytes(b"".join(parts))
    with pytest.raises(VideoError, match=r"joined\.ts: the presentation times go back from "
                                         r"2\.900 s to 0\.000 s at decoded frame 30"):
        read_video(p, VideoConfig(height=48, width=64), progress=False)
    assert read_video(tmp_path / "200.ts", progress=False).num_frames == 18  # one part is read


def test_clip_windows() -> None:
    assert clip_windows(12, 5, 5) == [(0, 5), (5, 10)]
    assert clip_windows(12, 5, 2) == [(0, 5), (2, 7), (4, 9), (6, 11)]
    # the video's last frames in a last window that overlaps the one before
    assert clip_windows(12, 5, 5, cover_tail=True) == [(0, 5), (5, 10), (7, 12)]
    assert clip_windows(12, 5, 2, cover_tail=True) == [(0, 5), (2, 7), (4, 9), (6, 11), (7, 12)]
    assert clip_windows(10, 5, 5, cover_tail=True) == [(0, 5), (5, 10)]  # nothing left over
    with pytest.raises(VideoError, match="a clip needs 20 frames"):
        clip_windows(12, 20, 20, source="v.mp4")


def test_video_shorter_than_clip(tmp_path: Path) -> None:
    p = _ramp_video(tmp_path / "ramp.mp4", 10, 40)
    v = read_video(p, VideoConfig(height=48, width=64), progress=False)
    with pytest.raises(VideoError, match="12 frames at 3 fps.*needs 20 frames"):
        clip_windows(v.num_frames, 20, 20, source=str(p))


def test_intrinsics_default_from_hfov() -> None:
    K = intrinsics_from_hfov(200, 356, 90.0)
    assert K[0, 0] == pytest.approx(178.0) and K[1, 1] == pytest.approx(178.0)
    assert (K[0, 2], K[1, 2]) == (178.0, 100.0)
    K60 = intrinsics_from_hfov(200, 356, 60.0, source_size=(720, 1280))
    assert K60[0, 0] == pytest.approx(178 / math.tan(math.radians(30)), rel=1e-6)
    assert K60[1, 1] == pytest.approx(K60[0, 0] * (200 / 720) / (356 / 1280), rel=1e-6)
    with pytest.raises(IntrinsicsError):
        intrinsics_from_hfov(200, 356, 180.0)


def test_intrinsics_files(tmp_path: Path) -> None:
    j = tmp_path / "k.json"
    j.write_text(json.dumps({"fx": 1000, "fy": 1000, "cx": 640, "cy": 360,
                             "width": 1280, "height": 720}))
    K = load_intrinsics(j, (1080, 1920), (200, 356))
    np.testing.assert_allclose(K, [[1000 * 356 / 1280, 0, 640 * 356 / 1280],
                                   [0, 1000 * 200 / 720, 360 * 200 / 720], [0, 0, 1]], rtol=1e-6)
    t = tmp_path / "k.txt"
    np.savetxt(t, [[712, 0, 356], [0, 712, 200], [0, 0, 1]])
    K = load_intrinsics(t, (400, 712), (200, 356))
    np.testing.assert_allclose(K, [[356, 0, 178], [0, 356, 100], [0, 0, 1]], rtol=1e-6)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"fx": 1}))
    with pytest.raises(IntrinsicsError, match="bad.json"):
        load_intrinsics(bad, (1, 1), (1, 1))
    with pytest.raises(IntrinsicsError, match="does not exist"):
        load_intrinsics(tmp_path / "none.json", (1, 1), (1, 1))


@pytest.mark.parametrize("size,given", [
    ({"width": 0, "height": 720}, "width 0 and height 720"),  # ZeroDivisionError
    ({"width": 1e400, "height": 720}, "width inf and height 720"),  # OverflowError
    ({"width": -1280, "height": 720}, "width -1280 and height 720"),  # K with fx < 0
    ({"width": 1280}, "width 1280 and height None"),  # silently read at the video's size
    ({"width": "1280", "height": 720}, "width '1280' and height 720"),
])
def test_intrinsics_file_with_a_bad_image_size_is_named(tmp_path: Path, size: dict[str, object],
                                                        given: str) -> None:
    j = tmp_path / "k.json"
    j.write_text(json.dumps({"fx": 1000, "fy": 1000, "cx": 640, "cy": 360, **size}))
    with pytest.raises(IntrinsicsError, match=rf"k\.json: \"width\" and \"height\" are the "
                                              rf"size .*got {given}; give both"):
        load_intrinsics(j, (1080, 1920), (200, 356))
    j.write_text(json.dumps({"fx": 1000, "fy": 1000, "cx": 640, "cy": 360, "width": 1280.0,
                             "height": 720}))
    np.testing.assert_allclose(load_intrinsics(j, (1080, 1920), (200, 356))[0, 0],
                               1000 * 356 / 1280, rtol=1e-6)


def test_synthetic_scene_decodes(tmp_path: Path) -> None:
    sc = three_agents()
    frames = np.stack([sc.render(f)[0] for f in range(sc.num_frames)])
    p = write_video(tmp_path / "s.mkv", frames, sc.fps)
    v = read_video(p, progress=False)
    assert v.frames.shape == (12, 200, 356, 3)
    # colour of agent 0 survives encoding at its box centre
    b = sc.boxes(0)[0]
    cu, cv = int((b[0] + b[2]) / 2), int((b[1] + b[3]) / 2)
    np.testing.assert_allclose(v.frames[0, cv, cu].astype(int), sc.colours[0], atol=12)


def _turned(path: Path, matrix: tuple[int, ...]) -> Path:
    """A 64 x 48 video, a white band on its left, with ``matrix`` as its track's display
    matrix (the rotation metadata a phone writes)."""
    import struct

    with av.open(str(path), "w") as out:
        stream = out.add_stream("libx264", rate=10)
        stream.width, stream.height, stream.pix_fmt = 64, 48, "yuv420p"
        img = np.zeros((48, 64, 3), np.uint8)
        img[:, :16] = 255
        for _ in range(10):
            for packet in stream.encode(av.VideoFrame.from_ndarray(img, format="rgb24")):
                out.mux(packet)
        for packet in stream.encode():
            out.mux(packet)
    data = bytearray(path.read_bytes())
    at = data.find(b"tkhd")
    # the matrix follows version and flags, the times and id, 8 reserved bytes, layer,
    # alternate group, volume and 2 reserved bytes
    at += 4 + 4 + (32 if data[at + 4] == 1 else 20) + 8 + 8
    data[at:at + 36] = struct.pack(">9i", *matrix)
    path.write_bytes(bytes(data))
    return path


def test_a_video_shown_upside_down_is_read_as_shown_and_a_quarter_turn_is_refused(
        tmp_path: Path) -> None:
    cfg = VideoConfig(fps=5, height=48, width=64)
    plain = _turned(tmp_path / "plain.mp4", (65536, 0, 0, 0, 65536, 0, 0, 0, 1 << 30))
    upside = _turned(tmp_path / "upside.mp4",
                     (-65536, 0, 0, 0, -65536, 0, 64 << 16, 48 << 16, 1 << 30))
    for path, band in ((plain, (0, 15)), (upside, (48, 63))):
        frame = read_video(path, cfg, progress=False).frames[0]
        white = np.flatnonzero(frame.mean(axis=(0, 2)) > 128)
        assert (white[0], white[-1]) == band, path.name
    quarter = _turned(tmp_path / "quarter.mp4", (0, 65536, 0, -65536, 0, 0, 0, 0, 1 << 30))
    with pytest.raises(VideoError, match=r"quarter.mp4 is to be shown turned by -?90 degrees"):
        read_video(quarter, cfg, progress=False)
