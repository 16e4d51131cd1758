"""Property-based tests of the Clip validator, save_clip and load_clip.

Every case builds a clip from hypothesis-drawn fields (a valid clip, then a few fields replaced
by odd values), or damages the bytes of a clip file. The validator and the reader must accept the
input and round-trip it, or refuse it with ``ClipValidationError`` naming the field (or file).
"""

from __future__ import annotations

import dataclasses
import io
import json
import tempfile
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from raist.data.clip import (
    Clip,
    ClipValidationError,
    Features,
    Labels,
    Tracks,
    load_clip,
    save_clip,
)
from raist.data.vocab import CATEGORIES, CAUSES, GOALS, STIMULI
from tests.fuzzing import anything, damaged, json_values, odd_arrays, outcome

#: Fields of a clip, as paths into its parts; each may be replaced by an odd value.
FIELDS = (
    "clip_id", "intrinsics", "ego_speed", "meta", "frames", "depth", "instance", "tracks",
    "tracks.track_ids", "tracks.category", "tracks.boxes", "tracks.present", "tracks.position",
    "tracks.visibility", "labels", "labels.stimulus", "labels.goal", "labels.cause",
    "labels.risk_ids", "labels.risk_groups", "labels.key_frame", "features", "features.agent",
    "features.ego", "features.context",
)

#: Float fields where a NaN or inf must be refused: (field, where the track must be present).
NON_FINITE = ("intrinsics", "depth", "tracks.boxes", "tracks.position", "tracks.visibility",
              "features.agent", "features.ego", "features.context")


@st.composite
def clip_parts(draw: st.DrawFn) -> dict[str, Any]:
    """The fields of a valid clip, as a dict of paths (see FIELDS)."""
    N, T, D = draw(st.integers(0, 3)), draw(st.integers(1, 4)), draw(st.integers(1, 3))
    H, W = draw(st.integers(1, 3)), draw(st.integers(1, 3))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    present = rng.random((N, T)) < 0.7
    present[:, rng.integers(0, T)] = True
    position = rng.normal(0, 10, (N, T, 3)).astype(np.float32)
    position[~present] = np.nan  # absent frames may hold NaN
    x1 = rng.uniform(0, 100, (N, T))
    parts: dict[str, Any] = {
        "clip_id": draw(st.text(min_size=1, max_size=6)),
        "intrinsics": np.array([[50, 0, 2], [0, 50, 2], [0, 0, 1]], np.float32),
        "ego_speed": np.where(rng.random(T) < 0.2, np.nan, rng.uniform(0, 15, T)).astype(
            np.float32),
        "meta": draw(st.dictionaries(st.text(max_size=4), json_values, max_size=2)),
        "frames": rng.integers(0, 256, (T, H, W, 3), dtype=np.uint8) if draw(st.booleans())
        else None,
        "depth": rng.uniform(0.5, 1000, (T, H, W)).astype(np.float32) if draw(st.booleans())
        else None,
        "instance": rng.integers(0, N + 1, (T, H, W)).astype(np.int32) if draw(st.booleans())
        else None,
        "tracks.track_ids": rng.permutation(50)[:N].astype(np.int64),
        "tracks.category": rng.integers(0, len(CATEGORIES), N).astype(np.int64),
        "tracks.boxes": np.stack([x1, x1, x1 + 5, x1 + 9], -1).astype(np.float32),
        "tracks.present": present,
        "tracks.position": position,
        "tracks.visibility": rng.random((N, T)).astype(np.float32) if draw(st.booleans())
        else None,
        "labels": draw(st.booleans()),
        "labels.stimulus": rng.integers(0, len(STIMULI), T).astype(np.int64),
        "labels.goal": draw(st.sampled_from(GOALS)),
        "labels.cause": draw(st.sampled_from((None, *CAUSES))),
        "labels.risk_ids": tuple(range(draw(st.integers(0, 2)))),  # replaced below
        "labels.risk_groups": (),
        "labels.key_frame": draw(st.integers(-T, T - 1)),
        "features": draw(st.booleans()),
        "features.agent": rng.normal(size=(N, T, D)).astype(np.float32),
        "features.ego": rng.normal(size=(T, D)).astype(np.float32),
        "features.context": rng.normal(size=(T, D)).astype(np.float32) if draw(st.booleans())
        else None,
    }
    ids = parts["tracks.track_ids"]
    parts["labels.risk_ids"] = tuple(int(i) for i in ids[: len(parts["labels.risk_ids"])])
    if N >= 2 and draw(st.booleans()):
        parts["labels.risk_groups"] = ((int(ids[0]), int(ids[1])),)
    return parts


