"""HDD (Honda Research Institute Driving Dataset) sessions and the risk-object lists of Li et al.

Assumed layout (the release is distributed on request; names are configurable in ``HDDLayout``)::

    ROOT/camera/<session>/<frame>.jpg        front-camera frames, <frame> an integer (zero-padded)
    ROOT/camera/<session>/timestamps.csv     header "frame,timestamp": frame number, unix time [s]
    ROOT/can/<session>.csv                   CAN bus, header with "timestamp" [s, unix],
                                             "speed" [km/h] and (optional) "yaw_rate" [deg/s,
                                             positive to the left] columns; others unused
    ROOT/eaf/<session>.eaf                   ELAN annotations; times [ms] from the first frame
    ROOT/splits/train.txt, splits/test.txt   one session id per line (100 and 36 sessions)

ELAN tiers are found by name (case-insensitive substring): ``goal`` (goal-oriented layer),
``stimulus`` (stimulus-driven layer) and ``cause`` (cause layer). Labels are normalised (lower
case, ``-``/``_`` -> space) and mapped onto ``raist.data.vocab``: goals by ``HDDLabelMap.goal``
(with ``goal_ignore`` mapped to ``cruising``), stimuli by prefix (``stop...`` -> stop,
``deviate...``/``avoid...`` -> deviate, no annotation -> go), causes by ``HDDLabelMap.cause``
(``cause_ignore`` -> None). Any other label raises ``HDDFormatError``.

Risk-object lists (Li et al., ``raist.data.hdd_risk``): one text file per cause named after it
(``crossing_vehicle.txt``, ...), one object per line: ``session clip_folder frame_id cx cy w h``,
whitespace- or comma-separated, the box normalised to [0, 1] by the image width and height.
"""

from __future__ import annotations

import csv
import math
import re
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from raist.data.vocab import CAUSES, GOALS, STIMULI


class HDDFormatError(ValueError):
    """An HDD file does not follow the documented layout; the message names file and fix."""


@dataclass(frozen=True)
class HDDLayout:
    """Where the parts of a session live under the HDD root."""

    camera_dir: str = "camera"  # folder of per-session frame folders
    frame_suffix: str = ".jpg"  # extension of the frame images
    timestamps_name: str = "timestamps.csv"  # per-session frame timestamps (frame, timestamp [s])
    can_dir: str = "can"  # folder of per-session CAN csv files
    eaf_dir: str = "eaf"  # folder of per-session ELAN files
    splits_dir: str = "splits"  # folder with train.txt and test.txt
    speed_column: str = "speed"  # CAN column holding the ego speed
    speed_unit: str = "km/h"  # unit of that column: "km/h" or "m/s"
    time_column: str = "timestamp"  # CAN column holding unix time [s]
    yaw_rate_column: str = "yaw_rate"  # CAN column holding the yaw rate (absent: straight drive)
    yaw_rate_unit: str = "deg/s"  # unit of that column: "deg/s" or "rad/s"
    yaw_rate_sign: float = 1.0  # +1 when the column counts turns to the left positive, -1 if
    # to the right
    camera_forward_m: float = 0.0  # how far the camera sits ahead of the point whose speed the
    # CAN gives [m] (the ego pose's lever arm; 0 = the camera's own speed)
    num_train: int = 100  # sessions in the train split (Li et al.)
    num_test: int = 36  # sessions in the test split (Li et al.)
    risk_dir: str = "risk_lists"  # folder of Li et al.'s risk-object lists (one .txt per cause)
    risk_frame: str = "frame"  # what a list's frame_id counts: "frame" = the session's camera
    # frame number (timestamps.csv's "frame" column), "tick" = the index of the resampled frame


def _norm(label: str) -> str:
    return re.sub(r"\s+", " ", re.sub(r"[-_]", " ", label.strip().lower()))


