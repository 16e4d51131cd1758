"""One clip as one ``.npz`` file: ``save_clip`` and ``load_clip`` (also in ``raist.data.clip``).

The file is a zip of ``.npy`` members, readable with plain ``numpy.load``. Writing is atomic
(``raist.io.atomic_write``) and deterministic: the same clip gives the same bytes (members in a
fixed order, zip timestamps fixed at 1980-01-01), so a resumed ``raist simulate`` rewrites a clip
byte for byte. Reading checks every member and every header field before building the ``Clip``;
a truncated or damaged file, or one of another layout, raises ``ClipValidationError`` naming the
file and the part that is wrong.
"""

from __future__ import annotations

import io
import json
import math
import os
import zipfile
from collections.abc import Collection
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

import numpy as np

from raist.data.npz import write_npz
from raist.io import atomic_write

if TYPE_CHECKING:
    from raist.data.clip import Clip, Labels

#: Version of the single-clip ``.npz`` layout written by ``save_clip``.
CLIP_FORMAT_VERSION = 1

#: Largest finite float16 value: depth is stored as float16 only when it stays below.
_FLOAT16_MAX = 65504.0

#: The image fields of a clip file (read by ``load_clip`` only when asked for).
IMAGE_FIELDS: tuple[str, ...] = ("frames", "depth", "instance")

#: Members every clip file has.
_REQUIRED = ("meta", "intrinsics", "ego_speed", "track_ids", "category", "boxes", "present",
             "position")


def _float32(clip_id: str, name: str, value: np.ndarray) -> np.ndarray:
    """``value`` as float32, refusing finite values that float32 cannot hold."""
    from raist.data.clip import ClipValidationError

    out = np.asarray(value).astype(np.float32)
    lost = np.isfinite(value) & ~np.isfinite(out)
    if lost.any():
        raise ClipValidationError(
            f"clip {clip_id!r}: field {name!r} expected values within float32 range "
            f"(|x| < 3.4e38), got {np.asarray(value)[lost].ravel()[0]!r}; rescale the values")
    return out


def _not_json(value: Any, where: str) -> tuple[str, str] | None:
    """(path, what) of the first part of ``value`` that JSON does not round-trip, or None."""
    if value is None or isinstance(value, bool | int | float | str):
        return None
    if isinstance(value, list | tuple):
        for k, item in enumerate(value):
            bad = _not_json(item, f"{where}[{k}]")
            if bad:
                return bad
        return None
    if isinstance(value, dict):
        for key, item in value.items():
            if not isinstance(key, str):
                return where, f"the key {key!r} of type {type(key).__name__}"
            bad = _not_json(item, f"{where}.{key}")
            if bad:
                return bad
        return None
    return where, f"a {type(value).__name__}"


