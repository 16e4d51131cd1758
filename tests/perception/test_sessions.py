from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from raist.data.batch import collate
from raist.data.clip import Features
from raist.data.egomotion import clip_ego_pose, pose_source
from raist.data.hdd import HDDFormatError
from raist.data.vocab import GOALS, STIMULI
from raist.perception.config import ExtractConfig, TrackerConfig, VideoConfig
from raist.perception.depth import GivenDepth
from raist.perception.detect import Detections, GivenDetector
from raist.perception.extract import FrontEnd
from raist.perception.sessions import prepare_session, session_clips
from raist.perception.track import DeepSortTracker, IouTracker
from tests.data.test_hdd import SESSION, _write_session
from tests.perception.synth import three_agents


def test_session_clips_labels_and_positions(tmp_path: Path) -> None:
    _write_session(tmp_path)  # 36 frames at 10 fps, labels from test_hdd's ELAN fixture
    scene = three_agents(fps=10.0, seconds=3.6)
    cam = tmp_path / "camera" / SESSION
    depth = []
    for i in range(36):
        img, d = scene.render(i)
        Image.fromarray(img).save(cam / f"{i:06d}.jpg", quality=95)
        depth.append(d)
    idx = np.rint(np.arange(11) / 3 * 10).astype(int)  # frames nearest to the 3 fps ticks
    front = FrontEnd(GivenDetector([scene.detections(i) for i in idx]),
                     DeepSortTracker(TrackerConfig(embedder="histogram")),
                     GivenDepth(np.stack(depth)[idx]))
    cfg = ExtractConfig(video=VideoConfig(clip_len=5, stride=5))
    clips = session_clips(tmp_path, SESSION, cfg, front, intrinsics=scene.K.astype(np.float32),
                          progress=False)
    assert [c.clip_id for c in clips] == [f"{SESSION}_000000", f"{SESSION}_000005"]
    a, b = clips
    go, stop = STIMULI.index("go"), STIMULI.index("stop")
    assert a.labels is not None and b.labels is not None
    assert a.labels.stimulus.tolist() == [go, go, go, stop, stop]
    assert a.labels.goal == "cruising" and a.labels.cause == "congestion"
    assert b.labels.stimulus.tolist() == [stop] * 4 + [STIMULI.index("deviate")]
    assert b.labels.goal == GOALS[GOALS.index("right_lane_change")]
    assert b.labels.cause == "parked_vehicle" and b.labels.key_frame == 4
    np.testing.assert_allclose(a.ego_speed, 10 * np.arange(5) / 3, atol=1e-4)
    np.testing.assert_allclose(b.tracks.position, scene.centres[:, idx[5:10]], atol=1e-3)
    assert a.meta["session"] == SESSION and a.frames is not None


def test_can_speed_and_yaw_rate_give_the_ego_poses(tmp_path: Path) -> None:
    """A constant 5 m/s and 0.3 rad/s to the left: the poses are arcs of a 16.7 m circle."""
    _write_session(tmp_path)
    t0 = 1488219420.0
    v, w = 5.0, 0.3
    (tmp_path / "can" / f"{SESSION}.csv").write_text("timestamp,speed,yaw_rate\n" + "".join(
        f"{t0 + k * 0.1:.3f},{3.6 * v},{np.degrees(w)}\n" for k in range(40)))
    cam = tmp_path / "camera" / SESSION
    for i in range(36):
        Image.fromarray(np.zeros((20, 36, 3), np.uint8)).save(cam / f"{i:06d}.jpg")
    front = FrontEnd(GivenDetector([Detections.empty()] * 11), IouTracker(),
                     GivenDepth(np.ones((11, 200, 356), np.float32)))
    cfg = ExtractConfig(video=VideoConfig(clip_len=5, stride=5))
    result = prepare_session(tmp_path, SESSION, cfg, front, progress=False)
    clip = result.clips[1]
    assert pose_source(clip) == "odometry" and clip.meta["yaw_rate"] == [pytest.approx(w)] * 5
    R = v / w
    theta = w * (np.arange(5) - 4) / 3  # heading at each frame relative to the key frame
    expected = np.stack([-R * (1 - np.cos(theta)), R * np.sin(theta), theta], axis=1)
    np.testing.assert_allclose(clip_ego_pose(clip), expected, atol=1e-5)
    clip.features = Features(np.zeros((0, 5, 2), np.float32), np.zeros((5, 2), np.float32))
    np.testing.assert_allclose(collate([clip]).ego_pose[0].numpy(), expected, atol=1e-5)
    assert result.unused == []


@pytest.mark.parametrize("damage", ["truncated", "not an image"])
def test_a_damaged_frame_image_is_an_error_naming_the_file(tmp_path: Path, damage: str) -> None:
    _write_session(tmp_path)
    cam = tmp_path / "camera" / SESSION
    for i in range(36):
        Image.fromarray(np.full((20, 36, 3), 128, np.uint8)).save(cam / f"{i:06d}.jpg")
    bad = cam / "000003.jpg"
    data = bad.read_bytes()
    bad.write_bytes(data[: len(data) // 2] if damage == "truncated" else b"not a jpeg")
    front = FrontEnd(GivenDetector([Detections.empty()] * 11), IouTracker(),
                     GivenDepth(np.ones((11, 200, 356), np.float32)))
    cfg = ExtractConfig(video=VideoConfig(clip_len=5, stride=5))
    with pytest.raises(HDDFormatError, match=r"000003\.jpg.*damaged"):
        prepare_session(tmp_path, SESSION, cfg, front, progress=False)


def test_detections_from_a_csv_keep_the_score_threshold(tmp_path: Path) -> None:
    _write_session(tmp_path)
    cam = tmp_path / "camera" / SESSION
    for i in range(36):
        Image.fromarray(np.zeros((20, 36, 3), np.uint8)).save(cam / f"{i:06d}.jpg")
    rows = "".join(f"{i},4,4,12,16,{0.9 if i < 18 else 0.2},car\n" for i in range(36))
    (tmp_path / "dets.csv").write_text("frame,x1,y1,x2,y2,score,category\n" + rows)
    front = FrontEnd(GivenDetector([]), IouTracker(),
                     GivenDepth(np.ones((11, 200, 356), np.float32)))
    cfg = ExtractConfig(video=VideoConfig(clip_len=5, stride=5))
    a, b = prepare_session(tmp_path, SESSION, cfg, front, detections=tmp_path / "dets.csv",
                           progress=False).clips
    assert a.num_agents == 1 and a.tracks.present.all()  # camera frames 0-13: score 0.9
    assert b.meta["source_frames"] == [17, 20, 23, 27, 30]  # from frame 18 on: score 0.2
    assert b.num_agents == 1 and b.tracks.present[0].tolist() == [True] + [False] * 4
