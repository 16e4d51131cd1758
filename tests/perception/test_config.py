"""The front end's settings refuse values outside their range, naming the field and its flag."""

from __future__ import annotations

from pathlib import Path

import pytest

from raist.cli import main
from raist.perception.config import DepthConfig, DetectorConfig, TrackerConfig


@pytest.mark.parametrize(("make", "match"), [
    (lambda: DetectorConfig(score_threshold=1.5), r"score_threshold \(--score-threshold\)"),
    (lambda: DetectorConfig(score_threshold=float("nan")), "score_threshold"),
    (lambda: DetectorConfig(nms_iou=-0.1), "nms_iou"),
    (lambda: DetectorConfig(min_size=0), r"min_size \(--min-size\)"),
    (lambda: DetectorConfig(max_detections=0), "max_detections"),
    (lambda: DetectorConfig(batch_size=0), "batch_size"),
    (lambda: TrackerConfig(embedder_size=0), r"embedder_size \(--embedder-size\)"),
    (lambda: TrackerConfig(n_init=0), "n_init"),
    (lambda: TrackerConfig(max_age=-1), "max_age"),
    (lambda: TrackerConfig(max_iou_distance=1.5), "max_iou_distance"),
    (lambda: TrackerConfig(nn_budget=0), "nn_budget"),
    (lambda: TrackerConfig(position_noise_scale=0.0), "position_noise_scale"),
    (lambda: TrackerConfig(embedder="colour"), r"embedder \(--embedder\)"),
    (lambda: DepthConfig(input_width=0), "input_width"),
    (lambda: DepthConfig(output="disparity"), r"output \(--depth-output\)"),
    (lambda: DepthConfig(window=0.0), "window"),
    (lambda: DepthConfig(max_relative_depth=1.0), "max_relative_depth"),
])
def test_out_of_range_settings_are_refused(make: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        make()  # type: ignore[operator]


@pytest.mark.parametrize(("flag", "value"), [("--score-threshold", "1.5"), ("--min-size", "0"),
                                             ("--embedder-size", "0"), ("--device", "cudaa")])
def test_bad_front_end_flags_are_one_line_errors(tmp_path: Path, flag: str, value: str,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "hdd").mkdir()
    assert main(["hdd", "prepare", "--root", str(tmp_path / "hdd"), "--out",
                 str(tmp_path / "out"), flag, value]) == 2
    err = capsys.readouterr().err
    assert flag in err and value in err and len(err.strip().splitlines()) == 1


def test_a_gpu_index_the_machine_lacks_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    import torch

    from raist.cli.errors import CommandError
    from raist.cli.video import _check_device

    # a machine with two GPUs (the count is the machine's, not what is under test)
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 2)
    _check_device("cuda:1")
    _check_device("cuda")
    with pytest.raises(CommandError, match=r"has 2 CUDA GPU\(s\), cuda:0 to cuda:1"):
        _check_device("cuda:2")
