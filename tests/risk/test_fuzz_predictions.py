"""Property-based tests of the prediction JSON-lines reader.

Lines are valid records with fields dropped or replaced by odd JSON values, NaN tokens, garbage
bytes or torn lines. ``read_predictions`` must return records that write back and read the same,
or raise ``PredictionFormatError`` naming ``file:line`` (and the field, for a bad field).
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path
from typing import Any

from hypothesis import given
from hypothesis import strategies as st

from raist.risk.predictions import (
    PredictionFormatError,
    RiskGroup,
    RiskPrediction,
    read_predictions,
    write_predictions,
)
from tests.fuzzing import json_values, outcome

_DIR = Path(tempfile.mkdtemp(prefix="raist-fuzz-pred-"))

finite = st.floats(-1e6, 1e6, allow_nan=False)
ids = st.integers(-5, 2**40)


@st.composite
def records(draw: st.DrawFn) -> RiskPrediction:
    """A valid record."""
    x1, y1 = draw(finite), draw(finite)
    scores = draw(st.dictionaries(ids, finite, max_size=3))
    named = st.sampled_from(sorted(scores)) if scores else ids  # a scored track, if any
    return RiskPrediction(
        clip_id=draw(st.text(min_size=1, max_size=5)),
        method=draw(st.sampled_from(["raist", "random", "range"])),
        fired=draw(st.booleans()),
        p_stop=draw(st.none() | st.floats(0, 1)),
        scores=scores,
        risk_id=draw(st.none() | named),
        risk_box=draw(st.none() | st.just((x1, y1, x1 + 5.0, y1 + 7.0))),
        groups=tuple(RiskGroup(tuple(g), s) for g, s in draw(
            st.lists(st.tuples(st.lists(ids, max_size=3), finite), max_size=2))),
        key_frame=draw(st.integers(-1, 50)),
        extra=draw(st.dictionaries(st.sampled_from(["delta", "note"]),
                                   st.integers() | st.text(max_size=4), max_size=1)),
    )


@st.composite
def lines(draw: st.DrawFn) -> bytes:
    """One line of a prediction file, valid or damaged."""
    obj: Any = draw(records()).to_dict()
    kind = draw(st.sampled_from(["valid"] * 4 + ["drop", "replace", "nan", "garbage", "torn",
                                                  "value", "score key"]))
    if kind == "drop":
        obj.pop(draw(st.sampled_from(sorted(obj))))
    elif kind == "replace":
        obj[draw(st.sampled_from(sorted(obj)))] = draw(json_values)
    elif kind == "value":
        obj = draw(json_values)
    elif kind == "score key":
        obj["scores"] = {draw(st.sampled_from(["01", " 1", "1_0", "x", "", "-0", "+3"])): 0.5}
    elif kind == "garbage":
        return draw(st.binary(max_size=10)).replace(b"\n", b"")
    text = json.dumps(obj, allow_nan=True).encode()
    if kind == "nan":
        text = text.replace(b"0.5", b"NaN").replace(b"true", b"Infinity", 1)
    if kind == "torn":
        text = text[: draw(st.integers(0, max(len(text) - 1, 0)))]
    return text


@given(content=st.lists(lines(), max_size=5))
def test_prediction_lines_are_read_or_the_bad_line_is_named(content: list[bytes]) -> None:
    path = _DIR / "pred.jsonl"
    path.write_bytes(b"".join(line + b"\n" for line in content))
    got = outcome(lambda: read_predictions(path), PredictionFormatError, rf"{path}:\d+: ")
    if got is None:
        return
    again = _DIR / "again.jsonl"
    assert write_predictions(again, got) == len(got)
    assert read_predictions(again) == got
    kept = [json.loads(line) for line in content if line.strip()]
    assert [r.to_dict() for r in got] == [RiskPrediction.from_dict(o).to_dict() for o in kept]


@given(record=records())
def test_valid_records_round_trip(record: RiskPrediction) -> None:
    path = _DIR / "one.jsonl"
    write_predictions(path, [record])
    assert read_predictions(path) == [record]