@dataclass(frozen=True)
class HDDLabelMap:
    """HDD label names (normalised) -> raist vocabularies."""

    goal: Mapping[str, str] = field(default_factory=lambda: {
        "intersection passing": "intersection_passing", "left turn": "left_turn",
        "right turn": "right_turn", "left lane change": "left_lane_change",
        "right lane change": "right_lane_change", "crosswalk passing": "crosswalk_passing",
        "background": "cruising"})  # goal-oriented label -> GOALS
    goal_ignore: frozenset[str] = frozenset({
        "left lane branch", "right lane branch", "railroad passing", "merge", "u turn",
        "park", "park park"})  # goal labels outside GOALS, read as cruising
    cause: Mapping[str, str] = field(default_factory=lambda: {
        "congestion": "congestion", "crossing vehicle": "crossing_vehicle",
        "crossing pedestrian": "crossing_pedestrian", "parked vehicle": "parked_vehicle",
        "sign": "sign", "red light": "red_light"})  # cause label -> CAUSES
    cause_ignore: frozenset[str] = frozenset({
        "yellow light", "merging vehicle", "on road bicyclist", "pedestrian near ego lane",
        "park", "on road motorcyclist", "vehicle cut in", "road work", "turning vehicle",
        "vehicle passing with lane departure"})  # causes outside CAUSES, read as None

    def __post_init__(self) -> None:
        for name, known in (("goal", GOALS), ("cause", CAUSES)):
            bad = {k: v for k, v in getattr(self, name).items() if v not in known}
            if bad:
                raise HDDFormatError(
                    f"HDDLabelMap.{name}: maps HDD labels onto names outside raist's "
                    f"{'GOALS' if name == 'goal' else 'CAUSES'} ({bad}); map each onto one of "
                    f"{known}, or list the label in {name}_ignore")

    def goal_of(self, label: str, where: str) -> str:
        """GOALS name of an HDD goal label."""
        n = _norm(label)
        if n in self.goal:
            return self.goal[n]
        if n in self.goal_ignore:
            return "cruising"
        raise HDDFormatError(f"{where}: unknown goal-oriented label {label!r}; known "
                             f"{sorted(self.goal)}, ignored {sorted(self.goal_ignore)}; add it "
                             "to HDDLabelMap.goal or goal_ignore")

    def stimulus_of(self, label: str, where: str) -> str:
        """STIMULI name of an HDD stimulus-driven label."""
        n = _norm(label)
        if n.startswith("stop"):
            return "stop"
        if n.startswith(("deviate", "avoid")):
            return "deviate"
        raise HDDFormatError(f"{where}: unknown stimulus-driven label {label!r}; expected a "
                             "label starting with stop, deviate or avoid")

    def cause_of(self, label: str, where: str) -> str | None:
        """CAUSES name of an HDD cause label (None for ignored causes)."""
        n = _norm(label)
        if n in self.cause:
            return self.cause[n]
        if n in self.cause_ignore:
            return None
        raise HDDFormatError(f"{where}: unknown cause label {label!r}; known "
                             f"{sorted(self.cause)}, ignored {sorted(self.cause_ignore)}; add it "
                             "to HDDLabelMap.cause or cause_ignore")


#: Default layout and label map.
DEFAULT_LAYOUT: HDDLayout = HDDLayout()
DEFAULT_LABELS: HDDLabelMap = HDDLabelMap()


@dataclass(frozen=True)
class Annotation:
    """One ELAN annotation: a labelled interval [start, end) in seconds."""

    start: float
    end: float
    value: str


