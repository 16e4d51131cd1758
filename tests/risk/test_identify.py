"""raist identify: checkpoint + dataset -> predictions; checkpoint + video -> annotated mp4."""

from __future__ import annotations

import dataclasses
import json
from fractions import Fraction
from pathlib import Path

import av
import pytest
import torch

from raist.cli import main
from raist.config import ModelConfig
from raist.features.config import FeatureConfig
from raist.perception.config import ExtractConfig, TrackerConfig, VideoConfig
from raist.perception.depth import GivenDepth
from raist.perception.detect import GivenDetector
from raist.perception.extract import FrontEnd, write_dataset
from raist.perception.track import IouTracker
from raist.risk.identify import IdentifyError, identify_video
from raist.risk.predictions import read_predictions
from raist.train.checkpoint import save_model
from tests.perception.synth import sampled_scene

FEATURES = FeatureConfig(backbone="small", weights=None, context=False, context_weights=None)


def _checkpoint(path: Path) -> Path:
    from raist.model import RAIST

    torch.manual_seed(0)
    cfg = ModelConfig(input_dim=64, hidden_dim=16, num_layers=2, distance_threshold=30.0)
    save_model(path, RAIST(cfg).state_dict(), cfg, {"features": FEATURES.as_dict()})
    return path


def _video_dataset(scene, folder: Path) -> list:  # type: ignore[no-untyped-def]
    """The clips of the synthetic video, written as a dataset in ``folder``."""
    from raist.perception.extract import extract_clips

    video, front = scene
    clips = extract_clips(video, ExtractConfig(video=VideoConfig(clip_len=6, stride=6)),
                          front.detector, front.tracker, front.depth, progress=False)
    write_dataset(clips, folder, {"source": "video"}, progress=False)
    return clips


@pytest.fixture
def scene(tmp_path: Path):  # type: ignore[no-untyped-def]
    scene, path, idx, depth = sampled_scene(tmp_path)
    front = FrontEnd(GivenDetector([scene.detections(i) for i in idx]),
                     IouTracker(TrackerConfig()), GivenDepth(depth))
    return path, front