def save_clip(
    clip: Clip,
    path: str | os.PathLike[str],
    *,
    include_images: bool = True,
    compress: bool = True,
) -> None:
    """Write one clip to ``path`` (``.npz``, readable with plain ``numpy.load``) atomically.

    Keys: ``intrinsics``, ``ego_speed``, ``track_ids``, ``category``, ``boxes``, ``present``,
    ``position``, ``visibility`` (optional), ``stimulus`` (optional), ``feat_agent``, ``feat_ego``,
    ``feat_context`` (optional), ``frames``, ``depth``, ``instance`` (optional), and ``meta``: a
    UTF-8 JSON string with ``format_version``, ``clip_id``, the scalar labels and ``meta``.

    With ``compress`` (default) members are deflated by ISA-L at level 1 (``raist.data.npz``;
    rendered frames shrink about 6.8x), ``depth`` is stored as float16 when it stays below 65504
    and ``instance`` as uint8 or uint16, the narrowest that holds it; ``load_clip`` returns them
    as float32 / int32 again.

    Raises:
        ClipValidationError: ``meta`` is not JSON-serialisable, or a float field holds values
            beyond float32 range. Nothing is written then.
    """
    from raist.data.clip import ClipValidationError

    cid, tr = clip.clip_id, clip.tracks
    arrays: dict[str, np.ndarray] = {
        "intrinsics": _float32(cid, "intrinsics", clip.intrinsics),
        "ego_speed": _float32(cid, "ego_speed", clip.ego_speed),
        "track_ids": tr.track_ids.astype(np.int64),
        "category": tr.category.astype(np.int64),
        "boxes": _float32(cid, "tracks.boxes", tr.boxes),
        "present": tr.present.astype(bool),
        "position": _float32(cid, "tracks.position", tr.position),
    }
    if tr.visibility is not None:
        arrays["visibility"] = _float32(cid, "tracks.visibility", tr.visibility)
    header: dict[str, Any] = {
        "format_version": CLIP_FORMAT_VERSION,
        "clip_id": cid,
        "meta": clip.meta,
        "labels": None,
    }
    if clip.labels is not None:
        lab = clip.labels
        arrays["stimulus"] = lab.stimulus.astype(np.int64)
        header["labels"] = {
            "goal": lab.goal,
            "cause": lab.cause,
            "risk_ids": list(lab.risk_ids),
            "risk_groups": [list(g) for g in lab.risk_groups],
            "key_frame": lab.key_frame,
        }
    if clip.features is not None:
        arrays["feat_agent"] = _float32(cid, "features.agent", clip.features.agent)
        arrays["feat_ego"] = _float32(cid, "features.ego", clip.features.ego)
        if clip.features.context is not None:
            arrays["feat_context"] = _float32(cid, "features.context", clip.features.context)
    if include_images:
        for name in IMAGE_FIELDS:
            value = getattr(clip, name)
            if value is not None:
                arrays[name] = np.asarray(value)
        if clip.depth is not None:
            depth = np.asarray(clip.depth)
            small = depth.size == 0 or float(np.abs(depth).max()) < _FLOAT16_MAX
            arrays["depth"] = (depth.astype(np.float16) if compress and small
                               else _float32(cid, "depth", depth))
        if compress and clip.instance is not None:
            arrays["instance"] = _narrow_instance(np.asarray(clip.instance))
    bad = _not_json(clip.meta, "meta")
    if bad:
        raise ClipValidationError(
            f"clip {cid!r}: field {bad[0]!r} expected JSON values (None, bool, int, float, str, "
            f"lists, dicts with string keys), got {bad[1]}; convert numpy values with .tolist() "
            "or float()")
    text = json.dumps(header)
    arrays["meta"] = np.frombuffer(text.encode("utf-8"), dtype=np.uint8)
    with atomic_write(path) as handle:  # members in order, time stamps 1980-01-01 00:00
        write_npz(handle, arrays, compress=compress)


def _narrow_instance(inst: np.ndarray) -> np.ndarray:
    """``inst`` as uint8 or uint16 when its values fit, else as it is."""
    if inst.size == 0:
        return inst.astype(np.uint8)
    lo, hi = int(inst.min()), int(inst.max())
    if lo < 0 or hi >= 2**16:
        return inst
    return inst.astype(np.uint8 if hi < 2**8 else np.uint16)


def _read_array(raw: bytes) -> np.ndarray:
    """The array of one ``.npy`` member, after checking that its header fits its bytes."""
    buf = io.BytesIO(raw)
    version = np.lib.format.read_magic(buf)
    if version == (1, 0):
        shape, fortran, dtype = np.lib.format.read_array_header_1_0(buf)
    else:
        shape, fortran, dtype = np.lib.format.read_array_header_2_0(buf)
    if dtype.hasobject:
        raise ValueError(f"an array of Python objects ({dtype}); clip files hold numbers only")
    count = math.prod(shape)
    if count * dtype.itemsize > len(raw) - buf.tell():
        raise ValueError(f"its header declares {count * dtype.itemsize} bytes of {dtype} "
                         f"{shape}, the member holds {len(raw) - buf.tell()}")
    flat = np.frombuffer(raw, dtype=dtype, count=count, offset=buf.tell())
    return flat.reshape(shape, order="F" if fortran else "C").copy()


