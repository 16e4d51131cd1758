from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from raist.cli import main
from raist.data.clip import load_clip
from raist.data.store import ClipStore
from raist.perception.config import ExtractConfig, TrackerConfig, VideoConfig
from raist.perception.depth import GivenDepth
from raist.perception.detect import Detections, GivenDetector, NoDetector
from raist.perception.errors import IntrinsicsError
from raist.perception.extract import (
    build_front_end,
    extract_clips,
    perceive,
    storable_depth,
    write_dataset,
)
from raist.perception.track import DeepSortTracker, IouTracker
from raist.perception.video import DecodedVideo
from tests.perception.synth import sampled_scene


@pytest.fixture
def scene_video(tmp_path: Path):  # type: ignore[no-untyped-def]
    return sampled_scene(tmp_path)


def test_extract_clips_end_to_end(scene_video, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    scene, path, idx, depth = scene_video
    cfg = ExtractConfig(video=VideoConfig(clip_len=5, stride=4),
                        tracker=TrackerConfig(embedder="histogram"))
    clips = extract_clips(path, cfg, GivenDetector([scene.detections(i) for i in idx]),
                          DeepSortTracker(cfg.tracker), GivenDepth(depth),
                          intrinsics=scene.K.astype(np.float32), progress=False)
    # 12 frames: windows at 0 and 4, and the last one [7, 12) that covers the end
    assert [c.clip_id for c in clips] == ["scene_000000", "scene_000004", "scene_000007"]
    for c, start in zip(clips, (0, 4, 7), strict=True):
        assert c.num_frames == 5 and c.num_agents == 3 and c.labels is None
        assert c.frames is not None and c.frames.shape == (5, 200, 356, 3)
        assert np.isnan(c.ego_speed).all()
        true = scene.centres[:, idx[start:start + 5]]
        np.testing.assert_allclose(c.tracks.position, true, atol=1e-3)
        assert c.meta["start_time"] == pytest.approx(start / 3)
        assert c.meta["depth_units"] == "m"
    # ids are shared across overlapping clips
    np.testing.assert_array_equal(clips[0].tracks.track_ids, clips[1].tracks.track_ids)
    manifest = write_dataset(clips, tmp_path / "ds", {"source": "video"}, progress=False)
    lines = [json.loads(x) for x in manifest.read_text().splitlines()]
    assert [x["clip_id"] for x in lines] == ["scene_000000", "scene_000004", "scene_000007"]
    assert lines[1]["path"] == "clips/scene_000004.npz" and lines[1]["num_agents"] == 3
    assert lines[1]["start_time"] == pytest.approx(4 / 3)
    back = load_clip(tmp_path / "ds" / lines[1]["path"])
    np.testing.assert_array_equal(back.tracks.boxes, clips[1].tracks.boxes)
    info = json.loads((tmp_path / "ds" / "dataset.json").read_text())
    assert info["num_clips"] == 3
    store = ClipStore(tmp_path / "ds")
    assert store.ids("test") == ["scene_000000", "scene_000004", "scene_000007"]
    assert store.ids("train") == []
    np.testing.assert_array_equal(store.load("scene_000000").tracks.position,
                                  clips[0].tracks.position)


def test_stored_depth_maps_put_their_holes_at_the_far_end(scene_video) -> None:  # type: ignore[no-untyped-def]
    scene, path, idx, depth = scene_video
    holed = depth.astype(np.float32).copy()
    holed[:, 0, 0], holed[:, 0, 1] = np.nan, np.inf  # e.g. a stereo matcher's holes
    cfg = ExtractConfig(video=VideoConfig(clip_len=5, stride=4), include_depth=True,
                        tracker=TrackerConfig(embedder="histogram"))
    clips = extract_clips(path, cfg, GivenDetector([scene.detections(i) for i in idx]),
                          DeepSortTracker(cfg.tracker), GivenDepth(holed),
                          intrinsics=scene.K.astype(np.float32), progress=False)
    first = clips[0]
    assert first.depth is not None and np.isfinite(first.depth).all()
    far = np.nanmax(np.where(np.isinf(holed[0]), np.nan, holed[0]))
    assert first.depth[0, 0, 0] == first.depth[0, 0, 1] == far
    np.testing.assert_array_equal(first.depth[0, 1:], holed[0, 1:])
    np.testing.assert_allclose(first.tracks.position, scene.centres[:, idx[:5]], atol=1e-3)
    with pytest.raises(ValueError, match="depth map of frame 0 holds no finite value"):
        storable_depth(np.full((1, 2, 2), np.nan))


def test_an_interrupted_rewrite_leaves_no_dataset_of_mixed_clips(
        scene_video, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:  # type: ignore[no-untyped-def]
    import raist.perception.extract as extract

    scene, path, idx, depth = scene_video
    cfg = ExtractConfig(video=VideoConfig(clip_len=6, stride=6),
                        tracker=TrackerConfig(embedder="histogram"))
    clips = extract_clips(path, cfg, GivenDetector([scene.detections(i) for i in idx]),
                          DeepSortTracker(cfg.tracker), GivenDepth(depth), progress=False)
    ds = tmp_path / "ds"
    write_dataset(clips, ds, {"source": "video", "fps": 3.0}, progress=False)
    # a rerun with other settings writes clips of the same ids; killed after the first, it left
    # the old dataset.json and manifest over one new clip and one old one
    saved = extract.save_clip

    def kill_after_one(clip, where):  # type: ignore[no-untyped-def]
        if clip.clip_id != clips[0].clip_id:
            raise KeyboardInterrupt
        saved(clip, where)

    monkeypatch.setattr(extract, "save_clip", kill_after_one)
    with pytest.raises(KeyboardInterrupt):
        write_dataset(clips, ds, {"source": "video", "fps": 6.0}, progress=False)
    with pytest.raises(ValueError, match="no dataset.json.*was stopped; rerun it"):
        ClipStore(ds)
    monkeypatch.setattr(extract, "save_clip", saved)
    write_dataset(clips, ds, {"source": "video", "fps": 6.0}, progress=False)  # the rerun
    assert ClipStore(ds).info["fps"] == 6.0
    # another kind of dataset is never written over
    (ds / "dataset.json").write_text(json.dumps({"format": "raist-sim", "format_version": 1}))
    with pytest.raises(ValueError, match="holds another dataset"):
        write_dataset(clips, ds, {"source": "video"}, progress=False)
    assert (ds / "dataset.json").is_file()


def test_cli_extract_with_depth_maps_and_random_detector(scene_video, tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]
                                                         ) -> None:  # type: ignore[no-untyped-def]
    _, path, _, depth = scene_video
    np.save(tmp_path / "depth.npy", depth)
    out = tmp_path / "ds"
    rc = main(["extract", "--video", str(path), "--out", str(out), "--clip-len", "6",
               "--stride", "6", "--detector", "mobilenet", "--random-weights", "--min-size", "96",
               "--depth-maps", str(tmp_path / "depth.npy"), "--embedder", "histogram",
               "--hfov", "90"])
    assert rc == 0
    lines = (out / "manifest.jsonl").read_text().splitlines()
    assert len(lines) == 2
    c = load_clip(out / json.loads(lines[0])["path"])
    assert c.num_frames == 6
    np.testing.assert_allclose(c.intrinsics[0, 0], 178.0, rtol=1e-6)
    assert "2 clips" in capsys.readouterr().out


@pytest.mark.parametrize("extra,message", [
    (["--depth-maps", "DEPTH"], "no Faster R-CNN"),
    (["--random-weights"], "needs 20 frames"),
    ([], "no depth source"),
])
def test_cli_extract_clear_errors(scene_video, tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                  extra: list[str], message: str,
                                  monkeypatch: pytest.MonkeyPatch) -> None:  # type: ignore[no-untyped-def]
    _, path, _, depth = scene_video
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    np.save(tmp_path / "depth.npy", depth)
    extra = [str(tmp_path / "depth.npy") if x == "DEPTH" else x for x in extra]
    clip_len = "20" if "needs" in message else "6"
    rc = main(["extract", "--video", str(path), "--out", str(tmp_path / "o"),
               "--detector", "mobilenet", "--min-size", "96", "--clip-len", clip_len, *extra])
    err = capsys.readouterr().err
    assert rc == 2 and message in err and "Traceback" not in err
    assert err.strip().splitlines()[-1].startswith("raist extract: error: ")


def test_cli_extract_missing_video(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["extract", "--video", str(tmp_path / "none.mp4"), "--out", str(tmp_path / "o"),
               "--random-weights"])
    assert rc == 2 and "does not exist" in capsys.readouterr().err


def test_a_bad_intrinsics_file_is_named_before_the_video_is_decoded(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # the file was read after decoding: minutes of a long video before its error
    video = tmp_path / "broken.mp4"
    video.write_bytes(b"not a video")  # decoding it would fail with a VideoError
    bad = tmp_path / "K.json"
    bad.write_text(json.dumps({"fx": 500.0, "fy": 500.0, "cx": 320.0}))
    np.save(tmp_path / "depth.npy", np.ones((1, 4, 4), np.float32))
    rc = main(["extract", "--video", str(video), "--out", str(tmp_path / "o"),
               "--random-weights", "--depth-maps", str(tmp_path / "depth.npy"),
               "--intrinsics", str(bad)])
    assert rc == 2 and "cannot read intrinsics file" in capsys.readouterr().err
    with pytest.raises(IntrinsicsError, match="cannot read intrinsics file"):
        extract_clips(video, ExtractConfig(), NoDetector(), IouTracker(TrackerConfig()),
                      GivenDepth(np.ones((1, 4, 4), np.float32)), intrinsics_file=bad,
                      progress=False)


@pytest.mark.parametrize("flags,named", [
    (["--tracker", "iou", "--embedder", "histogram"], "--embedder: the appearance embedder"),
    (["--tracker", "iou", "--embedder-size", "64"], "--embedder-size: the appearance"),
    (["--embedder", "histogram", "--embedder-weights", "w.pt"], "--embedder histogram reads"),
    (["--depth-output", "metric"], "--depth-maps are given depths"),
])
def test_cli_extract_refuses_flags_that_others_leave_unread(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], flags: list[str], named: str) -> None:
    # each was read by nobody: the tracker, the embedder or the given maps went their own way
    video = tmp_path / "broken.mp4"
    video.write_bytes(b"not a video")
    np.save(tmp_path / "depth.npy", np.ones((1, 4, 4), np.float32))
    rc = main(["extract", "--video", str(video), "--out", str(tmp_path / "o"),
               "--random-weights", "--depth-maps", str(tmp_path / "depth.npy"), *flags])
    err = capsys.readouterr().err
    assert rc == 2 and named in err and "Traceback" not in err


def test_cli_extract_names_depth_maps_of_the_wrong_length(scene_video, tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]
                                                          ) -> None:  # type: ignore[no-untyped-def]
    _, path, _, depth = scene_video
    short = tmp_path / "short.npy"
    np.save(short, depth[:5])
    rc = main(["extract", "--video", str(path), "--out", str(tmp_path / "o"), "--clip-len", "6",
               "--stride", "6", "--detector", "mobilenet", "--random-weights", "--min-size", "96",
               "--depth-maps", str(short), "--embedder", "histogram"])
    err = capsys.readouterr().err
    assert rc == 2 and f"--depth-maps {short} holds maps of shape (5, 200, 356)" in err
    assert "the video gives 12 frames of 200 x 356" in err and "F >= 12" in err