def build(parts: dict[str, Any]) -> Clip:
    """A Clip from its parts (a part that is not a dataclass is passed as it is)."""
    tracks = parts.get("tracks", Tracks(*(parts[f"tracks.{n}"] for n in (
        "track_ids", "category", "boxes", "present", "position", "visibility"))))
    labels = parts["labels"]
    if labels is True:
        labels = Labels(*(parts[f"labels.{n}"] for n in (
            "stimulus", "goal", "cause", "risk_ids", "risk_groups", "key_frame")))
    elif labels is False:
        labels = None
    features = parts["features"]
    if features is True:
        features = Features(parts["features.agent"], parts["features.ego"],
                            parts["features.context"])
    elif features is False:
        features = None
    return Clip(parts["clip_id"], parts["intrinsics"], tracks, parts["ego_speed"], labels,
                features, parts["frames"], parts["depth"], parts["instance"], parts["meta"])


def assert_round_trip(clip: Clip, back: Clip) -> None:
    """``back`` (loaded) equals ``clip`` (saved) in the stored dtypes."""
    def same(a: np.ndarray | None, b: np.ndarray | None, dtype: Any) -> None:
        assert (a is None) == (b is None)
        if a is not None:
            np.testing.assert_array_equal(b, np.asarray(a).astype(dtype))
            assert b.dtype == dtype

    assert back.clip_id == clip.clip_id
    same(clip.intrinsics, back.intrinsics, np.float32)
    same(clip.ego_speed, back.ego_speed, np.float32)
    for name, dtype in (("track_ids", np.int64), ("category", np.int64), ("boxes", np.float32),
                        ("present", bool), ("position", np.float32), ("visibility", np.float32)):
        same(getattr(clip.tracks, name), getattr(back.tracks, name), dtype)
    assert (clip.labels is None) == (back.labels is None)
    if clip.labels is not None:
        same(clip.labels.stimulus, back.labels.stimulus, np.int64)
        for name in ("goal", "cause", "risk_ids", "risk_groups", "key_frame"):
            assert getattr(back.labels, name) == getattr(clip.labels, name), name
    assert (clip.features is None) == (back.features is None)
    if clip.features is not None:
        for name in ("agent", "ego", "context"):
            same(getattr(clip.features, name), getattr(back.features, name), np.float32)
    same(clip.frames, back.frames, np.uint8)
    depth = clip.depth
    if depth is not None and np.abs(depth).max(initial=0) < 65504:
        depth = depth.astype(np.float16)
    same(depth, back.depth, np.float32)
    same(clip.instance, back.instance, np.int32)
    assert json.dumps(back.meta, sort_keys=True) == json.dumps(clip.meta, sort_keys=True)


_DIR = Path(tempfile.mkdtemp(prefix="raist-fuzz-clip-"))


def save_and_load(clip: Clip) -> Clip | None:
    path = _DIR / "clip.npz"
    if outcome(lambda: save_clip(clip, path) or True, ClipValidationError, r"field '") is None:
        assert not path.exists()  # nothing written
        return None
    back = load_clip(path)
    assert_round_trip(clip, back)
    path.unlink()
    return back


@given(parts=clip_parts(), data=st.data())
def test_odd_fields_are_refused_by_name_or_round_trip(parts: dict[str, Any],
                                                      data: st.DataObject) -> None:
    for name in data.draw(st.lists(st.sampled_from(FIELDS), max_size=3, unique=True)):
        parts[name] = data.draw(anything, label=name)
    clip = outcome(lambda: build(parts), ClipValidationError, r"field '|clip_id")
    if clip is not None:
        save_and_load(clip)


@given(parts=clip_parts(), name=st.sampled_from(NON_FINITE + ("ego_speed",)),
       value=st.sampled_from([np.nan, np.inf, -np.inf]), data=st.data())
