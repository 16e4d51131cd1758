import dataclasses
import json

import numpy as np
import pytest

from raist.data.clip import (
    Clip,
    ClipValidationError,
    Features,
    Labels,
    Tracks,
    load_clip,
    save_clip,
)
from tests.conftest import make_clip


def test_key_frame_defaults_to_last(clip):
    assert clip.key_frame == clip.num_frames - 1
    assert clip.labels.is_stop


@pytest.mark.parametrize(
    ("field", "value", "needle"),
    [
        ("boxes", np.zeros((3, 4, 4), np.float32), "tracks.boxes"),
        ("position", np.zeros((3, 5, 2), np.float32), "tracks.position"),
        ("present", np.ones((3, 5), np.float32), "bool dtype"),
        ("category", np.array([0, 1, 9]), "tracks.category"),
        ("track_ids", np.array([1, 1, 2]), "unique"),
        ("track_ids", np.array([-1, 1, 2]), r"ids >= 0 .*got \[-1\]"),
    ],
)
def test_bad_track_fields_name_the_field(clip, field, value, needle):
    tracks = dataclasses.replace(clip.tracks, **{field: value})
    with pytest.raises(ClipValidationError, match=needle):
        dataclasses.replace(clip, tracks=tracks)


def test_nan_position_where_present_is_rejected_with_track_and_frame(clip):
    pos = clip.tracks.position.copy()
    pos[1, 0, 2] = np.nan
    with pytest.raises(ClipValidationError, match=r"track id 11 at frame 0"):
        dataclasses.replace(clip, tracks=dataclasses.replace(clip.tracks, position=pos))


def test_nan_position_where_absent_is_allowed(clip):
    pos = clip.tracks.position.copy()
    present = clip.tracks.present.copy()
    present[1, 3] = False
    pos[1, 3] = np.nan
    dataclasses.replace(clip, tracks=dataclasses.replace(clip.tracks, position=pos,
                                                         present=present))


def test_reversed_box_where_present_is_rejected_and_allowed_where_absent(clip):
    boxes, present = clip.tracks.boxes.copy(), clip.tracks.present.copy()
    boxes[1, 2] = boxes[1, 2, [2, 1, 0, 3]]  # x1 and x2 swapped: ROIAlign would read nothing
    with pytest.raises(ClipValidationError, match=r"x1 <= x2 .*track id 11 at frame 2"):
        dataclasses.replace(clip, tracks=dataclasses.replace(clip.tracks, boxes=boxes))
    present[1, 2] = False
    dataclasses.replace(clip, tracks=dataclasses.replace(clip.tracks, boxes=boxes,
                                                         present=present))


def test_intrinsics_must_be_a_camera_matrix(clip):
    K = clip.intrinsics
    with pytest.raises(ClipValidationError, match=r"'intrinsics' .*last row \[0, 0, 1\]"):
        dataclasses.replace(clip, intrinsics=np.ascontiguousarray(K.T))  # cx, cy in the last row
    dataclasses.replace(clip, intrinsics=K * np.float32(1.0))


def test_track_never_present_is_rejected(clip):
    present = clip.tracks.present.copy()
    present[2] = False
    with pytest.raises(ClipValidationError, match="never present"):
        dataclasses.replace(clip, tracks=dataclasses.replace(clip.tracks, present=present))


def test_labels_and_features_are_checked(clip):
    with pytest.raises(ClipValidationError, match="labels.goal"):
        dataclasses.replace(clip, labels=dataclasses.replace(clip.labels, goal="flying"))
    with pytest.raises(ClipValidationError, match="unknown ids"):
        dataclasses.replace(clip, labels=dataclasses.replace(clip.labels, risk_ids=(99,)))
    feats = Features(clip.features.agent[:, :, :4], clip.features.ego)
    with pytest.raises(ClipValidationError, match="features.agent"):
        dataclasses.replace(clip, features=feats)
    bad = clip.features.ego.copy()
    bad[0, 0] = np.inf
    with pytest.raises(ClipValidationError, match="features.ego"):
        dataclasses.replace(clip, features=Features(clip.features.agent, bad))


def test_a_risk_id_given_twice_is_rejected(clip):
    # a repeat would make two counterfactual removals of one track, both with one clip id
    with pytest.raises(ClipValidationError, match=r"labels.risk_ids' expected each track id "
                                                  r"once, got \[10, 11, 10\]; drop the repeats"):
        dataclasses.replace(clip, labels=dataclasses.replace(clip.labels, risk_ids=(10, 11, 10)))
    dataclasses.replace(clip, labels=dataclasses.replace(clip.labels, risk_ids=(10, 11)))


def test_frames_must_be_uint8_rgb(clip):
    with pytest.raises(ClipValidationError, match="frames"):
        dataclasses.replace(clip, frames=np.zeros((5, 8, 8, 3), np.float32))
    with pytest.raises(ClipValidationError, match="depth"):
        dataclasses.replace(clip, frames=np.zeros((5, 8, 8, 3), np.uint8),
                            depth=np.zeros((5, 8, 9), np.float32))


def test_clip_without_agents_is_valid():
    T = 4
    c = Clip("empty", np.eye(3, dtype=np.float32), Tracks.empty(T), np.zeros(T, np.float32))
    assert c.num_agents == 0