def read_eaf(path: str | Path) -> dict[str, list[Annotation]]:
    """Tiers of an ELAN ``.eaf`` file: ``{tier id: annotations sorted by start}``.

    Times are seconds from the media start (``TIME_ORIGIN`` of the media descriptor added).

    Raises:
        HDDFormatError: missing file, bad XML or dangling time-slot references.
    """
    p = Path(path)
    if not p.is_file():
        raise HDDFormatError(f"ELAN file {p} does not exist")
    try:
        root = ET.parse(p).getroot()
    except (ET.ParseError, ValueError, LookupError) as err:  # LookupError: unknown encoding
        raise HDDFormatError(f"ELAN file {p} is not valid XML: {err}") from err
    origin = 0.0
    media = root.find("HEADER/MEDIA_DESCRIPTOR")
    if media is not None and media.get("TIME_ORIGIN"):
        origin = _number(media.get("TIME_ORIGIN", "0"), float, f"{p}: TIME_ORIGIN") / 1000.0
    slots = {s.get("TIME_SLOT_ID"): s.get("TIME_VALUE") for s in root.iter("TIME_SLOT")}
    tiers: dict[str, list[Annotation]] = {}
    for tier in root.iter("TIER"):
        tid = tier.get("TIER_ID", "")
        items = []
        for ann in tier.iter("ALIGNABLE_ANNOTATION"):
            a, b = ann.get("TIME_SLOT_REF1"), ann.get("TIME_SLOT_REF2")
            va, vb = slots.get(a), slots.get(b)
            if va is None or vb is None:
                raise HDDFormatError(f"{p}: tier {tid!r} annotation {ann.get('ANNOTATION_ID')} "
                                     f"refers to time slots {a}, {b} without a TIME_VALUE")
            where = f"{p}: tier {tid!r} annotation {ann.get('ANNOTATION_ID')} TIME_VALUE"
            value = (ann.findtext("ANNOTATION_VALUE") or "").strip()
            items.append(Annotation(_number(va, int, where) / 1000.0 + origin,
                                    _number(vb, int, where) / 1000.0 + origin, value))
        tiers[tid] = sorted(items, key=lambda x: x.start)
    return tiers


def _number(text: str, kind: type[int] | type[float], where: str) -> float:
    """``text`` as a finite int or float [ms], or an HDDFormatError naming ``where``."""
    try:
        value = float(kind(text.strip()))
    except (ValueError, OverflowError):
        value = math.nan
    if not math.isfinite(value):
        name = "an integer" if kind is int else "a finite number"
        raise HDDFormatError(f"{where}: expected {name} of milliseconds, got {text!r:.40}")
    return value


def _csv_rows(p: Path, what: str, **kwargs: Any) -> list[dict[str, Any]]:
    """Rows of a UTF-8 csv file with a header, or an HDDFormatError naming the file.

    A leading byte-order mark (which spreadsheets write) is dropped.
    """
    try:
        with p.open(newline="", encoding="utf-8-sig") as handle:
            return list(csv.DictReader(handle, **kwargs))
    except (UnicodeDecodeError, csv.Error) as err:
        raise HDDFormatError(f"{what} {p} is not a UTF-8 csv file ({err})") from err


def _text_lines(p: Path, what: str) -> list[str]:
    """Lines of a UTF-8 text file (without a leading byte-order mark)."""
    try:
        return p.read_bytes().decode("utf-8-sig").splitlines()
    except UnicodeDecodeError as err:
        raise HDDFormatError(f"{what} {p} is not UTF-8 text ({err})") from err


def _tier(tiers: Mapping[str, list[Annotation]], key: str, path: str) -> list[Annotation]:
    hits = [t for t in tiers if key in t.lower()]
    if len(hits) != 1:
        raise HDDFormatError(f"{path}: expected one tier whose name contains {key!r}, found "
                             f"{hits or 'none'} among {sorted(tiers)}")
    return tiers[hits[0]]


@dataclass
class FrameLabels:
    """Per-frame labels of a session at fixed times.

    Attributes:
        times: float64 [K] seconds from the first frame.
        stimulus: int64 [K] index into ``STIMULI``.
        goal: int64 [K] index into ``GOALS``.
        cause: list of K ``CAUSES`` names or None.
    """

    times: np.ndarray
    stimulus: np.ndarray
    goal: np.ndarray
    cause: list[str | None]


