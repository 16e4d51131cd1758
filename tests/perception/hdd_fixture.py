"""A tiny HDD-shaped tree written by the tests: rendered simulator frames, CAN, ELAN, risk lists.

Three sessions of 9 s on a straight two-lane road (``raist.sim.render``), the camera at 6 fps
and 712 x 400 px (the renders at 356 x 200, upscaled), each ending in a stop:

* ``TRAIN``: a truck parked on the ego lane (cause ``parked_vehicle``), a car on the other lane;
* ``VAL``: a pedestrian on the zebra (``crossing_pedestrian``), a car on the other lane;
* ``TEST``: a car ahead slowing to a halt (``congestion``), a car on the other lane.

Files follow ``docs/hdd.md``: ``camera/<s>/<frame>.jpg`` (frame numbers from 100, six digits)
with ``timestamps.csv``, ``can/<s>.csv`` at 10 Hz (``timestamp``, ``speed`` [km/h],
``yaw_rate`` [deg/s]), ``eaf/<s>.eaf`` (goal, stimulus and cause tiers), ``splits/*.txt`` (2 train
sessions, 1 test: a settings file ``layout.json`` says so) and ``risk_lists/<cause>.txt``: the
risk agent's rendered box at camera frame ``KEY_FRAME``, shrunk by 1 px on every side (so the
matched IoU is below 1), plus, in the test session, a ``crossing_vehicle`` box in the sky that no
track can match, and a sample of a session in no split. ``detections/<s>.csv`` holds every
visible agent's rendered box at every camera frame (in 712 x 400 pixels), the detections a
trained detector would give.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from raist.data.vocab import CATEGORIES
from raist.sim.camera import default_intrinsics
from raist.sim.render import CLASS_DIMENSIONS, Renderer
from raist.sim.scene import AgentState, EgoState, FrameScene, RoadGeometry

TRAIN, VAL, TEST = "201702271017", "201702281130", "201703011445"
SESSIONS = (TRAIN, VAL, TEST)
FPS = 6.0  # camera frame rate [frames/s]
SECONDS = 9.0  # session length [s]
FIRST_FRAME = 100  # number of the first camera frame
KEY_TIME = 7.0  # time of the annotated frame [s]
KEY_FRAME = FIRST_FRAME + int(KEY_TIME * FPS)  # its camera frame number
W, H = 356, 200  # render size [px]
SCALE = 2  # source images are SCALE times larger
T0 = 1488190620.0  # unix time of the first frame [s]
CAUSE_LABEL = {"parked_vehicle": "parked vehicle", "crossing_pedestrian": "crossing pedestrian",
               "congestion": "congestion"}
CAUSE_OF = {TRAIN: "parked_vehicle", VAL: "crossing_pedestrian", TEST: "congestion"}
EGO_Y = -1.75  # the ego lane's centre [m]


def road() -> RoadGeometry:
    """A straight road east-west with sidewalks and a zebra at x = 40 m."""
    return RoadGeometry(
        roads=[np.array([[-20, -3.5], [220, -3.5], [220, 3.5], [-20, 3.5]], float)],
        sidewalks=[np.array([[-20, 3.5], [220, 3.5], [220, 6.5], [-20, 6.5]], float),
                   np.array([[-20, -6.5], [220, -6.5], [220, -3.5], [-20, -3.5]], float)],
        crossings=[np.array([[38, -3.5], [42, -3.5], [42, 3.5], [38, 3.5]], float)],
        lane_markings=[np.array([[-20, 0.0], [220, 0.0]])],
        stop_lines=[], bounds=(-20, -20, 220, 20))


def ego_speed(t: np.ndarray) -> np.ndarray:
    """8 m/s, braking at 2.7 m/s^2 from 2 s to 5 s, then halted [m/s]."""
    return np.clip(8.0 - 8.0 / 3.0 * np.clip(t - 2.0, 0.0, None), 0.0, None)


def ego_x(t: np.ndarray) -> np.ndarray:
    """Position along the road of the speed profile above [m] (exact integral)."""
    t = np.asarray(t, float)
    a = 8.0 / 3.0
    cruise = 8.0 * np.minimum(t, 2.0)
    dt = np.clip(t - 2.0, 0.0, 3.0)
    return cruise + 8.0 * dt - 0.5 * a * dt**2


def _agent(tid: int, name: str, x: float, y: float, heading: float,
           color: tuple[int, int, int]) -> AgentState:
    length, width, height = CLASS_DIMENSIONS[name]
    return AgentState(tid, CATEGORIES.index(name), x, y, heading, length, width, height, color)


def agents(session: str, t: float) -> list[AgentState]:
    """The session's agents at time ``t``; id 1 is the risk agent."""
    other = _agent(2, "car", 90.0 - 5.0 * t, 1.75, np.pi, (40, 90, 200))
    if session == TRAIN:
        risk = _agent(1, "truck", 36.0, EGO_Y, 0.0, (200, 40, 40))
    elif session == VAL:
        risk = _agent(1, "person", 40.0, -4.5 + 1.0 * min(t, 5.0), np.pi / 2, (230, 200, 60))
    else:
        x = 30.0 + 4.0 * min(t, 2.5) - 0.8 * min(t, 2.5) ** 2
        risk = _agent(1, "car", x, EGO_Y, 0.0, (60, 160, 70))
    return [risk, other]


