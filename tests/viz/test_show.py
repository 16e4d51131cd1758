import json
import math

import cv2
import numpy as np
import pytest

from raist.cli import main
from raist.data.clip import Clip, Labels, Tracks, save_clip
from raist.data.store import DATASET_FORMAT_VERSION
from raist.data.vocab import CATEGORIES
from raist.sim.camera import default_intrinsics
from raist.sim.render import CLASS_DIMENSIONS, Renderer
from raist.sim.scene import AgentState, EgoState, FrameScene, RoadGeometry
from raist.viz.show import RISK_COLOR, select_frames, show_clip, strip_size

T = 6


def rendered_clip(risk: tuple[int, ...] = (2,), clip_id: str = "c-0001") -> Clip:
    """A clip rendered from a hand-built scene: a car ahead and a pedestrian crossing."""
    road = RoadGeometry(roads=[np.array([[-10, -7], [80, -7], [80, 7], [-10, 7]], float)],
                        bounds=(-10, -10, 80, 10))
    K = default_intrinsics()
    renderer = Renderer(road, K, seed=0)
    spec = [(1, "car", 20.0, -1.75, 0.0, 0.0), (2, "person", 14.0, -6.0, math.pi / 2, 1.2)]
    boxes = np.zeros((2, T, 4), np.float32)
    present = np.zeros((2, T), bool)
    pos = np.zeros((2, T, 3), np.float32)
    vis = np.zeros((2, T), np.float32)
    frames = []
    for t in range(T):
        agents = []
        for tid, name, x, y, h, v in spec:
            L, W, H = CLASS_DIMENSIONS[name]
            d = v * t / 3.0
            agents.append(AgentState(tid, CATEGORIES.index(name), x + d * math.cos(h),
                                     y + d * math.sin(h), h, L, W, H, (200, 200, 60)))
        fr = renderer.render(FrameScene(EgoState(t * 1.0, -1.75, 0.0, 3.0), agents))
        frames.append(fr.rgb)
        boxes[:, t], present[:, t], pos[:, t], vis[:, t] = (
            fr.boxes, fr.in_view, fr.position_cam, fr.visible_fraction)
    tracks = Tracks(np.array([1, 2]), np.array([2, 0]), boxes, present, pos, vis)
    labels = Labels(np.array([0, 0, 0, 1, 1, 1]), "crosswalk_passing",
                    "crossing_pedestrian" if risk else None, risk, (), 4)
    return Clip(clip_id, K, tracks, np.full(T, 3.0, np.float32), labels, frames=np.stack(frames))


def risk_pixels(path) -> int:
    img = cv2.imread(str(path))[:, :, ::-1].astype(int)
    rgb = [int(RISK_COLOR[i:i + 2], 16) for i in (1, 3, 5)]
    return int((np.abs(img - rgb).sum(axis=2) <= 6).sum())


def test_select_frames():
    assert select_frames(20, 14, 4) == [0, 6, 13, 14, 19]
    assert select_frames(20, 19, 4) == [0, 6, 13, 19]
    assert select_frames(3, 0, 10) == [0, 1, 2]
    with pytest.raises(ValueError, match="frames"):
        select_frames(20, 0, 0)


def test_show_clip_writes_png_of_expected_size(tmp_path):
    clip = rendered_clip()
    out = show_clip(clip, tmp_path / "sub" / "clip.png", frames=3)
    img = cv2.imread(str(out))
    n = len(select_frames(T, 4, 3))
    w, h = strip_size(n)
    assert img.shape == (h, w, 3)
    assert [p.name for p in (tmp_path / "sub").iterdir()] == ["clip.png"]  # no temp file left


def test_risk_object_is_highlighted(tmp_path):
    with_risk = show_clip(rendered_clip((2,)), tmp_path / "a.png")
    without = show_clip(rendered_clip(()), tmp_path / "b.png")
    assert risk_pixels(with_risk) > 300
    # without a risk object only the key frame title uses the risk colour
    assert risk_pixels(without) < risk_pixels(with_risk) / 3


def test_risk_scores_and_no_frames(tmp_path):
    clip = rendered_clip(())
    clip.frames = None
    out = show_clip(clip, tmp_path / "s.png", risk_scores={1: 0.1, 2: 0.95})
    assert cv2.imread(str(out)).shape[:2] == strip_size(len(select_frames(T, 4, 4)))[::-1]


def test_bad_output_path(tmp_path):
    clip = rendered_clip()
    with pytest.raises(ValueError, match=r"\.png"):
        show_clip(clip, tmp_path / "clip.jpg")
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    with pytest.raises(OSError, match="cannot create folder"):
        show_clip(clip, blocker / "clip.png")
    assert blocker.read_text() == "not a folder"


def write_store(root, clips: list[Clip]) -> None:
    root.mkdir(parents=True, exist_ok=True)
    rows = []
    for k, clip in enumerate(clips):
        save_clip(clip, root / "clips" / f"{clip.clip_id}.npz")
        rows.append(json.dumps({"clip_id": clip.clip_id, "path": f"clips/{clip.clip_id}.npz",
                                "index": k}))
    (root / "manifest.jsonl").write_text("\n".join(rows) + "\n")
    (root / "dataset.json").write_text(json.dumps({"format_version": DATASET_FORMAT_VERSION}))


def test_cli_show(tmp_path, capsys):
    write_store(tmp_path / "ds", [rendered_clip(clip_id="c-0001")])
    out = tmp_path / "show.png"
    assert main(["show", str(tmp_path / "ds"), "--clip", "c-0001", "--out", str(out),
                 "--frames", "2"]) == 0
    assert cv2.imread(str(out)).shape[:2] == strip_size(len(select_frames(T, 4, 2)))[::-1]
    assert "c-0001" in capsys.readouterr().out

    assert main(["show", str(tmp_path / "ds"), "--clip", "nope", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "'nope' is not in" in err and "c-0001" in err
    assert main(["show", str(tmp_path / "missing"), "--clip", "c-0001", "--out", str(out)]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["show", str(tmp_path / "ds"), "--clip", "c-0001", "--out",
                 str(tmp_path / "x.gif")]) == 2
    assert ".png" in capsys.readouterr().err


@pytest.mark.parametrize(("units", "label"), [(None, "[m]"), ("m", "[m]"),
                                              ("relative", "[relative depth]")])
def test_birds_eye_axes_name_the_clip_depth_units(units, label):
    import matplotlib.pyplot as plt

    from raist.viz.show import _draw

    clip = rendered_clip()
    if units is not None:
        clip.meta["depth_units"] = units
    clip.tracks.position[0] *= 100.0 / clip.tracks.position[0, :, 2:3]  # z = 100 (the cap)
    fig = plt.figure()
    try:
        _draw(fig, clip, [0, 4], None)
        bev = next(ax for ax in fig.axes if ax.get_xlabel().startswith("x right"))
        assert bev.get_xlabel() == f"x right {label}"
        assert bev.get_ylabel() == f"z forward {label}"
        assert (bev.get_ylim()[1] > 100.0) == (units == "relative")  # metres: 90 m at most
    finally:
        plt.close(fig)
