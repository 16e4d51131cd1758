from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from raist.data.vocab import CATEGORIES
from raist.perception.config import DetectorConfig
from raist.perception.detect import (
    COCO_TO_CATEGORY,
    Detector,
    FasterRCNNDetector,
    GivenDetector,
    _to_detections,
    build_faster_rcnn,
    read_detections_csv,
)
from raist.perception.errors import WeightsNotFoundError


def test_coco_mapping_matches_torchvision_names() -> None:
    from torchvision.models.detection import FasterRCNN_ResNet50_FPN_V2_Weights as W

    names = W.DEFAULT.meta["categories"]
    assert {names[k]: CATEGORIES[v] for k, v in COCO_TO_CATEGORY.items()} == {
        c: c for c in CATEGORIES}


def test_mobilenet_random_init_runs_on_tiny_frames() -> None:
    torch.manual_seed(0)
    cfg = DetectorConfig(arch="mobilenet", min_size=64, score_threshold=0.0, batch_size=2)
    det = FasterRCNNDetector(cfg, weights=None)
    assert isinstance(det, Detector)
    frames = np.random.default_rng(0).integers(0, 255, (3, 48, 64, 3), dtype=np.uint8)
    out = det.detect(frames)
    assert len(out) == 3
    for d in out:
        assert d.boxes.shape == (len(d), 4) and d.scores.shape == (len(d),)
        assert d.boxes.dtype == np.float32 and d.category.dtype == np.int64
        assert set(d.category.tolist()) <= set(range(len(CATEGORIES)))


def test_label_filter_and_threshold() -> None:
    res = {"boxes": torch.tensor([[0, 0, 1, 1], [1, 1, 2, 2], [2, 2, 3, 3], [3, 3, 4, 4.]]),
           "labels": torch.tensor([1, 5, 8, 3]), "scores": torch.tensor([0.9, 0.9, 0.6, 0.4])}
    d = _to_detections(res, 0.5)
    assert d.category.tolist() == [CATEGORIES.index("person"), CATEGORIES.index("truck")]
    np.testing.assert_allclose(d.boxes, [[0, 0, 1, 1], [2, 2, 3, 3]])
    np.testing.assert_allclose(d.scores, [0.9, 0.6])


def test_missing_weights_clear_errors(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    with pytest.raises(WeightsNotFoundError, match="no Faster R-CNN .*--detector-weights"):
        build_faster_rcnn(DetectorConfig(arch="mobilenet"), weights="default")
    with pytest.raises(WeightsNotFoundError, match="does not exist"):
        build_faster_rcnn(DetectorConfig(arch="mobilenet"), weights=tmp_path / "x.pth")
    bad = tmp_path / "bad.pth"
    torch.save({"nothing": torch.zeros(1)}, bad)
    with pytest.raises(WeightsNotFoundError, match="does not fit"):
        build_faster_rcnn(DetectorConfig(arch="mobilenet"), weights=bad)
    bad.write_bytes(b"garbage")
    with pytest.raises(WeightsNotFoundError, match="does not fit"):
        build_faster_rcnn(DetectorConfig(arch="mobilenet"), weights=bad)
    with pytest.raises(ValueError, match="arch"):
        build_faster_rcnn(DetectorConfig(arch="yolo"))


def test_corrupt_cached_weights_clear_error(tmp_path: Path,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    from torchvision.models.detection import FasterRCNN_MobileNet_V3_Large_FPN_Weights as W

    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    cached = Path(torch.hub.get_dir()) / "checkpoints" / Path(W.DEFAULT.url).name
    cached.parent.mkdir(parents=True)
    cached.write_bytes(b"not a checkpoint")
    with pytest.raises(WeightsNotFoundError, match="cannot get Faster R-CNN"):
        build_faster_rcnn(DetectorConfig(arch="mobilenet"), weights="default")


def test_weights_file_roundtrip(tmp_path: Path) -> None:
    torch.manual_seed(0)
    cfg = DetectorConfig(arch="mobilenet", min_size=64, score_threshold=0.0)
    model = build_faster_rcnn(cfg)
    path = tmp_path / "w.pth"
    torch.save(model.state_dict(), path)
    loaded = build_faster_rcnn(cfg, weights=path)
    for (k, a), b in zip(model.state_dict().items(), loaded.state_dict().values(), strict=True):
        assert torch.equal(a, b), k


def test_given_detector_needs_enough_frames() -> None:
    with pytest.raises(ValueError, match="holds 0 frames"):
        GivenDetector([]).detect(np.zeros((1, 4, 4, 3), np.uint8))


def test_detections_csv_rows_scaled_filtered_and_checked(tmp_path: Path) -> None:
    path = tmp_path / "dets.csv"
    path.write_text("frame,x1,y1,x2,y2,score,category\n"
                    "3,10,20,30,40,0.9,car\n"
                    "3,50,20,70,40,0.3,person\n"  # below the score threshold
                    "3,50,20,70,40,0.95,traffic light\n"  # not a road agent
                    "5,0,0,20,10,0.5,bus\n")
    dets = read_detections_csv(path, [3, 4, 5], scale=(0.5, 2.0), min_score=0.5)
    assert [len(d) for d in dets] == [1, 0, 1]
    np.testing.assert_allclose(dets[0].boxes, [[5, 40, 15, 80]])
    assert dets[0].category.tolist() == [CATEGORIES.index("car")]
    assert dets[2].scores.tolist() == [0.5] and dets[2].category.tolist() == [4]
    assert [len(d) for d in read_detections_csv(path, [3], min_score=0.0)] == [2]
    for score in ("nan", "1.5", "-0.1"):
        path.write_text(f"frame,x1,y1,x2,y2,score,category\n3,10,20,30,40,{score},car\n")
        with pytest.raises(ValueError, match=r"dets\.csv:2: field 'score'"):
            read_detections_csv(path, [3])


def test_a_detections_csv_that_is_not_utf8_is_named(tmp_path: Path) -> None:
    # a bare UnicodeDecodeError, which raist hdd prepare noted without the file's name
    path = tmp_path / "dets.csv"
    path.write_bytes(b"frame,x1,y1,x2,y2,score,category\n3,10,20,30,40,0.9,car\xff\n")
    with pytest.raises(ValueError, match=r"dets\.csv: byte 54 is not UTF-8") as info:
        read_detections_csv(path, [3])
    assert not isinstance(info.value, UnicodeDecodeError)