@dataclass
class Fixture:
    """Where the tree is and what the tests can check against."""

    root: Path
    layout: Path  # settings file: 2 train sessions, 1 test
    detections: Path  # folder of per-session detection csv files
    key_boxes: dict[str, np.ndarray]  # annotated box [px, 356 x 200] of each session's risk agent
    key_detections: dict[str, np.ndarray]  # detected boxes [px, 356 x 200] at KEY_FRAME, id order


def _eaf(stop_from: float, cause: str) -> str:
    end = int(SECONDS * 1000)
    start = int(stop_from * 1000)
    ann = ("<ANNOTATION><ALIGNABLE_ANNOTATION ANNOTATION_ID=\"{a}\" TIME_SLOT_REF1=\"{r1}\" "
           "TIME_SLOT_REF2=\"{r2}\"><ANNOTATION_VALUE>{v}</ANNOTATION_VALUE>"
           "</ALIGNABLE_ANNOTATION></ANNOTATION>")
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<ANNOTATION_DOCUMENT AUTHOR="" FORMAT="2.7" VERSION="2.7">
  <HEADER MEDIA_FILE="" TIME_UNITS="milliseconds"/>
  <TIME_ORDER>
    <TIME_SLOT TIME_SLOT_ID="ts0" TIME_VALUE="0"/>
    <TIME_SLOT TIME_SLOT_ID="ts1" TIME_VALUE="{start}"/>
    <TIME_SLOT TIME_SLOT_ID="ts2" TIME_VALUE="{end}"/>
  </TIME_ORDER>
  <TIER TIER_ID="Operation_Goal-oriented">{ann.format(a="a1", r1="ts0", r2="ts2",
                                                       v="background")}</TIER>
  <TIER TIER_ID="Operation_Stimulus-driven">{ann.format(a="a2", r1="ts1", r2="ts2",
                                                         v="Stop 4 " + cause)}</TIER>
  <TIER TIER_ID="Cause">{ann.format(a="a3", r1="ts1", r2="ts2", v=cause)}</TIER>