def test_identify_video_writes_annotated_mp4_and_predictions(scene, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    video, front = scene
    ckpt = _checkpoint(tmp_path / "m.pt")
    cfg = ExtractConfig(video=VideoConfig(clip_len=6, stride=6))
    summary = identify_video(ckpt, video, tmp_path / "out.mp4", cfg, front, delta=0.0)
    assert "2 clips" in summary
    assert summary.endswith(f"-> {tmp_path / 'out.mp4'}, {tmp_path / 'out.json'}, "
                            f"{tmp_path / 'out.predictions.jsonl'}")
    preds = read_predictions(tmp_path / "out.predictions.jsonl")
    assert len(preds) == 2 and all(p.fired and len(p.scores) == 3 for p in preds)
    with av.open(str(tmp_path / "out.mp4")) as container:
        assert sum(1 for _ in container.decode(video=0)) == 12
    meta = json.loads((tmp_path / "out.json").read_text())
    assert meta["checkpoint"] == str(ckpt)
    with pytest.raises(IdentifyError, match="mp4"):
        identify_video(ckpt, video, tmp_path / "out.avi", cfg, front)
    with pytest.raises(IdentifyError, match="--ego-intent: expected one of"):
        identify_video(ckpt, video, tmp_path / "out.mp4", cfg, front, ego_intent="north")
    with pytest.raises(IdentifyError, match=r"--ego-intent left: .*m\.pt does not read the "
                                            "ego's intent"):
        identify_video(ckpt, video, tmp_path / "out.mp4", cfg, front, ego_intent="left")
    with pytest.raises(IdentifyError, match="--intent: expected one of"):
        identify_video(ckpt, video, tmp_path / "out.mp4", cfg, front, intent="oracle")


def test_the_annotated_video_draws_overlapping_clips_once(scene, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    from raist.perception.video import read_video

    video, front = scene
    ckpt = _checkpoint(tmp_path / "m.pt")
    cfg = ExtractConfig(video=VideoConfig(clip_len=6, stride=4))
    decoded = read_video(video, cfg.video, progress=False)
    assert decoded.num_frames == 12
    summary = identify_video(ckpt, video, tmp_path / "out.mp4", cfg, front, delta=0.0)
    # windows [0, 6), [4, 10) and the last one that covers the end, [6, 12)
    assert "3 clips" in summary
    meta = json.loads((tmp_path / "out.json").read_text())
    assert meta["num_frames"] == 12 and meta["fps"] == 3.0
    assert [f["time"] for f in meta["frames"]] == pytest.approx(list(decoded.times))
    with av.open(str(tmp_path / "out.mp4")) as container:
        assert container.streams.video[0].average_rate == 3
        assert sum(1 for _ in container.decode(video=0)) == 12


def test_the_annotated_video_plays_at_a_rate_that_is_not_whole(tmp_path: Path) -> None:
    import numpy as np

    from raist.viz.video import write_annotated_video

    frames = np.zeros((5, 16, 16, 3), np.uint8)
    boxes = np.zeros((0, 5, 4), np.float32)
    write_annotated_video(frames, boxes, np.zeros(0, np.int64), {}, None, None,
                          tmp_path / "v.mp4", fps=2.5, progress=False)
    with av.open(str(tmp_path / "v.mp4")) as container:
        assert container.streams.video[0].average_rate == Fraction(5, 2)
    assert json.loads((tmp_path / "v.json").read_text())["fps"] == 2.5


def test_cli_identify_on_a_dataset(  # type: ignore[no-untyped-def]
    scene, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    clips = _video_dataset(scene, tmp_path / "ds")
    ckpt = _checkpoint(tmp_path / "m.pt")
    out = tmp_path / "pred.jsonl"
    assert main(["identify", "--ckpt", str(ckpt), "--data", str(tmp_path / "ds"),
                 "--out", str(out), "--delta", "0"]) == 0
    preds = read_predictions(out)
    assert [p.clip_id for p in preds] == [c.clip_id for c in clips]
    assert all(p.method == "raist" and p.risk_id in {int(i) for i in c.tracks.track_ids}
               for p, c in zip(preds, clips, strict=True))
    # the features were cached beside the dataset and are reused
    assert any((tmp_path / "ds" / "features").rglob("*.npz"))
    # two networks: their mean
    other = tmp_path / "m2.pt"
    from raist.model import RAIST

    torch.manual_seed(1)
    cfg = ModelConfig(input_dim=64, hidden_dim=16, num_layers=2, distance_threshold=30.0)
    save_model(other, RAIST(cfg).state_dict(), cfg, {"features": FEATURES.as_dict()})
    assert main(["identify", "--ckpt", str(other), "--data", str(tmp_path / "ds"),
                 "--out", str(tmp_path / "p2.jsonl"), "--delta", "0"]) == 0
    assert main(["identify", "--ckpt", str(ckpt), "--ckpt", str(other), "--data",
                 str(tmp_path / "ds"), "--out", str(tmp_path / "e.jsonl"), "--delta", "0"]) == 0
    mean = read_predictions(tmp_path / "e.jsonl")
    # --name: the method name of the predictions (two runs then evaluate side by side)
    assert main(["identify", "--ckpt", str(ckpt), "--ckpt", str(other), "--data",
                 str(tmp_path / "ds"), "--out", str(tmp_path / "n.jsonl"), "--delta", "0",
                 "--name", "raist-ens"]) == 0
    named = read_predictions(tmp_path / "n.jsonl")
    assert {p.method for p in named} == {"raist-ens"}
    assert [dataclasses.replace(p, method="raist") for p in named] == mean
    assert main(["identify", "--ckpt", str(ckpt), "--data", str(tmp_path / "ds"),
                 "--out", str(out), "--name", " "]) == 2
    assert "--name: give the predictions a method name" in capsys.readouterr().err
    for a, b, m in zip(preds, read_predictions(tmp_path / "p2.jsonl"), mean, strict=True):
        assert m.p_stop == pytest.approx((a.p_stop + b.p_stop) / 2)
        assert m.scores == pytest.approx({k: (a.scores[k] + b.scores[k]) / 2 for k in a.scores})
    # members trained on other features cannot be averaged
    s3d = tmp_path / "m3.pt"
    save_model(s3d, RAIST(cfg).state_dict(), cfg,
               {"features": {**FEATURES.as_dict(), "backbone": "s3d"}})
    assert main(["identify", "--ckpt", str(ckpt), "--ckpt", str(s3d), "--data",
                 str(tmp_path / "ds"), "--out", str(out), "--delta", "0"]) == 2
    assert "other features" in capsys.readouterr().err
    # a missing checkpoint is one clear line
    assert main(["identify", "--ckpt", str(tmp_path / "none.pt"), "--data",
                 str(tmp_path / "ds"), "--out", str(out)]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_cli_identify_blends_a_removal_head_at_the_given_weight(  # type: ignore[no-untyped-def]
    scene, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from raist.model import RAIST

    _video_dataset(scene, tmp_path / "ds")
    torch.manual_seed(2)
    cfg = ModelConfig(input_dim=64, hidden_dim=16, num_layers=2, distance_threshold=30.0,
                      removal_head=True)
    ckpt = tmp_path / "head.pt"
    save_model(ckpt, RAIST(cfg).state_dict(), cfg, {"features": FEATURES.as_dict()})
    runs = {}
    for weight in ("0", "1"):
        out = tmp_path / f"w{weight}.jsonl"
        assert main(["identify", "--ckpt", str(ckpt), "--data", str(tmp_path / "ds"),
                     "--out", str(out), "--delta", "0", "--head-weight", weight]) == 0
        assert f"w = {float(weight)}" in capsys.readouterr().out
        runs[weight] = read_predictions(out)
    for masking, head in zip(runs["0"], runs["1"], strict=True):
        frees = {int(k): v for k, v in head.extra["frees"].items()}
        assert masking.scores == pytest.approx({int(k): v for k, v in
                                                head.extra["masked"].items()})
        assert head.scores == pytest.approx(
            {k: (1 - head.p_stop) + head.p_stop * f for k, f in frees.items()})
    assert main(["identify", "--ckpt", str(ckpt), "--data", str(tmp_path / "ds"),
                 "--out", str(tmp_path / "bad.jsonl"), "--head-weight", "2"]) == 2
    assert "--head-weight" in capsys.readouterr().err


def test_cli_identify_refuses_a_queue_gate_without_queue_release(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["identify", "--ckpt", str(tmp_path / "m.pt"), "--data", str(tmp_path),
                 "--out", str(tmp_path / "p.jsonl"), "--queue-gate", "0.5"]) == 2
    assert "add --queue-release" in capsys.readouterr().err


def test_identify_refuses_an_epsilon_of_nan(tmp_path: Path) -> None:
    from raist.risk.identify import identify_dataset

    ckpt = _checkpoint(tmp_path / "m.pt")
    with pytest.raises(IdentifyError, match="--epsilon must be >= 0"):  # it named nobody
        identify_dataset(ckpt, tmp_path, "test", tmp_path / "p.jsonl", epsilon=float("nan"))


@pytest.mark.parametrize("gate", ["nan", "1.5"])
def test_cli_identify_refuses_a_queue_gate_that_is_not_a_probability(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], gate: str) -> None:
    # NaN released nobody (no f is below it), as if no queue release had been asked for
    assert main(["identify", "--ckpt", str(tmp_path / "m.pt"), "--data", str(tmp_path),
                 "--out", str(tmp_path / "p.jsonl"), "--queue-release", "--queue-gate",
                 gate]) == 2
    assert "--queue-gate is a threshold" in capsys.readouterr().err
