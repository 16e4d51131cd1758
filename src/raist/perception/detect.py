"""Road-agent detection: a small ``Detector`` protocol and torchvision's Faster R-CNN.

The paper detects road agents with Faster R-CNN. Three torchvision builders are offered:
``fasterrcnn_resnet50_fpn_v2`` (``arch="resnet50"``, the paper's detector family),
``fasterrcnn_mobilenet_v3_large_fpn`` (``arch="mobilenet"``) and
``fasterrcnn_mobilenet_v3_large_320_fpn`` (``arch="mobilenet320"``: the same network at a 320 px
short side with 150 proposals, the CPU profile's). Their COCO labels are mapped onto
``raist.data.vocab.CATEGORIES``; other COCO classes are dropped.

Weights: ``weights=None`` builds a randomly initialised network (tests, timing);
``weights="default"`` takes torchvision's COCO weights from the torch hub cache
(``$TORCH_HOME/hub/checkpoints``), downloading them only when ``allow_download`` is set;
a path loads a state dict saved with ``torch.save(model.state_dict(), path)``.
"""

from __future__ import annotations

import os
import pickle
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from raist.data.clip import proper_boxes
from raist.data.vocab import CATEGORIES
from raist.perception.config import DetectorConfig
from raist.perception.errors import WeightsNotFoundError

#: Default DetectorConfig (frozen, shared).
DEFAULT_DETECTOR = DetectorConfig()

#: torchvision COCO label index -> index into ``CATEGORIES``.
COCO_TO_CATEGORY: dict[int, int] = {
    1: CATEGORIES.index("person"),
    2: CATEGORIES.index("bicycle"),
    3: CATEGORIES.index("car"),
    4: CATEGORIES.index("motorcycle"),
    6: CATEGORIES.index("bus"),
    8: CATEGORIES.index("truck"),
}

#: ``DetectorConfig.arch`` values.
ARCHS: tuple[str, ...] = ("resnet50", "mobilenet", "mobilenet320")


@dataclass
class Detections:
    """Detections of one frame.

    Attributes:
        boxes: float32 [M, 4] x1, y1, x2, y2 [px].
        scores: float32 [M] confidence in [0, 1].
        category: int64 [M] index into ``CATEGORIES``.
    """

    boxes: np.ndarray
    scores: np.ndarray
    category: np.ndarray

    def __post_init__(self) -> None:
        """Refuse what a tracker cannot use, as a detector of one's own might produce it."""
        boxes, scores, cat = (np.asarray(a) for a in (self.boxes, self.scores, self.category))
        if boxes.ndim != 2 or boxes.shape[1] != 4 or scores.shape != (boxes.shape[0],) or (
                cat.shape != (boxes.shape[0],)):
            raise ValueError(f"Detections: expected boxes [M, 4], scores [M] and category [M], "
                             f"got {boxes.shape}, {scores.shape} and {cat.shape}")
        bad = ~proper_boxes(boxes) | ~(scores >= 0) | ~(scores <= 1)
        if cat.size and (cat.dtype.kind not in "iu" or cat.min() < 0
                         or cat.max() >= len(CATEGORIES)):
            raise ValueError(f"Detections: category expected indices into CATEGORIES "
                             f"(0 .. {len(CATEGORIES) - 1}), got {cat.tolist()[:8]}")
        if bad.any():
            j = int(np.flatnonzero(bad)[0])
            raise ValueError(f"Detections: detection {j} expected a finite box x1, y1, x2, y2 "
                             f"[px] with x2 >= x1 and y2 >= y1 and a score in [0, 1], got "
                             f"{boxes[j].tolist()} with score {float(scores[j])}; drop it in "
                             "the detector")

    def __len__(self) -> int:
        return int(self.boxes.shape[0])

    @staticmethod
    def empty() -> Detections:
        """No detections."""
        return Detections(np.zeros((0, 4), np.float32), np.zeros(0, np.float32),
                          np.zeros(0, np.int64))


@runtime_checkable
class Detector(Protocol):
    """Anything that turns frames into per-frame detections."""

    def detect(self, frames: np.ndarray) -> list[Detections]:
        """Detect road agents.

        **Shape**: ``frames`` uint8 [F, H, W, 3] RGB -> a list of F ``Detections``.
        """
        ...


def _checkpoint_file(url: str) -> Path:
    return Path(torch.hub.get_dir()) / "checkpoints" / os.path.basename(url)


