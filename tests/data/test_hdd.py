from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from raist.data.hdd import (
    HDDFormatError,
    HDDLabelMap,
    HDDLayout,
    load_session,
    nearest_indices,
    read_can_signals,
    read_eaf,
    read_risk_list,
    read_risk_lists,
    read_split,
    read_timestamps,
)
from raist.data.vocab import GOALS, STIMULI

EAF = """<?xml version="1.0" encoding="UTF-8"?>
<ANNOTATION_DOCUMENT AUTHOR="" DATE="2017-02-27T10:17:00" FORMAT="2.7" VERSION="2.7">
  <HEADER MEDIA_FILE="" TIME_UNITS="milliseconds">
    <MEDIA_DESCRIPTOR MEDIA_URL="file:///s.mp4" MIME_TYPE="video/mp4" TIME_ORIGIN="{origin}"/>
  </HEADER>
  <TIME_ORDER>
    <TIME_SLOT TIME_SLOT_ID="ts1" TIME_VALUE="0"/>
    <TIME_SLOT TIME_SLOT_ID="ts2" TIME_VALUE="1000"/>
    <TIME_SLOT TIME_SLOT_ID="ts3" TIME_VALUE="1500"/>
    <TIME_SLOT TIME_SLOT_ID="ts4" TIME_VALUE="3000"/>
    <TIME_SLOT TIME_SLOT_ID="ts5" TIME_VALUE="3400"/>
  </TIME_ORDER>
  <TIER LINGUISTIC_TYPE_REF="default" TIER_ID="Operation_Goal-oriented">
    <ANNOTATION><ALIGNABLE_ANNOTATION ANNOTATION_ID="a1" TIME_SLOT_REF1="ts1" TIME_SLOT_REF2="ts2">
      <ANNOTATION_VALUE>left turn</ANNOTATION_VALUE></ALIGNABLE_ANNOTATION></ANNOTATION>
    <ANNOTATION><ALIGNABLE_ANNOTATION ANNOTATION_ID="a2" TIME_SLOT_REF1="ts4" TIME_SLOT_REF2="ts5">
      <ANNOTATION_VALUE>{goal2}</ANNOTATION_VALUE></ALIGNABLE_ANNOTATION></ANNOTATION>
  </TIER>
  <TIER LINGUISTIC_TYPE_REF="default" TIER_ID="Operation_Stimulus-driven">
    <ANNOTATION><ALIGNABLE_ANNOTATION ANNOTATION_ID="a3" TIME_SLOT_REF1="ts2" TIME_SLOT_REF2="ts4">
      <ANNOTATION_VALUE>Stop 4 congestion</ANNOTATION_VALUE></ALIGNABLE_ANNOTATION></ANNOTATION>
    <ANNOTATION><ALIGNABLE_ANNOTATION ANNOTATION_ID="a4" TIME_SLOT_REF1="ts4" TIME_SLOT_REF2="ts5">
      <ANNOTATION_VALUE>Avoid parked car</ANNOTATION_VALUE></ALIGNABLE_ANNOTATION></ANNOTATION>
  </TIER>
  <TIER LINGUISTIC_TYPE_REF="default" TIER_ID="Cause">
    <ANNOTATION><ALIGNABLE_ANNOTATION ANNOTATION_ID="a5" TIME_SLOT_REF1="ts2" TIME_SLOT_REF2="ts4">
      <ANNOTATION_VALUE>congestion</ANNOTATION_VALUE></ALIGNABLE_ANNOTATION></ANNOTATION>
    <ANNOTATION><ALIGNABLE_ANNOTATION ANNOTATION_ID="a6" TIME_SLOT_REF1="ts4" TIME_SLOT_REF2="ts5">
      <ANNOTATION_VALUE>Parked vehicle</ANNOTATION_VALUE></ALIGNABLE_ANNOTATION></ANNOTATION>
    <ANNOTATION><ALIGNABLE_ANNOTATION ANNOTATION_ID="a7" TIME_SLOT_REF1="ts1" TIME_SLOT_REF2="ts2">
      <ANNOTATION_VALUE>yellow light</ANNOTATION_VALUE></ALIGNABLE_ANNOTATION></ANNOTATION>
  </TIER>
  <TIER LINGUISTIC_TYPE_REF="default" TIER_ID="Attention"/>
</ANNOTATION_DOCUMENT>
"""

SESSION = "201702271017"


