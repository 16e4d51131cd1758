"""The Clip contract: one ego vehicle, T frames, N tracked road agents.

Every source (the SUMO benchmark, a dashcam video, an HDD session) produces ``Clip`` objects and
every consumer (features, model, risk identification, metrics) reads them. Arrays are numpy;
shapes are part of the API:

======================  ====================  =================================================
field                   shape / dtype         meaning
======================  ====================  =================================================
``intrinsics``          float32 [3, 3]        camera matrix K (pixels)
``frames``              uint8 [T, H, W, 3]    RGB frames, optional once features are cached
``depth``               float32 [T, H, W]     depth along the optical axis (finite), optional
``instance``            int32 [T, H, W]       track index + 1 per pixel (0 = background), optional
``ego_speed``           float32 [T]           ego speed [m/s], NaN where unknown (never inf)
``tracks.track_ids``    int64 [N]             stable ids within the clip (unique, >= 0)
``tracks.category``     int64 [N]             index into ``vocab.CATEGORIES``
``tracks.boxes``        float32 [N, T, 4]     x1, y1, x2, y2 [px]; ignored where not present
``tracks.present``      bool [N, T]           tracklet presence r_i
``tracks.position``     float32 [N, T, 3]     camera frame [m or relative-depth units]:
                                              x right, y down, z forward
``tracks.visibility``   float32 [N, T]        visible fraction of the box in [0, 1]
                                              (0 = outside the view or fully occluded)
``labels.stimulus``     int64 [T]             index into ``vocab.STIMULI`` per frame
``labels.goal``         str                   tactical behaviour, one of ``vocab.GOALS``
``labels.cause``        str | None            one of ``vocab.CAUSES``; None for Go clips
``labels.risk_ids``     tuple[int, ...]       track ids of the causal risk object(s)
``labels.risk_groups``  tuple[tuple[int]]     minimal sets of track ids whose joint removal
                                              frees the ego
``labels.key_frame``    int                   frame the behaviour and risk labels refer to
``features.agent``      float32 [N, T, D]     appearance a_i^t per track
``features.ego``        float32 [T, D]        global video feature (the ego node)
``features.context``    float32 [T, D]        static-scene context c^t, optional
======================  ====================  =================================================

The ego is not a track: the model adds it as node 0 at the origin.

Non-finite numbers are refused at this boundary: positions and boxes wherever the track is
present, visibility, depth, features and intrinsics everywhere, ego speed where it is inf (NaN
there means "unknown").
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, NoReturn

import numpy as np

from raist.data.vocab import CATEGORIES, CAUSES, GOALS, STIMULI, VULNERABLE_INDICES


class ClipValidationError(ValueError):
    """A clip field has the wrong shape, dtype or value; the message names field and fix."""


def _fail(clip_id: str, name: str, expected: str, got: str, fix: str = "") -> NoReturn:
    msg = f"clip {clip_id!r}: field {name!r} expected {expected}, got {got}"
    if fix:
        msg += f"; {fix}"
    raise ClipValidationError(msg)


def proper_boxes(boxes: np.ndarray) -> np.ndarray:
    """Which boxes are finite with x1 <= x2 and y1 <= y2 (corners x1, y1, x2, y2 [px]).

    **Shape**: [..., 4] -> bool [...].
    """
    boxes = np.asarray(boxes, np.float64)
    with np.errstate(invalid="ignore"):
        ordered = (boxes[..., 2] >= boxes[..., 0]) & (boxes[..., 3] >= boxes[..., 1])
    return np.isfinite(boxes).all(axis=-1) & ordered


def _shape_str(array: Any) -> str:
    if isinstance(array, np.ndarray):
        return f"shape {tuple(array.shape)} dtype {array.dtype}"
    return f"{type(array).__name__}"


def _check_array(
    clip_id: str, name: str, array: Any, shape: tuple[int | None, ...], kind: str
) -> np.ndarray:
    """Check ndim, sizes (None = any) and dtype kind ('f', 'i', 'b', 'u')."""
    expected = "[" + ", ".join("*" if s is None else str(s) for s in shape) + "]"
    if not isinstance(array, np.ndarray):
        _fail(clip_id, name, f"a numpy array of shape {expected}", _shape_str(array))
    if array.ndim != len(shape) or any(
        s is not None and s != a for s, a in zip(shape, array.shape, strict=False)
    ):
        _fail(clip_id, name, f"shape {expected}", f"shape {tuple(array.shape)}")
    kinds = {"f": "f", "i": "iu", "b": "b", "u": "u"}[kind]
    if array.dtype.kind not in kinds:
        names = {"f": "real float", "i": "integer", "b": "bool", "u": "uint8"}
        _fail(clip_id, name, f"{names[kind]} dtype", f"dtype {array.dtype}")
    return array


def _is_int(value: Any) -> bool:
    return isinstance(value, int | np.integer) and not isinstance(value, bool | np.bool_)


def _int_tuple(clip_id: str, name: str, values: Any) -> tuple[int, ...]:
    """``values`` as a tuple of ints, or a ClipValidationError naming ``name``."""
    if isinstance(values, np.ndarray):
        values = values.tolist()
    if not isinstance(values, list | tuple) or not all(_is_int(v) for v in values):
        _fail(clip_id, name, "a tuple of integer track ids", f"{values!r:.80}")
    return tuple(int(v) for v in values)


@dataclass(eq=False)
class Tracks:
    """The N road agents of a clip (see the module docstring for shapes)."""

    track_ids: np.ndarray
    category: np.ndarray
    boxes: np.ndarray
    present: np.ndarray
    position: np.ndarray
    visibility: np.ndarray | None = None

    @property
    def num_agents(self) -> int:
        """N, the number of tracks."""
        return int(self.track_ids.shape[0])

    @property
    def vulnerable(self) -> np.ndarray:
        """Bool [N]: person or bicycle (m = 1)."""
        return np.isin(self.category, sorted(VULNERABLE_INDICES))

    @staticmethod
    def empty(num_frames: int) -> Tracks:
        """Tracks of a clip with no road agents."""
        return Tracks(
            track_ids=np.zeros(0, np.int64),
            category=np.zeros(0, np.int64),
            boxes=np.zeros((0, num_frames, 4), np.float32),
            present=np.zeros((0, num_frames), bool),
            position=np.zeros((0, num_frames, 3), np.float32),
            visibility=np.zeros((0, num_frames), np.float32),
        )

    def index_of(self, track_id: int) -> int:
        """Row of ``track_id`` in the arrays.

        Raises:
            KeyError: naming the known ids.
        """
        hits = np.flatnonzero(self.track_ids == track_id)
        if hits.size == 0:
            raise KeyError(f"track id {track_id} not in clip; known ids {self.track_ids.tolist()}")
        return int(hits[0])

    def select(self, rows: np.ndarray | list[int]) -> Tracks:
        """A copy holding only ``rows`` (in that order)."""
        idx = np.asarray(rows, dtype=np.int64)
        return Tracks(
            track_ids=self.track_ids[idx].copy(),
            category=self.category[idx].copy(),
            boxes=self.boxes[idx].copy(),
            present=self.present[idx].copy(),
            position=self.position[idx].copy(),
            visibility=None if self.visibility is None else self.visibility[idx].copy(),
        )


@dataclass(eq=False)
class Labels:
    """Behaviour and risk labels of a clip."""

    stimulus: np.ndarray
    goal: str = "cruising"
    cause: str | None = None
    risk_ids: tuple[int, ...] = ()
    risk_groups: tuple[tuple[int, ...], ...] = ()
    key_frame: int = -1

    @property
    def is_stop(self) -> bool:
        """True when the key frame's stimulus is Stop or Deviate (the Stop class of Stop/Go)."""
        return int(self.stimulus[self.key_frame]) != STIMULI.index("go")


