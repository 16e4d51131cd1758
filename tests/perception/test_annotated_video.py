from __future__ import annotations

import json
from pathlib import Path

import av
import numpy as np
import pytest

from raist.viz.video import STRIP_HEIGHT, risk_colour, write_annotated_video
from tests.perception.synth import three_agents


def test_risk_colour_ramp() -> None:
    assert risk_colour(0.0) == (0, 200, 0)
    assert risk_colour(0.5) == (255, 200, 0)
    assert risk_colour(1.0) == (255, 0, 0)
    assert risk_colour(None) == (160, 160, 160)


def test_writes_mp4_and_json(tmp_path: Path) -> None:
    scene = three_agents(fps=3.0, seconds=2.0)
    T = scene.num_frames
    frames = np.zeros((T, 200, 356, 3), np.uint8)  # black, so only drawings show
    boxes = np.stack([scene.boxes(f) for f in range(T)], axis=1)  # [3, T, 4]
    boxes[2, :2] = np.nan  # track 3 absent in the first two frames
    p_stop = np.linspace(0.1, 0.9, T)
    out = tmp_path / "out" / "ann.mp4"
    js = write_annotated_video(frames, boxes, np.array([1, 2, 3]), {1: 0.95, 2: 0.05, 3: 0.4},
                               1, p_stop, out, meta={"clip_id": "c"}, progress=False)
    assert js == out.with_suffix(".json") and out.is_file()
    with av.open(str(out)) as c:
        decoded = [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]
    assert len(decoded) == T
    assert decoded[0].shape == (400 + STRIP_HEIGHT, 712, 3)
    # the left edge of track 2's box (score 0.05) is green, the chosen track 1 is red/white
    x1, y1, x2, y2 = (scene.boxes(0)[1] * 2).round().astype(int)
    edge = decoded[0][(y1 + y2) // 2, x1].astype(int)
    assert edge[1] > 150 and edge[0] < 80
    x1, y1, x2, y2 = (scene.boxes(0)[0] * 2).round().astype(int)
    edge = decoded[0][(y1 + y2) // 2, x1 - 1].astype(int)
    assert edge[0] > 200 and edge[2] < 90
    info = json.loads(js.read_text())
    assert info["chosen_risk_id"] == 1 and info["num_frames"] == T
    assert info["risk_scores"] == {"1": 0.95, "2": 0.05, "3": 0.4}
    assert info["frames"][0]["track_ids"] == [1, 2] and info["frames"][2]["track_ids"] == [1, 2, 3]
    assert info["clip_id"] == "c"
    np.testing.assert_allclose(info["p_stop"], p_stop, atol=1e-6)


def test_per_frame_lists_and_iterator(tmp_path: Path) -> None:
    frames = (np.full((40, 60, 3), 80, np.uint8) for _ in range(3))
    boxes = [np.array([[5, 5, 20, 30]]), np.zeros((0, 4)), np.array([[6, 5, 21, 30]])]
    ids = [np.array([7]), np.zeros(0, np.int64), np.array([7])]
    js = write_annotated_video(frames, boxes, ids, {}, None, None, tmp_path / "a.mp4",
                               num_frames=3, progress=False)
    info = json.loads(js.read_text())
    assert info["chosen_risk_id"] is None and info["p_stop"] is None
    assert [f["track_ids"] for f in info["frames"]] == [[7], [], [7]]
    with pytest.raises(ValueError, match="p_stop: expected 3"):
        write_annotated_video(np.zeros((3, 40, 60, 3), np.uint8), boxes, ids, {}, None,
                              [0.1], tmp_path / "b.mp4", progress=False)
    assert not (tmp_path / "b.mp4").exists()


def test_per_frame_scores_chosen_and_unknown_p_stop(tmp_path: Path) -> None:
    frames = np.zeros((4, 40, 60, 3), np.uint8)
    boxes = np.tile(np.array([[[5, 5, 20, 30]], [[30, 5, 50, 30]]], np.float64), (1, 4, 1))
    scores = [{1: 0.9, 2: 0.1}] * 2 + [{1: 0.2, 2: 0.7}] * 2
    js = write_annotated_video(frames, boxes, np.array([1, 2]), scores, [1, 1, 2, None],
                               np.array([0.8, 0.9, np.nan, 0.3]), tmp_path / "c.mp4",
                               progress=False)
    info = json.loads(js.read_text())
    assert info["chosen_risk_id"] is None and info["risk_scores"] is None
    assert [f["chosen_risk_id"] for f in info["frames"]] == [1, 1, 2, None]
    assert info["frames"][2]["risk_scores"] == {"1": 0.2, "2": 0.7}
    assert info["p_stop"] == [0.8, 0.9, None, 0.3]
    with pytest.raises(ValueError, match="chosen_risk_id: expected one id or 4"):
        write_annotated_video(frames, boxes, np.array([1, 2]), scores, [1], None,
                              tmp_path / "d.mp4", progress=False)


def test_too_few_frames_leave_the_earlier_mp4_and_json(tmp_path: Path) -> None:
    boxes = [np.array([[5, 5, 20, 30]])] * 3
    ids = [np.array([7])] * 3
    out = tmp_path / "a.mp4"
    js = write_annotated_video(np.full((3, 40, 60, 3), 80, np.uint8), boxes, ids, {}, None,
                               None, out, progress=False)
    before = out.read_bytes(), js.read_bytes()
    # an iterator that ends early: the error came after the short mp4 had replaced the old
    # one, beside the old JSON of 3 frames
    frames = (np.zeros((40, 60, 3), np.uint8) for _ in range(2))
    with pytest.raises(ValueError, match="frames: expected 3 frames, got 2"):
        write_annotated_video(frames, boxes, ids, {}, None, None, out, num_frames=3,
                              progress=False)
    assert (out.read_bytes(), js.read_bytes()) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json", "a.mp4"]


@pytest.mark.parametrize(("height", "width", "scale"), [(1, 1, 1), (7, 9, 1), (1, 1, 2)])
def test_odd_and_one_pixel_frames_are_padded_to_even_sides(tmp_path: Path, height: int,
                                                           width: int, scale: int) -> None:
    frames = np.full((2, height, width, 3), 200, np.uint8)
    out = tmp_path / "odd.mp4"
    write_annotated_video(frames, np.zeros((0, 2, 4)), np.zeros(0, np.int64), {}, None, None,
                          out, scale=scale, progress=False)
    with av.open(str(out)) as c:
        decoded = [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]
    h, w = height * scale + STRIP_HEIGHT, width * scale
    assert len(decoded) == 2 and decoded[0].shape == (h + h % 2, w + w % 2, 3)