def _write_session(root: Path, *, origin: int = 0, goal2: str = "right lane change") -> None:
    cam = root / "camera" / SESSION
    cam.mkdir(parents=True)
    t0 = 1488219420.0
    fps = 10  # 36 frames = 3.6 s
    rows = ["frame,timestamp"] + [f"{i},{t0 + i / fps:.3f}" for i in range(36)]
    (cam / "timestamps.csv").write_text("\n".join(rows) + "\n")
    for i in range(36):
        (cam / f"{i:06d}.jpg").write_bytes(b"\xff\xd8\xff\xd9")
    (root / "can").mkdir()
    can = ["timestamp, speed, steer"] + [f"{t0 + k * 0.5:.3f}, {36.0 * k * 0.5:.2f}, 0"
                                         for k in range(7)]  # speed = 10 m/s^2 * t, to 3 s
    (root / "can" / f"{SESSION}.csv").write_text("\n".join(can) + "\n")
    (root / "eaf").mkdir()
    (root / "eaf" / f"{SESSION}.eaf").write_text(EAF.format(origin=origin, goal2=goal2))


def test_read_eaf_exact(tmp_path: Path) -> None:
    _write_session(tmp_path, origin=200)
    tiers = read_eaf(tmp_path / "eaf" / f"{SESSION}.eaf")
    assert sorted(tiers) == ["Attention", "Cause", "Operation_Goal-oriented",
                             "Operation_Stimulus-driven"]
    goal = tiers["Operation_Goal-oriented"]
    assert [(a.start, a.end, a.value) for a in goal] == [
        (0.2, 1.2, "left turn"), (3.2, 3.6, "right lane change")]
    assert tiers["Attention"] == []


def test_load_session_labels_speed_frames(tmp_path: Path) -> None:
    _write_session(tmp_path)
    s = load_session(tmp_path, SESSION)
    np.testing.assert_allclose(s.times, np.arange(11) / 3)  # 3.6 s -> ticks 0 .. 10/3
    assert [p.name for p in s.frame_paths[:4]] == ["000000.jpg", "000003.jpg", "000007.jpg",
                                                   "000010.jpg"]
    np.testing.assert_allclose(s.ego_speed[:10], 10 * s.times[:10], atol=1e-4)
    assert np.isnan(s.ego_speed[10])  # 3.33 s is past the last CAN row (3 s)
    go, stop, dev = (STIMULI.index(x) for x in ("go", "stop", "deviate"))
    # ticks: 0 .33 .67 1 1.33 1.67 2 2.33 2.67 3 3.33
    assert s.labels.stimulus.tolist() == [go, go, go, stop, stop, stop, stop, stop, stop, dev, dev]
    lt, rlc, cr = (GOALS.index(x) for x in ("left_turn", "right_lane_change", "cruising"))
    assert s.labels.goal.tolist() == [lt, lt, lt] + [cr] * 6 + [rlc, rlc]
    assert s.labels.cause == [None] * 3 + ["congestion"] * 6 + ["parked_vehicle"] * 2


def test_unknown_labels_are_errors_or_ignored(tmp_path: Path) -> None:
    _write_session(tmp_path, goal2="teleport")
    with pytest.raises(HDDFormatError, match="unknown goal-oriented label 'teleport'"):
        load_session(tmp_path, SESSION)
    extended = HDDLabelMap(goal_ignore=HDDLabelMap().goal_ignore | {"teleport"})
    s = load_session(tmp_path, SESSION, label_map=extended)
    assert s.labels.goal[-1] == GOALS.index("cruising")


def test_missing_files(tmp_path: Path) -> None:
    _write_session(tmp_path)
    (tmp_path / "can" / f"{SESSION}.csv").unlink()
    with pytest.raises(HDDFormatError, match="CAN file .* does not exist"):
        load_session(tmp_path, SESSION)
    with pytest.raises(HDDFormatError, match="timestamps file"):
        load_session(tmp_path, "nope")


def test_repeated_frame_numbers_are_refused(tmp_path: Path) -> None:
    _write_session(tmp_path)
    stamps = tmp_path / "camera" / SESSION / "timestamps.csv"
    lines = stamps.read_text().splitlines()
    lines[3] = "1," + lines[3].split(",")[1]  # frame 2's row now names frame 1 again
    stamps.write_text("\n".join(lines) + "\n")
    with pytest.raises(HDDFormatError, match=r"repeats frame numbers \(1\)"):
        load_session(tmp_path, SESSION)


@pytest.mark.parametrize("fps", [0, -3.0, float("nan"), float("inf"), True])
def test_load_session_refuses_a_rate_that_is_not_positive(tmp_path: Path, fps: float) -> None:
    _write_session(tmp_path)
    with pytest.raises(ValueError, match="fps must be a finite number"):
        load_session(tmp_path, SESSION, fps=fps)