def test_non_finite_numbers_are_refused_with_the_field_named(
        parts: dict[str, Any], name: str, value: float, data: st.DataObject) -> None:
    if name == "ego_speed" and np.isnan(value):
        value = np.inf  # NaN is "unknown" there
    if name.startswith("features"):
        parts["features"] = True
    if name == "features.context" and parts[name] is None:
        parts[name] = np.zeros_like(parts["features.ego"])
    if name in ("depth", "tracks.visibility") and parts[name] is None:
        shape = ((len(parts["ego_speed"]), 2, 2) if name == "depth"
                 else parts["tracks.present"].shape)
        parts[name] = np.full(shape, 0.5, np.float32)
        parts["frames"] = parts["instance"] = None
    array = np.array(parts[name], np.float32)
    if array.size == 0:
        return
    if name in ("tracks.boxes", "tracks.position"):  # where the track is present
        rows = np.argwhere(parts["tracks.present"])
        n, t = rows[data.draw(st.integers(0, len(rows) - 1))]
        array[n, t, data.draw(st.integers(0, array.shape[-1] - 1))] = value
    else:
        array.reshape(-1)[data.draw(st.integers(0, array.size - 1))] = value
    parts[name] = array
    with pytest.raises(ClipValidationError, match=rf"field '{name}'"):
        build(parts)


@pytest.fixture(scope="module")
def clip_file() -> tuple[Clip, bytes]:
    rng = np.random.default_rng(1)
    from tests.conftest import make_clip

    clip = make_clip("damaged", num_agents=2, num_frames=3, dim=4)
    clip = dataclasses.replace(clip, frames=rng.integers(0, 256, (3, 4, 5, 3), dtype=np.uint8),
                               depth=rng.uniform(1, 50, (3, 4, 5)).astype(np.float32),
                               instance=rng.integers(0, 3, (3, 4, 5)).astype(np.int32),
                               meta={"family": "grid"})
    path = _DIR / "original.npz"
    save_clip(clip, path)
    return load_clip(path), path.read_bytes()


@given(data=st.data())
def test_damaged_clip_files_are_refused_or_load_unchanged(clip_file: tuple[Clip, bytes],
                                                          data: st.DataObject) -> None:
    original, raw = clip_file
    path = _DIR / "damaged.npz"
    path.write_bytes(data.draw(damaged(raw)))
    back = outcome(lambda: load_clip(path), ClipValidationError, str(path))
    if back is not None:  # only bytes that do not matter were hit (e.g. a zip timestamp)
        assert_round_trip(original, back)


@given(data=st.data())
def test_odd_members_and_headers_are_refused_by_name_or_round_trip(
        clip_file: tuple[Clip, bytes], data: st.DataObject) -> None:
    original, raw = clip_file
    with zipfile.ZipFile(_DIR / "original.npz") as archive:
        members = {n.removesuffix(".npy"): archive.read(n) for n in archive.namelist()}
    arrays = {k: np.load(io.BytesIO(v)) for k, v in members.items()}
    header = json.loads(bytes(arrays.pop("meta")))
    for _ in range(data.draw(st.integers(1, 3))):
        what = data.draw(st.sampled_from(["drop", "replace", "header", "label", "add"]))
        if what == "drop" and arrays:
            arrays.pop(data.draw(st.sampled_from(sorted(arrays))))
        elif what == "replace" and arrays:
            arrays[data.draw(st.sampled_from(sorted(arrays)))] = data.draw(odd_arrays())
        elif what == "header":
            key = data.draw(st.sampled_from(["format_version", "clip_id", "meta", "labels"]))
            header[key] = data.draw(json_values)
        elif what == "label" and isinstance(header.get("labels"), dict) and header["labels"]:
            key = data.draw(st.sampled_from(sorted(header["labels"])))
            header["labels"][key] = data.draw(json_values)
        else:
            arrays[data.draw(st.text("abcxyz_", min_size=1, max_size=6))] = data.draw(odd_arrays())
    meta = json.dumps(header).encode() if data.draw(st.booleans()) else data.draw(st.binary())
    path = _DIR / "odd.npz"
    np.savez(path, meta=np.frombuffer(meta, np.uint8), **arrays)
    back = outcome(lambda: load_clip(path), ClipValidationError, rf"{path}|field '")
    if back is not None:
        save_and_load(back)
