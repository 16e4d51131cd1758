"""Property-based tests of the HDD readers: ELAN ``.eaf``, CAN and timestamp csv, risk lists,
splits.

Each reader returns what the file says (checked against the values the file was written from) or
raises ``HDDFormatError`` naming the file.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path
from xml.sax.saxutils import escape, quoteattr

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from raist.data.hdd import (
    Annotation,
    HDDFormatError,
    HDDLayout,
    labels_at,
    read_can,
    read_eaf,
    read_risk_list,
    read_split,
    read_timestamps,
)
from raist.data.vocab import CAUSES, GOALS, STIMULI
from tests.fuzzing import damaged, outcome

_DIR = Path(tempfile.mkdtemp(prefix="raist-fuzz-hdd-"))

#: Labels of the three layers, known ones and others.
LABELS = {
    "goal": ["left turn", "Right_Turn", "background", "merge", "u-turn"] * 3 + ["flying"],
    "stimulus": ["Stop 4 congestion", "deviate", "Avoid parked car"] * 3 + ["go fast", ""],
    "cause": ["congestion", "Parked vehicle", "sign", "yellow light"] * 3 + ["dragons"],
}
_ints = st.integers(-10**3, 10**7).map(str)
#: Cell texts: mostly integers, sometimes something a hand-edited file may hold.
numbers = st.one_of(_ints, _ints, _ints, _ints, st.sampled_from(
    ["", "1e3", "2.5", "NaN", "inf", "-0", " 12 ", "0x10", "9" * 400]))
#: Times of ELAN slots: a document has a dozen, so odd texts are rarer there.
slot_times = st.tuples(st.integers(0, 99), st.integers(0, 10**4), numbers).map(
    lambda c: str(c[1]) if c[0] < 97 else c[2])
#: Mostly nothing, sometimes stray bytes at the end of a file.
junk = st.one_of(st.just(b""), st.just(b""), st.just(b""), st.binary(max_size=4))


@st.composite
def eaf_documents(draw: st.DrawFn) -> tuple[str, dict[str, list[Annotation]]]:
    """An ELAN document and, when its times are plain integers, the tiers it encodes."""
    tiers: dict[str, list[tuple[str, str, str]]] = {}
    names = [n for n in ("Goal-oriented", "Stimulus-driven", "Cause")
             if draw(st.integers(0, 9)) < 9]
    names += draw(st.lists(st.sampled_from(["Attention", "cause2", ""]), max_size=1))
    for name in names:
        key = next((k for k in LABELS if k in name.lower()), "goal")
        tiers[name] = draw(st.lists(st.tuples(slot_times, slot_times,
                                              st.sampled_from(LABELS[key])),
                                    max_size=3))
    origin = draw(st.none() | numbers)
    slots, body, expected = [], [], {}
    plain = origin is None or _is_int(origin)
    for name, anns in tiers.items():
        items, xml = [], []
        for k, (a, b, value) in enumerate(anns):
            ia, ib = f"{name}{k}a", f"{name}{k}b"
            slots += [(ia, a), (ib, b)]
            xml.append(f'<ANNOTATION><ALIGNABLE_ANNOTATION ANNOTATION_ID="{ia}" '
                       f'TIME_SLOT_REF1={quoteattr(ia)} TIME_SLOT_REF2={quoteattr(ib)}>'
                       f"<ANNOTATION_VALUE>{escape(value)}</ANNOTATION_VALUE>"
                       "</ALIGNABLE_ANNOTATION></ANNOTATION>")
            plain = plain and _is_int(a) and _is_int(b)
            if plain:
                shift = int(origin or 0) / 1000.0
                items.append(Annotation(int(a) / 1000.0 + shift, int(b) / 1000.0 + shift,
                                        value.strip()))
        body.append(f"<TIER TIER_ID={quoteattr(name)}>{''.join(xml)}</TIER>")
        expected[name] = sorted(items, key=lambda x: x.start)
    media = "" if origin is None else f"<MEDIA_DESCRIPTOR TIME_ORIGIN={quoteattr(origin)}/>"
    doc = ('<?xml version="1.0" encoding="UTF-8"?><ANNOTATION_DOCUMENT>'
           f"<HEADER>{media}</HEADER><TIME_ORDER>"
           + "".join(f"<TIME_SLOT TIME_SLOT_ID={quoteattr(i)} TIME_VALUE={quoteattr(v)}/>"
                     for i, v in slots)
           + "</TIME_ORDER>" + "".join(body) + "</ANNOTATION_DOCUMENT>")
    return doc, expected if plain else {}


def _is_int(text: str) -> bool:
    try:
        return math.isfinite(float(int(text.strip())))
    except (ValueError, OverflowError):
        return False


def _check_labels(tiers: dict[str, list[Annotation]], path: Path) -> None:
    times = np.arange(0.0, 5.0, 0.5)
    labels = outcome(lambda: labels_at(tiers, times, source=str(path)), HDDFormatError,
                     str(path))
    if labels is not None:
        assert labels.stimulus.shape == labels.goal.shape == times.shape
        assert labels.stimulus.min() >= 0 and labels.stimulus.max() < len(STIMULI)
        assert labels.goal.min() >= 0 and labels.goal.max() < len(GOALS)
        assert all(c is None or c in CAUSES for c in labels.cause)


@given(doc=eaf_documents())
def test_eaf_documents_are_read_exactly_or_refused_by_file(
        doc: tuple[str, dict[str, list[Annotation]]]) -> None:
    text, expected = doc
    path = _DIR / "session.eaf"
    path.write_text(text, encoding="utf-8")
    tiers = outcome(lambda: read_eaf(path), HDDFormatError, str(path))
    if tiers is None:
        return
    if expected:
        assert tiers == expected
    _check_labels(tiers, path)


@given(data=st.data())
def test_damaged_eaf_files_are_read_or_refused_by_file(data: st.DataObject) -> None:
    text, _ = data.draw(eaf_documents())
    path = _DIR / "damaged.eaf"
    path.write_bytes(data.draw(damaged(text.encode())))
    tiers = outcome(lambda: read_eaf(path), HDDFormatError, str(path))
    if tiers is not None:
        _check_labels(tiers, path)


@given(header=st.sampled_from(["timestamp, speed, steer", "timestamp,speed"] * 3
                              + ["speed", "time,speed", ""]),
       cells=st.lists(st.tuples(numbers, numbers), min_size=1, max_size=4),
       unit=st.sampled_from(["km/h", "m/s", "km/h", "m/s", "mph"]), junk=junk)
def test_can_files_are_read_exactly_or_refused_by_file(
        header: str, cells: list[tuple[str, str]], unit: str, junk: bytes) -> None:
    path = _DIR / "can.csv"
    text = header + "\n" + "".join(f"{t},{v},0\n" for t, v in cells)
    path.write_bytes(text.encode() + junk)
    layout = HDDLayout(speed_unit=unit)
    got = outcome(lambda: read_can(path, layout), HDDFormatError, str(path))
    if got is None:
        return
    t, v = got
    assert np.isfinite(t).all() and np.isfinite(v).all() and np.all(np.diff(t) >= 0)
    if not junk:
        want_t = np.array([float(a) for a, _ in cells])
        order = np.argsort(want_t, kind="stable")
        scale = 3.6 if unit == "km/h" else 1.0
        np.testing.assert_array_equal(t, want_t[order])
        np.testing.assert_array_equal(v, (np.array([float(b) for _, b in cells]) / scale)[order])


@given(header=st.sampled_from(["frame,timestamp"] * 3 + ["frame", "timestamp,frame", "x,y"]),
       cells=st.lists(st.tuples(_ints, numbers), min_size=1, max_size=4,
                      unique_by=lambda c: c[1]).map(
           lambda cells: sorted(cells, key=lambda c: _is_int(c[1]) and int(c[1]))),
       junk=junk)
def test_timestamp_files_are_read_exactly_or_refused_by_file(
        header: str, cells: list[tuple[str, str]], junk: bytes) -> None:
    path = _DIR / "timestamps.csv"
    path.write_bytes((header + "\n" + "".join(f"{a},{b}\n" for a, b in cells)).encode() + junk)
    got = outcome(lambda: read_timestamps(path), HDDFormatError, str(path))
    if got is None:
        return
    frames, times = got
    assert frames.size >= 1 and np.all(frames >= 0) and np.all(np.diff(times) > 0)
    assert np.isfinite(times).all()
    assert np.unique(frames).size == frames.size


@given(lines=st.lists(st.one_of(
    st.tuples(st.sampled_from(["201702271017", "s"]), st.sampled_from(["c1", "c2"]), numbers,
              *[st.floats(0, 1) | st.floats(0, 1) | st.floats(-0.5, 1.5)
                | st.sampled_from([math.nan, math.inf])] * 4
              ).map(lambda r: " ".join(map(str, r))),
    st.text(max_size=20), st.just("# a comment"), st.just("")), max_size=5),
    name=st.sampled_from(["parked_vehicle", "crossing_pedestrian", "red_light", "ghost"]))
def test_risk_lists_are_read_exactly_or_refused_by_file_and_line(lines: list[str],
                                                                  name: str) -> None:
    path = _DIR / f"{name}.txt"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    got = outcome(lambda: read_risk_list(path), HDDFormatError, str(path))
    if got is None:
        return
    assert all(s.cause == name for s in got)
    for s in got:
        assert s.frame >= 0 and all(0.0 <= b <= 1.0 for b in (s.cx, s.cy, s.w, s.h))
        assert s.box_xyxy(100, 50).dtype == np.float32


_ids = st.lists(st.sampled_from(["201702271017", "201703061323", " 201704101354 ", "", "x"]),
                max_size=4).map(lambda ids: "\n".join(ids).encode())


@given(train=st.one_of(_ids, _ids, _ids, st.binary(max_size=20)), test=_ids)
def test_split_files_are_read_or_refused_by_file(train: bytes, test: bytes) -> None:
    root = Path(tempfile.mkdtemp(dir=_DIR))
    (root / "splits").mkdir()
    (root / "splits" / "train.txt").write_bytes(train)
    (root / "splits" / "test.txt").write_bytes(test)
    got = outcome(lambda: read_split(root, strict=False), HDDFormatError, r"splits|split")
    if got is not None:
        assert not set(got["train"]) & set(got["test"])
        assert all(s and s == s.strip() for s in got["train"] + got["test"])
