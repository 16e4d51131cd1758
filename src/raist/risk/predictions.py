"""Risk-identification predictions: one record per clip and method, stored as JSON lines.

Every risk identifier (RAIST's causal intervention, the random and range baselines) writes these
records and ``raist evaluate`` reads them. One line per clip::

    {"clip_id": "c0", "method": "range", "p_stop": null, "fired": true,
     "scores": {"10": 0.2, "11": 0.05}, "risk_id": 10, "risk_box": [x1, y1, x2, y2],
     "groups": [{"track_ids": [10, 11], "score": 0.9}], "key_frame": 19}

A file may hold several methods. ``p_stop`` is P(Stop) of the clip (``null`` for methods without a
driving model); ``fired`` says whether the method named a risk object (RAIST fires when
P(Stop) >= delta); ``scores`` maps track id (as a string) to its risk score; ``risk_box`` is the
chosen object's box at ``key_frame`` in pixels. ``p_agent_cause`` (written only when known) is
the probability that the network's cause head gives to the causes that are agents (crossing
vehicle or pedestrian, parked vehicle, congestion), against a sign, a red light or none:
``raist.risk.threshold`` can name nobody when it is low. ``clip_id``, ``method`` and ``fired``
are required; the other fields default to null / empty; unknown fields are kept in ``extra``.
Where ``scores`` is not empty, ``risk_id`` is one of its tracks (a method that scores nothing
may still name one).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from raist.io import atomic_write

#: How far a probability written from float32 sums may leave [0, 1] and still be read.
ROUNDING = 1e-6

_FIELDS = ("clip_id", "method", "p_stop", "fired", "scores", "risk_id", "risk_box", "groups",
           "key_frame", "p_agent_cause")


class PredictionFormatError(ValueError):
    """A prediction line is not valid JSON or has a field of the wrong type."""


@dataclass(frozen=True)
class RiskGroup:
    """A set of tracks removed together in one intervention, and its risk score."""

    track_ids: tuple[int, ...]  # ids of the tracks in the set
    score: float  # risk score of the set (P(Go) without the set, for RAIST)


@dataclass
class RiskPrediction:
    """One method's risk identification for one clip (see the module docstring)."""

    clip_id: str  # the clip
    method: str  # name of the method, e.g. "raist", "random", "range"
    fired: bool  # whether the method named a risk object
    p_stop: float | None = None  # P(Stop) of the whole clip; None without a driving model
    scores: dict[int, float] = field(default_factory=dict)  # risk score per track id
    risk_id: int | None = None  # track id of the chosen risk object
    risk_box: tuple[float, float, float, float] | None = None  # its box at key_frame [px]
    groups: tuple[RiskGroup, ...] = ()  # groups tried, with their scores
    key_frame: int = -1  # frame the prediction refers to (-1: unknown)
    p_agent_cause: float | None = None  # P(an agent causes the stop), from a cause head
    extra: dict[str, Any] = field(default_factory=dict)  # unknown fields, kept on round-trip

    def to_dict(self) -> dict[str, Any]:
        """The JSON object of one line."""
        out: dict[str, Any] = {
            "clip_id": self.clip_id,
            "method": self.method,
            "p_stop": None if self.p_stop is None else float(self.p_stop),
            "fired": bool(self.fired),
            "scores": {str(int(k)): float(v) for k, v in self.scores.items()},
            "risk_id": None if self.risk_id is None else int(self.risk_id),
            "risk_box": None if self.risk_box is None else [float(v) for v in self.risk_box],
            "groups": [
                {"track_ids": [int(i) for i in g.track_ids], "score": float(g.score)}
                for g in self.groups
            ],
            "key_frame": int(self.key_frame),
        }
        if self.p_agent_cause is not None:
            out["p_agent_cause"] = float(self.p_agent_cause)
        shadowed = sorted(set(self.extra) & set(_FIELDS))
        if shadowed:  # from_dict never puts these in extra; a hand-built record might
            raise ValueError(f"clip {self.clip_id!r}, method {self.method!r}: extra fields "
                             f"{shadowed} would overwrite the record's own; set the field itself "
                             "or rename the extra one")
        out.update(self.extra)
        return out

    @staticmethod
    def from_dict(obj: Any, where: str = "prediction", *,
                  fix: str = "write predictions with raist.risk.predictions.write_predictions",
                  ) -> RiskPrediction:
        """Parse and validate one JSON object.

        Args:
            obj: the decoded JSON value.
            where: location used in error messages (e.g. ``"pred.jsonl:3"``).
            fix: the advice that ends an error message.

        Raises:
            PredictionFormatError: naming ``where``, the field, what was expected and what came.
        """

        def fail(name: str, expected: str, got: Any) -> PredictionFormatError:
            return PredictionFormatError(
                f"{where}: field {name!r} expected {expected}, got {got!r}; {fix}"
            )

        if not isinstance(obj, dict):
            raise PredictionFormatError(f"{where}: expected a JSON object, got {obj!r:.80}")
        for name in ("clip_id", "method", "fired"):
            if name not in obj:
                raise fail(name, "a value (required field)", "nothing")
        clip_id, method, fired = obj["clip_id"], obj["method"], obj["fired"]
        if not isinstance(clip_id, str) or not clip_id:
            raise fail("clip_id", "a non-empty string", clip_id)
        if not isinstance(method, str) or not method:
            raise fail("method", "a non-empty string", method)
        if not isinstance(fired, bool):
            raise fail("fired", "true or false", fired)
        p_stop = obj.get("p_stop")
        if p_stop is not None and (not _is_finite(p_stop) or not 0.0 <= p_stop <= 1.0):
            raise fail("p_stop", "null or a number in [0, 1]", p_stop)
        scores_obj = obj.get("scores")
        scores_obj = {} if scores_obj is None else scores_obj
        if not isinstance(scores_obj, dict):
            raise fail("scores", "an object {track_id: score}", scores_obj)
        scores: dict[int, float] = {}
        for key, value in scores_obj.items():
            if not _is_int_string(key) or not _is_finite(value):
                raise fail("scores", "integer-string keys (e.g. \"12\") and finite numbers",
                           {key: value})
            scores[int(key)] = float(value)
        risk_id = obj.get("risk_id")
        if risk_id is not None and not _is_int(risk_id):
            raise fail("risk_id", "null or an integer track id", risk_id)
        if risk_id is not None and scores and int(risk_id) not in scores:
            raise fail("risk_id", f"one of the tracks scored in 'scores' ({sorted(scores)}), "
                       "or null", risk_id)
        box = obj.get("risk_box")
        risk_box: tuple[float, float, float, float] | None = None
        if box is not None:
            if (not isinstance(box, list) or len(box) != 4
                    or not all(_is_finite(v) for v in box)
                    or box[2] < box[0] or box[3] < box[1]):
                raise fail("risk_box", "null or [x1, y1, x2, y2] with x2 >= x1, y2 >= y1", box)
            risk_box = (float(box[0]), float(box[1]), float(box[2]), float(box[3]))
        groups_obj = obj.get("groups")
        groups_obj = [] if groups_obj is None else groups_obj
        if not isinstance(groups_obj, list):
            raise fail("groups", "a list of {track_ids, score}", groups_obj)
        groups = []
        for g in groups_obj:
            if (not isinstance(g, dict) or not isinstance(g.get("track_ids"), list)
                    or not all(_is_int(i) for i in g["track_ids"])
                    or not _is_finite(g.get("score"))):
                raise fail("groups", "items {'track_ids': [int], 'score': finite float}", g)
            groups.append(RiskGroup(tuple(int(i) for i in g["track_ids"]), float(g["score"])))
        key_frame = obj.get("key_frame", -1)
        if not _is_int(key_frame):
            raise fail("key_frame", "an integer frame index", key_frame)
        p_agent = obj.get("p_agent_cause")
        if p_agent is not None and (not _is_finite(p_agent)
                                    or not -ROUNDING <= p_agent <= 1.0 + ROUNDING):
            raise fail("p_agent_cause", "null or a number in [0, 1]", p_agent)
        if p_agent is not None:  # a sum of float32 probabilities may pass 1 by an ulp
            p_agent = min(max(float(p_agent), 0.0), 1.0)
        return RiskPrediction(
            clip_id=clip_id,
            method=method,
            fired=fired,
            p_stop=None if p_stop is None else float(p_stop),
            scores=scores,
            risk_id=None if risk_id is None else int(risk_id),
            risk_box=risk_box,
            groups=tuple(groups),
            key_frame=int(key_frame),
            p_agent_cause=None if p_agent is None else float(p_agent),
            extra={k: v for k, v in obj.items() if k not in _FIELDS},
        )