@dataclass(eq=False)
class Features:
    """Per-node features of a clip, from a video backbone (see the module docstring)."""

    agent: np.ndarray
    ego: np.ndarray
    context: np.ndarray | None = None

    @property
    def dim(self) -> int:
        """D, the feature size."""
        return int(self.ego.shape[-1])


@dataclass(eq=False)
class Clip:
    """One clip of T frames: the data contract of raist.

    Construction validates every field and raises ``ClipValidationError`` naming the field,
    the expected shape and what came. ``key_frame`` -1 is normalised to T - 1.
    """

    clip_id: str
    intrinsics: np.ndarray
    tracks: Tracks
    ego_speed: np.ndarray
    labels: Labels | None = None
    features: Features | None = None
    frames: np.ndarray | None = None
    depth: np.ndarray | None = None
    instance: np.ndarray | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.validate()

    @property
    def num_frames(self) -> int:
        """T."""
        return int(self.ego_speed.shape[0])

    @property
    def num_agents(self) -> int:
        """N."""
        return self.tracks.num_agents

    @property
    def key_frame(self) -> int:
        """The labelled frame (the last when there are no labels)."""
        return self.labels.key_frame if self.labels is not None else self.num_frames - 1

    def validate(self) -> None:
        """Check every field; see the class docstring."""
        cid = self.clip_id
        if not isinstance(cid, str) or not cid:
            raise ClipValidationError(f"clip_id must be a non-empty string, got {cid!r}")
        speed = _check_array(cid, "ego_speed", self.ego_speed, (None,), "f")
        T = self.num_frames
        if T < 1:
            _fail(cid, "ego_speed", "at least one frame", "0 frames")
        if np.isinf(speed).any():
            _fail(cid, "ego_speed", "finite speeds [m/s] or NaN where unknown",
                  f"inf at frames {np.flatnonzero(np.isinf(speed)).tolist()[:5]}",
                  "write NaN where the speed is unknown")
        if not isinstance(self.meta, dict):
            _fail(cid, "meta", "a dict", type(self.meta).__name__)
        K = _check_array(cid, "intrinsics", self.intrinsics, (3, 3), "f")
        if (not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0
                or K[1, 0] != 0 or K[2].tolist() != [0, 0, 1]):
            _fail(cid, "intrinsics", "a finite K = [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with "
                  "fx, fy > 0 (last row [0, 0, 1])", f"{K.tolist()}",
                  "a K with cx, cy in its last row is transposed: pass K.T")
        self._validate_tracks(T)
        if self.labels is not None:
            if not isinstance(self.labels, Labels):
                _fail(cid, "labels", "a Labels or None", type(self.labels).__name__)
            self._validate_labels(T)
        if self.features is not None:
            if not isinstance(self.features, Features):
                _fail(cid, "features", "a Features or None", type(self.features).__name__)
            self._validate_features(T)
        self._validate_images(T)

    def _validate_tracks(self, T: int) -> None:
        cid, tr = self.clip_id, self.tracks
        if not isinstance(tr, Tracks):
            _fail(cid, "tracks", "a Tracks", type(tr).__name__)
        ids = _check_array(cid, "tracks.track_ids", tr.track_ids, (None,), "i")
        N = ids.shape[0]
        if N and ids.dtype.kind == "u" and int(ids.max()) > np.iinfo(np.int64).max:
            _fail(cid, "tracks.track_ids", "ids that fit int64", f"{int(ids.max())}")
        if np.unique(ids).size != N:
            _fail(cid, "tracks.track_ids", "unique ids", f"duplicates in {ids.tolist()}")
        if N and int(ids.min()) < 0:
            _fail(cid, "tracks.track_ids", "ids >= 0 (negative ids mark padded nodes and "
                  "annotated boxes without a track)", f"{sorted(i for i in ids.tolist() if i < 0)}",
                  "renumber the tracks from 0")
        cat = _check_array(cid, "tracks.category", tr.category, (N,), "i")
        if N and (cat.min() < 0 or cat.max() >= len(CATEGORIES)):
            _fail(cid, "tracks.category", f"indices into {CATEGORIES}", f"{cat.tolist()}")
        present = _check_array(cid, "tracks.present", tr.present, (N, T), "b")
        boxes = _check_array(cid, "tracks.boxes", tr.boxes, (N, T, 4), "f")
        pos = _check_array(cid, "tracks.position", tr.position, (N, T, 3), "f")
        never = np.flatnonzero(~present.any(axis=1)) if N else np.zeros(0, np.int64)
        if never.size:
            _fail(
                cid,
                "tracks.present",
                "every track present in at least one frame",
                f"track ids {ids[never].tolist()} never present",
                "drop those tracks",
            )
        for name, arr in (("tracks.position", pos), ("tracks.boxes", boxes)):
            bad = ~np.isfinite(arr).all(axis=-1) & present
            if bad.any():
                n, t = np.argwhere(bad)[0]
                _fail(
                    cid,
                    name,
                    "finite values wherever the track is present",
                    f"NaN/inf for track id {int(ids[n])} at frame {int(t)} "
                    f"({int(bad.sum())} entries in all)",
                    "mark those frames as not present or fix the values",
                )
        reversed_ = np.isfinite(boxes).all(axis=-1) & present & ~proper_boxes(boxes)
        if reversed_.any():
            n, t = np.argwhere(reversed_)[0]
            _fail(cid, "tracks.boxes", "x1 <= x2 and y1 <= y2 (corners x1, y1, x2, y2 [px]) "
                  "wherever the track is present",
                  f"{boxes[n, t].tolist()} for track id {int(ids[n])} at frame {int(t)} "
                  f"({int(reversed_.sum())} entries in all)",
                  "write the top-left corner first (boxes given as x, y, w, h or y1, x1, y2, x2 "
                  "need converting)")
        if tr.visibility is not None:
            vis = _check_array(cid, "tracks.visibility", tr.visibility, (N, T), "f")
            if np.any((vis < 0) | (vis > 1) | ~np.isfinite(vis)):
                _fail(cid, "tracks.visibility", "values in [0, 1]", "values outside")

    def _validate_labels(self, T: int) -> None:
        cid, lab = self.clip_id, self.labels
        assert lab is not None
        stim = _check_array(cid, "labels.stimulus", lab.stimulus, (T,), "i")
        if stim.min() < 0 or stim.max() >= len(STIMULI):
            _fail(cid, "labels.stimulus", f"indices into {STIMULI}", f"{stim.tolist()}")
        if not isinstance(lab.goal, str) or lab.goal not in GOALS:
            _fail(cid, "labels.goal", f"one of {GOALS}", repr(lab.goal))
        if lab.cause is not None and (not isinstance(lab.cause, str) or lab.cause not in CAUSES):
            _fail(cid, "labels.cause", f"None or one of {CAUSES}", repr(lab.cause))
        if not _is_int(lab.key_frame):
            _fail(cid, "labels.key_frame", "an integer frame index", repr(lab.key_frame))
        lab.key_frame = int(lab.key_frame)
        if lab.key_frame < 0:
            lab.key_frame += T
        if not 0 <= lab.key_frame < T:
            _fail(cid, "labels.key_frame", f"a frame index in [0, {T})", str(lab.key_frame))
        known = set(self.tracks.track_ids.tolist())
        lab.risk_ids = _int_tuple(cid, "labels.risk_ids", lab.risk_ids)
        if len(set(lab.risk_ids)) != len(lab.risk_ids):
            _fail(cid, "labels.risk_ids", "each track id once", f"{list(lab.risk_ids)}",
                  "drop the repeats")
        if not isinstance(lab.risk_groups, list | tuple):
            _fail(cid, "labels.risk_groups", "a tuple of tuples of track ids",
                  type(lab.risk_groups).__name__)
        lab.risk_groups = tuple(_int_tuple(cid, "labels.risk_groups", g) for g in lab.risk_groups)
        if any(not g for g in lab.risk_groups):
            _fail(cid, "labels.risk_groups", "non-empty groups of track ids",
                  f"{[list(g) for g in lab.risk_groups]}")
        for name, ids in (("labels.risk_ids", lab.risk_ids),) + tuple(
            ("labels.risk_groups", g) for g in lab.risk_groups
        ):
            missing = sorted(set(ids) - known)
            if missing:
                _fail(cid, name, "ids of tracks in the clip", f"unknown ids {missing}")

    def _validate_features(self, T: int) -> None:
        cid, feat = self.clip_id, self.features
        assert feat is not None
        ego = _check_array(cid, "features.ego", feat.ego, (T, None), "f")
        D = ego.shape[1]
        if D < 1:
            _fail(cid, "features.ego", "a feature size D >= 1", f"shape {tuple(ego.shape)}")
        agent = _check_array(cid, "features.agent", feat.agent, (self.num_agents, T, D), "f")
        arrays = [("features.ego", ego), ("features.agent", agent)]
        if feat.context is not None:
            arrays.append(("features.context", _check_array(
                cid, "features.context", feat.context, (T, D), "f")))
        for name, arr in arrays:
            if not np.isfinite(arr).all():
                _fail(cid, name, "finite values", "NaN/inf", "re-extract the features")

    def _validate_images(self, T: int) -> None:
        cid = self.clip_id
        hw: tuple[int, int] | None = None
        if self.frames is not None:
            fr = _check_array(cid, "frames", self.frames, (T, None, None, 3), "u")
            if fr.dtype != np.uint8:
                _fail(cid, "frames", "dtype uint8", f"dtype {fr.dtype}")
            hw = (fr.shape[1], fr.shape[2])
        for name, kind in (("depth", "f"), ("instance", "i")):
            arr = getattr(self, name)
            if arr is None:
                continue
            shape = (T, *hw) if hw is not None else (T, None, None)
            arr = _check_array(cid, name, arr, shape, kind)
            hw = hw or (arr.shape[1], arr.shape[2])
            if name == "instance" and arr.size:
                lo, hi, n = int(arr.min()), int(arr.max()), self.tracks.num_agents
                if lo < 0 or hi > n:
                    _fail(cid, "instance", f"track row + 1 per pixel in [0, {n}] (0 = background; "
                          f"the clip has {n} tracks)", f"values in [{lo}, {hi}]",
                          "write the instance map after the tracks are final, or drop it")
            if name == "depth" and not np.isfinite(arr).all():
                t = int(np.argwhere(~np.isfinite(arr))[0][0])
                _fail(cid, "depth", "finite depth values", f"NaN/inf in frame {t}",
                      "fill holes with a far depth (the simulator writes 1000 m for the sky)")

    def without_tracks(self, track_ids: list[int] | tuple[int, ...]) -> Clip:
        """The same clip built without the given tracks (features and labels follow).

        Risk labels that name a removed track are dropped from the copy.
        """
        drop = set(int(i) for i in track_ids)
        keep = [n for n, tid in enumerate(self.tracks.track_ids.tolist()) if tid not in drop]
        feats = self.features
        if feats is not None:
            feats = Features(feats.agent[keep].copy(), feats.ego.copy(),
                             None if feats.context is None else feats.context.copy())
        labels = self.labels
        if labels is not None:
            labels = dataclasses.replace(
                labels,
                risk_ids=tuple(i for i in labels.risk_ids if i not in drop),
                risk_groups=tuple(g for g in labels.risk_groups if not set(g) & drop),
            )
        instance = self.instance
        if instance is not None:  # old row + 1 -> new row + 1; a removed track's pixels -> 0
            new_index = np.zeros(self.tracks.num_agents + 1, instance.dtype)
            new_index[np.asarray(keep, np.int64) + 1] = np.arange(1, len(keep) + 1)
            instance = new_index.take(instance)
        return dataclasses.replace(self, tracks=self.tracks.select(keep), features=feats,
                                   labels=labels, instance=instance)


# --------------------------------------------------------------------------- save / load
# (in raist.data.clipfile; imported here last, because that module builds Clip objects)

from raist.data.clipfile import CLIP_FORMAT_VERSION as CLIP_FORMAT_VERSION  # noqa: E402
from raist.data.clipfile import IMAGE_FIELDS as IMAGE_FIELDS  # noqa: E402
from raist.data.clipfile import load_clip as load_clip  # noqa: E402
from raist.data.clipfile import save_clip as save_clip  # noqa: E402