def test_cli_extract_refuses_weights_that_random_weights_would_not_read(
        scene_video, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:  # type: ignore[no-untyped-def]
    _, path, _, depth = scene_video
    np.save(tmp_path / "depth.npy", depth)
    weights = tmp_path / "detector.pt"
    weights.write_bytes(b"a state dict")  # never opened: random weights were built instead
    rc = main(["extract", "--video", str(path), "--out", str(tmp_path / "o"), "--clip-len", "6",
               "--stride", "6", "--detector", "mobilenet", "--random-weights", "--min-size", "96",
               "--detector-weights", str(weights), "--depth-maps", str(tmp_path / "depth.npy"),
               "--embedder", "histogram"])
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err
    assert err.strip().splitlines()[-1] == (
        "raist extract: error: --random-weights builds random detector and depth networks, so "
        "--detector-weights would not be read; give one or the other")
    assert not (tmp_path / "o" / "manifest.jsonl").exists()
    with pytest.raises(ValueError, match="so --detector-weights and --depth-weights would not"):
        build_front_end(ExtractConfig(), random_weights=True, detector_weights=weights,
                        depth_weights=tmp_path / "depth-model")


def test_depth_maps_that_are_not_one_float_array_are_named(tmp_path: Path) -> None:
    archive = tmp_path / "d.npz"
    np.savez(archive, depth=np.ones((12, 200, 356), np.float32))
    with pytest.raises(ValueError, match=r"d\.npz is an \.npz archive \(arrays \['depth'\]\); "
                                         r"expected a \.npy float array"):
        build_front_end(ExtractConfig(), random_weights=True, depth_maps=archive)
    words = tmp_path / "w.npy"
    np.save(words, np.array(["near", "far"]))
    with pytest.raises(ValueError, match=r"--depth-maps .*w\.npy holds <U4 values; expected a "
                                         r"float array"):
        build_front_end(ExtractConfig(), random_weights=True, depth_maps=words)


def test_given_depth_maps_of_the_wrong_length_are_refused_before_detection() -> None:
    video = DecodedVideo(np.zeros((4, 8, 10, 3), np.uint8), np.arange(4) / 3, np.arange(4) / 3,
                         (8, 10), 3.0, Path("v.mp4"))
    short = GivenDepth(np.ones((3, 8, 10), np.float32), source="--depth-maps d.npy")
    # NoDetector raises when called: the maps' error must come first, not after hours of
    # detection
    with pytest.raises(ValueError, match=r"--depth-maps d\.npy holds maps of shape \(3, 8, 10\);"
                                         r" the video gives 4 frames of 8 x 10"):
        perceive(video, ExtractConfig(), NoDetector(), IouTracker(), short, np.eye(3))
    maps = np.full((4, 8, 10), 7.0, np.float32)
    boxes = np.array([[2, 2, 6, 6]], np.float32)
    found = Detections(boxes, np.array([0.9], np.float32), np.array([2]))
    p = perceive(video, ExtractConfig(), GivenDetector([found] * 4), IouTracker(),
                 GivenDepth(maps), np.eye(3, dtype=np.float32))
    np.testing.assert_allclose(p.position[0], [[28.0, 28.0, 7.0]] * 4)
    assert p.present.all()
