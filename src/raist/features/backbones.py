"""Video backbones and ROIAlign: frames -> appearance a_i^t per track and frame, ego feature.

Paper "Appearance": a 3-D video network (I3D cut at Mixed_3c) gives a spatio-temporal feature
map; ROIAlign over each track's box at each frame gives the object feature a_i^t, and global
average pooling of the map at each frame gives the ego node's feature.

Backbones (``get_backbone(name)``), D = their natural channel count (the network projects
``input_dim`` -> 256 when they differ):

===============  =====  ========  =========  =========================================
name             D      t-stride  s-stride   what
===============  =====  ========  =========  =========================================
``s3d``          480    2         8          torchvision S3D (Kinetics-400) cut after
                                             Mixed_3c
``small``        64     1         8          ``SmallVideoCNN``, 3 x (Conv3d + BN + ReLU),
                                             from scratch
``mobilenetv2``  96     1         16         per-frame ImageNet MobileNetV2 cut at stride
                                             16, causal mean over 3 frames
                                             (``raist.features.mobilenet``)
===============  =====  ========  =========  =========================================

Frames are fed at their native size (paper: 200 x 356), without the 224 x 224 crop of the
Kinetics recipe, so that every box stays in the map; only the colour normalisation is kept.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
from torch import Tensor, nn
from torch.nn import functional as F
from torchvision.ops import roi_align

from raist.features.weights import (
    WeightsUnavailableError,
    file_digest,
    load_state_dict_file,
    load_torchvision_weights,
    load_weights_into,
    strip_prefix,
)

if TYPE_CHECKING:
    from raist.data.clip import Clip

#: Colour statistics of the Kinetics-400 recipe of torchvision's video models (RGB, in [0, 1]).
KINETICS_MEAN = (0.43216, 0.394666, 0.37645)
KINETICS_STD = (0.22803, 0.22145, 0.216989)

#: Child modules of ``torchvision.models.video.s3d().features`` up to and including Mixed_3c:
#: 0 conv1 (s 1x2x2 spatial, 2x1x1 temporal), 1 pool, 2 conv2a, 3 conv2b, 4 pool, 5 Mixed_3b,
#: 6 Mixed_3c (480 channels). Index 7 is the next max-pool.
S3D_MIXED_3C_END = 7


def time_index(num_frames: int, map_frames: int, device: torch.device | None = None) -> Tensor:
    """Feature-map time index of each input frame: ``t -> floor(t * T' / T)``.

    **Shape:** returns int64 (T,).
    """
    t = torch.arange(num_frames, device=device)
    return torch.div(t * map_frames, num_frames, rounding_mode="floor")


#: activation bytes of one eval-mode forward of a per-image network (``images_per_forward``):
#: glibc maps every block above its mmap threshold (at most 32 MiB) afresh, and the kernel
#: zeroes its pages on each forward, which cost more time than the convolutions of 20 frames
#: of 200 x 356 at once (``docs/benchmarks.md``)
CHUNK_BYTES = 24 * 2**20


def images_per_forward(x: Tensor, channels_at_half_size: int, chunk_bytes: int | None) -> int:
    """How many of ``x``'s images one forward may take to stay within ``chunk_bytes``.

    The largest activation of the per-image networks here is ``channels_at_half_size``
    channels at half the image's height and width (MobileNetV2: 96; ResNet-18: 64).

    Args:
        x: the images, (M, C, H, W).
        channels_at_half_size: channels of the largest activation, at stride 2.
        chunk_bytes: the budget [bytes]; None: every image at once.
    """
    if chunk_bytes is None:
        return int(x.shape[0])
    peak = channels_at_half_size * -(-x.shape[2] // 2) * -(-x.shape[3] // 2) * x.element_size()
    return max(1, min(int(x.shape[0]), chunk_bytes // peak))


def forward_in_chunks(fn: Callable[[Tensor], Tensor], x: Tensor, n: int) -> Tensor:
    """``fn`` over ``x``'s images ``n`` at a time, concatenated (``fn(x)`` when n covers x).

    Equal to ``fn(x)`` to float rounding for a network whose images are independent (eval
    mode).
    """
    if n >= x.shape[0]:
        return fn(x)
    return torch.cat([fn(x[i:i + n]) for i in range(0, x.shape[0], n)])


#: half the side [input px] given to a box side of zero length before ROIAlign
DEGENERATE_HALF_SIDE = 0.01


def _widen_degenerate(boxes: Tensor) -> Tensor:
    """Boxes whose width or height is zero, widened to a sliver of ``2 * DEGENERATE_HALF_SIDE``.

    ROIAlign samples ``ceil(side / bins)`` points per bin, none for a side of zero length, and
    returns zeros; the sliver is read at its centre line instead. Boxes with both sides positive
    are returned unchanged.

    **Shape:** boxes (K, 4) x1, y1, x2, y2 -> (K, 4)
    """
    x1, y1, x2, y2 = boxes.unbind(dim=1)  # (K,) each
    flat_x = x2 <= x1
    flat_y = y2 <= y1
    if not bool(flat_x.any() or flat_y.any()):
        return boxes
    h = DEGENERATE_HALF_SIDE
    x1, x2 = torch.where(flat_x, x1 - h, x1), torch.where(flat_x, x2 + h, x2)
    y1, y2 = torch.where(flat_y, y1 - h, y1), torch.where(flat_y, y2 + h, y2)
    return torch.stack([x1, y1, x2, y2], dim=1)  # (K, 4)


def pool_features(
    fmap: Tensor,
    boxes: Tensor,
    present: Tensor,
    *,
    spatial_stride: float,
    output_size: int = 7,
) -> tuple[Tensor, Tensor]:
    """ROIAlign per (track, frame) and global average pooling per frame of a video feature map.

    Frame t of the input reads map time index ``floor(t * T' / T)``; boxes in input pixels are
    scaled by ``1 / spatial_stride`` (``aligned=True``: pixel centres at +0.5); the
    ``output_size`` x ``output_size`` ROIAlign grid is averaged to one vector. Entries where
    ``present`` is False are exactly zero. Differentiable with respect to ``fmap``.

    The trunks pad their odd kernels k by k // 2, so map cell j is centred on input pixel
    s j, while ROIAlign puts it at (j + 0.5) s: a box pools the cells (s - 1) / 2 px up and
    left of it (3.5 px at stride 8, 7.5 px at 16). Shifting the boxes to centre them was
    measured and not kept (``docs/results.md``, "ROIAlign over the map cells centred in each
    box"); every trained network reads the features as they are. A box side of zero length is
    read along its line (``_widen_degenerate``), not as zeros.

    **Shape:**
        - fmap: (B, C, T', H', W')
        - boxes: (B, N, T, 4) x1, y1, x2, y2 [input px]
        - present: bool (B, N, T)
        - returns agent (B, N, T, C) and ego (B, T, C)
    """
    if fmap.ndim != 5:
        raise ValueError(f"fmap: expected (B, C, T', H', W'), got shape {tuple(fmap.shape)}")
    B, C, Tp, Hp, Wp = fmap.shape
    if boxes.ndim != 4 or boxes.shape[0] != B or boxes.shape[-1] != 4:
        raise ValueError(f"boxes: expected (B={B}, N, T, 4), got shape {tuple(boxes.shape)}")
    N, T = boxes.shape[1], boxes.shape[2]
    if tuple(present.shape) != (B, N, T):
        raise ValueError(f"present: expected ({B}, {N}, {T}), got shape {tuple(present.shape)}")
    tidx = time_index(T, Tp, fmap.device)  # (T,)
    ego = fmap.mean(dim=(3, 4))[:, :, tidx].permute(0, 2, 1)  # (B, T, C)
    agent = fmap.new_zeros(B, N, T, C)
    b, n, t = present.to(fmap.device).nonzero(as_tuple=True)  # (K,) each
    if b.numel() == 0:
        return agent, ego
    planes = fmap.permute(0, 2, 1, 3, 4).reshape(B * Tp, C, Hp, Wp)  # (B*T', C, H', W')
    plane = (b * Tp + tidx[t]).to(fmap.dtype)[:, None]  # (K, 1)
    rois = torch.cat([plane, _widen_degenerate(boxes.to(fmap)[b, n, t])], dim=1)  # (K, 5)
    pooled = roi_align(
        planes, rois, output_size=output_size, spatial_scale=1.0 / spatial_stride, aligned=True
    )  # (K, C, s, s)
    agent = agent.index_put((b, n, t), pooled.mean(dim=(2, 3)))  # (B, N, T, C)
    return agent, ego


class VideoBackbone(nn.Module):
    """A 3-D video network with ROIAlign read-out; subclasses define ``trunk`` and the strides.

    Attributes:
        name: table name (``get_backbone``).
        out_channels: C = D, the feature size of ``agent`` and ``ego``.
        temporal_stride: T / T' of the map (T' = ceil(T / stride)).
        spatial_stride: input pixels per feature cell (H' = ceil(H / stride)).
        weights_id: identity of the weights (cache key): ``random-seed<k>``, a torchvision
            weights name, or ``file-<sha1>``.
        roi_output_size: side of the ROIAlign grid averaged into one vector.
    """

    name: str = "backbone"
    #: how the features are computed beyond the weights (the trunk's computation, the
    #: read-out), part of the feature cache key
    compute_id: str = "plain"
    out_channels: int = 0
    temporal_stride: int = 1
    spatial_stride: int = 1
    mean: tuple[float, float, float] = KINETICS_MEAN
    std: tuple[float, float, float] = KINETICS_STD
    _mean: Tensor
    _std: Tensor

    def __init__(self, *, roi_output_size: int = 7) -> None:
        super().__init__()
        if roi_output_size < 1:
            raise ValueError(f"roi_output_size must be >= 1, got {roi_output_size}")
        self.roi_output_size = roi_output_size
        self.weights_id = "random"
        self.trunk: nn.Module = nn.Identity()
        self.register_buffer("_mean", torch.tensor(self.mean).view(1, 3, 1, 1, 1), persistent=False)
        self.register_buffer("_std", torch.tensor(self.std).view(1, 3, 1, 1, 1), persistent=False)

    # ------------------------------------------------------------------ freezing
    @property
    def frozen(self) -> bool:
        """True when no parameter takes gradients (the module then stays in eval mode)."""
        return not any(p.requires_grad for p in self.parameters())

    def freeze(self) -> VideoBackbone:
        """Stop gradients and keep batch-norm statistics fixed; returns self."""
        for p in self.parameters():
            p.requires_grad_(False)
        return self.eval()

    def unfreeze(self) -> VideoBackbone:
        """Let gradients flow into the backbone (end-to-end training); returns self."""
        for p in self.parameters():
            p.requires_grad_(True)
        return self

    def train(self, mode: bool = True) -> VideoBackbone:
        """Switch train/eval mode; a frozen backbone always stays in eval mode."""
        return super().train(mode and not self.frozen)

    # ------------------------------------------------------------------ forward
    def preprocess(self, frames: Tensor) -> Tensor:
        """uint8 RGB frames -> normalised float input of ``forward``.

        **Shape:** (B, T, H, W, 3) uint8 -> (B, 3, T, H, W) float32.
        """
        if frames.ndim != 5 or frames.shape[-1] != 3:
            raise ValueError(
                f"frames: expected uint8 (B, T, H, W, 3) RGB, got shape {tuple(frames.shape)}; "
                "stack clip.frames (each [T, H, W, 3]) along a new first axis"
            )
        if frames.dtype != torch.uint8:  # a float tensor would be scaled by 1/255 in place
            raise ValueError(
                f"frames: expected uint8 (B, T, H, W, 3) RGB in 0..255, got dtype {frames.dtype}; "
                "pass the uint8 clip.frames (float images in [0, 1]: (frames * 255).round()"
                ".to(torch.uint8))"
            )
        # (B, 3, T, H, W) in torch.channels_last_3d: the frames' own memory order (the
        # conversion keeps it), which the 3-D convolutions read fastest; normalised in place
        x = frames.permute(0, 4, 1, 2, 3).to(self._mean.device).float()
        return x.div_(255.0).sub_(self._mean).div_(self._std)

    def forward(self, frames: Tensor) -> Tensor:
        """Feature map of normalised frames.

        **Shape:** (B, 3, T, H, W) -> (B, C, ceil(T / temporal_stride), ceil(H / s), ceil(W / s))
        with s = ``spatial_stride``.
        """
        if frames.ndim != 5 or frames.shape[1] != 3:
            raise ValueError(
                f"frames: expected normalised float (B, 3, T, H, W), got shape "
                f"{tuple(frames.shape)}; convert uint8 [B, T, H, W, 3] with backbone.preprocess()"
            )
        if not frames.is_floating_point():
            raise ValueError(
                f"frames: expected a float tensor, got dtype {frames.dtype}; "
                "use backbone.preprocess() on uint8 frames"
            )
        return self.run_trunk(frames)

    def run_trunk(self, frames: Tensor) -> Tensor:
        """The trunk on checked input (subclasses may compute it another way)."""
        return self.trunk(frames)

    def extract(self, frames: Tensor, boxes: Tensor, present: Tensor) -> tuple[Tensor, Tensor]:
        """Appearance per track and frame and the ego feature per frame (differentiable).

        **Shape:**
            - frames: (B, 3, T, H, W) normalised float
            - boxes: (B, N, T, 4) x1, y1, x2, y2 [px]
            - present: bool (B, N, T)
            - returns agent (B, N, T, C) (zero where not present) and ego (B, T, C)
        """
        fmap = self(frames)  # (B, C, T', H', W')
        return pool_features(
            fmap,
            boxes,
            present,
            spatial_stride=self.spatial_stride,
            output_size=self.roi_output_size,
        )

    @torch.no_grad()
    def appearance(self, clip: Clip) -> tuple[np.ndarray, np.ndarray]:
        """Features of one clip (no gradients): agent float32 [N, T, C], ego float32 [T, C]."""
        if clip.frames is None:
            raise ValueError(
                f"clip {clip.clip_id!r}: field 'frames' is None; features need the RGB frames "
                "(load the clip with images=True)"
            )
        device = self._mean.device
        frames = self.preprocess(torch.from_numpy(np.ascontiguousarray(clip.frames))[None])
        boxes = torch.from_numpy(clip.tracks.boxes.astype(np.float32))[None].to(device)
        present = torch.from_numpy(clip.tracks.present.astype(bool))[None].to(device)
        agent, ego = self.extract(frames, boxes, present)
        return agent[0].float().cpu().numpy(), ego[0].float().cpu().numpy()


def _conv_block(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv3d(cin, cout, kernel_size=3, stride=(1, 2, 2), padding=1, bias=False),
        nn.BatchNorm3d(cout),
        nn.ReLU(inplace=True),
    )


class SmallVideoCNN(VideoBackbone):
    """A small 3-D CNN that trains from scratch on a CPU.

    Three blocks of Conv3d(3x3x3, spatial stride 2, temporal stride 1) + BatchNorm + ReLU with
    ``channels`` outputs (default 16, 32, 64): T' = T, spatial stride 8, D = channels[-1].
    Trainable by default (use it end to end); ``freeze()`` makes it a fixed extractor.
    The default widths cost 5.4 GFLOP per paper-size clip (T=20, 200 x 356), a quarter of
    (32, 64, 128) (21.6 GFLOP), see docs/benchmarks.md "Feature extraction (CPU)".

    With ``fold_batch_norm`` a frozen network folds each eval-mode batch norm into its
    convolution (``w' = w * g / sqrt(v + eps)``, ``b' = b - m * g / sqrt(v + eps)``), which
    saves a pass over every activation; the map equals the plain ``trunk``'s up to float
    rounding (about 1e-6 relative). Training, or ``fold_batch_norm=False``, runs the plain
    modules.

    **Shape:** (B, 3, T, H, W) -> (B, channels[-1], T, ceil(H/8), ceil(W/8)).
    """

    name = "small"
    temporal_stride = 1
    spatial_stride = 8

    def __init__(
        self,
        *,
        weights: str | os.PathLike[str] | None = None,
        channels: tuple[int, int, int] = (16, 32, 64),
        roi_output_size: int = 7,
        seed: int = 0,
        fold_batch_norm: bool = True,
    ) -> None:
        super().__init__(roi_output_size=roi_output_size)
        self.fold_batch_norm = fold_batch_norm
        if len(channels) != 3:
            raise ValueError(f"channels: expected 3 block widths, got {channels}")
        self.out_channels = int(channels[-1])
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.trunk = nn.Sequential(
                _conv_block(3, channels[0]),
                _conv_block(channels[0], channels[1]),
                _conv_block(channels[1], channels[2]),
            )
        self.weights_id = f"random-seed{seed}-c{'-'.join(map(str, channels))}"
        if weights is not None:
            state = load_state_dict_file(weights, what="SmallVideoCNN", flag="--backbone-weights")
            load_weights_into(self.trunk, strip_prefix(state, "trunk."), what="SmallVideoCNN",
                              source=str(weights),
                              expected=f"a SmallVideoCNN(channels={tuple(channels)}) state dict")
            self.weights_id = f"file-{file_digest(Path(weights))}"

    @property
    def compute_id(self) -> str:  # type: ignore[override]
        """``bn-folded`` when ``run_trunk`` folds the batch norms, else ``plain``."""
        return "bn-folded" if self.fold_batch_norm else "plain"

    def run_trunk(self, frames: Tensor) -> Tensor:
        """The trunk, its batch norms folded into the convolutions when frozen (class docstring)."""
        if not (self.fold_batch_norm and self.frozen and not self.training):
            return self.trunk(frames)
        x = frames
        for block in self.trunk.children():
            conv, norm, _ = block.children()  # Conv3d, BatchNorm3d, ReLU
            assert isinstance(conv, nn.Conv3d) and isinstance(norm, nn.BatchNorm3d)
            assert norm.running_mean is not None and norm.running_var is not None
            scale = norm.weight / torch.sqrt(norm.running_var + norm.eps)  # (C_out,)
            shift = norm.bias - norm.running_mean * scale  # (C_out,)
            weight = conv.weight * scale[:, None, None, None, None]  # (C_out, C_in, 3, 3, 3)
            x = F.conv3d(x, weight, shift, conv.stride, conv.padding).relu_()
        return x


class S3DBackbone(VideoBackbone):
    """torchvision S3D cut after Mixed_3c (480 channels, temporal stride 2, spatial stride 8).

    Args:
        weights: None (random init, seeded), ``"kinetics"`` (torchvision
            ``S3D_Weights.KINETICS400_V1`` via the weights API and the torch hub cache), or the
            path of a local ``.pth`` state dict of the full ``s3d()`` model or of this cut.
        roi_output_size: side of the ROIAlign grid.
        seed: seed of the random initialisation when ``weights`` is None.

    Pretrained weights make the backbone frozen (eval mode, no gradients).

    Raises:
        WeightsUnavailableError: the weights cannot be found; the message says where to put them.

    **Shape:** (B, 3, T, H, W) -> (B, 480, ceil(T/2), ceil(H/8), ceil(W/8)).
    """

    name = "s3d"
    out_channels = 480
    temporal_stride = 2
    spatial_stride = 8

    def __init__(
        self,
        *,
        weights: str | os.PathLike[str] | None = None,
        roi_output_size: int = 7,
        seed: int = 0,
    ) -> None:
        super().__init__(roi_output_size=roi_output_size)
        from torchvision.models.video import S3D_Weights, s3d

        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            full = s3d(weights=None)
        self.weights_id = f"random-seed{seed}"
        if weights is not None:
            if str(weights) == "kinetics":
                state = load_torchvision_weights(
                    S3D_Weights.KINETICS400_V1, what="S3D backbone", flag="--backbone-weights"
                )
                self.weights_id = "S3D_Weights.KINETICS400_V1"
            else:
                state = load_state_dict_file(
                    weights, what="S3D backbone", flag="--backbone-weights"
                )
                self.weights_id = f"file-{file_digest(Path(weights))}"
            self._load_cut(full, state, str(weights))
        self.trunk = full.features[:S3D_MIXED_3C_END]
        if weights is not None:
            self.freeze()

    @staticmethod
    def _load_cut(full: nn.Module, state: dict[str, Tensor], source: str) -> None:
        """Load the ``features.0`` .. ``features.6`` entries of a full or cut state dict."""
        state = strip_prefix(state, "trunk.")
        if not any(k.startswith("features.") for k in state):
            state = {f"features.{k}": v for k, v in state.items()}

        def in_cut(key: str) -> bool:  # features.<block>.*, block < S3D_MIXED_3C_END
            parts = key.split(".")
            return (len(parts) > 2 and parts[0] == "features" and parts[1].isdigit()
                    and int(parts[1]) < S3D_MIXED_3C_END)

        wanted = {k: v for k, v in state.items() if in_cut(k)}
        own = {k for k in full.state_dict() if in_cut(k)}
        expected = "a state dict of torchvision.models.video.s3d() or of this cut"
        missing = sorted(own - set(wanted))
        if missing:
            raise WeightsUnavailableError(
                f"S3D backbone: weights file {source} lacks {len(missing)} entries of the layers "
                f"up to Mixed_3c (e.g. {missing[:3]}); expected {expected}"
            )
        load_weights_into(full, wanted, what="S3D backbone", source=source, expected=expected,
                          strict=False)


def get_backbone(
    name: str,
    *,
    weights: str | os.PathLike[str] | None = None,
    roi_output_size: int = 7,
    seed: int = 0,
) -> VideoBackbone:
    """Build a backbone by table name: ``"s3d"``, ``"small"`` or ``"mobilenetv2"``.

    Raises:
        ValueError: unknown name (the message lists the known ones).
    """
    if name == "s3d":
        return S3DBackbone(weights=weights, roi_output_size=roi_output_size, seed=seed)
    if name == "small":
        return SmallVideoCNN(weights=weights, roi_output_size=roi_output_size, seed=seed)
    if name == "mobilenetv2":
        from raist.features.mobilenet import MobileNetV2Backbone  # it subclasses VideoBackbone

        return MobileNetV2Backbone(weights=weights, roi_output_size=roi_output_size, seed=seed)
    raise ValueError(f"backbone: unknown name {name!r}; choose one of {BACKBONES}")


#: Names accepted by ``get_backbone``.
BACKBONES = ("s3d", "small", "mobilenetv2")

#: The weights each backbone gets unless told otherwise (``raist train --backbone-weights``):
#: its pretrained ones, or None (random init) for the small CNN, which has none.
DEFAULT_WEIGHTS: dict[str, str | None] = {
    "s3d": "kinetics", "small": None, "mobilenetv2": "imagenet"}
