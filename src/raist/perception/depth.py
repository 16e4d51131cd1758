"""Monocular depth: a ``DepthSource`` protocol, MiDaS-family networks and given depth maps.

Units. Every ``DepthSource`` returns depth *along the optical axis* (larger = farther), which is
the ``delta`` of the paper's Eq. 1, and states its unit in ``units``:

* ``"relative"``: MiDaS / DPT / Depth Anything (relative) predict *inverse* depth up to an unknown
  scale and shift. raist turns a frame's prediction ``q`` into relative depth
  ``delta = max(q) / max(q, max(q) / cap)``: 1 at the nearest pixel, growing with distance, capped
  at ``DepthConfig.max_relative_depth``. It is monotone in true depth but not metric (the paper's
  distance gate mu = 3 is in such units).
* ``"m"``: metric depth, from a metric model (``DepthConfig.output = "metric"``) or from maps given
  in metres (``GivenDepth``, e.g. the simulator's rendered depth).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from tqdm import tqdm

from raist.perception.config import DepthConfig
from raist.perception.errors import WeightsNotFoundError

#: Default DepthConfig (frozen, shared).
DEFAULT_DEPTH = DepthConfig()


@runtime_checkable
class DepthSource(Protocol):
    """Anything that gives a depth map per frame."""

    units: str  # "relative" or "m"

    def estimate(self, frames: np.ndarray) -> np.ndarray:
        """Depth along the optical axis.

        **Shape**: ``frames`` uint8 [F, H, W, 3] RGB -> float32 [F, H, W].
        """
        ...


@dataclass
class GivenDepth:
    """Depth maps known in advance (e.g. rendered by the simulator), frame-aligned with the video.

    Attributes:
        depth: float32 [F, H, W] depth along the optical axis.
        units: ``"m"`` (default) or ``"relative"``.
        source: where the maps came from, as an error names them (e.g. ``--depth-maps d.npy``).
    """

    depth: np.ndarray
    units: str = "m"
    source: str = "GivenDepth"

    def estimate(self, frames: np.ndarray) -> np.ndarray:
        """The stored maps of frames ``0 .. F-1``.

        Raises:
            ValueError: when the stored maps do not cover the frames or differ in size.
        """
        F_, H, W = frames.shape[:3]
        if self.depth.ndim != 3 or self.depth.shape[0] < F_ or self.depth.shape[1:] != (H, W):
            raise ValueError(f"{self.source} holds maps of shape {self.depth.shape}; the video "
                             f"gives {F_} frames of {H} x {W} (--fps, --height, --width): give "
                             f"a float array [F, {H}, {W}], F >= {F_}: one H x W map per frame")
        return self.depth[:F_].astype(np.float32)


def relative_from_inverse(inverse: np.ndarray, cap: float = 100.0) -> np.ndarray:
    """Relative depth from a relative inverse-depth map (see the module docstring).

    **Shape**: [..., H, W] -> [..., H, W]; the maximum is taken per map, over its finite
    values. A NaN or +inf prediction is unknown: NaN there (which lifting skips).
    """
    q = np.clip(np.asarray(inverse, np.float64), 0.0, None)
    finite = np.isfinite(q)
    top = np.where(finite, q, 0.0).max(axis=(-2, -1), keepdims=True)
    safe = np.where(top > 0, top, 1.0)
    out = np.where(top > 0, safe / np.maximum(q, safe / cap), cap)
    return np.where(finite, out, np.nan).astype(np.float32)


class TransformersDepth:
    """A depth network from ``transformers`` (DPT / MiDaS v3, Depth Anything, ...).

    Frames are resized to ``config.input_height x config.input_width``, normalised with the
    model's ``image_mean`` / ``image_std``, and the prediction is resized back bilinearly.

    Args:
        model: a ``*ForDepthEstimation`` module whose output has ``predicted_depth`` [B, h, w].
        config: input size, output kind and batching.
        image_mean: per-channel mean of the normalisation (RGB, in [0, 1]).
        image_std: per-channel std of the normalisation.
    """

    def __init__(self, model: nn.Module, config: DepthConfig = DEFAULT_DEPTH, *,
                 image_mean: tuple[float, float, float] = (0.5, 0.5, 0.5),
                 image_std: tuple[float, float, float] = (0.5, 0.5, 0.5),
                 progress: bool = False) -> None:
        if config.output not in ("inverse", "metric"):
            raise ValueError(f"depth output must be 'inverse' or 'metric', got {config.output!r}")
        self.model = model.eval().to(torch.device(config.device))
        self.config = config
        self.mean = torch.tensor(image_mean, dtype=torch.float32).view(1, 3, 1, 1)
        self.std = torch.tensor(image_std, dtype=torch.float32).view(1, 3, 1, 1)
        self.units = "relative" if config.output == "inverse" else "m"
        self.progress = progress

    @classmethod
    def from_pretrained(cls, path: str | os.PathLike[str], config: DepthConfig = DEFAULT_DEPTH,
                        *, progress: bool = True) -> TransformersDepth:
        """Load a saved model folder (``config.json`` + weights) without network access.

        Raises:
            WeightsNotFoundError: when the folder is missing or not a depth model, or its
                ``preprocessor_config.json`` is damaged.
        """
        p = Path(path)
        hint = ("expected a folder saved by transformers (config.json + model.safetensors), "
                "e.g. Intel/dpt-hybrid-midas or depth-anything/Depth-Anything-V2-Small-hf")
        if not (p / "config.json").is_file():
            raise WeightsNotFoundError(f"depth weights folder {p} has no config.json; {hint}")
        from safetensors import SafetensorError
        from transformers import AutoModelForDepthEstimation

        try:
            model = AutoModelForDepthEstimation.from_pretrained(str(p), local_files_only=True)
        except (OSError, ValueError, KeyError, RuntimeError, SafetensorError) as err:
            first = (str(err).strip().splitlines() or [type(err).__name__])[0]
            raise WeightsNotFoundError(
                f"cannot load depth model from {p}: {first}; {hint}") from err
        mean, std = (0.5, 0.5, 0.5), (0.5, 0.5, 0.5)
        proc = p / "preprocessor_config.json"
        if proc.is_file():
            mean, std = _normalisation(proc, mean, std)
        return cls(model, config, image_mean=mean, image_std=std, progress=progress)

    @torch.inference_mode()
    def predict(self, frames: np.ndarray) -> np.ndarray:
        """Raw network output resized to the frame size.

        **Shape**: uint8 [F, H, W, 3] -> float32 [F, H, W].
        """
        F_, H, W = frames.shape[:3]
        device = torch.device(self.config.device)
        out = np.zeros((F_, H, W), np.float32)
        bs = max(1, self.config.batch_size)
        size = (self.config.input_height, self.config.input_width)
        for s in tqdm(range(0, F_, bs), desc="depth", unit="batch", disable=not self.progress):
            x = torch.from_numpy(np.ascontiguousarray(frames[s:s + bs]))
            x = x.permute(0, 3, 1, 2).float().div_(255.0)  # (B, 3, H, W)
            x = F.interpolate(x, size=size, mode="bilinear", align_corners=False)
            x = ((x - self.mean) / self.std).to(device)
            pred = self.model(pixel_values=x).predicted_depth  # (B, h, w)
            pred = F.interpolate(pred[:, None].float(), size=(H, W), mode="bilinear",
                                 align_corners=False)[:, 0]  # (B, H, W)
            out[s:s + bs] = pred.cpu().numpy()
        return out

    def estimate(self, frames: np.ndarray) -> np.ndarray:
        """Depth along the optical axis in ``self.units`` (see the module docstring).

        **Shape**: uint8 [F, H, W, 3] -> float32 [F, H, W].
        """
        raw = self.predict(frames)
        if self.config.output == "inverse":
            return relative_from_inverse(raw, self.config.max_relative_depth)
        return np.clip(raw, 1e-3, None).astype(np.float32)


def _normalisation(path: Path, mean: tuple[float, float, float],
                   std: tuple[float, float, float]
                   ) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """``image_mean`` and ``image_std`` of a ``preprocessor_config.json`` (defaults where absent).

    Each is one number for every channel or three (R, G, B); a std must be > 0.

    Raises:
        WeightsNotFoundError: naming the file when it is not such JSON.
    """
    try:
        obj = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise WeightsNotFoundError(f"depth preprocessor file {path} cannot be read ({err}); "
                                   "copy it again with the model folder") from None
    if not isinstance(obj, dict):
        raise WeightsNotFoundError(f"depth preprocessor file {path}: expected a JSON object, "
                                   f"got {type(obj).__name__}")
    out = []
    for key, default in (("image_mean", mean), ("image_std", std)):
        value = obj.get(key, default)
        values = [value] * 3 if isinstance(value, int | float) else value
        ok = (isinstance(values, list | tuple) and len(values) == 3
              and all(isinstance(v, int | float) and not isinstance(v, bool)
                      and np.isfinite(v) for v in values)
              and (key == "image_mean" or all(v > 0 for v in values)))
        if not ok:
            raise WeightsNotFoundError(
                f"depth preprocessor file {path}: field {key!r} expected one number or three "
                f"(R, G, B){', each > 0' if key == 'image_std' else ''}, got {value!r}")
        out.append((float(values[0]), float(values[1]), float(values[2])))
    return out[0], out[1]


def tiny_dpt(seed: int = 0) -> nn.Module:
    """A randomly initialised, tiny DPT (2 layers, 32 channels) for tests and timing.

    It takes square inputs whose side is a multiple of 16 (use input_height = input_width = 64).
    """
    from transformers import DPTConfig, DPTForDepthEstimation

    torch.manual_seed(seed)
    cfg = DPTConfig(hidden_size=32, num_hidden_layers=4, num_attention_heads=2,
                    intermediate_size=64, image_size=64, patch_size=16,
                    neck_hidden_sizes=[8, 16, 32, 32], fusion_hidden_size=16,
                    backbone_out_indices=[0, 1, 2, 3])
    return DPTForDepthEstimation(cfg)


#: ``DepthConfig.random_arch`` values.
RANDOM_ARCHS: tuple[str, ...] = ("dpt-hybrid", "depth-anything-small", "tiny")


def random_depth_model(arch: str, seed: int = 0) -> nn.Module:
    """A randomly initialised depth network shaped like a released one (timing, plumbing).

    ``"dpt-hybrid"`` has the configuration of ``Intel/dpt-hybrid-midas`` (ViT-Base on a
    ResNet-50 stem, 122 M parameters), ``"depth-anything-small"`` that of
    ``depth-anything/Depth-Anything-V2-Small-hf`` (DINOv2 ViT-S/14, 25 M parameters), ``"tiny"``
    is ``tiny_dpt``. Random weights cost the same operations as trained ones; their output is
    meaningless.

    Raises:
        ValueError: an unknown ``arch``.
    """
    from transformers import (
        DepthAnythingConfig,
        DepthAnythingForDepthEstimation,
        Dinov2Config,
        DPTConfig,
        DPTForDepthEstimation,
    )

    torch.manual_seed(seed)
    if arch == "tiny":
        return tiny_dpt(seed)
    if arch == "dpt-hybrid":
        return DPTForDepthEstimation(DPTConfig(
            is_hybrid=True, neck_hidden_sizes=[256, 512, 768, 768],
            reassemble_factors=[1, 1, 1, 0.5], backbone_out_indices=[2, 5, 8, 11]))
    if arch == "depth-anything-small":
        stages: dict[str, Any] = {"out_features": ["stage3", "stage6", "stage9", "stage12"],
                                  "out_indices": [3, 6, 9, 12]}
        backbone = Dinov2Config(
            hidden_size=384, num_hidden_layers=12, num_attention_heads=6, patch_size=14,
            image_size=518, layerscale_value=1.0, reshape_hidden_states=False, **stages)
        return DepthAnythingForDepthEstimation(DepthAnythingConfig(
            backbone_config=backbone, neck_hidden_sizes=[48, 96, 192, 384],
            fusion_hidden_size=64, head_hidden_size=32, reassemble_factors=[4, 2, 1, 0.5]))
    raise ValueError(f"DepthConfig.random_arch: expected one of {RANDOM_ARCHS}, got {arch!r}")