def labels_at(tiers: Mapping[str, list[Annotation]], times: np.ndarray,
              label_map: HDDLabelMap = DEFAULT_LABELS, *, source: str = "eaf") -> FrameLabels:
    """Labels of the goal, stimulus and cause tiers at ``times`` [s] (interval [start, end))."""
    times = np.asarray(times, np.float64)
    K = times.shape[0]
    goal = np.full(K, GOALS.index("cruising"), np.int64)
    stim = np.full(K, STIMULI.index("go"), np.int64)
    cause: list[str | None] = [None] * K
    layers = (("goal", label_map.goal_of), ("stimulus", label_map.stimulus_of),
              ("cause", label_map.cause_of))
    for key, fn in layers:
        for ann in _tier(tiers, key, source):
            name = fn(ann.value, f"{source} tier {key} at {ann.start:.3f} s")
            hit = np.flatnonzero((times >= ann.start) & (times < ann.end))
            for k in hit:
                if key == "goal":
                    goal[k] = GOALS.index(str(name))
                elif key == "stimulus":
                    stim[k] = STIMULI.index(str(name))
                elif name is not None:
                    assert name in CAUSES
                    cause[k] = name
    return FrameLabels(times, stim, goal, cause)


def read_timestamps(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """``(frame numbers int64 [F], unix times float64 [F])`` from a timestamps csv."""
    p = Path(path)
    if not p.is_file():
        raise HDDFormatError(f"frame timestamps file {p} does not exist")
    rows = _csv_rows(p, "frame timestamps file")
    try:
        frames = np.array([int(r["frame"]) for r in rows], np.int64)
        times = np.array([float(r["timestamp"]) for r in rows], np.float64)
    except (KeyError, ValueError, TypeError, OverflowError) as err:
        raise HDDFormatError(f"{p}: expected a header 'frame,timestamp' and numbers ({err})"
                             ) from err
    if not np.isfinite(times).all() or np.any(frames < 0):
        raise HDDFormatError(f"{p}: column 'timestamp' expected finite unix times [s] and "
                             "column 'frame' frame numbers >= 0")
    if frames.size == 0 or not np.all(np.diff(times) > 0):
        raise HDDFormatError(f"{p}: expected at least one row and increasing timestamps")
    values, counts = np.unique(frames, return_counts=True)
    if np.any(counts > 1):
        repeated = ", ".join(str(int(v)) for v in values[counts > 1][:5])
        raise HDDFormatError(f"{p}: column 'frame' repeats frame numbers ({repeated}); each row "
                             "must name its own image, so drop the repeated rows")
    return frames, times


@dataclass
class CanSignals:
    """The CAN signals raist reads, sorted by time.

    Attributes:
        time: float64 [R] unix time [s].
        speed: float64 [R] ego speed [m/s].
        yaw_rate: float64 [R] yaw rate [rad/s, positive to the left], or None when the file has
            no ``HDDLayout.yaw_rate_column``.
    """

    time: np.ndarray
    speed: np.ndarray
    yaw_rate: np.ndarray | None


def read_can_signals(path: str | Path, layout: HDDLayout = DEFAULT_LAYOUT) -> CanSignals:
    """Time, speed and (where the column exists) yaw rate of a CAN csv, in SI units.

    Raises:
        HDDFormatError: a missing file or column, a non-number, or an unknown unit.
    """
    p = Path(path)
    if not p.is_file():
        raise HDDFormatError(f"CAN file {p} does not exist")
    rows = _csv_rows(p, "CAN file", skipinitialspace=True)
    has_yaw = bool(rows) and layout.yaw_rate_column in rows[0]
    columns = [layout.time_column, layout.speed_column] + (
        [layout.yaw_rate_column] if has_yaw else [])
    missing = [c for c in columns if rows and c not in rows[0]]
    if missing:
        raise HDDFormatError(f"{p}: expected columns {layout.time_column!r} and "
                             f"{layout.speed_column!r}, the header lacks {missing}; name this "
                             "file's columns in HDDLayout.time_column and speed_column")
    values = [_column(p, rows, c) for c in columns]
    if values[0].size == 0:
        raise HDDFormatError(f"{p}: expected at least one row of CAN data")
    for name, column in zip(columns, values, strict=True):
        if not np.isfinite(column).all():
            row = int(np.flatnonzero(~np.isfinite(column))[0]) + 2
            raise HDDFormatError(f"{p}:{row}: column {name!r} expected a finite number, got "
                                 f"{column[row - 2]}; drop that row")
    t, v = values[0], values[1]
    if layout.speed_unit == "km/h":
        v = v / 3.6
    elif layout.speed_unit != "m/s":
        raise HDDFormatError(f"{p}: HDDLayout.speed_unit must be 'km/h' or 'm/s', got "
                             f"{layout.speed_unit!r}")
    yaw = None
    if has_yaw:
        if layout.yaw_rate_unit not in ("deg/s", "rad/s"):
            raise HDDFormatError(f"{p}: HDDLayout.yaw_rate_unit must be 'deg/s' or 'rad/s', "
                                 f"got {layout.yaw_rate_unit!r}")
        yaw = values[2] * (math.pi / 180.0 if layout.yaw_rate_unit == "deg/s" else 1.0)
        yaw = yaw * float(layout.yaw_rate_sign)
    order = np.argsort(t, kind="stable")
    return CanSignals(t[order], v[order], None if yaw is None else yaw[order])


def _column(p: Path, rows: list[dict[str, Any]], name: str) -> np.ndarray:
    """Column ``name`` of the csv rows of ``p`` as float64, or an error naming the bad line."""
    try:
        return np.array([float(r[name]) for r in rows], np.float64)
    except (ValueError, TypeError, OverflowError):
        for line, r in enumerate(rows, start=2):  # line 1 is the header
            try:
                float(r[name])
            except (ValueError, TypeError, OverflowError):
                raise HDDFormatError(f"{p}:{line}: column {name!r} expected a number, got "
                                     f"{r[name]!r:.40}; fix or drop that row") from None
        raise


def read_can(path: str | Path, layout: HDDLayout = DEFAULT_LAYOUT
             ) -> tuple[np.ndarray, np.ndarray]:
    """``(unix times [s], ego speed [m/s])`` from a CAN csv (see ``read_can_signals``)."""
    can = read_can_signals(path, layout)
    return can.time, can.speed


def nearest_indices(times: np.ndarray, ticks: np.ndarray) -> np.ndarray:
    """Index of the time nearest to each tick (ties go to the earlier time).

    **Shape**: ``times`` [F] increasing, ``ticks`` [K] -> int64 [K].
    """
    times = np.asarray(times, np.float64)
    if times.size == 1:
        return np.zeros(len(ticks), np.int64)
    hi = np.clip(np.searchsorted(times, ticks), 1, times.size - 1)
    earlier = np.abs(times[hi - 1] - ticks) <= np.abs(times[hi] - ticks)
    return np.where(earlier, hi - 1, hi).astype(np.int64)


@dataclass
class HDDSession:
    """One session resampled to a fixed rate.

    Attributes:
        session_id: e.g. ``201702271017``.
        frame_paths: K image paths, the frame nearest to each tick.
        times: float64 [K] tick times [s] from the first frame.
        ego_speed: float32 [K] [m/s] (linear interpolation of the CAN speed; NaN outside it).
        labels: per-tick labels.
        frame_numbers: int64 [K] camera frame number of each tick's frame.
        source_frames: int64 [F] every camera frame number of the session, in time order.
        source_times: float64 [F] their times [s] from the first frame.
        yaw_rate: float32 [K] [rad/s, positive to the left] (the CAN yaw rate interpolated at
            each tick; NaN outside it), or None when the CAN file has no yaw-rate column.
    """

    session_id: str
    frame_paths: list[Path]
    times: np.ndarray
    ego_speed: np.ndarray
    labels: FrameLabels
    frame_numbers: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    source_frames: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    source_times: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float64))
    yaw_rate: np.ndarray | None = None

    def frame_path(self, frame_number: int, layout: HDDLayout = DEFAULT_LAYOUT) -> Path:
        """The image of a camera frame, named as the session's other frames."""
        first = self.frame_paths[0]
        width = len(first.stem)
        return first.with_name(f"{int(frame_number):0{width}d}{layout.frame_suffix}")