</ANNOTATION_DOCUMENT>
"""


def _norm_box(box: np.ndarray) -> str:
    x1, y1, x2, y2 = (float(v) for v in box)
    cx, cy, w, h = (x1 + x2) / 2 / W, (y1 + y2) / 2 / H, (x2 - x1) / W, (y2 - y1) / H
    return f"{cx:.6f} {cy:.6f} {w:.6f} {h:.6f}"


def write_hdd_tree(root: Path, *, broken_session: bool = False) -> Fixture:
    """Write the tree under ``root`` (module docstring).

    With ``broken_session``, a fourth session listed in the test split has no ``.eaf`` file.
    """
    renderer = Renderer(road(), default_intrinsics(W, H), W, H, seed=0)
    times = np.arange(int(SECONDS * FPS)) / FPS
    lists: dict[str, list[str]] = {c: [] for c in (*CAUSE_LABEL, "crossing_vehicle")}
    key_boxes, key_dets = {}, {}
    for session in SESSIONS:
        cam = root / "camera" / session
        cam.mkdir(parents=True)
        det_rows = ["frame,x1,y1,x2,y2,score,category"]
        for k, t in enumerate(times):
            ego = EgoState(float(ego_x(t)), EGO_Y, 0.0, float(ego_speed(t)))
            scene_agents = agents(session, float(t))
            fr = renderer.render(FrameScene(ego, scene_agents))
            frame = FIRST_FRAME + k
            Image.fromarray(fr.rgb).resize((W * SCALE, H * SCALE), Image.Resampling.BILINEAR) \
                .save(cam / f"{frame:06d}.jpg", quality=92)
            seen = fr.in_view & (fr.visible_fraction > 0.1)
            for a, box, ok in zip(scene_agents, fr.boxes, seen, strict=True):
                if ok:
                    x1, y1, x2, y2 = (float(v) * SCALE for v in box)
                    det_rows.append(f"{frame},{x1:.2f},{y1:.2f},{x2:.2f},{y2:.2f},0.9,"
                                    f"{CATEGORIES[a.category]}")
            if frame == KEY_FRAME:
                assert seen[0], f"{session}: the risk agent must be visible at the key frame"
                # as the csv gives them: 2 decimals in source pixels
                key_dets[session] = np.round(fr.boxes[seen].astype(np.float64) * SCALE,
                                             2) / SCALE
                key_boxes[session] = fr.boxes[0].astype(np.float64) + [1, 1, -1, -1]
        (cam / "timestamps.csv").write_text("frame,timestamp\n" + "".join(
            f"{FIRST_FRAME + k},{T0 + t:.6f}\n" for k, t in enumerate(times)))
        (root / "detections").mkdir(exist_ok=True)
        (root / "detections" / f"{session}.csv").write_text("\n".join(det_rows) + "\n")
        can_t = np.arange(0.0, SECONDS, 0.1)
        (root / "can").mkdir(exist_ok=True)
        (root / "can" / f"{session}.csv").write_text("timestamp,speed,yaw_rate\n" + "".join(
            f"{T0 + t:.3f},{3.6 * ego_speed(np.array(t)):.4f},0.0\n" for t in can_t))
        (root / "eaf").mkdir(exist_ok=True)
        stop_from = 4.25  # below 2 m/s from 4.25 s
        eaf = _eaf(stop_from, CAUSE_LABEL[CAUSE_OF[session]])
        (root / "eaf" / f"{session}.eaf").write_text(eaf)
        lists[CAUSE_OF[session]].append(
            f"{session} {session}_clip01 {KEY_FRAME} {_norm_box(key_boxes[session])}")
    lists["crossing_vehicle"].append(f"{TEST} {TEST}_clip02 {KEY_FRAME} 0.5 0.1 0.05 0.05")
    lists["congestion"].append(f"209912310000 209912310000_clip01 {KEY_FRAME} 0.5 0.5 0.1 0.1")
    (root / "risk_lists").mkdir()
    for cause, lines in lists.items():
        (root / "risk_lists" / f"{cause}.txt").write_text("\n".join(lines) + "\n")
    tests = [TEST]
    if broken_session:
        tests.append("201703021200")
        (root / "camera" / tests[-1]).mkdir()
        (root / "camera" / tests[-1] / "timestamps.csv").write_text("frame,timestamp\n")
    (root / "splits").mkdir()
    (root / "splits" / "train.txt").write_text(f"{VAL}\n{TRAIN}\n")  # seed 0 holds out the first
    (root / "splits" / "test.txt").write_text("\n".join(tests) + "\n")
    layout = root / "layout.json"
    layout.write_text(json.dumps({"num_train": 2, "num_test": len(tests)}))
    return Fixture(root, layout, root / "detections", key_boxes, key_dets)
