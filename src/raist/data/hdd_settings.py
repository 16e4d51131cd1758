"""Settings of an HDD copy read from a JSON file: layout, label names, split sizes.

Every assumption ``raist.data.hdd`` makes about the release is a field of ``HDDLayout`` or
``HDDLabelMap``; a copy arranged differently is described by a JSON object whose keys are those
fields (``raist hdd prepare --layout FILE``), e.g.::

    {"camera_dir": "frames", "speed_unit": "m/s", "yaw_rate_column": "yaw",
     "num_train": 100, "num_test": 37,
     "cause": {"crossing vehicle": "crossing_vehicle", "crossing car": "crossing_vehicle"}}

Keys not given keep their defaults. ``goal`` and ``cause`` replace the whole mapping of
``HDDLabelMap``; ``goal_ignore`` and ``cause_ignore`` are lists of labels.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

from raist.data.hdd import (
    DEFAULT_LABELS,
    DEFAULT_LAYOUT,
    HDDFormatError,
    HDDLabelMap,
    HDDLayout,
    _norm,
)


def _fields(cls: type) -> dict[str, Any]:
    return {f.name: f for f in dataclasses.fields(cls)}


def load_settings(path: str | Path) -> tuple[HDDLayout, HDDLabelMap]:
    """``(layout, label map)`` from a JSON settings file (module docstring).

    Raises:
        HDDFormatError: naming the file and the key of an unknown key, a value of the wrong
            type, a non-finite number or a ``yaw_rate_sign`` other than 1 or -1.
    """
    p = Path(path)
    try:
        obj = json.loads(p.read_text(encoding="utf-8-sig"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise HDDFormatError(f"HDD settings file {p}: cannot read it as JSON ({err})") from None
    if not isinstance(obj, dict):
        raise HDDFormatError(f"HDD settings file {p}: expected a JSON object of HDDLayout / "
                             f"HDDLabelMap fields, got {type(obj).__name__}")
    layout_fields, label_fields = _fields(HDDLayout), _fields(HDDLabelMap)
    layout: dict[str, Any] = {}
    labels: dict[str, Any] = {}
    for key, value in obj.items():
        if key in layout_fields:
            default = getattr(DEFAULT_LAYOUT, key)
            kind = type(default)
            ok = isinstance(value, kind) and not (kind is int and isinstance(value, bool))
            if kind is float and isinstance(value, int) and not isinstance(value, bool):
                value, ok = float(value), True
            if not ok:
                raise HDDFormatError(f"HDD settings file {p}: key {key!r} expected a "
                                     f"{kind.__name__} (default {default!r}), got {value!r:.60}")
            if kind is float and not math.isfinite(value):  # json reads NaN and Infinity
                raise HDDFormatError(f"HDD settings file {p}: key {key!r} expected a finite "
                                     f"number (default {default!r}), got {value!r}")
            if key == "yaw_rate_sign" and value not in (1.0, -1.0):
                raise HDDFormatError(f"HDD settings file {p}: key 'yaw_rate_sign' expected 1 "
                                     "(the yaw-rate column counts turns to the left positive) "
                                     f"or -1 (to the right), got {value!r}")
            layout[key] = value
        elif key in ("goal", "cause"):
            if not isinstance(value, dict) or not all(
                    isinstance(k, str) and isinstance(v, str) for k, v in value.items()):
                raise HDDFormatError(f"HDD settings file {p}: key {key!r} expected an object "
                                     f"{{HDD label: raist name}}, got {value!r:.60}")
            labels[key] = {_norm(k): v for k, v in value.items()}
        elif key in ("goal_ignore", "cause_ignore"):
            if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
                raise HDDFormatError(f"HDD settings file {p}: key {key!r} expected a list of "
                                     f"labels, got {value!r:.60}")
            labels[key] = frozenset(_norm(v) for v in value)
        else:
            known = sorted(layout_fields) + sorted(label_fields)
            raise HDDFormatError(f"HDD settings file {p}: unknown key {key!r}; known keys: "
                                 f"{', '.join(known)}")
    try:
        label_map = dataclasses.replace(DEFAULT_LABELS, **labels)
    except HDDFormatError as err:
        raise HDDFormatError(f"HDD settings file {p}: {err}") from None
    return dataclasses.replace(DEFAULT_LAYOUT, **layout), label_map


def settings_record(layout: HDDLayout, labels: HDDLabelMap) -> dict[str, Any]:
    """The layout and label map as JSON-ready values (sets as sorted lists)."""
    out: dict[str, Any] = dataclasses.asdict(layout)
    for f in dataclasses.fields(HDDLabelMap):
        value = getattr(labels, f.name)
        out[f.name] = sorted(value) if isinstance(value, frozenset) else dict(value)
    return out