def load_session(root: str | Path, session_id: str, *, fps: float = 3.0,
                 layout: HDDLayout = DEFAULT_LAYOUT,
                 label_map: HDDLabelMap = DEFAULT_LABELS) -> HDDSession:
    """Read one session and resample it to ``fps`` (nearest frame to each tick).

    Raises:
        HDDFormatError: naming the missing or malformed file.
    """
    if not (isinstance(fps, (int, float)) and not isinstance(fps, bool)
            and math.isfinite(fps) and fps > 0):
        raise ValueError(f"load_session: fps must be a finite number of frames per second > 0, "
                         f"got {fps!r}")
    base = Path(root)
    cam = base / layout.camera_dir / session_id
    frames, stamps = read_timestamps(cam / layout.timestamps_name)
    rel = stamps - stamps[0]
    end = rel[-1] + (float(np.median(np.diff(rel))) if rel.size > 1 else 1.0 / fps)
    ticks = np.arange(0.0, end - 1e-9, 1.0 / fps)
    pick = nearest_indices(rel, ticks)
    width = len(next(iter(sorted(p.stem for p in cam.glob("*" + layout.frame_suffix))), "0"))
    paths = [cam / f"{int(frames[i]):0{width}d}{layout.frame_suffix}" for i in pick]
    missing = [p for p in paths if not p.is_file()]
    if missing:
        raise HDDFormatError(f"session {session_id}: {len(missing)} frame images missing, e.g. "
                             f"{missing[0]}")
    can_path = base / layout.can_dir / f"{session_id}.csv"
    can = read_can_signals(can_path, layout)
    if can.time[-1] < stamps[0] or can.time[0] > stamps[0] + ticks[-1]:
        raise HDDFormatError(
            f"{can_path}: column {layout.time_column!r} spans unix times [{can.time[0]:.3f}, "
            f"{can.time[-1]:.3f}] s, outside the session's frames [{stamps[0]:.3f}, "
            f"{stamps[-1]:.3f}] s, so no frame would get a speed; the column must hold unix "
            "seconds (not milliseconds), and the file must be this session's")
    speed = np.interp(stamps[0] + ticks, can.time, can.speed, left=np.nan, right=np.nan)
    yaw = None if can.yaw_rate is None else np.interp(
        stamps[0] + ticks, can.time, can.yaw_rate, left=np.nan, right=np.nan).astype(np.float32)
    eaf = base / layout.eaf_dir / f"{session_id}.eaf"
    labels = labels_at(read_eaf(eaf), ticks, label_map, source=str(eaf))
    return HDDSession(session_id, paths, ticks, speed.astype(np.float32), labels,
                      frame_numbers=frames[pick].astype(np.int64), source_frames=frames,
                      source_times=rel, yaw_rate=yaw)