def _builder(arch: str) -> tuple[Any, Any]:
    from torchvision.models import detection as tvd

    if arch == "resnet50":
        return tvd.fasterrcnn_resnet50_fpn_v2, tvd.FasterRCNN_ResNet50_FPN_V2_Weights.DEFAULT
    if arch == "mobilenet":
        return (tvd.fasterrcnn_mobilenet_v3_large_fpn,
                tvd.FasterRCNN_MobileNet_V3_Large_FPN_Weights.DEFAULT)
    if arch == "mobilenet320":
        return (tvd.fasterrcnn_mobilenet_v3_large_320_fpn,
                tvd.FasterRCNN_MobileNet_V3_Large_320_FPN_Weights.DEFAULT)
    raise ValueError(f"detector arch must be one of {ARCHS}, got {arch!r}")


def build_faster_rcnn(
    config: DetectorConfig = DEFAULT_DETECTOR,
    *,
    weights: str | os.PathLike[str] | None = None,
    weights_backbone: Any = None,
    allow_download: bool = False,
) -> nn.Module:
    """Build a torchvision Faster R-CNN with 91 COCO classes.

    Args:
        config: architecture, thresholds, NMS and input size.
        weights: None (random init), ``"default"`` (torchvision COCO weights from the cache) or
            the path of a state dict.
        weights_backbone: torchvision backbone weights when ``weights`` is None (None = random).
        allow_download: let torchvision download the default weights when they are not cached.

    Raises:
        WeightsNotFoundError: when the weights are neither cached nor at the given path.
    """
    build, default = _builder(config.arch)
    kwargs: dict[str, Any] = {
        "box_score_thresh": config.score_threshold,
        "box_nms_thresh": config.nms_iou,
        "box_detections_per_img": config.max_detections,
    }
    if config.min_size is not None:
        kwargs["min_size"] = config.min_size
    if weights is None:
        return build(weights=None, weights_backbone=weights_backbone, num_classes=91, **kwargs)
    if str(weights) == "default":
        cached = _checkpoint_file(default.url)
        if not cached.is_file() and not allow_download:
            raise WeightsNotFoundError(
                f"no Faster R-CNN ({config.arch}) weights in the torch cache: {cached} is "
                f"missing; copy {default.url} there (set $TORCH_HOME to move the cache), "
                "pass --detector-weights PATH (a state dict), or allow the download (--download)"
            )
        try:
            return build(weights=default, weights_backbone=None, **kwargs)
        except (OSError, RuntimeError, ValueError, EOFError, pickle.UnpicklingError) as err:
            raise WeightsNotFoundError(
                f"cannot get Faster R-CNN ({config.arch}) weights {default.url} ({err}); "
                "pass --detector-weights PATH"
            ) from err
    path = Path(weights)
    if not path.is_file():
        raise WeightsNotFoundError(
            f"detector weights file {path} does not exist; expected a state dict of "
            f"torchvision's Faster R-CNN {config.arch} (91 COCO classes)"
        )
    model = build(weights=None, weights_backbone=None, num_classes=91, **kwargs)
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
        if isinstance(state, dict) and "model" in state and isinstance(state["model"], dict):
            state = state["model"]
        model.load_state_dict(state)
    except (RuntimeError, OSError, KeyError, TypeError, ValueError, EOFError,
            pickle.UnpicklingError) as err:
        first = (str(err).strip().splitlines() or [type(err).__name__])[0]
        raise WeightsNotFoundError(
            f"detector weights file {path} does not fit Faster R-CNN {config.arch}: {first}; "
            "check --detector matches the weights"
        ) from err
    return model


class FasterRCNNDetector:
    """``Detector`` backed by a torchvision Faster R-CNN (see ``build_faster_rcnn``)."""

    def __init__(
        self,
        config: DetectorConfig = DEFAULT_DETECTOR,
        *,
        weights: str | os.PathLike[str] | None = None,
        weights_backbone: Any = None,
        allow_download: bool = False,
        model: nn.Module | None = None,
        progress: bool = False,
    ) -> None:
        self.config = config
        self.model = model if model is not None else build_faster_rcnn(
            config, weights=weights, weights_backbone=weights_backbone,
            allow_download=allow_download)
        self.model.eval().to(torch.device(config.device))
        self.progress = progress
        self.weights = None if weights is None else str(weights)

    @torch.inference_mode()
    def detect(self, frames: np.ndarray) -> list[Detections]:
        """Detect persons, bicycles, cars, motorcycles, buses and trucks.

        **Shape**: ``frames`` uint8 [F, H, W, 3] RGB -> F ``Detections``.
        """
        if frames.ndim != 4 or frames.shape[-1] != 3:
            raise ValueError(f"frames: expected [F, H, W, 3] RGB, got {frames.shape}")
        device = torch.device(self.config.device)
        out: list[Detections] = []
        bs = max(1, self.config.batch_size)
        starts = range(0, frames.shape[0], bs)
        for s in tqdm(starts, desc="detect", unit="batch", disable=not self.progress):
            batch = torch.from_numpy(np.ascontiguousarray(frames[s:s + bs])).to(device)
            images = list(batch.permute(0, 3, 1, 2).float().div_(255.0))  # F x (3, H, W)
            for res in self.model(images):
                out.append(_to_detections(res, self.config.score_threshold))
        return out