def _read_members(p: Path, images: frozenset[str]) -> dict[str, np.ndarray]:
    """Every ``.npy`` member of the ``.npz`` at ``p`` (of the image members, those in ``images``).

    Each member is read whole, which checks its zip CRC, so a truncated or bit-flipped file
    fails here rather than later.
    """
    from raist.data.clip import ClipValidationError

    with p.open("rb") as handle:
        magic = handle.read(4)
    if magic[:2] != b"PK":
        raise ClipValidationError(
            f"{p} is not a raist clip file (it starts with {magic!r}, not the zip signature "
            "b'PK' of an .npz); re-create it with save_clip or `raist simulate`")
    arrays: dict[str, np.ndarray] = {}
    try:
        with zipfile.ZipFile(p) as archive:
            for info in archive.infolist():
                name = info.filename.removesuffix(".npy")
                if name == info.filename:
                    raise ValueError(f"member {info.filename!r} is not an .npy array")
                if name in images or name not in IMAGE_FIELDS:
                    arrays[name] = _read_array(archive.read(info))
    except Exception as err:  # zipfile, zlib and numpy raise many types for damaged files
        first = str(err).splitlines()[0] if str(err) else ""
        raise ClipValidationError(
            f"{p} is not a raist clip file or is damaged ({type(err).__name__}: {first:.200}); "
            "it is truncated, corrupt or of another kind: re-create it with save_clip (in a "
            "simulated dataset: delete the file and its manifest line, then rerun `raist "
            "simulate` with the same settings to remake it)"
        ) from err
    return arrays


def _bad(p: Path, name: str, expected: str, got: Any) -> NoReturn:
    from raist.data.clip import ClipValidationError

    raise ClipValidationError(f"{p}: field {name!r} expected {expected}, got {got!r:.120}; "
                              "the file is damaged or was not written by save_clip")