def read_split(root: str | Path, layout: HDDLayout = DEFAULT_LAYOUT, *,
               strict: bool = True) -> dict[str, list[str]]:
    """``{"train": [...], "test": [...]}`` session ids from the split files.

    Raises:
        HDDFormatError: a missing file, a session listed twice or in both splits, or
            (``strict``) counts other than ``layout.num_train`` / ``layout.num_test``.
    """
    out = {}
    for name, count in (("train", layout.num_train), ("test", layout.num_test)):
        p = Path(root) / layout.splits_dir / f"{name}.txt"
        if not p.is_file():
            raise HDDFormatError(f"split file {p} does not exist; one session id per line")
        ids = [line.strip() for line in _text_lines(p, "split file") if line.strip()]
        repeated = sorted({i for i in ids if ids.count(i) > 1})
        if repeated:
            raise HDDFormatError(f"{p}: sessions listed more than once: {repeated[:5]}; list "
                                 "each session once")
        if strict and len(ids) != count:
            raise HDDFormatError(f"{p}: expected {count} sessions (the {layout.num_train}/"
                                 f"{layout.num_test} split), got {len(ids)}")
        out[name] = ids
    both = sorted(set(out["train"]) & set(out["test"]))
    if both:
        raise HDDFormatError(f"sessions in both train and test splits: {both}")
    return out


# --------------------------------------------------------------------------- risk-object lists
# (in raist.data.hdd_risk; imported here last, because that module uses the names above)

from raist.data.hdd_risk import RiskObjectSample as RiskObjectSample  # noqa: E402
from raist.data.hdd_risk import read_risk_list as read_risk_list  # noqa: E402
from raist.data.hdd_risk import read_risk_lists as read_risk_lists  # noqa: E402