def _to_detections(res: dict[str, torch.Tensor], threshold: float) -> Detections:
    labels = res["labels"].cpu().numpy()
    scores = res["scores"].cpu().numpy()
    boxes = res["boxes"].cpu().numpy()
    keep = np.isin(labels, list(COCO_TO_CATEGORY)) & (scores >= threshold)
    cat = np.array([COCO_TO_CATEGORY[int(lab)] for lab in labels[keep]], np.int64)
    return Detections(boxes[keep].astype(np.float32), scores[keep].astype(np.float32), cat)


class NoDetector:
    """The detector of a run whose detections come from files; it must not be called."""

    def detect(self, frames: np.ndarray) -> list[Detections]:
        """Never returns.

        Raises:
            RuntimeError: always.
        """
        raise RuntimeError("no detector was built: detections were to come from files")


class GivenDetector:
    """``Detector`` that returns boxes known in advance (ground truth, another detector's file).

    Args:
        detections: one ``Detections`` per frame, in frame order.
    """

    def __init__(self, detections: Sequence[Detections]) -> None:
        self.detections = list(detections)

    def detect(self, frames: np.ndarray) -> list[Detections]:
        """The stored detections of frames ``0 .. F-1`` (F = ``len(frames)``).

        Raises:
            ValueError: when fewer detections than frames are stored.
        """
        if frames.shape[0] > len(self.detections):
            raise ValueError(f"GivenDetector holds {len(self.detections)} frames of "
                             f"detections, {frames.shape[0]} frames were given")
        return self.detections[: frames.shape[0]]



def read_detections_csv(path: str | os.PathLike[str], frame_numbers: Sequence[int] | np.ndarray,
                        scale: tuple[float, float] = (1.0, 1.0), *,
                        min_score: float = 0.0) -> list[Detections]:
    """Detections made elsewhere, for the given camera frames (e.g. a detector run on a GPU).

    The file is a csv with the header ``frame,x1,y1,x2,y2,score,category``: a camera frame
    number, a box in the pixels of the source image, a score in [0, 1] and a class name of
    ``CATEGORIES``. Rows of other classes and rows scored below ``min_score`` are skipped, as
    the detector skips them. Frames without rows have no detections.

    Args:
        path: the csv file.
        frame_numbers: the camera frame of each resampled frame, in order.
        scale: (x, y) factors from source pixels to output pixels (W / W0, H / H0).
        min_score: least score kept (``DetectorConfig.score_threshold``).

    Returns:
        One ``Detections`` per entry of ``frame_numbers``.

    Raises:
        ValueError: naming the file, the line and the field of a malformed row.
    """
    import csv
    import io

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"detections file {p} does not exist; expected a csv "
                                "'frame,x1,y1,x2,y2,score,category' per session")
    rows: dict[int, list[tuple[list[float], float, int]]] = {}
    try:
        text = p.read_bytes().decode("utf-8")
    except UnicodeDecodeError as err:
        raise ValueError(f"{p}: byte {err.start} is not UTF-8 text; expected a csv "
                         "'frame,x1,y1,x2,y2,score,category' (write it again)") from None
    with io.StringIO(text, newline="") as handle:
        for n, row in enumerate(csv.DictReader(handle, skipinitialspace=True), start=2):
            try:
                name = str(row["category"]).strip()
                frame = int(row["frame"])
                box = [float(row[k]) for k in ("x1", "y1", "x2", "y2")]
                score = float(row["score"])
            except (KeyError, TypeError, ValueError) as err:
                raise ValueError(f"{p}:{n}: expected columns frame,x1,y1,x2,y2,score,category "
                                 f"with numbers and a class name ({err})") from None
            if not 0.0 <= score <= 1.0:
                raise ValueError(f"{p}:{n}: field 'score' expected a number in [0, 1], "
                                 f"got {row['score']!r}")
            if name not in CATEGORIES or score < min_score:
                continue
            if not np.isfinite(box).all() or box[2] <= box[0] or box[3] <= box[1]:
                raise ValueError(f"{p}:{n}: field 'x1,y1,x2,y2' expected a box with x2 > x1 "
                                 f"and y2 > y1 in pixels, got {box}")
            rows.setdefault(frame, []).append((box, score, CATEGORIES.index(name)))
    sx, sy = scale
    out = []
    for f in frame_numbers:
        items = rows.get(int(f), [])
        if not items:
            out.append(Detections.empty())
            continue
        factor = np.array([sx, sy, sx, sy], np.float32)
        boxes = np.array([b for b, _, _ in items], np.float32) * factor
        out.append(Detections(boxes, np.array([s for _, s, _ in items], np.float32),
                              np.array([c for _, _, c in items], np.int64)))
    return out