def _int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _header(p: Path, arrays: dict[str, np.ndarray]) -> dict[str, Any]:
    """The JSON header of a clip file, its fields type-checked."""
    meta = arrays["meta"]
    if meta.dtype != np.uint8 or meta.ndim != 1:
        _bad(p, "meta", "a uint8 [*] array of UTF-8 JSON", f"shape {meta.shape} {meta.dtype}")
    try:
        header = json.loads(meta.tobytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as err:
        _bad(p, "meta", "UTF-8 JSON", f"{type(err).__name__}: {err}")
    if not isinstance(header, dict):
        _bad(p, "meta", "a JSON object", type(header).__name__)
    if header.get("format_version") != CLIP_FORMAT_VERSION:
        from raist.data.clip import ClipValidationError

        raise ClipValidationError(
            f"{p}: clip format version {header.get('format_version')!r} is not supported "
            f"(this raist reads version {CLIP_FORMAT_VERSION}); re-create the clip with this "
            "raist")
    if not isinstance(header.get("clip_id"), str):
        _bad(p, "clip_id", "a string", header.get("clip_id"))
    if not isinstance(header.get("meta"), dict | None):
        _bad(p, "meta.meta", "a JSON object or null", header.get("meta"))
    return header


def _labels(p: Path, header: dict[str, Any], arrays: dict[str, np.ndarray]) -> Labels | None:
    """The labels of a clip file (None without), their header fields type-checked."""
    from raist.data.clip import Labels

    lab = header.get("labels")
    if lab is None:
        return None
    if not isinstance(lab, dict):
        _bad(p, "labels", "a JSON object or null", lab)
    for name in ("goal", "cause", "risk_ids", "risk_groups", "key_frame"):
        if name not in lab:
            _bad(p, f"labels.{name}", "a value (required field)", "nothing")
    if "stimulus" not in arrays:
        _bad(p, "stimulus", "a member beside labelled clips' header", "nothing")
    ids, groups = lab["risk_ids"], lab["risk_groups"]
    if not isinstance(ids, list) or not all(_int(i) for i in ids):
        _bad(p, "labels.risk_ids", "a list of integer track ids", ids)
    if not isinstance(groups, list) or not all(
            isinstance(g, list) and all(_int(i) for i in g) for g in groups):
        _bad(p, "labels.risk_groups", "a list of lists of integer track ids", groups)
    if not _int(lab["key_frame"]):
        _bad(p, "labels.key_frame", "an integer frame index", lab["key_frame"])
    return Labels(stimulus=arrays["stimulus"], goal=lab["goal"], cause=lab["cause"],
                  risk_ids=tuple(ids), risk_groups=tuple(tuple(g) for g in groups),
                  key_frame=int(lab["key_frame"]))


def _image(arrays: dict[str, np.ndarray], name: str) -> np.ndarray | None:
    """An image member in the contract's dtype (float32 depth, int32 instance) where it fits."""
    value = arrays.get(name)
    if value is None:
        return None
    if name == "depth" and value.dtype.kind == "f":
        return value.astype(np.float32, copy=False)
    if name == "instance" and value.dtype.kind in "iu" and (
            value.size == 0 or (int(value.min()) >= -(2**31) and int(value.max()) < 2**31)):
        return value.astype(np.int32, copy=False)
    return value  # left as stored: the validator names the field


def load_clip(path: str | os.PathLike[str], *, images: bool | Collection[str] = True) -> Clip:
    """Read a clip written by ``save_clip``.

    ``images``: True reads every image field (``IMAGE_FIELDS``), False none, or a collection of
    the names to read (e.g. ``("frames",)`` or ``"frames"``: the other image members are not
    decompressed).

    Raises:
        FileNotFoundError: when ``path`` does not exist.
        ClipValidationError: when the file is truncated, damaged, not a clip file, of another
            format version, or holds invalid fields (each named).
    """
    from raist.data.clip import Clip, ClipValidationError, Features, Tracks

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"clip file {p} does not exist")
    if isinstance(images, str):  # one field's name, not its letters
        images = (images,)
    wanted = frozenset(IMAGE_FIELDS if images is True else () if images is False else images)
    unknown = wanted - set(IMAGE_FIELDS)
    if unknown:
        raise ValueError(f"load_clip: images names unknown fields {sorted(unknown)}; choose "
                         f"among {IMAGE_FIELDS}")
    arrays = _read_members(p, wanted)
    missing = [name for name in _REQUIRED if name not in arrays]
    if missing:
        _bad(p, missing[0], "a member of every clip file", f"nothing (missing {missing})")
    header = _header(p, arrays)
    labels = _labels(p, header, arrays)
    features = None
    if "feat_ego" in arrays or "feat_agent" in arrays:
        if "feat_ego" not in arrays or "feat_agent" not in arrays:
            _bad(p, "feat_agent", "feat_agent and feat_ego together", sorted(arrays))
        features = Features(arrays["feat_agent"], arrays["feat_ego"], arrays.get("feat_context"))
    tracks = Tracks(track_ids=arrays["track_ids"], category=arrays["category"],
                    boxes=arrays["boxes"], present=arrays["present"],
                    position=arrays["position"], visibility=arrays.get("visibility"))
    try:
        return Clip(clip_id=header["clip_id"], intrinsics=arrays["intrinsics"], tracks=tracks,
                    ego_speed=arrays["ego_speed"], labels=labels, features=features,
                    frames=arrays.get("frames"), depth=_image(arrays, "depth"),
                    instance=_image(arrays, "instance"),
                    meta=header.get("meta") or {})
    except ClipValidationError as err:  # name the file: the field alone does not say which
        raise ClipValidationError(f"{p}: {err}") from err