def test_split(tmp_path: Path) -> None:
    (tmp_path / "splits").mkdir()
    (tmp_path / "splits" / "train.txt").write_text("\n".join(f"s{i}" for i in range(100)))
    (tmp_path / "splits" / "test.txt").write_text("\n".join(f"t{i}" for i in range(36)) + "\n")
    sp = read_split(tmp_path)
    assert len(sp["train"]) == 100 and sp["test"][:2] == ["t0", "t1"]
    (tmp_path / "splits" / "test.txt").write_text("t0\ns5\n")
    with pytest.raises(HDDFormatError, match="expected 36 sessions"):
        read_split(tmp_path)
    with pytest.raises(HDDFormatError, match="both"):
        read_split(tmp_path, HDDLayout(), strict=False)


def test_risk_lists_exact(tmp_path: Path) -> None:
    (tmp_path / "crossing_vehicle.txt").write_text(
        "201702271017 clip_0012 37 0.5 0.25 0.1 0.2\n\n# comment\n"
        "201704101354,clip_0003,120,0.75,0.5,0.5,1.0\n")
    (tmp_path / "parked_vehicle.txt").write_text("201706081335 c1 5 0.1 0.1 0.2 0.2\n")
    lists = read_risk_lists(tmp_path)
    assert sorted(lists) == ["crossing_vehicle", "parked_vehicle"]
    a, b = lists["crossing_vehicle"]
    assert (a.session, a.clip, a.frame, a.cause) == ("201702271017", "clip_0012", 37,
                                                     "crossing_vehicle")
    assert (a.cx, a.cy, a.w, a.h) == (0.5, 0.25, 0.1, 0.2)
    np.testing.assert_allclose(a.box_xyxy(1280, 720), [576, 108, 704, 252])
    np.testing.assert_allclose(b.box_xyxy(356, 200), [178, 0, 356, 200])
    bad = tmp_path / "bad" / "congestion.txt"
    bad.parent.mkdir()
    bad.write_text("s c 1 0.5 0.5 0.1\n")
    with pytest.raises(HDDFormatError, match=r"congestion.txt:1: expected"):
        read_risk_list(bad)
    (tmp_path / "bad" / "congestion.txt").write_text("s c 1 0.5 0.5 0.1 1.5\n")
    with pytest.raises(HDDFormatError, match="outside"):
        read_risk_list(bad)


def test_nearest_indices() -> None:
    assert nearest_indices(np.array([0.0, 0.1, 0.2, 0.3]), np.array([0.05, 0.16, 1.0])
                           ).tolist() == [0, 2, 3]


def test_can_yaw_rate_units_and_sign(tmp_path: Path) -> None:
    p = tmp_path / "can.csv"
    p.write_text("timestamp,speed,yaw_rate\n2.0,36,-90\n1.0,18,45\n")
    can = read_can_signals(p)
    np.testing.assert_allclose(can.time, [1.0, 2.0])  # sorted by time
    np.testing.assert_allclose(can.speed, [5.0, 10.0])
    assert can.yaw_rate is not None
    np.testing.assert_allclose(can.yaw_rate, [np.pi / 4, -np.pi / 2])
    right = read_can_signals(p, HDDLayout(yaw_rate_sign=-1.0, yaw_rate_unit="rad/s"))
    assert right.yaw_rate is not None
    np.testing.assert_allclose(right.yaw_rate, [-45.0, 90.0])
    assert read_can_signals(p, HDDLayout(yaw_rate_column="yaw")).yaw_rate is None
    with pytest.raises(HDDFormatError, match="yaw_rate_unit"):
        read_can_signals(p, HDDLayout(yaw_rate_unit="rpm"))
    p.write_text("timestamp,speed,yaw_rate\n1.0,18,nan\n")
    with pytest.raises(HDDFormatError, match="column 'yaw_rate' expected a finite number"):
        read_can_signals(p)


def test_load_session_reads_the_yaw_rate_at_the_ticks(tmp_path: Path) -> None:
    _write_session(tmp_path)
    assert load_session(tmp_path, SESSION).yaw_rate is None  # the fixture's CAN has none
    t0 = 1488219420.0
    (tmp_path / "can" / f"{SESSION}.csv").write_text("timestamp,speed,yaw_rate\n" + "".join(
        f"{t0 + k * 0.5:.3f},{36.0 * k * 0.5:.2f},{10.0 * k:.1f}\n" for k in range(7)))
    s = load_session(tmp_path, SESSION)
    assert s.yaw_rate is not None  # 20 deg/s per s, to 3 s
    np.testing.assert_allclose(s.yaw_rate[:10], np.radians(20.0 * s.times[:10]), atol=1e-6)
    assert np.isnan(s.yaw_rate[10])


def test_a_can_record_that_misses_every_frame_is_an_error(tmp_path: Path) -> None:
    _write_session(tmp_path)
    can = tmp_path / "can" / f"{SESSION}.csv"
    rows = can.read_text().splitlines()
    t0 = 1488219420.0  # the same record in milliseconds: no tick would get a speed
    can.write_text("\n".join([rows[0]] + [f"{(t0 + k * 0.5) * 1000:.0f}, {18.0 * k:.2f}, 0"
                                          for k in range(7)]) + "\n")
    with pytest.raises(HDDFormatError, match=r"\.csv: .*timestamp.* unix seconds"):
        load_session(tmp_path, SESSION)


