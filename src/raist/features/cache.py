"""FeatureExtractor: batched feature extraction with an on-disk cache for frozen backbones.

Cache layout: ``<cache_dir>/<backbone_key>/<clip_id>.npz`` holding ``agent``, ``ego``,
``context`` (optional), ``frames_digest`` and ``tracks_digest``.

- ``backbone_key`` = ``<backbone name>-<sha1 of (name, weights identity, ROI size, parameter
  digest, context encoder identity)>``: another backbone, other weights or another context
  encoder write to another folder.
- The clip fingerprint (digest of the frames and of boxes/present/instance/shape) is stored in the
  file; a file whose fingerprint differs from the clip is recomputed and overwritten. A clip loaded
  without frames is served from the cache when its track digest matches.
- Files are written atomically (``raist.io.atomic_write``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import re
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from raist.data.clip import Clip, Features
from raist.features.backbones import VideoBackbone, get_backbone
from raist.features.config import FeatureConfig
from raist.features.context import ContextEncoder, opencv_inpainter
from raist.features.cues import with_track_cues
from raist.io import atomic_write

#: Bumped when the meaning of cached arrays changes.
CACHE_VERSION = 1


def _digest(*arrays: np.ndarray | None) -> str:
    h = hashlib.blake2b(digest_size=16)
    for arr in arrays:
        if arr is None:
            h.update(b"<none>")
            continue
        a = np.ascontiguousarray(arr)
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.data)
    return h.hexdigest()


def clip_fingerprint(clip: Clip, *, instance: bool = True) -> tuple[str, str]:
    """(frames digest, tracks digest) of a clip: a change of either invalidates its cache entry.

    The tracks digest covers boxes, presence, the instance map (with ``instance``) and T; the
    frames digest the RGB bytes ("" when the clip has no frames). An extractor without the
    static-scene context never reads the instance map, so it fingerprints without it, and a
    clip loaded with or without its instance map has one entry.
    """
    tr = clip.tracks
    tracks = _digest(
        tr.boxes.astype(np.float32),
        tr.present.astype(bool),
        clip.instance if instance else None,
        np.asarray([clip.num_frames]),
    )
    frames = "" if clip.frames is None else _digest(clip.frames)
    return frames, tracks


def module_digest(module: torch.nn.Module) -> str:
    """Digest of a module's state dict (parameters and buffers, in order)."""
    h = hashlib.blake2b(digest_size=16)
    for key, value in module.state_dict().items():
        t = value.detach().cpu().contiguous()
        h.update(f"{key}{t.dtype}{tuple(t.shape)}".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    return h.hexdigest()


def _safe_name(clip_id: str) -> str:
    name = re.sub(r"[^A-Za-z0-9._-]", "_", clip_id)
    if name != clip_id:
        name += "-" + hashlib.sha1(clip_id.encode()).hexdigest()[:8]
    return name


def _bad_entry(clip: Clip, feats: Features) -> str | None:
    """What is wrong with a cached entry for ``clip`` (shape, dtype, NaN/inf), or None."""
    T, N = clip.num_frames, clip.num_agents
    D = feats.ego.shape[-1] if feats.ego.ndim == 2 else -1
    for name, arr, shape in (("ego", feats.ego, (T, D)), ("agent", feats.agent, (N, T, D)),
                             ("context", feats.context, (T, D))):
        if arr is None:
            continue
        if arr.dtype.kind != "f" or arr.shape != shape or D < 1:
            return f"{name!r} expected float {shape}, got {arr.dtype} {arr.shape}"
        if not np.isfinite(arr).all():
            return f"{name!r} holds NaN/inf"
    return None


class FeatureExtractor:
    """Features of clips from a backbone and an optional context encoder, cached on disk.

    Args:
        backbone: the video backbone (put in eval mode, run without gradients).
        context_encoder: the static-scene context; None gives ``Features.context = None``.
        cache_dir: folder of the cache; None disables caching.
        batch_size: clips per backbone forward (clips with equal frame shapes are batched).
        progress: show a tqdm bar in ``with_features``.
        track_cues: append each track's kinematic cues to the features it returns
            (``raist.features.cues``; computed from the tracks, never cached).
    """

    def __init__(
        self,
        backbone: VideoBackbone,
        context_encoder: ContextEncoder | None = None,
        cache_dir: str | os.PathLike[str] | None = None,
        *,
        batch_size: int = 4,
        progress: bool = True,
        track_cues: bool = False,
    ) -> None:
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        if context_encoder is not None and context_encoder.out_dim != backbone.out_channels:
            raise ValueError(
                f"context_encoder.out_dim {context_encoder.out_dim} != backbone "
                f"{backbone.name!r} out_channels {backbone.out_channels}; a * c needs equal D: "
                f"build ContextEncoder(out_dim={backbone.out_channels})"
            )
        self.backbone = backbone
        self.context_encoder = context_encoder
        self.cache_dir = None if cache_dir is None else Path(cache_dir)
        self.batch_size = batch_size
        self.progress = progress
        #: clips whose features were computed (not read from the cache) by this extractor
        self.track_cues = track_cues
        if track_cues and context_encoder is not None:
            raise ValueError(
                "FeatureExtractor: track cues cannot be combined with the static-scene context "
                "(its channels multiply the appearance ones one to one); turn one of them off "
                "(--no-context or no --track-cues)")
        self.computed = 0
        self._key: str | None = None

    @property
    def image_fields(self) -> tuple[str, ...]:
        """The image fields of a clip that the features are computed from.

        The frames, and the instance map for the context's agent masks; they are also what
        the cache fingerprints (``clip_fingerprint``).
        """
        return ("frames",) if self.context_encoder is None else ("frames", "instance")

    # ------------------------------------------------------------------ keys
    @property
    def backbone_key(self) -> str:
        """Cache folder name: backbone name + digest of its identity and the context encoder's."""
        if self._key is None:
            bb, ce = self.backbone, self.context_encoder
            parts = [
                f"v{CACHE_VERSION}", bb.name, bb.weights_id, f"roi{bb.roi_output_size}",
                type(bb).__name__, module_digest(bb),
            ]
            if bb.compute_id != "plain":  # keys of the plain computation stay as they were
                parts.append(bb.compute_id)
            if ce is None:
                parts.append("context-none")
            else:
                parts += [ce.weights_id, ce.inpaint_id, f"D{ce.out_dim}", module_digest(ce)]
            self._key = f"{bb.name}-{hashlib.sha1('|'.join(parts).encode()).hexdigest()[:16]}"
        return self._key

    def cache_path(self, clip: Clip) -> Path | None:
        """Where the features of ``clip`` are cached (None without a cache folder)."""
        if self.cache_dir is None:
            return None
        return self.cache_dir / self.backbone_key / f"{_safe_name(clip.clip_id)}.npz"

    # ------------------------------------------------------------------ cache io
    def _fingerprint(self, clip: Clip) -> tuple[str, str]:
        """``clip_fingerprint`` of the fields this extractor reads (``image_fields``)."""
        return clip_fingerprint(clip, instance="instance" in self.image_fields)

    def _load(self, clip: Clip) -> Features | None:
        path = self.cache_path(clip)
        if path is None or not path.is_file():
            return None
        frames_d, tracks_d = self._fingerprint(clip)
        try:
            with np.load(path, allow_pickle=False) as data:
                if str(data["tracks_digest"]) != tracks_d:
                    return None
                if clip.frames is not None and str(data["frames_digest"]) != frames_d:
                    return None
                context = data["context"] if "context" in data.files else None
                feats = Features(data["agent"], data["ego"], context)
        # zipfile, zlib and numpy raise many types for a damaged file (BadZipFile, zlib.error,
        # NotImplementedError for a bad method, RuntimeError for a set encryption flag, ...)
        except Exception:  # noqa: BLE001
            return None  # unreadable entry: recompute and overwrite
        if (context is None) != (self.context_encoder is None):
            return None
        bad = _bad_entry(clip, feats)
        if bad is not None:
            warnings.warn(f"{path}: cached field {bad}; the entry is recomputed and overwritten",
                          stacklevel=2)
            return None
        return feats

    def _store(self, clip: Clip, feats: Features) -> None:
        path = self.cache_path(clip)
        if path is None:
            return
        frames_d, tracks_d = self._fingerprint(clip)
        arrays: dict[str, np.ndarray] = {
            "agent": feats.agent, "ego": feats.ego,
            "frames_digest": np.asarray(frames_d), "tracks_digest": np.asarray(tracks_d),
        }
        if feats.context is not None:
            arrays["context"] = feats.context
        with atomic_write(path) as handle:
            np.savez(handle, **arrays)  # type: ignore[arg-type]

    # ------------------------------------------------------------------ compute
    def _device(self) -> torch.device:
        for p in self.backbone.parameters():
            return p.device
        return torch.device("cpu")

    @torch.no_grad()
    def _compute(self, clips: Sequence[Clip]) -> list[Features]:
        """One backbone forward for clips of equal frame shape (tracks padded to max N)."""
        for clip in clips:
            if clip.frames is None:
                raise ValueError(
                    f"clip {clip.clip_id!r}: field 'frames' is None and no cached features match; "
                    "load the clip with images=True or point cache_dir at its cached features"
                )
        device = self._device()
        n_max = max(c.num_agents for c in clips)
        T = clips[0].num_frames
        boxes = np.zeros((len(clips), n_max, T, 4), np.float32)
        present = np.zeros((len(clips), n_max, T), bool)
        for b, c in enumerate(clips):
            boxes[b, : c.num_agents] = np.nan_to_num(c.tracks.boxes)
            present[b, : c.num_agents] = c.tracks.present
        frames = torch.from_numpy(np.stack([c.frames for c in clips]))  # type: ignore[misc]
        x = self.backbone.preprocess(frames.to(device))  # (B, 3, T, H, W)
        training = self.backbone.training  # a trainable backbone goes back to its mode after
        self.backbone.eval()
        try:
            agent, ego = self.backbone.extract(
                x, torch.from_numpy(boxes).to(device), torch.from_numpy(present).to(device)
            )  # (B, N, T, C), (B, T, C)
        finally:
            self.backbone.train(training)
        agent_np, ego_np = agent.float().cpu().numpy(), ego.float().cpu().numpy()
        out = []
        for b, c in enumerate(clips):
            ctx = None if self.context_encoder is None else self.context_encoder.encode(c)
            feats = Features(agent_np[b, : c.num_agents].copy(), ego_np[b].copy(), ctx)
            for field, arr in (("agent", feats.agent), ("ego", feats.ego),
                               ("context", feats.context)):
                if arr is not None and not np.isfinite(arr).all():
                    net = self.context_encoder if field == "context" else self.backbone
                    raise ValueError(
                        f"clip {c.clip_id!r}: the {type(net).__name__} (weights "
                        f"{getattr(net, 'weights_id', '?')}) gave NaN/inf {field!r} features, "
                        "which are neither cached nor returned; its parameters hold NaN/inf "
                        "(a diverged training?): load finite weights")
            out.append(feats)
        self.computed += len(clips)
        return out

    def features(self, clip: Clip) -> Features:
        """Features of one clip, from the cache when its entry matches, else computed and stored.

        As in ``with_features``, a trainable backbone's cache key is recomputed first.
        """
        if not self.backbone.frozen:
            self._key = None
        return self._features_many([clip])[0]

    def _features_many(self, clips: Sequence[Clip], bar: tqdm | None = None) -> list[Features]:
        result: list[Features | None] = [self._load(c) for c in clips]
        todo = [i for i, f in enumerate(result) if f is None]
        if bar is not None:
            bar.update(len(clips) - len(todo))
        groups: dict[tuple[int, ...], list[int]] = {}
        for i in todo:
            shape = () if clips[i].frames is None else tuple(clips[i].frames.shape)  # type: ignore[union-attr]
            groups.setdefault(shape, []).append(i)
        for idx in groups.values():
            for start in range(0, len(idx), self.batch_size):
                chunk = idx[start : start + self.batch_size]
                for i, feats in zip(chunk, self._compute([clips[i] for i in chunk]), strict=True):
                    self._store(clips[i], feats)
                    result[i] = feats
                if bar is not None:
                    bar.update(len(chunk))
        done = [f for f in result if f is not None]
        if self.track_cues:
            done = [with_track_cues(c, f) for c, f in zip(clips, done, strict=True)]
        return done

    def with_features(self, clips: Sequence[Clip]) -> list[Clip]:
        """Copies of ``clips`` with ``.features`` filled (the inputs are not modified).

        The cache key of a trainable (not frozen) backbone is recomputed first, so a backbone
        trained further since the last call reads and writes its own cache folder.
        """
        if not self.backbone.frozen:
            self._key = None
        out: list[Clip] = []
        step = max(self.batch_size * 8, 1)
        with tqdm(total=len(clips), desc=f"features ({self.backbone.name})", unit="clip",
                  disable=not self.progress) as bar:
            for start in range(0, len(clips), step):
                part = clips[start : start + step]
                feats = self._features_many(part, bar)
                out += [
                    dataclasses.replace(c, features=f) for c, f in zip(part, feats, strict=True)
                ]
        return out


def build_extractor(
    config: FeatureConfig, cache_dir: str | os.PathLike[str] | None = None, *, progress: bool = True
) -> FeatureExtractor:
    """A ``FeatureExtractor`` made from a ``FeatureConfig`` (backbone frozen, on ``config.device``).

    Raises:
        WeightsUnavailableError: pretrained weights are asked for but not available offline.
        ValueError: track cues asked for with the static-scene context.
    """
    if config.track_cues and config.context:
        raise ValueError("track cues (--track-cues) cannot be combined with the static-scene "
                         "context, whose channels multiply the appearance ones one to one; "
                         "add --no-context or drop --track-cues")
    backbone = get_backbone(config.backbone, weights=config.weights,
                            roi_output_size=config.roi_output_size, seed=config.seed)
    backbone.freeze().to(config.device)
    context = None
    if config.context:
        inpainter = (None if config.inpaint == "none"
                     else opencv_inpainter(config.inpaint, config.inpaint_radius))
        context = ContextEncoder(
            out_dim=config.context_dim or backbone.out_channels,
            weights=config.context_weights,
            inpainter=inpainter,
            inpaint=config.inpaint != "none",
            mask_dilation=config.mask_dilation,
            scale=config.context_scale,
            seed=config.seed,
            network=config.context_backbone,
        ).to(config.device)
    return FeatureExtractor(backbone, context, cache_dir, batch_size=config.batch_size,
                            progress=progress, track_cues=config.track_cues)