def _is_finite(v: Any) -> bool:
    """A JSON number (not a bool) that is finite as a float (huge integers are not)."""
    if not isinstance(v, int | float) or isinstance(v, bool):
        return False
    try:
        return math.isfinite(v)
    except OverflowError:
        return False


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_int_string(s: Any) -> bool:
    """A track id written as ``str(int)``: one spelling per id, so keys cannot collide."""
    if not isinstance(s, str) or not 0 < len(s) <= 30:
        return False
    try:
        return str(int(s)) == s
    except ValueError:
        return False


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a JSON number; write finite numbers or null")


def write_predictions(path: str | os.PathLike[str], records: Iterable[RiskPrediction]) -> int:
    """Write records as JSON lines to ``path`` atomically (the whole file or nothing).

    Each record is checked as ``read_predictions`` checks a line, so that a written file can
    be read back.

    Returns:
        The number of lines written.

    Raises:
        PredictionFormatError: naming the record (its position, clip and method) and the field
            that ``read_predictions`` would refuse (e.g. a NaN score or ``p_stop``), an extra
            field that is not JSON, or a (clip_id, method) pair written twice; nothing is
            written then.
    """
    n = 0
    seen: dict[tuple[str, str], int] = {}
    with atomic_write(path, "w") as handle:
        for record in records:
            n += 1
            obj = record.to_dict()
            where = f"{path}: record {n} (clip {record.clip_id!r}, method {record.method!r})"
            RiskPrediction.from_dict(obj, where, fix="fix the record before writing it")
            key = (record.clip_id, record.method)
            if key in seen:
                raise PredictionFormatError(
                    f"{where}: already given as record {seen[key]}; write one record per clip "
                    "and method"
                )
            seen[key] = n
            try:
                line = json.dumps(obj, allow_nan=False)
            except (TypeError, ValueError) as err:  # in ``extra``, which is not checked above
                raise PredictionFormatError(
                    f"{where}: not JSON ({err}); extra fields must hold finite numbers, "
                    "strings, booleans, null, lists and objects"
                ) from None
            handle.write(line + "\n")
    return n