def test_a_label_map_onto_unknown_names_is_refused(tmp_path: Path) -> None:
    from raist.data.hdd_settings import load_settings

    for obj, needle in (({"cause": {"congestion": "traffic_jam"}}, r"cause: .*traffic_jam"),
                        ({"goal": {"left turn": "turn_left"}}, r"goal: .*turn_left")):
        path = tmp_path / "settings.json"
        path.write_text(json.dumps(obj))
        with pytest.raises(HDDFormatError, match=rf"settings file .*HDDLabelMap\.{needle}"):
            load_settings(path)
    with pytest.raises(HDDFormatError, match="cause_ignore"):
        HDDLabelMap(cause={"congestion": "jam"})


def test_a_session_listed_twice_in_a_split_is_an_error(tmp_path: Path) -> None:
    (tmp_path / "splits").mkdir()
    train = [f"s{i}" for i in range(99)] + ["s7"]  # 100 lines, 99 sessions
    (tmp_path / "splits" / "train.txt").write_text("\n".join(train) + "\n")
    (tmp_path / "splits" / "test.txt").write_text("\n".join(f"t{i}" for i in range(36)) + "\n")
    with pytest.raises(HDDFormatError, match=r"train.txt: sessions listed more than once: "
                       r"\['s7'\]"):
        read_split(tmp_path)


def test_settings_refuse_nan_and_a_yaw_rate_sign_other_than_one(tmp_path: Path) -> None:
    from raist.data.hdd_settings import load_settings

    path = tmp_path / "settings.json"
    for text, needle in (('{"camera_forward_m": NaN}', r"'camera_forward_m' expected a finite"),
                         ('{"yaw_rate_sign": Infinity}', r"'yaw_rate_sign' expected a finite"),
                         ('{"yaw_rate_sign": 0}', r"'yaw_rate_sign' expected 1 .* or -1"),
                         ('{"yaw_rate_sign": NaN}', r"'yaw_rate_sign' expected a finite")):
        path.write_text(text)  # json.loads reads NaN and Infinity
        with pytest.raises(HDDFormatError, match=rf"settings file .*{needle}"):
            load_settings(path)
    path.write_text('{"yaw_rate_sign": -1, "camera_forward_m": 1.5}')
    layout, _ = load_settings(path)
    assert layout.yaw_rate_sign == -1.0 and layout.camera_forward_m == 1.5


def test_a_bad_can_cell_is_named_by_its_column_and_line(tmp_path: Path) -> None:
    p = tmp_path / "can.csv"
    p.write_text("timestamp,speed,yaw_rate\n1.0,10,0.5\n1.5,11,\n2.0,12,0.5\n")
    with pytest.raises(HDDFormatError, match=r"can\.csv:3: column 'yaw_rate' expected a number, "
                                             r"got ''"):
        read_can_signals(p)
    p.write_text("time,speed\n1.0,10\n")
    with pytest.raises(HDDFormatError, match=r"the header lacks \['timestamp'\]"):
        read_can_signals(p)


def test_files_saved_with_a_byte_order_mark_read_as_without(tmp_path: Path) -> None:
    from raist.data.hdd_settings import load_settings

    bom = b"\xef\xbb\xbf"
    (tmp_path / "can.csv").write_bytes(bom + b"timestamp,speed\n1.0,18\n")
    can = read_can_signals(tmp_path / "can.csv")
    assert can.time.tolist() == [1.0] and can.speed.tolist() == [5.0]
    (tmp_path / "timestamps.csv").write_bytes(bom + b"frame,timestamp\n3,1.0\n4,1.1\n")
    frames, times = read_timestamps(tmp_path / "timestamps.csv")
    assert frames.tolist() == [3, 4] and times.tolist() == [1.0, 1.1]
    (tmp_path / "splits").mkdir()
    (tmp_path / "splits" / "train.txt").write_bytes(bom + b"s0\ns1\n")
    (tmp_path / "splits" / "test.txt").write_bytes(bom + b"t0\n")
    layout = HDDLayout(num_train=2, num_test=1)
    assert read_split(tmp_path, layout) == {"train": ["s0", "s1"], "test": ["t0"]}
    (tmp_path / "parked_vehicle.txt").write_bytes(bom + b"201706081335 c1 5 0.1 0.1 0.2 0.2\n")
    assert [s.session for s in read_risk_list(tmp_path / "parked_vehicle.txt")] == [
        "201706081335"]
    (tmp_path / "settings.json").write_bytes(bom + b'{"num_test": 37}')
    assert load_settings(tmp_path / "settings.json")[0].num_test == 37
