"""Li et al.'s risk-object lists: one text file per cause, one annotated box per line.

Format (``docs/hdd.md``): ``session clip_folder frame_id cx cy w h``, whitespace- or
comma-separated, the box centre and size normalised to [0, 1] by the image width and height;
empty lines and lines starting with ``#`` are skipped. The file name gives the cause
(``crossing_vehicle.txt``, ...; spaces or hyphens are accepted).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from raist.data.hdd import DEFAULT_LABELS, HDDFormatError, HDDLabelMap, _text_lines
from raist.data.vocab import CAUSES


@dataclass(frozen=True)
class RiskObjectSample:
    """One annotated risk object: normalised centre box at a frame of a clip of a session."""

    session: str
    clip: str
    frame: int
    cause: str
    cx: float
    cy: float
    w: float
    h: float

    def box_xyxy(self, width: int, height: int) -> np.ndarray:
        """The box in pixels, x1, y1, x2, y2 (float32 [4])."""
        return np.array([(self.cx - self.w / 2) * width, (self.cy - self.h / 2) * height,
                         (self.cx + self.w / 2) * width, (self.cy + self.h / 2) * height],
                        np.float32)


def read_risk_list(path: str | Path, cause: str | None = None,
                   label_map: HDDLabelMap = DEFAULT_LABELS) -> list[RiskObjectSample]:
    """Read one risk-object list; ``cause`` defaults to the file name (e.g. parked_vehicle.txt).

    Raises:
        HDDFormatError: naming the file and line of a malformed entry.
    """
    p = Path(path)
    if not p.is_file():
        raise HDDFormatError(f"risk-object list {p} does not exist")
    name = cause if cause is not None else label_map.cause_of(p.stem, str(p))
    if name is None or name not in CAUSES:
        raise HDDFormatError(f"{p}: cause {p.stem!r} is not one of {CAUSES}")
    out = []
    for n, line in enumerate(_text_lines(p, "risk-object list"), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        parts = [x for x in re.split(r"[\s,]+", line.strip()) if x]
        try:
            if len(parts) != 7:
                raise ValueError(f"{len(parts)} fields")
            box = [float(x) for x in parts[3:]]
            frame = int(parts[2])
            if not all(0.0 <= b <= 1.0 for b in box):
                raise ValueError("box values outside [0, 1]")
            if frame < 0:
                raise ValueError("a negative frame_id")
        except ValueError as err:
            raise HDDFormatError(f"{p}:{n}: expected 'session clip_folder frame_id cx cy w h' "
                                 f"with a normalised box, got {line.strip()!r} ({err})") from err
        out.append(RiskObjectSample(parts[0], parts[1], frame, name, *box))
    return out


def read_risk_lists(folder: str | Path, label_map: HDDLabelMap = DEFAULT_LABELS
                    ) -> dict[str, list[RiskObjectSample]]:
    """All ``*.txt`` risk-object lists of ``folder``, keyed by cause."""
    p = Path(folder)
    files = sorted(p.glob("*.txt"))
    if not files:
        raise HDDFormatError(f"no risk-object lists (*.txt) in {p}")
    out: dict[str, list[RiskObjectSample]] = {}
    for f in files:
        samples = read_risk_list(f, label_map=label_map)
        if samples:
            out.setdefault(samples[0].cause, []).extend(samples)
    return out