def test_without_tracks_drops_rows_features_and_risk_labels(clip):
    c = clip.without_tracks([10])
    assert c.tracks.track_ids.tolist() == [11, 12]
    np.testing.assert_array_equal(c.features.agent, clip.features.agent[1:])
    assert c.labels.risk_ids == ()
    assert clip.labels.risk_ids == (10,)  # the original is untouched


def test_instance_values_must_name_a_track_row(clip):
    inst = np.zeros((5, 4, 6), np.int32)
    inst[0, 0, 0] = 3  # the clip has 3 tracks: rows 1..3 and 0 for the background
    dataclasses.replace(clip, instance=inst)
    inst[0, 0, 0] = 4
    with pytest.raises(ClipValidationError, match=r"'instance'.*in \[0, 3\].*values in \[0, 4\]"):
        dataclasses.replace(clip, instance=inst)
    inst[0, 0, 0] = -1
    with pytest.raises(ClipValidationError, match="instance"):
        dataclasses.replace(clip, instance=inst)


def test_without_tracks_renumbers_the_instance_map(clip):
    inst = np.array([[[0, 1, 2, 3]]] * 5, np.int32)  # one pixel per track row (ids 10, 11, 12)
    c = dataclasses.replace(clip, instance=inst).without_tracks([11])
    assert c.tracks.track_ids.tolist() == [10, 12]
    assert c.instance[0, 0].tolist() == [0, 1, 0, 2]  # 11's pixel is background, 12 is row 2
    assert inst[0, 0].tolist() == [0, 1, 2, 3]  # the original is untouched


def test_save_load_round_trip(tmp_path, clip):
    frames = np.random.default_rng(0).integers(0, 255, (5, 6, 7, 3), dtype=np.uint8)
    clip = dataclasses.replace(clip, frames=frames, meta={"family": "grid", "evidence": [1.5]})
    path = tmp_path / "c.npz"
    save_clip(clip, path)
    back = load_clip(path)
    for name in ("track_ids", "category", "boxes", "present", "position", "visibility"):
        np.testing.assert_array_equal(getattr(back.tracks, name), getattr(clip.tracks, name))
    np.testing.assert_array_equal(back.features.context, clip.features.context)
    np.testing.assert_array_equal(back.frames, frames)
    np.testing.assert_array_equal(back.labels.stimulus, clip.labels.stimulus)
    for name in ("goal", "cause", "risk_ids", "risk_groups", "key_frame"):
        assert getattr(back.labels, name) == getattr(clip.labels, name)
    assert back.meta == clip.meta
    assert load_clip(path, images=False).frames is None
    only = load_clip(path, images=("frames",))
    np.testing.assert_array_equal(only.frames, frames)
    assert only.depth is None and only.instance is None
    with pytest.raises(ValueError, match="unknown fields"):
        load_clip(path, images=("rgb",))
    # readable without raist
    raw = np.load(path)
    assert json.loads(bytes(raw["meta"]))["clip_id"] == "c0"


def test_images_may_name_one_field(tmp_path, clip):
    clip = dataclasses.replace(clip, frames=np.zeros((5, 4, 6, 3), np.uint8),
                               depth=np.ones((5, 4, 6), np.float32))
    save_clip(clip, tmp_path / "c.npz")
    back = load_clip(tmp_path / "c.npz", images="frames")
    assert back.frames is not None and back.depth is None
    with pytest.raises(ValueError, match=r"unknown fields \['rgb'\]"):
        load_clip(tmp_path / "c.npz", images="rgb")


def test_load_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_clip(tmp_path / "nope.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ClipValidationError, match="not a raist clip file"):
        load_clip(bad)


def test_a_stored_clip_failing_validation_names_the_file(tmp_path, clip):
    path = tmp_path / "c.npz"
    save_clip(clip, path)
    with np.load(path) as raw:
        arrays = {k: raw[k] for k in raw.files}
    header = json.loads(bytes(arrays["meta"]))
    header["clip_id"] = ""
    arrays["meta"] = np.frombuffer(json.dumps(header).encode(), np.uint8)
    np.savez(path, **arrays)
    with pytest.raises(ClipValidationError, match=r"c\.npz: clip_id must be a non-empty string"):
        load_clip(path)


def test_save_is_atomic_on_failure(tmp_path, clip):
    path = tmp_path / "c.npz"
    save_clip(clip, path)
    before = path.read_bytes()
    broken = make_clip()
    broken.meta = {"x": object()}  # not JSON-serialisable
    with pytest.raises(ClipValidationError, match="field 'meta.x' expected JSON values"):
        save_clip(broken, path)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["c.npz"]


def test_labels_default_key_frame_negative_index():
    T = 3
    tracks = Tracks(np.array([1]), np.array([2]), np.zeros((1, T, 4), np.float32),
                    np.ones((1, T), bool), np.zeros((1, T, 3), np.float32))
    lab = Labels(np.array([0, 1, 0]), key_frame=-2)
    c = Clip("k", np.eye(3, dtype=np.float32), tracks, np.zeros(T, np.float32), lab)
    assert c.key_frame == 1 and c.labels.is_stop