def read_predictions(path: str | os.PathLike[str]) -> list[RiskPrediction]:
    """Read and validate a JSON-lines prediction file (blank lines are skipped).

    Raises:
        FileNotFoundError: when ``path`` does not exist.
        PredictionFormatError: naming ``path:line`` of the first bad line, or of a repeated
            (clip_id, method) pair.
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"prediction file {p} does not exist")
    records: list[RiskPrediction] = []
    seen: dict[tuple[str, str], int] = {}
    with p.open("rb") as handle:
        for lineno, raw in enumerate(handle, start=1):
            if not raw.strip():
                continue
            where = f"{p}:{lineno}"
            try:
                obj = json.loads(raw.decode("utf-8"), parse_constant=_no_constant)
            except json.JSONDecodeError as err:
                raise PredictionFormatError(
                    f"{where}: not valid JSON ({err.msg} at column {err.colno}); each line must "
                    "be one JSON object"
                ) from None
            except (UnicodeDecodeError, RecursionError, ValueError) as err:
                raise PredictionFormatError(
                    f"{where}: not valid JSON ({type(err).__name__}: {str(err):.80}); each line "
                    "must be one UTF-8 JSON object"
                ) from None
            record = RiskPrediction.from_dict(obj, where)
            key = (record.clip_id, record.method)
            if key in seen:
                raise PredictionFormatError(
                    f"{where}: clip {record.clip_id!r} of method {record.method!r} already "
                    f"predicted at line {seen[key]}; keep one line per clip and method"
                )
            seen[key] = lineno
            records.append(record)
    return records
